//! The UV sample cache (`.skc`): the file the pre-pass writes once per character and every frame
//! job maps. Its bytes are specified in `cache-format.md` at the repository root; this module is
//! the reference implementation of that document, and the two must change together.
//!
//! Every sample is addressed by its (u,v) on the rest pose's UV layout (paper 4.3, 4.4), stored
//! as the rest triangle and barycentrics that give it: the uv is the rest UV triangle (section
//! RTUV) interpolated there. A frame mesh with the rest pose's triangles (its topology hash is
//! the header's) uses the (triangle, barycentrics) as they are, with no lookup at all; any other
//! tessellation with the same UV charts resolves the (u,v) on its own triangles once per
//! sequence.
//!
//! Records are little-endian `bytemuck::Pod` arrays, one section per field (struct of arrays),
//! read in place from a memory map after the header, the section table and every section's
//! CRC-32 have been checked. Files are written atomically, so a frame job that maps the previous
//! cache never sees a half-written one.
//!
//! - this module: the format's constants and record types;
//! - [`encode`]: [`CacheContents`], what the pre-pass hands the writer, and its encoding;
//! - [`view`]: [`CacheView`], the validating zero-copy reader;
//! - [`file`](mod@file): [`Cache`], a mapped cache file, and [`AlignedBuf`], an in-memory one.

pub mod encode;
pub mod file;
pub mod view;

pub use encode::{CacheContents, SampleParts};
pub use file::{AlignedBuf, Cache};
pub use view::{CacheView, Samples};

use bytemuck::{Pod, Zeroable};

pub const MAGIC: [u8; 8] = *b"SKINCACH";
pub const VERSION: u32 = 2;
pub const ENDIAN_MARK: u32 = 0x0102_0304;
pub const HEADER_SIZE: usize = std::mem::size_of::<Header>();
pub const SECTION_ALIGN: usize = 16;

pub const FLAG_QUANTISED: u32 = 1;
pub const FLAG_FRONT: u32 = 2;
pub const FLAG_BACK: u32 = 4;

/// A rest-triangle corner without a shading point (texel caches; vertices of non-skin parts).
pub const NO_POINT: u32 = u32::MAX;

pub const TAG_POINTS: [u8; 4] = *b"PNTS";
pub const TAG_CHARTS: [u8; 4] = *b"CHRT";
pub const TAG_TRI_CHART: [u8; 4] = *b"TCHR";
pub const TAG_REST_UV: [u8; 4] = *b"RTUV";
pub const TAG_REST_POINTS: [u8; 4] = *b"RTPT";
pub const TAG_FRONT_TRI: [u8; 4] = *b"FTRI";
pub const TAG_FRONT_BARY: [u8; 4] = *b"FBAR";
pub const TAG_FRONT_PDF: [u8; 4] = *b"FPDF";
pub const TAG_BACK_TRI: [u8; 4] = *b"BTRI";
pub const TAG_BACK_BARY: [u8; 4] = *b"BBAR";
pub const TAG_BACK_PDF: [u8; 4] = *b"BPDF";
/// The ratio estimator's per-point normalisation: optional (header `norm_front_probes` and
/// `norm_back_rays` both 0 when absent), after the eleven.
pub const TAG_NORM: [u8; 4] = *b"NORM";
/// Header `norm_front_probes` when NORM's front masses were integrated by quadrature over the
/// rest surface rather than estimated with N probes (the pre-pass's default): as many probes as
/// a u32 counts, which is what an exact mass stands for. Any reader that checks `N >= K` accepts
/// it.
pub const NORM_FRONT_QUADRATURE: u32 = u32::MAX;

/// Every section of a version-2 file, in the order writers emit them.
pub const SECTIONS: [[u8; 4]; 11] = [
    TAG_POINTS,
    TAG_CHARTS,
    TAG_TRI_CHART,
    TAG_REST_UV,
    TAG_REST_POINTS,
    TAG_FRONT_TRI,
    TAG_FRONT_BARY,
    TAG_FRONT_PDF,
    TAG_BACK_TRI,
    TAG_BACK_BARY,
    TAG_BACK_PDF,
];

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
    /// Points drawn on the rest surface from the front mass quadrature's partition, no rays.
    Area = 3,
}

impl SamplerKind {
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Mis),
            1 => Some(Self::Paper),
            2 => Some(Self::PaperNoReprobe),
            3 => Some(Self::Area),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Mis => "mis",
            Self::Paper => "paper",
            Self::PaperNoReprobe => "paper-no-reprobe",
            Self::Area => "area",
        }
    }
}

/// The fixed 160-byte header at offset 0 (cache-format.md, "Header").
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
    /// FNV-1a 64 of the rest mesh's triangles and uvs (`uv::topology_hash`): a frame mesh with
    /// this hash has the rest pose's triangles, and samples need no lookup.
    pub topology_hash: u64,
    /// FNV-1a 64 of the chart table (`uv::layout_hash`): informational.
    pub layout_hash: u64,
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
    /// Quantised front densities: `pdf = 2^(front_pdf_log2_min + q * front_pdf_log2_step)`.
    pub front_pdf_log2_min: f32,
    pub front_pdf_log2_step: f32,
    /// Quantised back densities, likewise.
    pub back_pdf_log2_min: f32,
    pub back_pdf_log2_step: f32,
    /// CRC-32 (IEEE) of the header's 160 bytes with this field set to zero.
    pub header_crc: u32,
    /// N, the front probes (K included) the NORM masses were estimated with; 0: no NORM;
    /// [`NORM_FRONT_QUADRATURE`]: integrated by quadrature.
    pub norm_front_probes: u32,
    /// The back rays (M included) of NORM's cone transmittance; 0 with no NORM.
    pub norm_back_rays: u32,
    pub reserved: u32,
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

/// A shading point: its own (u,v) and chart first, as the paper's cacheFrontScatter stores it,
/// then where it lies on the rest mesh (its triangle and barycentrics, the fast path's address)
/// and where its samples are.
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
#[repr(C)]
pub struct PointRecord {
    pub u: f32,
    pub v: f32,
    pub chart: u32,
    /// Rest-mesh vertex the point sits on, or u32::MAX for a texel point.
    pub vertex: u32,
    pub tri: u32,
    pub b1: f32,
    pub b2: f32,
    pub front_first: u32,
    pub front_count: u32,
    pub back_first: u32,
    pub back_count: u32,
    pub reserved: u32,
}

/// One shading point's ratio-estimator normalisation (section NORM): per channel, the rest pose's
/// kernel mass estimated with N probes over the same from the point's own K samples (front), and
/// likewise the cone's transmittance with N rays over M (back). The frame multiplies its sums by
/// them when it shades with the attenuation the cache was sampled for.
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
#[repr(C)]
pub struct NormRecord {
    pub front: [f32; 3],
    pub back: [f32; 3],
}

impl NormRecord {
    /// No normalisation: the plain estimator.
    pub const IDENTITY: NormRecord = NormRecord {
        front: [1.0; 3],
        back: [1.0; 3],
    };
}

/// A UV chart and what identifies it on another tessellation: its UV box, orientation, UV area
/// and centroid, and where it was at rest.
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
#[repr(C)]
pub struct ChartRecord {
    pub uv_min: [f32; 2],
    pub uv_max: [f32; 2],
    pub flags: u32,
    pub triangle_count: u32,
    /// UV area covered (sum of |signed area| of its triangles).
    pub uv_area: f32,
    /// Area-weighted UV centroid.
    pub uv_centroid: [f32; 2],
    /// Area-weighted 3-D centroid at rest (tells apart charts with identical UVs).
    pub rest_centroid: [f32; 3],
}

/// One sample as the writer is handed it: the rest triangle and barycentrics (b1, b2; b0 is
/// `1 - b1 - b2`) that give its (u,v), and its density in UV-area measure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub tri: u32,
    pub b1: f32,
    pub b2: f32,
    /// Front: `pdf_area * dA/dUV` at the rest hit. Back: the ray's solid-angle density carried
    /// onto the rest surface, `(1/Omega) |cos theta| / d^2 * dA/dUV` (see cache-format.md).
    pub pdf_uv: f32,
}

/// Bytes per front and per back sample: 10 quantised (u32 triangle, 2 x u16 barycentrics, u16
/// density), 16 full precision (u32, 2 x f32, f32).
pub fn sample_record_size(quantised: bool) -> usize {
    if quantised {
        10
    } else {
        16
    }
}

/// The first index of `items` where `bad` holds, as a serial scan finds it, searched in parallel
/// chunks of 16 384: rayon's own `position_first` consults the other tasks' best position after
/// every item, which made the reader's check of a head's 5 million samples 100 ms slower than
/// the serial scan.
pub(crate) fn first_bad<T: Sync>(items: &[T], bad: impl Fn(&T) -> bool + Sync) -> Option<usize> {
    use rayon::prelude::*;
    const CHUNK: usize = 1 << 14;
    items
        .par_chunks(CHUNK)
        .enumerate()
        .find_map_first(|(k, c)| c.iter().position(&bad).map(|i| k * CHUNK + i))
}

/// CRC-32 of `bytes` (crc32fast's, the checksum cache-format.md names): chunks of 256 kB hashed
/// in parallel and combined in order, the same value as hashing them at once. The writer and
/// the reader both checksum every section, some 50 MB for a head at the default K.
pub(crate) fn crc32(bytes: &[u8]) -> u32 {
    use rayon::prelude::*;
    bytes
        .par_chunks(1 << 18)
        .map(|c| {
            let mut h = crc32fast::Hasher::new();
            h.update(c);
            h
        })
        .reduce(crc32fast::Hasher::new, |mut a, b| {
            a.combine(&b);
            a
        })
        .finalize()
}

/// Barycentrics quantised to 16 bits each, with `q1 + q2 <= 65535` so the third weight stays
/// non-negative after decoding.
pub fn quantise_bary(b1: f32, b2: f32) -> [u16; 2] {
    let q = |b: f32| (b.clamp(0.0, 1.0) * 65535.0).round() as u32;
    let (mut q1, mut q2) = (q(b1), q(b2));
    if q1 + q2 > 65535 {
        let over = q1 + q2 - 65535;
        if q1 >= q2 {
            q1 -= over;
        } else {
            q2 -= over;
        }
    }
    [q1 as u16, q2 as u16]
}

#[cfg(test)]
mod tests;
