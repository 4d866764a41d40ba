//! The format's own tests: round trips, corruption, truncation, versions, record sizes.

use super::view::{Bary, Pdf};
use super::*;
use glam::Vec3;
use std::path::Path;

fn contents(quantised: bool) -> CacheContents {
    let chart = |lo: [f32; 2], hi: [f32; 2], flags: u32| ChartRecord {
        uv_min: lo,
        uv_max: hi,
        flags,
        triangle_count: 2,
        uv_area: 0.1,
        uv_centroid: [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0],
        rest_centroid: [0.0, 1.0, 2.0],
    };
    let s = |tri, b1, b2, pdf_uv| Sample {
        tri,
        b1,
        b2,
        pdf_uv,
    };
    CacheContents {
        quantised,
        sampler: SamplerKind::Mis,
        points: PointsKind::Vertices,
        front_probes: 2,
        back_rays: 4,
        seed: 7,
        topology_hash: 0xdead_beef,
        layout_hash: 0xfeed,
        triangle_count: 5,
        vertex_count: 9,
        mm_per_unit: 18.0,
        attenuation: Vec3::new(1.0, 2.0, 3.0),
        r_max: 9.2,
        back_cone_deg: 90.0,
        front_enabled: true,
        back_enabled: true,
        point_records: vec![PointRecord {
            u: 0.3,
            v: 0.5,
            chart: 0,
            vertex: 0,
            tri: 1,
            b1: 0.0,
            b2: 1.0,
            front_first: 0,
            front_count: 3,
            back_first: 0,
            back_count: 1,
            reserved: 0,
        }],
        charts: vec![
            chart([0.1, 0.2], [0.5, 0.9], 0),
            chart([0.5, 0.0], [1.0, 0.4], 1),
        ],
        tri_chart: vec![0, 0, 0, 1, 1],
        rest_uv: vec![[0.1, 0.2, 0.5, 0.2, 0.1, 0.9]; 5],
        rest_points: vec![[0, NO_POINT, NO_POINT]; 5],
        front: vec![
            s(0, 0.2, 0.3, 12.5),
            s(3, 0.9, 0.1, 3.0e4),
            s(2, 0.0, 0.0, 0.02),
        ],
        back: vec![s(4, 0.25, 0.5, 7.0)],
        norm: vec![NormRecord {
            front: [0.9, 1.1, 1.3],
            back: [2.5, 1.0, 0.0],
        }],
        norm_front_probes: 32,
        norm_back_rays: 64,
    }
}

#[test]
fn round_trip_full_is_exact_and_quantised_is_close() {
    for q in [false, true] {
        let c = contents(q);
        let bytes = c.encode().unwrap();
        let buf = AlignedBuf::new(&bytes);
        let v = buf.view(Path::new("t.skc")).unwrap();
        assert_eq!(v.quantised(), q);
        assert_eq!(v.points, &c.point_records[..]);
        assert_eq!(v.charts, &c.charts[..]);
        assert_eq!(v.rest_uv, &c.rest_uv[..]);
        assert_eq!(v.norm, Some(&c.norm[..]));
        assert_eq!(
            (v.header.norm_front_probes, v.header.norm_back_rays),
            (32, 64)
        );
        for (set, got) in [(&c.front, &v.front), (&c.back, &v.back)] {
            for (i, s) in set.iter().enumerate() {
                let d = got.get(i);
                assert_eq!(d.tri, s.tri);
                // Barycentrics to half a 16-bit step; the log2 density scale here spans
                // log2(3e4/0.02) = 20.5 octaves: step 3.1e-4, rounding to half of it.
                let (tb, tp) = if q {
                    (
                        0.5 / 65535.0 + 1e-7,
                        2f32.powf(20.6 / 65535.0 / 2.0) - 1.0 + 1e-6,
                    )
                } else {
                    (0.0, 0.0)
                };
                assert!(
                    (d.b1 - s.b1).abs() <= tb && (d.b2 - s.b2).abs() <= tb,
                    "{d:?} {s:?}"
                );
                assert!(
                    ((d.pdf_uv - s.pdf_uv) / s.pdf_uv).abs() <= tp,
                    "{d:?} {s:?}"
                );
            }
        }
        // The uv of a sample is its rest triangle's uvs at its barycentrics.
        let (uv, chart) = v.sample_uv(&v.front, 0);
        let (b1, b2) = v.front.bary(0);
        let want = glam::DVec2::new(0.1, 0.2)
            + glam::DVec2::new(0.4, 0.0) * b1 as f64
            + glam::DVec2::new(0.0, 0.7) * b2 as f64;
        assert!((uv - want).length() < 1e-7 && chart == 0);
    }
}

/// The encoder writes its sections in parallel, 16 384 records and 256 kB of checksum a task:
/// a cache of 100 003 front samples (seven tasks, the last one short) opens (every section's
/// CRC-32 is checked against a serial hash of its bytes), and every record is the serial
/// definition's, bit for bit: the triangle, `quantise_bary`, and the density's 16-bit code
/// `round((log2 pdf - min) / step)` on the header's scale (full precision: the f32s themselves).
#[test]
fn parallel_encoding_is_the_serial_definition() {
    for q in [false, true] {
        let mut c = contents(q);
        let n = 100_003;
        c.front = (0..n)
            .map(|i| {
                let t = (i * 7919 % 1000) as f32 / 1000.0;
                Sample {
                    tri: (i % 5) as u32,
                    b1: t * 0.6,
                    b2: (1.0 - t) * 0.4,
                    pdf_uv: 0.02 * (1.0 + i as f32 * 0.37).powf(1.3),
                }
            })
            .collect();
        c.point_records[0].front_count = n as u32;
        let bytes = c.encode().unwrap();
        let buf = AlignedBuf::new(&bytes);
        let v = buf.view(Path::new("t.skc")).unwrap();
        assert_eq!(v.front.len(), n);
        let (lmin, step) = (v.header.front_pdf_log2_min, v.header.front_pdf_log2_step);
        for (i, s) in c.front.iter().enumerate() {
            assert_eq!(v.front.tri[i], s.tri, "sample {i}");
            match (v.front.bary, v.front.pdf) {
                (Bary::Quantised(b), Pdf::Quantised { q: p, .. }) => {
                    assert_eq!(b[i], quantise_bary(s.b1, s.b2), "sample {i}");
                    let code = ((s.pdf_uv.log2() - lmin) / step)
                        .round()
                        .clamp(0.0, 65535.0);
                    assert_eq!(p[i], code as u16, "sample {i}");
                }
                (Bary::Full(b), Pdf::Full(p)) => {
                    assert_eq!(b[i], [s.b1, s.b2], "sample {i}");
                    assert_eq!(p[i].to_bits(), s.pdf_uv.to_bits(), "sample {i}");
                }
                _ => panic!("precision flags disagree"),
            }
        }
        // The scale spans exactly the densities present.
        let logs = c.front.iter().map(|s| s.pdf_uv.log2());
        let (lo, hi) = logs.fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), l| {
            (a.min(l), b.max(l))
        });
        assert_eq!(lmin, lo);
        assert_eq!(step, ((hi - lo) / 65535.0).max(1e-9));
    }
}

/// A sample set encoded from runs ([`SampleParts`], as the pre-pass hands its chunks' samples
/// over) gives the bytes of the same set encoded from one vector: 100 003 front and 30 001 back
/// samples cut into runs of lengths 0 to 40 000 (empty runs among them, at the start, the end
/// and where a run ends on an encoder task's boundary), quantised and full. And a bad density
/// in a run is named as in the vector. Mutations that fail it: a run entered one sample late,
/// or each run's last sample dropped.
#[test]
fn encoding_from_runs_is_encoding_the_vector() {
    let make = |n: usize, salt: usize| -> Vec<Sample> {
        (0..n)
            .map(|i| {
                let t = ((i + salt) * 7919 % 1000) as f32 / 1000.0;
                Sample {
                    tri: (i % 5) as u32,
                    b1: t * 0.6,
                    b2: (1.0 - t) * 0.4,
                    pdf_uv: 0.02 * (1.0 + (i + salt) as f32 * 0.37).powf(1.3),
                }
            })
            .collect()
    };
    fn cut<'a>(v: &'a [Sample], lens: &[usize]) -> Vec<&'a [Sample]> {
        let mut runs: Vec<&[Sample]> = vec![&v[..0]];
        let (mut at, mut k) = (0, 0);
        while at < v.len() {
            let n = lens[k % lens.len()].min(v.len() - at);
            runs.push(&v[at..at + n]);
            at += n;
            k += 1;
        }
        runs.push(&v[v.len()..]);
        runs
    }
    for q in [false, true] {
        let mut c = contents(q);
        let (front, back) = (make(100_003, 0), make(30_001, 17));
        c.point_records[0].front_count = front.len() as u32;
        c.point_records[0].back_count = back.len() as u32;
        (c.front, c.back) = (front.clone(), back.clone());
        let want = c.encode().unwrap();
        (c.front, c.back) = (Vec::new(), Vec::new());
        let lens = [1, 0, 16_383, 1, 16_384, 0, 7, 40_000, 3];
        let (fr, br) = (cut(&front, &lens), cut(&back, &[0, 5, 16_384, 2]));
        assert!(fr.len() > 8 && br.len() > 4);
        let got = c
            .encode_samples(&SampleParts::new(fr), &SampleParts::new(br))
            .unwrap();
        assert!(got == want, "quantised {q}: the bytes differ");
        // A bad density, named by the runs as by the vector.
        let mut bad = front.clone();
        bad[50_000].pdf_uv = f32::NAN;
        (c.front, c.back) = (bad.clone(), back.clone());
        let want = c.encode().unwrap_err().to_string();
        (c.front, c.back) = (Vec::new(), Vec::new());
        let got = c
            .encode_samples(
                &SampleParts::new(cut(&bad, &lens)),
                &SampleParts::one(&back),
            )
            .unwrap_err()
            .to_string();
        assert_eq!(got, want);
    }
}

/// The frame's per-code table of inverse densities is the per-sample decode bit for bit, for
/// every sample of a quantised set whose 100 003 densities span a 60x range (so most codes
/// occur), and there is no table for a full-precision set.
#[test]
fn inverse_densities_by_code_are_the_per_sample_decode() {
    for q in [false, true] {
        let mut c = contents(q);
        let n = 100_003;
        c.front = (0..n)
            .map(|i| Sample {
                tri: (i % 5) as u32,
                b1: 0.25,
                b2: 0.25,
                pdf_uv: 0.05 * (1.0 + i as f32 * 0.000_6).powi(2),
            })
            .collect();
        c.point_records[0].front_count = n as u32;
        let bytes = c.encode().unwrap();
        let buf = AlignedBuf::new(&bytes);
        let v = buf.view(Path::new("t.skc")).unwrap();
        let Some(table) = v.front.inv_pdf_by_code() else {
            assert!(!q, "a quantised set has a table");
            assert!(v.front.pdf_codes().is_none());
            continue;
        };
        assert!(q, "a full-precision set has no table");
        assert_eq!(table.len(), 65536);
        let codes = v.front.pdf_codes().unwrap();
        for i in 0..n {
            let want = 1.0 / v.front.pdf(i);
            assert_eq!(
                table[codes[i] as usize].to_bits(),
                want.to_bits(),
                "sample {i}"
            );
        }
        let distinct: std::collections::HashSet<u16> = codes.iter().copied().collect();
        assert!(distinct.len() > 30_000, "{} codes", distinct.len());
    }
}

#[test]
fn quantised_barycentrics_stay_in_their_triangle() {
    for (b1, b2) in [(0.5, 0.5), (0.49999, 0.50001), (1.0, 0.0), (0.7, 0.30001)] {
        let q = quantise_bary(b1, b2);
        assert!(q[0] as u32 + q[1] as u32 <= 65535, "{b1} {b2} -> {q:?}");
    }
}

#[test]
fn every_single_byte_flip_is_caught() {
    let bytes = contents(true).encode().unwrap();
    for i in 0..bytes.len() {
        let mut b = bytes.clone();
        b[i] ^= 0x10;
        let buf = AlignedBuf::new(&b);
        let r = buf.view(Path::new("t.skc"));
        // Flips inside padding bytes between sections are not covered by any checksum and
        // change nothing that is read; everything else must be refused.
        if r.is_ok() {
            assert!(is_padding(&bytes, i), "flip at byte {i} went unnoticed");
        }
    }
}

fn is_padding(bytes: &[u8], i: usize) -> bool {
    let h: Header = bytemuck::pod_read_unaligned(&bytes[..HEADER_SIZE]);
    let n = h.section_count as usize;
    let table_end = HEADER_SIZE + n * std::mem::size_of::<SectionEntry>();
    if i < table_end {
        // Reserved fields of the table are not checksummed either.
        let e = (i - HEADER_SIZE) % std::mem::size_of::<SectionEntry>();
        return i >= HEADER_SIZE && e >= 28;
    }
    (0..n).all(|k| {
        let o = HEADER_SIZE + k * std::mem::size_of::<SectionEntry>();
        let e: SectionEntry =
            bytemuck::pod_read_unaligned(&bytes[o..o + std::mem::size_of::<SectionEntry>()]);
        !(e.offset as usize <= i && i < (e.offset + e.length) as usize)
    })
}

#[test]
fn truncation_and_other_versions_are_refused() {
    let bytes = contents(false).encode().unwrap();
    for len in [0, 10, HEADER_SIZE, bytes.len() - 16] {
        let buf = AlignedBuf::new(&bytes[..len]);
        assert!(buf.view(Path::new("t.skc")).is_err(), "len {len}");
    }
    for (version, word) in [(3u32, "newer"), (1, "older")] {
        let mut other = bytes.clone();
        other[8..12].copy_from_slice(&version.to_le_bytes());
        let e = AlignedBuf::new(&other)
            .view(Path::new("t.skc"))
            .err()
            .unwrap();
        assert!(e.to_string().contains(word), "{e}");
    }
}

#[test]
fn samples_off_every_chart_are_refused() {
    let mut c = contents(false);
    c.front[1].tri = 7; // past the five triangles
    let e = AlignedBuf::new(&c.encode().unwrap())
        .view(Path::new("t.skc"))
        .err()
        .unwrap();
    assert!(e.to_string().contains("front sample 1"), "{e}");
    let mut c = contents(false);
    c.tri_chart[3] = crate::uv::NO_CHART;
    let e = AlignedBuf::new(&c.encode().unwrap())
        .view(Path::new("t.skc"))
        .err()
        .unwrap();
    assert!(e.to_string().contains("no chart"), "{e}");
}

/// The reader checks a cache's millions of samples in parallel chunks, and still names the first
/// bad one, as a serial scan would: 100 000 samples with triangles off the mesh at 90 000
/// (a later chunk, checked first by whichever thread gets there) and 20 000.
#[test]
fn the_first_bad_sample_of_a_large_cache_is_the_one_named() {
    let mut c = contents(false);
    c.front = (0..100_000)
        .map(|i| Sample {
            tri: (i % 5) as u32,
            b1: 0.25,
            b2: 0.25,
            pdf_uv: 1.0,
        })
        .collect();
    c.point_records[0].front_count = 100_000;
    c.front[90_000].tri = 7;
    c.front[20_000].tri = 9;
    let e = AlignedBuf::new(&c.encode().unwrap())
        .view(Path::new("t.skc"))
        .err()
        .unwrap();
    assert!(
        e.to_string()
            .contains("front sample 20000 lies on triangle 9"),
        "{e}"
    );
}

#[test]
fn normalisation_is_optional_and_checked() {
    // A cache without it (an older pre-pass, or --norm-factor 0) reads as the plain estimator.
    let mut c = contents(false);
    c.norm.clear();
    let bytes = c.encode().unwrap();
    let v = AlignedBuf::new(&bytes);
    let v = v.view(Path::new("t.skc")).unwrap();
    assert_eq!(v.norm, None);
    assert_eq!(v.header.section_count, 11);
    // The writer refuses what no reader could use.
    let mut c = contents(false);
    c.norm[0].back[1] = f32::NAN;
    assert!(c
        .encode()
        .unwrap_err()
        .to_string()
        .contains("normalisation"));
    let mut c = contents(false);
    c.norm.push(NormRecord::IDENTITY);
    assert!(c
        .encode()
        .unwrap_err()
        .to_string()
        .contains("2 normalisation records for 1 points"));
    // Fewer mass probes than samples is not a file any pre-pass writes.
    let mut c = contents(false);
    c.norm_front_probes = 1;
    let e = AlignedBuf::new(&c.encode().unwrap())
        .view(Path::new("t.skc"))
        .err()
        .unwrap();
    assert!(e.to_string().contains("fewer than the samples"), "{e}");
}

#[test]
fn record_sizes_are_as_documented() {
    assert_eq!(HEADER_SIZE, 160);
    assert_eq!(std::mem::size_of::<SectionEntry>(), 32);
    assert_eq!(std::mem::size_of::<PointRecord>(), 48);
    assert_eq!(std::mem::size_of::<ChartRecord>(), 48);
    assert_eq!(std::mem::size_of::<NormRecord>(), 24);
    assert_eq!(sample_record_size(true), 10);
    assert_eq!(sample_record_size(false), 16);
}
