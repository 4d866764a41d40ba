//! A second `.skc` reader, written from `cache-format.md` alone: plain byte offsets, its own
//! CRC-32 and FNV-1a, no type from the project's crates. It parses caches the pre-pass writes
//! (quantised and full precision) and must agree with `skin_core::cache` on every field and
//! every decoded sample, and refuse what the document says a reader refuses. If the document and
//! the code drift apart, this test fails.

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

    #[derive(Debug, Clone, Copy)]
    pub struct Section {
        pub record_size: usize,
        pub offset: usize,
        pub length: usize,
    }

    /// A point: (u, v, chart, vertex, tri, b1, b2, front_first, front_count, back_first, back_count).
    pub type Point = (f32, f32, u32, u32, u32, f32, f32, u32, u32, u32, u32);

    /// A sample: (tri, b1, b2, pdf_uv, u, v, chart), uv computed from RTUV as the document says.
    pub type Sample = (u32, f64, f64, f64, f64, f64, u32);

    #[derive(Debug)]
    pub struct Parsed {
        pub version: u32,
        pub flags: u32,
        pub sampler: u32,
        pub front_probes: u32,
        pub back_rays: u32,
        pub seed: u64,
        pub topology_hash: u64,
        pub point_count: u32,
        pub chart_count: u32,
        pub triangle_count: u32,
        pub attenuation: [f32; 3],
        pub r_max: f32,
        pub back_cone_deg: f32,
        pub points: Vec<Point>,
        pub tri_chart: Vec<u32>,
        pub front: Vec<Sample>,
        pub back: Vec<Sample>,
        /// Header words 148 and 152: the normalisation's probe and ray counts.
        pub norm_counts: (u32, u32),
        /// NORM, when those are not both 0: per point, front then back factors per channel.
        pub norm: Option<Vec<[f32; 6]>>,
    }

    pub fn parse(b: &[u8]) -> Result<Parsed, String> {
        if b.len() < 16 || &b[0..8] != b"SKINCACH" {
            return Err("not a cache".into());
        }
        let version = u32_at(b, 8);
        if version != 2 {
            return Err(format!("version {version}"));
        }
        if b.len() < 160 || u32_at(b, 12) != 0x0102_0304 || u32_at(b, 16) != 160 {
            return Err("bad endian mark or header size".into());
        }
        let mut header = b[0..160].to_vec();
        header[144..148].fill(0);
        if crc32(&header) != u32_at(b, 144) {
            return Err("header crc".into());
        }
        let n = u32_at(b, 44) as usize;
        let mut sections = std::collections::HashMap::new();
        for i in 0..n {
            let e = 160 + 32 * i;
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
        let quantised = u32_at(b, 20) & 1 != 0;
        let sec = |t: &str, size: usize| -> Result<Section, String> {
            let s = *sections.get(t).ok_or(format!("no {t}"))?;
            if s.record_size != size {
                return Err(format!("{t} record size {}", s.record_size));
            }
            Ok(s)
        };
        let triangle_count = u32_at(b, 96);
        let pts = sec("PNTS", 48)?;
        let points: Vec<Point> = (0..pts.length / 48)
            .map(|i| {
                let o = pts.offset + 48 * i;
                (
                    f32_at(b, o),
                    f32_at(b, o + 4),
                    u32_at(b, o + 8),
                    u32_at(b, o + 12),
                    u32_at(b, o + 16),
                    f32_at(b, o + 20),
                    f32_at(b, o + 24),
                    u32_at(b, o + 28),
                    u32_at(b, o + 32),
                    u32_at(b, o + 36),
                    u32_at(b, o + 40),
                )
            })
            .collect();
        let tc = sec("TCHR", 4)?;
        let tri_chart: Vec<u32> = (0..tc.length / 4)
            .map(|i| u32_at(b, tc.offset + 4 * i))
            .collect();
        let ruv = sec("RTUV", 24)?;
        if tri_chart.len() != triangle_count as usize || ruv.length / 24 != triangle_count as usize
        {
            return Err("triangle tables disagree with the header".into());
        }
        let rest_uv = |t: usize, k: usize| f32_at(b, ruv.offset + 24 * t + 4 * k) as f64;
        let set = |t: &str,
                   bar: &str,
                   pdf: &str,
                   lmin: f32,
                   lstep: f32,
                   count: u64|
         -> Result<Vec<Sample>, String> {
            let (bs, ps) = if quantised { (4, 2) } else { (8, 4) };
            let (ts, bsec, psec) = (sec(t, 4)?, sec(bar, bs)?, sec(pdf, ps)?);
            let n = ts.length / 4;
            if n as u64 != count || bsec.length / bs != n || psec.length / ps != n {
                return Err(format!("{t} counts"));
            }
            (0..n)
                .map(|i| {
                    let tri = u32_at(b, ts.offset + 4 * i);
                    if tri >= triangle_count || tri_chart[tri as usize] == u32::MAX {
                        return Err(format!("{t} sample {i} off every chart"));
                    }
                    let (b1, b2, p) = if quantised {
                        (
                            u16_at(b, bsec.offset + 4 * i) as f64 / 65535.0,
                            u16_at(b, bsec.offset + 4 * i + 2) as f64 / 65535.0,
                            2f64.powf(
                                lmin as f64 + u16_at(b, psec.offset + 2 * i) as f64 * lstep as f64,
                            ),
                        )
                    } else {
                        (
                            f32_at(b, bsec.offset + 8 * i) as f64,
                            f32_at(b, bsec.offset + 8 * i + 4) as f64,
                            f32_at(b, psec.offset + 4 * i) as f64,
                        )
                    };
                    let t = tri as usize;
                    let u = rest_uv(t, 0)
                        + b1 * (rest_uv(t, 2) - rest_uv(t, 0))
                        + b2 * (rest_uv(t, 4) - rest_uv(t, 0));
                    let v = rest_uv(t, 1)
                        + b1 * (rest_uv(t, 3) - rest_uv(t, 1))
                        + b2 * (rest_uv(t, 5) - rest_uv(t, 1));
                    Ok((tri, b1, b2, p, u, v, tri_chart[t]))
                })
                .collect()
        };
        let front = set(
            "FTRI",
            "FBAR",
            "FPDF",
            f32_at(b, 128),
            f32_at(b, 132),
            u64_at(b, 72),
        )?;
        let back = set(
            "BTRI",
            "BBAR",
            "BPDF",
            f32_at(b, 136),
            f32_at(b, 140),
            u64_at(b, 80),
        )?;
        for p in &points {
            if (p.7 + p.8) as usize > front.len()
                || (p.9 + p.10) as usize > back.len()
                || p.4 >= triangle_count
            {
                return Err("point out of range".into());
            }
        }
        let norm_counts = (u32_at(b, 148), u32_at(b, 152));
        let norm = if norm_counts != (0, 0) {
            let ns = sec("NORM", 24)?;
            if ns.length / 24 != points.len() {
                return Err("NORM count".into());
            }
            let recs: Vec<[f32; 6]> = (0..points.len())
                .map(|i| std::array::from_fn(|c| f32_at(b, ns.offset + 24 * i + 4 * c)))
                .collect();
            if recs.iter().flatten().any(|v| !(v.is_finite() && *v >= 0.0)) {
                return Err("NORM factor negative or not finite".into());
            }
            Some(recs)
        } else {
            None
        };
        Ok(Parsed {
            norm_counts,
            norm,
            version,
            flags: u32_at(b, 20),
            sampler: u32_at(b, 24),
            front_probes: u32_at(b, 36),
            back_rays: u32_at(b, 40),
            seed: u64_at(b, 48),
            topology_hash: u64_at(b, 56),
            point_count: u32_at(b, 88),
            chart_count: u32_at(b, 92),
            triangle_count,
            attenuation: [f32_at(b, 108), f32_at(b, 112), f32_at(b, 116)],
            r_max: f32_at(b, 120),
            back_cone_deg: f32_at(b, 124),
            points,
            tri_chart,
            front,
            back,
        })
    }

    /// The topology hash from a vertex count and a triangle list:
    /// (corner indices, skin, corner uvs u0 v0 u1 v1 u2 v2).
    pub fn topology_hash(vertices: u32, tris: &[([u32; 3], bool, [f32; 6])]) -> u64 {
        let mut bytes = Vec::new();
        bytes.extend_from_slice(&vertices.to_le_bytes());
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

use skin_core::cache::{AlignedBuf, PointsKind};
use skin_core::uv::UvLayout;
use skin_fixtures::shapes;
use skin_prepass::{cache_contents, run, PrepassParams};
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
        assert_eq!((ours.r_max, ours.back_cone_deg), (h.r_max, h.back_cone_deg));
        assert_eq!(ours.topology_hash, h.topology_hash);
        // The ratio estimator's normalisation (front only by default, its masses integrated).
        assert_eq!(ours.norm_counts, (h.norm_front_probes, h.norm_back_rays));
        assert_eq!(
            ours.norm_counts,
            (skin_core::cache::NORM_FRONT_QUADRATURE, 0)
        );
        let norm = ours.norm.as_ref().expect("NORM is written by default");
        let theirs_norm = theirs.norm.expect("the crate reads NORM");
        for (a, b) in norm.iter().zip(theirs_norm) {
            assert_eq!(a[..3], b.front);
            assert_eq!(a[3..], b.back);
        }
        // The topology hash recomputed from the mesh's own arrays, as the document defines it.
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
            reader::topology_hash(mesh.positions.len() as u32, &tris),
            ours.topology_hash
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
                    b.tri,
                    b.b1,
                    b.b2,
                    b.front_first,
                    b.front_count,
                    b.back_first,
                    b.back_count
                )
            );
        }
        assert_eq!(ours.tri_chart, theirs.tri_chart);
        assert!(!ours.front.is_empty() && !ours.back.is_empty());
        for (set, s) in [(&ours.front, &theirs.front), (&ours.back, &theirs.back)] {
            assert_eq!(set.len(), s.len());
            for (i, f) in set.iter().enumerate() {
                let d = s.get(i);
                let (uv, chart) = theirs.sample_uv(s, i);
                assert_eq!(f.0, d.tri);
                assert_eq!(f.6, chart);
                assert!(
                    close(f.1, d.b1 as f64, 1e-6) && close(f.2, d.b2 as f64, 1e-6),
                    "{i}: {f:?} vs {d:?}"
                );
                assert!(
                    close(f.3, d.pdf_uv as f64, 1e-6),
                    "{i}: pdf {} vs {}",
                    f.3,
                    d.pdf_uv
                );
                // f32 or f64 decoding of the barycentrics: the uvs agree to f32 rounding.
                assert!(
                    (f.4 - uv.x).abs() < 1e-7 && (f.5 - uv.y).abs() < 1e-7,
                    "{i}: uv {} {} vs {uv}",
                    f.4,
                    f.5
                );
                // The sample lies where it says: its uv is inside its rest triangle's uvs.
                assert!(f.1 >= 0.0 && f.2 >= 0.0 && f.1 + f.2 <= 1.0 + 1e-6);
            }
        }
    }
}

/// The checks the document lists, made by the independent reader itself: a flipped byte inside
/// a section (its CRC), in the header (the header CRC), a truncated file, and an older version are
/// refused, and the crate refuses the same bytes.
#[test]
fn independent_reader_checks_what_the_document_says() {
    assert_eq!(reader::crc32(b"123456789"), 0xCBF4_3926);
    let (bytes, _) = make_cache(true, PointsKind::Vertices);
    let n = reader::u32_at(&bytes, 44) as usize;
    let frnt = (0..n)
        .map(|i| 160 + 32 * i)
        .find(|&e| &bytes[e..e + 4] == b"FBAR")
        .expect("no FBAR entry in the section table");
    let offset = reader::u64_at(&bytes, frnt + 8) as usize;
    let length = reader::u64_at(&bytes, frnt + 16) as usize;
    assert!(length > 16);
    for at in [offset, offset + length / 2, offset + length - 1] {
        let mut bad = bytes.clone();
        bad[at] ^= 0x04;
        let e = reader::parse(&bad).err();
        assert!(
            e.as_deref().is_some_and(|e| e.contains("FBAR crc")),
            "flip at {at}: {e:?}"
        );
        assert!(AlignedBuf::new(&bad).view(Path::new("x")).is_err());
    }
    let mut bad_header = bytes.clone();
    bad_header[100] ^= 1;
    assert_eq!(
        reader::parse(&bad_header).err().as_deref(),
        Some("header crc")
    );
    assert!(AlignedBuf::new(&bad_header).view(Path::new("x")).is_err());
    let truncated = &bytes[..offset + length / 2];
    assert!(reader::parse(truncated).is_err());
    assert!(AlignedBuf::new(truncated).view(Path::new("x")).is_err());
    let mut old = bytes.clone();
    old[8..12].copy_from_slice(&1u32.to_le_bytes());
    assert!(reader::parse(&old).is_err());
    assert!(AlignedBuf::new(&old).view(Path::new("x")).is_err());
}
