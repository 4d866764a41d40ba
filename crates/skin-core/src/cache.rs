//! The UV sample cache (`.skc`): the file the pre-pass writes once per character and every frame
//! job maps. Its bytes are specified in `cache-format.md` at the repository root; this module is
//! the reference implementation of that document, and the two must change together.
//!
//! Records are `#[repr(C)]` little-endian `bytemuck::Pod` structs, read in place from a memory
//! map after the header, the section table and every section's CRC-32 have been checked. Files
//! are written atomically (temporary file in the same directory, fsync, rename), so a frame job
//! that maps the previous cache never sees a half-written one.

use crate::uv::{Chart, NO_CHART};
use crate::SkinError;
use bytemuck::{Pod, Zeroable};
use glam::{DVec2, Vec2, Vec3};
use std::path::{Path, PathBuf};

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

/// What the pre-pass hands the writer.
#[derive(Debug, Clone)]
pub struct CacheContents {
    pub quantised: bool,
    pub sampler: SamplerKind,
    pub points_kind: u32,
    pub texel_res: u32,
    pub front_probes: u32,
    pub back_rays: u32,
    pub seed: u64,
    pub uv_fingerprint: u64,
    pub triangle_count: u32,
    pub vertex_count: u32,
    pub mm_per_unit: f32,
    pub attenuation: Vec3,
    pub r_max: f32,
    pub back_cone_deg: f32,
    pub front_enabled: bool,
    pub back_enabled: bool,
    pub points: Vec<PointRecord>,
    pub charts: Vec<Chart>,
    pub tri_chart: Vec<u32>,
    pub front: Vec<Sample>,
    pub back: Vec<Sample>,
}

fn quantise_unit(x: f64) -> u16 {
    (x.clamp(0.0, 1.0) * 65535.0).round() as u16
}

fn chart_frac(uv: DVec2, c: &ChartRecord) -> DVec2 {
    let lo = Vec2::from(c.uv_min).as_dvec2();
    let ext = (Vec2::from(c.uv_max).as_dvec2() - lo).max(DVec2::splat(f64::MIN_POSITIVE));
    (uv - lo) / ext
}

fn chart_unfrac(q: DVec2, c: &ChartRecord) -> DVec2 {
    let lo = Vec2::from(c.uv_min).as_dvec2();
    lo + q * (Vec2::from(c.uv_max).as_dvec2() - lo)
}

fn pad_to(buf: &mut Vec<u8>, align: usize) {
    while !buf.len().is_multiple_of(align) {
        buf.push(0);
    }
}

impl CacheContents {
    /// Serialise to the bytes of a `.skc` file.
    pub fn encode(&self) -> Result<Vec<u8>, SkinError> {
        let charts: Vec<ChartRecord> = self
            .charts
            .iter()
            .map(|c| ChartRecord {
                uv_min: c.uv_min.into(),
                uv_max: c.uv_max.into(),
                flags: c.flags,
                triangle_count: c.triangle_count,
            })
            .collect();
        if self.quantised && charts.len() >= NO_CHART_16 as usize {
            return Err(SkinError::Cache {
                path: PathBuf::new(),
                message: format!("{} UV charts do not fit the quantised records (at most 65534); use --precision full", charts.len()),
            });
        }
        let total = self.front.len().max(self.back.len());
        if total > u32::MAX as usize {
            return Err(SkinError::Cache {
                path: PathBuf::new(),
                message: "more than 2^32 samples; split the character or lower --front/--back"
                    .into(),
            });
        }
        // The pdf log scale covers exactly the values present.
        let (mut lmin, mut lmax) = (f32::INFINITY, f32::NEG_INFINITY);
        for s in &self.front {
            let l = s.pdf_uv.log2();
            lmin = lmin.min(l);
            lmax = lmax.max(l);
        }
        if !lmin.is_finite() {
            (lmin, lmax) = (0.0, 0.0);
        }
        let step = ((lmax - lmin) / 65535.0).max(1e-9);

        let (front_bytes, front_size, back_bytes, back_size): (Vec<u8>, u32, Vec<u8>, u32) =
            if self.quantised {
                let chart16 = |c: u32| if c == NO_CHART { NO_CHART_16 } else { c as u16 };
                let q = |s: &Sample| {
                    let f = chart_frac(s.uv, &charts[s.chart as usize]);
                    (quantise_unit(f.x), quantise_unit(f.y), chart16(s.chart))
                };
                let front: Vec<FrontQ> = self
                    .front
                    .iter()
                    .map(|s| {
                        let (u, v, chart) = q(s);
                        let p = ((s.pdf_uv.log2() - lmin) / step)
                            .round()
                            .clamp(0.0, 65535.0) as u16;
                        FrontQ {
                            u,
                            v,
                            chart,
                            pdf: p,
                        }
                    })
                    .collect();
                let back: Vec<BackQ> = self
                    .back
                    .iter()
                    .map(|s| {
                        let (u, v, chart) = q(s);
                        BackQ { u, v, chart }
                    })
                    .collect();
                (
                    bytemuck::cast_slice(&front).to_vec(),
                    8,
                    bytemuck::cast_slice(&back).to_vec(),
                    6,
                )
            } else {
                let front: Vec<FrontF> = self
                    .front
                    .iter()
                    .map(|s| FrontF {
                        u: s.uv.x,
                        v: s.uv.y,
                        chart: s.chart,
                        pdf_uv: s.pdf_uv,
                    })
                    .collect();
                let back: Vec<BackF> = self
                    .back
                    .iter()
                    .map(|s| BackF {
                        u: s.uv.x,
                        v: s.uv.y,
                        chart: s.chart,
                        reserved: 0,
                    })
                    .collect();
                (
                    bytemuck::cast_slice(&front).to_vec(),
                    24,
                    bytemuck::cast_slice(&back).to_vec(),
                    24,
                )
            };

        let sections: [([u8; 4], u32, &[u8]); 5] = [
            (
                TAG_POINTS,
                std::mem::size_of::<PointRecord>() as u32,
                bytemuck::cast_slice(&self.points),
            ),
            (
                TAG_CHARTS,
                std::mem::size_of::<ChartRecord>() as u32,
                bytemuck::cast_slice(&charts),
            ),
            (TAG_TRI_CHART, 4, bytemuck::cast_slice(&self.tri_chart)),
            (TAG_FRONT, front_size, &front_bytes),
            (TAG_BACK, back_size, &back_bytes),
        ];
        let table_size = sections.len() * std::mem::size_of::<SectionEntry>();
        let mut offset = HEADER_SIZE + table_size;
        offset = offset.div_ceil(SECTION_ALIGN) * SECTION_ALIGN;
        let mut entries = Vec::with_capacity(sections.len());
        for (tag, record_size, bytes) in &sections {
            entries.push(SectionEntry {
                tag: *tag,
                record_size: *record_size,
                offset: offset as u64,
                length: bytes.len() as u64,
                crc32: crc32fast::hash(bytes),
                reserved: 0,
            });
            offset += bytes.len().div_ceil(SECTION_ALIGN) * SECTION_ALIGN;
        }
        let mut flags = 0;
        if self.quantised {
            flags |= FLAG_QUANTISED;
        }
        if self.front_enabled {
            flags |= FLAG_FRONT;
        }
        if self.back_enabled {
            flags |= FLAG_BACK;
        }
        let mut header = Header {
            magic: MAGIC,
            version: VERSION,
            endian: ENDIAN_MARK,
            header_size: HEADER_SIZE as u32,
            flags,
            sampler: self.sampler as u32,
            points_kind: self.points_kind,
            texel_res: self.texel_res,
            front_probes: self.front_probes,
            back_rays: self.back_rays,
            section_count: sections.len() as u32,
            seed: self.seed,
            uv_fingerprint: self.uv_fingerprint,
            front_sample_count: self.front.len() as u64,
            back_sample_count: self.back.len() as u64,
            point_count: self.points.len() as u32,
            chart_count: charts.len() as u32,
            triangle_count: self.triangle_count,
            vertex_count: self.vertex_count,
            mm_per_unit: self.mm_per_unit,
            attenuation: self.attenuation.into(),
            r_max: self.r_max,
            back_cone_deg: self.back_cone_deg,
            pdf_log2_min: lmin,
            pdf_log2_step: step,
            header_crc: 0,
            reserved: [0; 3],
        };
        header.header_crc = crc32fast::hash(bytemuck::bytes_of(&header));
        let mut out = Vec::with_capacity(offset);
        out.extend_from_slice(bytemuck::bytes_of(&header));
        out.extend_from_slice(bytemuck::cast_slice(&entries));
        for (_, _, bytes) in &sections {
            pad_to(&mut out, SECTION_ALIGN);
            out.extend_from_slice(bytes);
        }
        pad_to(&mut out, SECTION_ALIGN);
        Ok(out)
    }
}

/// A validated view of a cache's bytes (a memory map, or any 16-byte-aligned buffer).
pub struct CacheView<'a> {
    pub header: Header,
    pub points: &'a [PointRecord],
    pub charts: &'a [ChartRecord],
    pub tri_chart: &'a [u32],
    front: Records<'a, FrontQ, FrontF>,
    back: Records<'a, BackQ, BackF>,
}

enum Records<'a, Q, F> {
    Quantised(&'a [Q]),
    Full(&'a [F]),
}

impl<Q, F> Records<'_, Q, F> {
    fn len(&self) -> usize {
        match self {
            Records::Quantised(q) => q.len(),
            Records::Full(f) => f.len(),
        }
    }
}

fn cache_err(path: &Path, message: impl Into<String>) -> SkinError {
    SkinError::Cache {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl<'a> CacheView<'a> {
    /// Validate everything before any record is used: magic, endianness, version, header CRC,
    /// section bounds, alignment and record sizes, section CRCs, and the cross references
    /// (point sample ranges, chart indices). `path` only names the file in errors.
    pub fn parse(bytes: &'a [u8], path: &Path) -> Result<CacheView<'a>, SkinError> {
        let err = |m: String| cache_err(path, m);
        if bytes.len() < HEADER_SIZE {
            return Err(err(format!("is {} bytes, shorter than the {HEADER_SIZE}-byte header: truncated or not a skin cache; re-run skin-prepass", bytes.len())));
        }
        if bytes[..8] != MAGIC {
            return Err(err(
                "is not a skin cache (bad magic); pass the .skc file skin-prepass wrote".into(),
            ));
        }
        let mut header: Header = bytemuck::pod_read_unaligned(&bytes[..HEADER_SIZE]);
        if header.endian != ENDIAN_MARK {
            return Err(err(format!(
                "has byte-order mark {:#010x}; only little-endian caches exist",
                header.endian
            )));
        }
        if header.version > VERSION {
            return Err(err(format!(
                "was written by a newer skin-prepass (cache format version {}); this program reads version {VERSION}: upgrade skin-frame, or re-run this version's skin-prepass",
                header.version
            )));
        }
        if header.version != VERSION || header.header_size as usize != HEADER_SIZE {
            return Err(err(format!("has format version {} with a {}-byte header, which this program does not read; re-run skin-prepass", header.version, header.header_size)));
        }
        let want_crc = header.header_crc;
        header.header_crc = 0;
        if crc32fast::hash(bytemuck::bytes_of(&header)) != want_crc {
            return Err(err(
                "header checksum mismatch: the file is corrupt; re-run skin-prepass".into(),
            ));
        }
        header.header_crc = want_crc;
        let n_sections = header.section_count as usize;
        let table_end = HEADER_SIZE + n_sections * std::mem::size_of::<SectionEntry>();
        if n_sections > 64 || bytes.len() < table_end {
            return Err(err(
                "section table runs past the end of the file: truncated; re-run skin-prepass"
                    .into(),
            ));
        }
        let entries: Vec<SectionEntry> = (0..n_sections)
            .map(|i| {
                let o = HEADER_SIZE + i * std::mem::size_of::<SectionEntry>();
                bytemuck::pod_read_unaligned(&bytes[o..o + std::mem::size_of::<SectionEntry>()])
            })
            .collect();
        let find = |tag: [u8; 4]| -> Result<&'a [u8], SkinError> {
            let e = entries.iter().find(|e| e.tag == tag).ok_or_else(|| {
                err(format!(
                    "has no {} section; re-run skin-prepass",
                    String::from_utf8_lossy(&tag)
                ))
            })?;
            let name = String::from_utf8_lossy(&tag).into_owned();
            let end = e
                .offset
                .checked_add(e.length)
                .filter(|&end| end <= bytes.len() as u64);
            let Some(end) = end else {
                return Err(err(format!("section {name} ends past the end of the file ({} bytes): truncated; re-run skin-prepass", bytes.len())));
            };
            if !(e.offset as usize).is_multiple_of(SECTION_ALIGN)
                || e.record_size == 0
                || e.length % e.record_size as u64 != 0
            {
                return Err(err(format!(
                    "section {name} is misaligned or not a whole number of records: corrupt"
                )));
            }
            let s = &bytes[e.offset as usize..end as usize];
            if crc32fast::hash(s) != e.crc32 {
                return Err(err(format!(
                    "section {name} checksum mismatch: the file is corrupt; re-run skin-prepass"
                )));
            }
            Ok(s)
        };
        let record_size = |tag: [u8; 4]| {
            entries
                .iter()
                .find(|e| e.tag == tag)
                .map(|e| e.record_size)
                .unwrap_or(0)
        };
        let cast = |tag: [u8; 4], s: &'a [u8], size: usize| -> Result<(), SkinError> {
            if record_size(tag) as usize != size {
                return Err(err(format!(
                    "section {} has {}-byte records, expected {size}",
                    String::from_utf8_lossy(&tag),
                    record_size(tag)
                )));
            }
            if !(s.as_ptr() as usize).is_multiple_of(8) {
                return Err(err(
                    "is mapped at an address that is not 8-byte aligned".into()
                ));
            }
            Ok(())
        };
        let quantised = header.flags & FLAG_QUANTISED != 0;
        let ps = find(TAG_POINTS)?;
        cast(TAG_POINTS, ps, std::mem::size_of::<PointRecord>())?;
        let cs = find(TAG_CHARTS)?;
        cast(TAG_CHARTS, cs, std::mem::size_of::<ChartRecord>())?;
        let ts = find(TAG_TRI_CHART)?;
        cast(TAG_TRI_CHART, ts, 4)?;
        let fs = find(TAG_FRONT)?;
        let bs = find(TAG_BACK)?;
        let (front, back) = if quantised {
            cast(TAG_FRONT, fs, 8)?;
            cast(TAG_BACK, bs, 6)?;
            (
                Records::Quantised(bytemuck::cast_slice(fs)),
                Records::Quantised(bytemuck::cast_slice(bs)),
            )
        } else {
            cast(TAG_FRONT, fs, 24)?;
            cast(TAG_BACK, bs, 24)?;
            (
                Records::Full(bytemuck::cast_slice(fs)),
                Records::Full(bytemuck::cast_slice(bs)),
            )
        };
        let view = CacheView {
            header,
            points: bytemuck::cast_slice(ps),
            charts: bytemuck::cast_slice(cs),
            tri_chart: bytemuck::cast_slice(ts),
            front,
            back,
        };
        view.check_references(path)?;
        Ok(view)
    }

    fn check_references(&self, path: &Path) -> Result<(), SkinError> {
        let err = |m: String| cache_err(path, m);
        let h = &self.header;
        if self.points.len() != h.point_count as usize
            || self.charts.len() != h.chart_count as usize
            || self.tri_chart.len() != h.triangle_count as usize
            || self.front.len() as u64 != h.front_sample_count
            || self.back.len() as u64 != h.back_sample_count
        {
            return Err(err(
                "section lengths disagree with the header's counts: corrupt".into(),
            ));
        }
        if SamplerKind::from_u32(h.sampler).is_none() {
            return Err(err(format!("names an unknown sampler {}", h.sampler)));
        }
        let nc = self.charts.len() as u32;
        for (i, p) in self.points.iter().enumerate() {
            let fe = p.front_first as u64 + p.front_count as u64;
            let be = p.back_first as u64 + p.back_count as u64;
            if fe > self.front.len() as u64
                || be > self.back.len() as u64
                || (p.chart >= nc && p.chart != NO_CHART)
            {
                return Err(err(format!(
                    "point {i} refers to samples or a chart that do not exist: corrupt"
                )));
            }
        }
        if self.tri_chart.iter().any(|&c| c >= nc && c != NO_CHART) {
            return Err(err(
                "the triangle chart table names a chart that does not exist: corrupt".into(),
            ));
        }
        let bad_chart = |c: u32| c >= nc;
        for i in 0..self.front.len() {
            if bad_chart(self.front_raw_chart(i)) {
                return Err(err(format!(
                    "front sample {i} names chart {} of {nc}: corrupt",
                    self.front_raw_chart(i)
                )));
            }
        }
        for i in 0..self.back.len() {
            if bad_chart(self.back_raw_chart(i)) {
                return Err(err(format!(
                    "back sample {i} names chart {} of {nc}: corrupt",
                    self.back_raw_chart(i)
                )));
            }
        }
        if !(h.r_max.is_finite()
            && h.r_max > 0.0
            && h.attenuation.iter().all(|s| s.is_finite() && *s > 0.0))
        {
            return Err(err(
                "has a non-positive r_max or attenuation: corrupt".into()
            ));
        }
        Ok(())
    }

    fn front_raw_chart(&self, i: usize) -> u32 {
        match &self.front {
            Records::Quantised(q) => q[i].chart as u32,
            Records::Full(f) => f[i].chart,
        }
    }

    fn back_raw_chart(&self, i: usize) -> u32 {
        match &self.back {
            Records::Quantised(q) => q[i].chart as u32,
            Records::Full(f) => f[i].chart,
        }
    }

    pub fn quantised(&self) -> bool {
        self.header.flags & FLAG_QUANTISED != 0
    }

    pub fn front_len(&self) -> usize {
        self.front.len()
    }

    pub fn back_len(&self) -> usize {
        self.back.len()
    }

    pub fn sampler(&self) -> SamplerKind {
        SamplerKind::from_u32(self.header.sampler).unwrap_or(SamplerKind::Mis)
    }

    /// Front sample `i`, decoded.
    #[inline]
    pub fn front(&self, i: usize) -> Sample {
        match &self.front {
            Records::Quantised(q) => {
                let r = q[i];
                let c = &self.charts[r.chart as usize];
                let uv = chart_unfrac(DVec2::new(r.u as f64, r.v as f64) / 65535.0, c);
                let l = self.header.pdf_log2_min + r.pdf as f32 * self.header.pdf_log2_step;
                Sample {
                    uv,
                    chart: r.chart as u32,
                    pdf_uv: l.exp2(),
                }
            }
            Records::Full(f) => {
                let r = f[i];
                Sample {
                    uv: DVec2::new(r.u, r.v),
                    chart: r.chart,
                    pdf_uv: r.pdf_uv,
                }
            }
        }
    }

    /// Front sample `i`'s pdf_uv only (what weighting it needs once it is resolved).
    #[inline]
    pub fn front_pdf(&self, i: usize) -> f32 {
        match &self.front {
            Records::Quantised(q) => {
                (self.header.pdf_log2_min + q[i].pdf as f32 * self.header.pdf_log2_step).exp2()
            }
            Records::Full(f) => f[i].pdf_uv,
        }
    }

    /// Front sample `i`'s uv and chart only (what resolving it needs; skips the pdf's exp2).
    #[inline]
    pub fn front_uv(&self, i: usize) -> (DVec2, u32) {
        match &self.front {
            Records::Quantised(q) => {
                let r = q[i];
                (
                    chart_unfrac(
                        DVec2::new(r.u as f64, r.v as f64) / 65535.0,
                        &self.charts[r.chart as usize],
                    ),
                    r.chart as u32,
                )
            }
            Records::Full(f) => (DVec2::new(f[i].u, f[i].v), f[i].chart),
        }
    }

    /// Back sample `i`, decoded (pdf_uv is unused for back samples and set to 1).
    #[inline]
    pub fn back(&self, i: usize) -> Sample {
        match &self.back {
            Records::Quantised(q) => {
                let r = q[i];
                let c = &self.charts[r.chart as usize];
                Sample {
                    uv: chart_unfrac(DVec2::new(r.u as f64, r.v as f64) / 65535.0, c),
                    chart: r.chart as u32,
                    pdf_uv: 1.0,
                }
            }
            Records::Full(f) => {
                let r = f[i];
                Sample {
                    uv: DVec2::new(r.u, r.v),
                    chart: r.chart,
                    pdf_uv: 1.0,
                }
            }
        }
    }

    /// Refuse a mesh whose UV layout is not the one the cache was made for.
    pub fn check_layout(
        &self,
        path: &Path,
        mesh_path: &Path,
        fingerprint: u64,
        triangle_count: usize,
    ) -> Result<(), SkinError> {
        if self.header.uv_fingerprint != fingerprint
            || self.header.triangle_count as usize != triangle_count
        {
            return Err(SkinError::LayoutMismatch {
                cache: path.to_path_buf(),
                mesh: mesh_path.to_path_buf(),
                detail: format!(
                    "the cache was made for a UV layout with fingerprint {:016x} and {} triangles; the mesh has {:016x} and {} triangles",
                    self.header.uv_fingerprint, self.header.triangle_count, fingerprint, triangle_count
                ),
            });
        }
        Ok(())
    }
}

/// An owned, 16-byte-aligned copy of a cache's bytes: what a memory map gives, for caches made
/// in memory (tests, the report, benchmarks) rather than read from a file.
pub struct AlignedBuf {
    words: Vec<u128>,
    len: usize,
}

impl AlignedBuf {
    pub fn new(bytes: &[u8]) -> AlignedBuf {
        let mut words = vec![0u128; bytes.len().div_ceil(16)];
        bytemuck::cast_slice_mut::<u128, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        AlignedBuf {
            words,
            len: bytes.len(),
        }
    }

    pub fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<u128, u8>(&self.words)[..self.len]
    }

    /// The validated view; `name` stands for the file in errors.
    pub fn view(&self, name: &Path) -> Result<CacheView<'_>, SkinError> {
        CacheView::parse(self.bytes(), name)
    }
}

/// A cache file mapped into memory. The map is read-only; the pre-pass replaces files by rename,
/// so the mapped inode never changes under a reader.
pub struct Cache {
    pub path: PathBuf,
    map: memmap2::Mmap,
}

impl Cache {
    pub fn open(path: &Path) -> Result<Cache, SkinError> {
        let file = std::fs::File::open(path).map_err(|e| SkinError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        // SAFETY: the map is read-only, and skin-prepass never writes a cache in place (it renames
        // a new file over the old one), so the bytes cannot change while mapped. Another program
        // truncating the file in place could still fault the reader; that is outside our contract.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| SkinError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        let cache = Cache {
            path: path.to_path_buf(),
            map,
        };
        cache.view()?;
        Ok(cache)
    }

    /// The validated records. Validation (CRCs included) runs on every call: call it once per
    /// process and keep the view.
    pub fn view(&self) -> Result<CacheView<'_>, SkinError> {
        CacheView::parse(&self.map, &self.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
            points_kind: 0,
            texel_res: 0,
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
            points: vec![PointRecord {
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
            assert_eq!(v.points, &c.points[..]);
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
