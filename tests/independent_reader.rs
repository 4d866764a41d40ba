//! A second `.skc` reader, written from `cache-format.md` alone: plain byte offsets, its own
//! CRC-32 and FNV-1a, no type from the project's crates. It parses caches the pre-pass writes
//! (quantised and full precision) and must agree with `skin_core::cache` on every field and
//! every decoded sample. If the document and the code drift apart, this test fails.

mod reader {
    pub fn u16_at(b: &[u8], o: usize) -> u16 {
        u16::from_le_bytes([b[o], b[o + 1]])
    }
    pub fn u32_at(b: &[u8], o: usize) -> u32 {
        u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
    }
    pub fn u64_at(b: &[u8], o: usize) -> u64 {
        u32_at(b, o) as u64 | (u32_at(b, o + 4) as u64) << 32
    }
    pub fn f32_at(b: &[u8], o: usize) -> f32 {
        f32::from_bits(u32_at(b, o))
    }
    pub fn f64_at(b: &[u8], o: usize) -> f64 {
        f64::from_bits(u64_at(b, o))
    }

    /// CRC-32, reflected polynomial 0xEDB88320, init and final XOR 0xFFFFFFFF, bit by bit.
    pub fn crc32(data: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &byte in data {
            c ^= byte as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    (c >> 1) ^ 0xEDB8_8320
                } else {
                    c >> 1
                };
            }
        }
        c ^ 0xFFFF_FFFF
    }

    pub fn fnv1a(data: &[u8]) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        for &b in data {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        h
    }

    #[derive(Debug)]
    pub struct Section {
        pub record_size: usize,
        pub offset: usize,
        pub length: usize,
    }

    /// (u, v, chart, vertex, front_first, front_count, back_first, back_count)
    pub type Point = (f32, f32, u32, u32, u32, u32, u32, u32);

    #[derive(Debug)]
    pub struct Parsed {
        pub version: u32,
        pub flags: u32,
        pub sampler: u32,
        pub front_probes: u32,
        pub back_rays: u32,
        pub seed: u64,
        pub fingerprint: u64,
        pub point_count: u32,
        pub chart_count: u32,
        pub triangle_count: u32,
        pub attenuation: [f32; 3],
        pub r_max: f32,
        pub points: Vec<Point>,
        /// (uv_min, uv_max)
        pub charts: Vec<([f32; 2], [f32; 2])>,
        pub tri_chart: Vec<u32>,
        /// (u, v, chart, pdf_uv)
        pub front: Vec<(f64, f64, u32, f32)>,
        pub back: Vec<(f64, f64, u32)>,
    }

    pub fn parse(b: &[u8]) -> Result<Parsed, String> {
        if b.len() < 144 || &b[0..8] != b"SKINCACH" {
            return Err("not a cache".into());
        }
        if u32_at(b, 12) != 0x0102_0304 || u32_at(b, 16) != 144 {
            return Err("bad endian mark or header size".into());
        }
        let version = u32_at(b, 8);
        if version != 1 {
            return Err(format!("version {version}"));
        }
        let mut header = b[0..144].to_vec();
        header[128..132].fill(0);
        if crc32(&header) != u32_at(b, 128) {
            return Err("header crc".into());
        }
        let n = u32_at(b, 44) as usize;
        let mut sections = std::collections::HashMap::new();
        for i in 0..n {
            let e = 144 + 32 * i;
            if e + 32 > b.len() {
                return Err("table".into());
            }
            let tag = String::from_utf8_lossy(&b[e..e + 4]).into_owned();
            let s = Section {
                record_size: u32_at(b, e + 4) as usize,
                offset: u64_at(b, e + 8) as usize,
                length: u64_at(b, e + 16) as usize,
            };
            if !s.offset.is_multiple_of(16)
                || s.offset + s.length > b.len()
                || s.record_size == 0
                || !s.length.is_multiple_of(s.record_size)
            {
                return Err(format!("section {tag} bounds"));
            }
            if crc32(&b[s.offset..s.offset + s.length]) != u32_at(b, e + 24) {
                return Err(format!("section {tag} crc"));
            }
            sections.insert(tag, s);
        }
        let sec = |t: &str| sections.get(t).ok_or(format!("no {t}"));
        let flags = u32_at(b, 20);
        let quantised = flags & 1 != 0;
        let pts = sec("PNTS")?;
        let points = (0..pts.length / 32)
            .map(|i| {
                let o = pts.offset + 32 * i;
                (
                    f32_at(b, o),
                    f32_at(b, o + 4),
                    u32_at(b, o + 8),
                    u32_at(b, o + 12),
                    u32_at(b, o + 16),
                    u32_at(b, o + 20),
                    u32_at(b, o + 24),
                    u32_at(b, o + 28),
                )
            })
            .collect();
        let ch = sec("CHRT")?;
        let charts: Vec<([f32; 2], [f32; 2])> = (0..ch.length / 24)
            .map(|i| {
                let o = ch.offset + 24 * i;
                (
                    [f32_at(b, o), f32_at(b, o + 4)],
                    [f32_at(b, o + 8), f32_at(b, o + 12)],
                )
            })
            .collect();
        let tc = sec("TCHR")?;
        let tri_chart = (0..tc.length / 4)
            .map(|i| u32_at(b, tc.offset + 4 * i))
            .collect();
        let (lmin, lstep) = (f32_at(b, 120), f32_at(b, 124));
        let unq =
            |q: u16, lo: f32, hi: f32| lo as f64 + (q as f64 / 65535.0) * (hi as f64 - lo as f64);
        let fr = sec("FRNT")?;
        let bk = sec("BACK")?;
        let (front, back) = if quantised {
            if fr.record_size != 8 || bk.record_size != 6 {
                return Err("record sizes".into());
            }
            let front = (0..fr.length / 8)
                .map(|i| {
                    let o = fr.offset + 8 * i;
                    let c = u16_at(b, o + 4) as usize;
                    let (lo, hi) = charts[c];
                    let pdf = (lmin + u16_at(b, o + 6) as f32 * lstep).exp2();
                    (
                        unq(u16_at(b, o), lo[0], hi[0]),
                        unq(u16_at(b, o + 2), lo[1], hi[1]),
                        c as u32,
                        pdf,
                    )
                })
                .collect();
            let back = (0..bk.length / 6)
                .map(|i| {
                    let o = bk.offset + 6 * i;
                    let c = u16_at(b, o + 4) as usize;
                    let (lo, hi) = charts[c];
                    (
                        unq(u16_at(b, o), lo[0], hi[0]),
                        unq(u16_at(b, o + 2), lo[1], hi[1]),
                        c as u32,
                    )
                })
                .collect();
            (front, back)
        } else {
            if fr.record_size != 24 || bk.record_size != 24 {
                return Err("record sizes".into());
            }
            let front = (0..fr.length / 24)
                .map(|i| {
                    let o = fr.offset + 24 * i;
                    (
                        f64_at(b, o),
                        f64_at(b, o + 8),
                        u32_at(b, o + 16),
                        f32_at(b, o + 20),
                    )
                })
                .collect();
            let back = (0..bk.length / 24)
                .map(|i| {
                    let o = bk.offset + 24 * i;
                    (f64_at(b, o), f64_at(b, o + 8), u32_at(b, o + 16))
                })
                .collect();
            (front, back)
        };
        Ok(Parsed {
            version,
            flags,
            sampler: u32_at(b, 24),
            front_probes: u32_at(b, 36),
            back_rays: u32_at(b, 40),
            seed: u64_at(b, 48),
            fingerprint: u64_at(b, 56),
            point_count: u32_at(b, 80),
            chart_count: u32_at(b, 84),
            triangle_count: u32_at(b, 88),
            attenuation: [f32_at(b, 100), f32_at(b, 104), f32_at(b, 108)],
            r_max: f32_at(b, 112),
            points,
            charts,
            tri_chart,
            front,
            back,
        })
    }

    /// The fingerprint from a vertex count and a triangle list:
    /// ([i0, i1, i2], is_skin, [u0, v0, u1, v1, u2, v2]) per triangle.
    pub fn fingerprint(vertices: u32, tris: &[([u32; 3], bool, [f32; 6])]) -> u64 {
        let mut bytes = vertices.to_le_bytes().to_vec();
        bytes.extend_from_slice(&(tris.len() as u32).to_le_bytes());
        for (idx, skin, uv) in tris {
            for i in idx {
                bytes.extend_from_slice(&i.to_le_bytes());
            }
            bytes.extend_from_slice(&(*skin as u32).to_le_bytes());
            if *skin {
                for x in uv {
                    bytes.extend_from_slice(&x.to_bits().to_le_bytes());
                }
            }
        }
        fnv1a(&bytes)
    }
}

use skin_core::cache::AlignedBuf;
use skin_core::uv::UvLayout;
use skin_fixtures::shapes;
use skin_prepass::{cache_contents, run, PointsKind, PrepassParams};
use std::path::Path;

fn make_cache(quantised: bool, points: PointsKind) -> (Vec<u8>, skin_core::mesh::Mesh) {
    let mesh = shapes::uv_sphere(1.0, 32, 16);
    let layout = UvLayout::analyse(&mesh, 256);
    let mut p = PrepassParams::from_scene(&skin_core::scene::Scene::default());
    p.attenuation = glam::Vec3::new(3.0, 5.0, 8.0);
    p.front_probes = 16;
    p.back_rays = 8;
    p.quantised = quantised;
    p.points = points;
    p.seed = 42;
    let res = run(&mesh, &layout, &p, &|_| {});
    (
        cache_contents(&mesh, &layout, &res, &p).encode().unwrap(),
        mesh,
    )
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()) + 1e-30
}

#[test]
fn independent_reader_agrees_with_the_crate() {
    for (quantised, points) in [
        (true, PointsKind::Vertices),
        (false, PointsKind::Vertices),
        (true, PointsKind::Texels(32)),
    ] {
        let (bytes, mesh) = make_cache(quantised, points);
        let ours = reader::parse(&bytes).expect("the independent reader refused a good cache");
        let buf = AlignedBuf::new(&bytes);
        let theirs = buf.view(Path::new("mem.skc")).unwrap();
        let h = &theirs.header;
        assert_eq!(ours.version, h.version);
        assert_eq!(ours.flags, h.flags);
        assert_eq!(ours.sampler, h.sampler);
        assert_eq!(
            (ours.front_probes, ours.back_rays, ours.seed),
            (h.front_probes, h.back_rays, h.seed)
        );
        assert_eq!(
            (ours.point_count, ours.chart_count, ours.triangle_count),
            (h.point_count, h.chart_count, h.triangle_count)
        );
        assert_eq!(ours.attenuation, h.attenuation);
        assert_eq!(ours.r_max, h.r_max);
        assert_eq!(ours.fingerprint, h.uv_fingerprint);
        // The fingerprint recomputed from the mesh's own arrays, as the document defines it.
        let tris: Vec<([u32; 3], bool, [f32; 6])> = mesh
            .triangles
            .iter()
            .map(|t| {
                let uv = |i: u32| mesh.uvs[i as usize];
                (
                    *t,
                    true,
                    [
                        uv(t[0]).x,
                        uv(t[0]).y,
                        uv(t[1]).x,
                        uv(t[1]).y,
                        uv(t[2]).x,
                        uv(t[2]).y,
                    ],
                )
            })
            .collect();
        assert_eq!(
            reader::fingerprint(mesh.positions.len() as u32, &tris),
            ours.fingerprint
        );
        assert_eq!(ours.points.len(), theirs.points.len());
        for (a, b) in ours.points.iter().zip(theirs.points) {
            assert_eq!(
                *a,
                (
                    b.u,
                    b.v,
                    b.chart,
                    b.vertex,
                    b.front_first,
                    b.front_count,
                    b.back_first,
                    b.back_count
                )
            );
        }
        assert_eq!(ours.tri_chart, theirs.tri_chart);
        assert_eq!(ours.charts.len(), theirs.charts.len());
        assert!(!ours.front.is_empty() && !ours.back.is_empty());
        assert_eq!(ours.front.len(), theirs.front_len());
        for (i, f) in ours.front.iter().enumerate() {
            let s = theirs.front(i);
            assert_eq!(f.2, s.chart);
            assert!(
                close(f.0, s.uv.x, 1e-6) && close(f.1, s.uv.y, 1e-6),
                "front {i}: {f:?} vs {s:?}"
            );
            assert!(
                close(f.3 as f64, s.pdf_uv as f64, 1e-6),
                "front {i}: pdf {} vs {}",
                f.3,
                s.pdf_uv
            );
        }
        assert_eq!(ours.back.len(), theirs.back_len());
        for (i, bk) in ours.back.iter().enumerate() {
            let s = theirs.back(i);
            assert_eq!(bk.2, s.chart);
            assert!(close(bk.0, s.uv.x, 1e-6) && close(bk.1, s.uv.y, 1e-6));
        }
        // Every point's samples are in range, as the document promises a validated file is.
        for p in &ours.points {
            assert!(
                (p.4 + p.5) as usize <= ours.front.len() && (p.6 + p.7) as usize <= ours.back.len()
            );
        }
    }
}

/// The checks the document lists, made by the independent reader itself: a flipped byte inside
/// a section (its CRC), in the header (the header CRC) or a truncated file is refused, and the
/// crate refuses the same bytes.
#[test]
fn independent_reader_checks_what_the_document_says() {
    assert_eq!(reader::crc32(b"123456789"), 0xCBF4_3926);
    let (bytes, _) = make_cache(true, PointsKind::Vertices);
    // Find the FRNT section through the table, as the document lays it out.
    let n = reader::u32_at(&bytes, 44) as usize;
    let frnt = (0..n)
        .map(|i| 144 + 32 * i)
        .find(|&e| &bytes[e..e + 4] == b"FRNT")
        .expect("no FRNT entry in the section table");
    let offset = reader::u64_at(&bytes, frnt + 8) as usize;
    let length = reader::u64_at(&bytes, frnt + 16) as usize;
    assert!(length > 16);
    for at in [offset, offset + length / 2, offset + length - 1] {
        let mut bad = bytes.clone();
        bad[at] ^= 0x04;
        let e = reader::parse(&bad).err();
        assert!(
            e.as_deref().is_some_and(|e| e.contains("FRNT crc")),
            "flip at {at}: {e:?}"
        );
        assert!(AlignedBuf::new(&bad).view(Path::new("x")).is_err());
    }
    let mut bad_header = bytes.clone();
    bad_header[96] ^= 1;
    assert_eq!(
        reader::parse(&bad_header).err().as_deref(),
        Some("header crc")
    );
    assert!(AlignedBuf::new(&bad_header).view(Path::new("x")).is_err());
    let truncated = &bytes[..offset + length / 2];
    assert!(reader::parse(truncated).is_err());
    assert!(AlignedBuf::new(truncated).view(Path::new("x")).is_err());
}
