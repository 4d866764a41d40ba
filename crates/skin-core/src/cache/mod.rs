//! The UV sample cache (`.skc`): the file the pre-pass writes once per character and every frame
//! job maps. Its bytes are specified in `cache-format.md` at the repository root; this module is
//! the reference implementation of that document, and the two must change together.
//!
//! Records are `#[repr(C)]` little-endian `bytemuck::Pod` structs, read in place from a memory
//! map after the header, the section table and every section's CRC-32 have been checked. Files
//! are written atomically (temporary file in the same directory, fsync, rename), so a frame job
//! that maps the previous cache never sees a half-written one.
//!
//! - this module: the format's constants and record types;
//! - [`encode`]: [`CacheContents`], what the pre-pass hands the writer, and its encoding;
//! - [`view`]: [`CacheView`], the validating zero-copy reader;
//! - [`file`](mod@file): [`Cache`], a mapped cache file, and [`AlignedBuf`], an in-memory one.

pub mod encode;
pub mod file;
pub mod view;

pub use encode::CacheContents;
pub use file::{AlignedBuf, Cache};
pub use view::CacheView;

use bytemuck::{Pod, Zeroable};
use glam::{DVec2, Vec2};

pub const MAGIC: [u8; 8] = *b"SKINCACH";
pub const VERSION: u32 = 1;
pub const ENDIAN_MARK: u32 = 0x0102_0304;
pub const HEADER_SIZE: usize = std::mem::size_of::<Header>();
pub const SECTION_ALIGN: usize = 16;

pub const FLAG_QUANTISED: u32 = 1;
pub const FLAG_FRONT: u32 = 2;
pub const FLAG_BACK: u32 = 4;

/// Chart value of a quantised record that has no chart (never written for a kept sample).
pub const NO_CHART_16: u16 = u16::MAX;

pub const TAG_POINTS: [u8; 4] = *b"PNTS";
pub const TAG_CHARTS: [u8; 4] = *b"CHRT";
pub const TAG_TRI_CHART: [u8; 4] = *b"TCHR";
pub const TAG_FRONT: [u8; 4] = *b"FRNT";
pub const TAG_BACK: [u8; 4] = *b"BACK";

/// Where the shading points are (header field `points_kind`, with `texel_res`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointsKind {
    /// One per vertex of a skin primitive.
    Vertices,
    /// Centres of the covered texels of an N x N grid over the unit UV square.
    Texels(u32),
}

impl std::str::FromStr for PointsKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "vertices" {
            return Ok(PointsKind::Vertices);
        }
        if let Some(n) = s.strip_prefix("texels:") {
            let n: u32 = n.parse().map_err(|_| {
                format!("`{s}`: expected texels:N with N a whole number, e.g. texels:512")
            })?;
            if !(1..=16384).contains(&n) {
                return Err(format!("`{s}`: N must be between 1 and 16384"));
            }
            return Ok(PointsKind::Texels(n));
        }
        Err(format!("`{s}`: expected `vertices` or `texels:N`"))
    }
}

impl PointsKind {
    /// The header's `(points_kind, texel_res)`.
    pub fn to_header(self) -> (u32, u32) {
        match self {
            PointsKind::Vertices => (0, 0),
            PointsKind::Texels(n) => (1, n),
        }
    }

    /// From the header's `(points_kind, texel_res)`; None for a kind this version does not know.
    pub fn from_header(kind: u32, res: u32) -> Option<PointsKind> {
        match (kind, res) {
            (0, _) => Some(PointsKind::Vertices),
            (1, n) if n > 0 => Some(PointsKind::Texels(n)),
            _ => None,
        }
    }
}

/// Which front sampler produced the samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum SamplerKind {
    Mis = 0,
    Paper = 1,
    PaperNoReprobe = 2,
}

impl SamplerKind {
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Mis),
            1 => Some(Self::Paper),
            2 => Some(Self::PaperNoReprobe),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Mis => "mis",
            Self::Paper => "paper",
            Self::PaperNoReprobe => "paper-no-reprobe",
        }
    }
}

/// The fixed 144-byte header at offset 0 (cache-format.md, "Header").
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
#[repr(C)]
pub struct Header {
    pub magic: [u8; 8],
    pub version: u32,
    pub endian: u32,
    pub header_size: u32,
    pub flags: u32,
    pub sampler: u32,
    /// 0: one point per mesh vertex; 1: texel centres.
    pub points_kind: u32,
    pub texel_res: u32,
    pub front_probes: u32,
    pub back_rays: u32,
    pub section_count: u32,
    pub seed: u64,
    pub uv_fingerprint: u64,
    pub front_sample_count: u64,
    pub back_sample_count: u64,
    pub point_count: u32,
    pub chart_count: u32,
    pub triangle_count: u32,
    pub vertex_count: u32,
    pub mm_per_unit: f32,
    /// s per channel per scene unit that the radii were sampled with.
    pub attenuation: [f32; 3],
    pub r_max: f32,
    pub back_cone_deg: f32,
    pub pdf_log2_min: f32,
    pub pdf_log2_step: f32,
    /// CRC-32 (IEEE) of the header's 144 bytes with this field set to zero.
    pub header_crc: u32,
    pub reserved: [u32; 3],
}

/// One entry of the section table that follows the header.
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
#[repr(C)]
pub struct SectionEntry {
    pub tag: [u8; 4],
    pub record_size: u32,
    pub offset: u64,
    pub length: u64,
    pub crc32: u32,
    pub reserved: u32,
}

/// A shading point: its own (u,v) first, as the paper's cacheFrontScatter stores it, then where
/// its samples are.
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
#[repr(C)]
pub struct PointRecord {
    pub u: f32,
    pub v: f32,
    pub chart: u32,
    /// Mesh vertex the point sits on, or u32::MAX for a texel point.
    pub vertex: u32,
    pub front_first: u32,
    pub front_count: u32,
    pub back_first: u32,
    pub back_count: u32,
}

#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
#[repr(C)]
pub struct ChartRecord {
    pub uv_min: [f32; 2],
    pub uv_max: [f32; 2],
    pub flags: u32,
    pub triangle_count: u32,
}

/// Quantised front sample, 8 bytes: uv as 16-bit fractions of its chart's UV box, the chart, and
/// pdf_uv as a 16-bit step on a log2 scale given by the header.
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
#[repr(C)]
pub struct FrontQ {
    pub u: u16,
    pub v: u16,
    pub chart: u16,
    pub pdf: u16,
}

/// Full-precision front sample, 24 bytes: uv in f64, so that the uv round trip adds no error
/// (an f32 uv near 0.5 is only good to 3e-8, a position error that the kernel's exp(-s r) turns
/// into 1e-5 relative for a fast channel on a finely tessellated head).
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
#[repr(C)]
pub struct FrontF {
    pub u: f64,
    pub v: f64,
    pub chart: u32,
    pub pdf_uv: f32,
}

/// Quantised back sample (a hit of a back ray), 6 bytes.
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
#[repr(C)]
pub struct BackQ {
    pub u: u16,
    pub v: u16,
    pub chart: u16,
}

/// Full-precision back sample, 24 bytes.
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
#[repr(C)]
pub struct BackF {
    pub u: f64,
    pub v: f64,
    pub chart: u32,
    pub reserved: u32,
}

/// Bytes per front-sample record: 8 quantised ([`FrontQ`]), 24 full precision ([`FrontF`]).
pub fn front_record_size(quantised: bool) -> usize {
    if quantised {
        std::mem::size_of::<FrontQ>()
    } else {
        std::mem::size_of::<FrontF>()
    }
}

/// A decoded sample: where it is in UV, which chart disambiguates it, and (front only) its density
/// in UV-area measure, `pdf_uv = pdf_area * dA/dUV` at the rest-pose hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub uv: DVec2,
    pub chart: u32,
    pub pdf_uv: f32,
}

pub(crate) fn chart_frac(uv: DVec2, c: &ChartRecord) -> DVec2 {
    let lo = Vec2::from(c.uv_min).as_dvec2();
    let ext = (Vec2::from(c.uv_max).as_dvec2() - lo).max(DVec2::splat(f64::MIN_POSITIVE));
    (uv - lo) / ext
}

pub(crate) fn chart_unfrac(q: DVec2, c: &ChartRecord) -> DVec2 {
    let lo = Vec2::from(c.uv_min).as_dvec2();
    lo + q * (Vec2::from(c.uv_max).as_dvec2() - lo)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uv::Chart;
    use glam::Vec3;
    use std::path::Path;

    fn contents(quantised: bool) -> CacheContents {
        let charts = vec![
            Chart {
                uv_min: Vec2::new(0.1, 0.2),
                uv_max: Vec2::new(0.5, 0.9),
                flags: 0,
                triangle_count: 3,
            },
            Chart {
                uv_min: Vec2::new(0.5, 0.0),
                uv_max: Vec2::new(1.0, 0.4),
                flags: 1,
                triangle_count: 2,
            },
        ];
        let front = vec![
            Sample {
                uv: DVec2::new(0.3, 0.5),
                chart: 0,
                pdf_uv: 12.5,
            },
            Sample {
                uv: DVec2::new(0.7, 0.1),
                chart: 1,
                pdf_uv: 3.0e4,
            },
            Sample {
                uv: DVec2::new(0.45, 0.85),
                chart: 0,
                pdf_uv: 0.02,
            },
        ];
        let back = vec![Sample {
            uv: DVec2::new(0.9, 0.3),
            chart: 1,
            pdf_uv: 1.0,
        }];
        CacheContents {
            quantised,
            sampler: SamplerKind::Mis,
            points: PointsKind::Vertices,
            front_probes: 2,
            back_rays: 4,
            seed: 7,
            uv_fingerprint: 0xdead_beef,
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
                front_first: 0,
                front_count: 3,
                back_first: 0,
                back_count: 1,
            }],
            charts,
            tri_chart: vec![0, 0, 0, 1, 1],
            front,
            back,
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
            for (i, s) in c.front.iter().enumerate() {
                let d = v.front(i);
                assert_eq!(d.chart, s.chart);
                let ch = &c.charts[s.chart as usize];
                let tol_uv = if q {
                    (ch.uv_max - ch.uv_min).max_element() as f64 / 65535.0
                } else {
                    0.0
                };
                assert!((d.uv - s.uv).abs().max_element() <= tol_uv, "{d:?} {s:?}");
                // log2 range here is log2(3e4/0.02) = 20.5 octaves: step 3.1e-4, rounding to half of it.
                let tol_pdf = if q {
                    2f32.powf(20.6 / 65535.0 / 2.0) - 1.0 + 1e-6
                } else {
                    0.0
                };
                assert!(
                    ((d.pdf_uv - s.pdf_uv) / s.pdf_uv).abs() <= tol_pdf,
                    "{d:?} {s:?}"
                );
            }
            assert_eq!(v.back(0).chart, 1);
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
            let o = table_end_entry(bytes, k);
            !(o.offset as usize <= i && i < (o.offset + o.length) as usize)
        })
    }

    fn table_end_entry(bytes: &[u8], k: usize) -> SectionEntry {
        let o = HEADER_SIZE + k * std::mem::size_of::<SectionEntry>();
        bytemuck::pod_read_unaligned(&bytes[o..o + std::mem::size_of::<SectionEntry>()])
    }

    #[test]
    fn truncation_and_newer_versions_are_refused() {
        let bytes = contents(false).encode().unwrap();
        for len in [0, 10, HEADER_SIZE, bytes.len() - 16] {
            let buf = AlignedBuf::new(&bytes[..len]);
            assert!(buf.view(Path::new("t.skc")).is_err(), "len {len}");
        }
        let mut newer = bytes.clone();
        newer[8..12].copy_from_slice(&2u32.to_le_bytes());
        let buf = AlignedBuf::new(&newer);
        let e = buf.view(Path::new("t.skc")).err().unwrap();
        assert!(e.to_string().contains("newer"), "{e}");
    }

    #[test]
    fn record_sizes_are_as_documented() {
        assert_eq!(HEADER_SIZE, 144);
        assert_eq!(std::mem::size_of::<SectionEntry>(), 32);
        assert_eq!(std::mem::size_of::<PointRecord>(), 32);
        assert_eq!(std::mem::size_of::<ChartRecord>(), 24);
        assert_eq!(std::mem::size_of::<FrontQ>(), 8);
        assert_eq!(std::mem::size_of::<FrontF>(), 24);
        assert_eq!(std::mem::size_of::<BackQ>(), 6);
        assert_eq!(std::mem::size_of::<BackF>(), 24);
    }
}
