//! The validating, zero-copy reader: every check cache-format.md lists runs before any record
//! is handed out, so nothing downstream has to bounds-check an index that came from the file.

use super::*;
use crate::uv::NO_CHART;
use crate::SkinError;
use glam::DVec2;
use std::path::Path;

/// Barycentrics of a sample set, as stored.
#[derive(Clone, Copy)]
pub enum Bary<'a> {
    Quantised(&'a [[u16; 2]]),
    Full(&'a [[f32; 2]]),
}

/// Densities of a sample set, as stored.
#[derive(Clone, Copy)]
pub enum Pdf<'a> {
    Quantised {
        q: &'a [u16],
        log2_min: f32,
        log2_step: f32,
    },
    Full(&'a [f32]),
}

/// A quantised density: `2^(log2_min + q log2_step)` (cache-format.md, the density code).
#[inline]
fn decode_pdf(q: u16, log2_min: f32, log2_step: f32) -> f32 {
    (log2_min + q as f32 * log2_step).exp2()
}

/// One sample set (front or back), struct of arrays, in point order.
#[derive(Clone, Copy)]
pub struct Samples<'a> {
    pub tri: &'a [u32],
    pub bary: Bary<'a>,
    pub pdf: Pdf<'a>,
}

impl Samples<'_> {
    pub fn len(&self) -> usize {
        self.tri.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tri.is_empty()
    }

    /// Sample `i`'s barycentrics (b1, b2) on its rest triangle.
    #[inline]
    pub fn bary(&self, i: usize) -> (f32, f32) {
        match self.bary {
            Bary::Quantised(q) => (q[i][0] as f32 / 65535.0, q[i][1] as f32 / 65535.0),
            Bary::Full(f) => (f[i][0], f[i][1]),
        }
    }

    /// Sample `i`'s density in UV-area measure.
    #[inline]
    pub fn pdf(&self, i: usize) -> f32 {
        match self.pdf {
            Pdf::Quantised {
                q,
                log2_min,
                log2_step,
            } => decode_pdf(q[i], log2_min, log2_step),
            Pdf::Full(f) => f[i],
        }
    }

    /// `1 / pdf` of every 16-bit density code of a quantised set, indexed by code: bit for bit
    /// `1.0 / self.pdf(i)` of a sample `i` with that code (`None` for a full-precision set).
    /// A reader of millions of samples looks each one up instead of taking an `exp2` and a
    /// division per sample.
    pub fn inv_pdf_by_code(&self) -> Option<Vec<f32>> {
        use rayon::prelude::*;
        match self.pdf {
            Pdf::Quantised {
                log2_min,
                log2_step,
                ..
            } => Some(
                (0..=u16::MAX)
                    .into_par_iter()
                    .with_min_len(4096)
                    .map(|q| 1.0 / decode_pdf(q, log2_min, log2_step))
                    .collect(),
            ),
            Pdf::Full(_) => None,
        }
    }

    /// The density codes of a quantised set (`None` for a full-precision set).
    pub fn pdf_codes(&self) -> Option<&[u16]> {
        match self.pdf {
            Pdf::Quantised { q, .. } => Some(q),
            Pdf::Full(_) => None,
        }
    }

    /// The sample as the writer was handed it (to within quantisation).
    pub fn get(&self, i: usize) -> Sample {
        let (b1, b2) = self.bary(i);
        Sample {
            tri: self.tri[i],
            b1,
            b2,
            pdf_uv: self.pdf(i),
        }
    }
}

/// A validated view of a cache's bytes (a memory map, or any 16-byte-aligned buffer).
pub struct CacheView<'a> {
    pub header: Header,
    pub points: &'a [PointRecord],
    pub charts: &'a [ChartRecord],
    pub tri_chart: &'a [u32],
    pub rest_uv: &'a [[f32; 6]],
    pub rest_points: &'a [[u32; 3]],
    pub front: Samples<'a>,
    pub back: Samples<'a>,
    /// The ratio estimator's normalisation, one record per point (None: the cache has none).
    pub norm: Option<&'a [NormRecord]>,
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
    /// (point sample ranges, triangle and chart indices). `path` only names the file in errors.
    pub fn parse(bytes: &'a [u8], path: &Path) -> Result<CacheView<'a>, SkinError> {
        let err = |m: String| cache_err(path, m);
        if bytes.len() < 16 {
            return Err(err(format!("is {} bytes, shorter than any header: truncated or not a skin cache; re-run skin-prepass", bytes.len())));
        }
        if bytes[..8] != MAGIC {
            return Err(err(
                "is not a skin cache (bad magic); pass the .skc file skin-prepass wrote".into(),
            ));
        }
        let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if version > VERSION {
            return Err(err(format!(
                "was written by a newer skin-prepass (cache format version {version}); this program reads version {VERSION}: upgrade skin-frame, or re-run this version's skin-prepass"
            )));
        }
        if version < VERSION {
            return Err(err(format!(
                "is cache format version {version}, from an older skin-prepass; this program reads version {VERSION}: re-run skin-prepass on the rest pose"
            )));
        }
        if bytes.len() < HEADER_SIZE {
            return Err(err(format!("is {} bytes, shorter than the {HEADER_SIZE}-byte header: truncated; re-run skin-prepass", bytes.len())));
        }
        let mut header: Header = bytemuck::pod_read_unaligned(&bytes[..HEADER_SIZE]);
        if header.endian != ENDIAN_MARK {
            return Err(err(format!(
                "has byte-order mark {:#010x}; only little-endian caches exist",
                header.endian
            )));
        }
        if header.header_size as usize != HEADER_SIZE {
            return Err(err(format!(
                "has a {}-byte header, expected {HEADER_SIZE}: corrupt",
                header.header_size
            )));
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
        let quantised = header.flags & FLAG_QUANTISED != 0;
        // A section by tag: bounds, alignment, whole records of the expected size, CRC.
        let find = |tag: [u8; 4], size: usize| -> Result<&'a [u8], SkinError> {
            let name = String::from_utf8_lossy(&tag).into_owned();
            let e = entries
                .iter()
                .find(|e| e.tag == tag)
                .ok_or_else(|| err(format!("has no {name} section; re-run skin-prepass")))?;
            let end = e
                .offset
                .checked_add(e.length)
                .filter(|&end| end <= bytes.len() as u64);
            let Some(end) = end else {
                return Err(err(format!("section {name} ends past the end of the file ({} bytes): truncated; re-run skin-prepass", bytes.len())));
            };
            if e.record_size as usize != size {
                return Err(err(format!(
                    "section {name} has {}-byte records, expected {size}",
                    e.record_size
                )));
            }
            if !(e.offset as usize).is_multiple_of(SECTION_ALIGN)
                || e.length % e.record_size as u64 != 0
            {
                return Err(err(format!(
                    "section {name} is misaligned or not a whole number of records: corrupt"
                )));
            }
            let s = &bytes[e.offset as usize..end as usize];
            if !(s.as_ptr() as usize).is_multiple_of(8) {
                return Err(err(
                    "is mapped at an address that is not 8-byte aligned".into()
                ));
            }
            if crc32(s) != e.crc32 {
                return Err(err(format!(
                    "section {name} checksum mismatch: the file is corrupt; re-run skin-prepass"
                )));
            }
            Ok(s)
        };
        let samples = |t: [u8; 4],
                       b: [u8; 4],
                       p: [u8; 4],
                       lmin: f32,
                       lstep: f32|
         -> Result<Samples<'a>, SkinError> {
            let tri: &[u32] = bytemuck::cast_slice(find(t, 4)?);
            let (bary, pdf) = if quantised {
                (
                    Bary::Quantised(bytemuck::cast_slice(find(b, 4)?)),
                    Pdf::Quantised {
                        q: bytemuck::cast_slice(find(p, 2)?),
                        log2_min: lmin,
                        log2_step: lstep,
                    },
                )
            } else {
                (
                    Bary::Full(bytemuck::cast_slice(find(b, 8)?)),
                    Pdf::Full(bytemuck::cast_slice(find(p, 4)?)),
                )
            };
            Ok(Samples { tri, bary, pdf })
        };
        let view = CacheView {
            header,
            points: bytemuck::cast_slice(find(TAG_POINTS, std::mem::size_of::<PointRecord>())?),
            charts: bytemuck::cast_slice(find(TAG_CHARTS, std::mem::size_of::<ChartRecord>())?),
            tri_chart: bytemuck::cast_slice(find(TAG_TRI_CHART, 4)?),
            rest_uv: bytemuck::cast_slice(find(TAG_REST_UV, 24)?),
            rest_points: bytemuck::cast_slice(find(TAG_REST_POINTS, 12)?),
            front: samples(
                TAG_FRONT_TRI,
                TAG_FRONT_BARY,
                TAG_FRONT_PDF,
                header.front_pdf_log2_min,
                header.front_pdf_log2_step,
            )?,
            back: samples(
                TAG_BACK_TRI,
                TAG_BACK_BARY,
                TAG_BACK_PDF,
                header.back_pdf_log2_min,
                header.back_pdf_log2_step,
            )?,
            norm: if header.norm_front_probes > 0 || header.norm_back_rays > 0 {
                Some(bytemuck::cast_slice(find(
                    TAG_NORM,
                    std::mem::size_of::<NormRecord>(),
                )?))
            } else {
                None
            },
        };
        view.check_references(path)?;
        Ok(view)
    }

    fn check_references(&self, path: &Path) -> Result<(), SkinError> {
        let err = |m: String| cache_err(path, m);
        let h = &self.header;
        let nt = h.triangle_count as usize;
        let same = |what: &str, a: usize, b: usize| {
            if a != b {
                Err(err(format!(
                    "section {what} has {a} records where the header says {b}: corrupt"
                )))
            } else {
                Ok(())
            }
        };
        same("PNTS", self.points.len(), h.point_count as usize)?;
        same("CHRT", self.charts.len(), h.chart_count as usize)?;
        same("TCHR", self.tri_chart.len(), nt)?;
        same("RTUV", self.rest_uv.len(), nt)?;
        if !self.rest_points.is_empty() {
            same("RTPT", self.rest_points.len(), nt)?;
        }
        if let Some(norm) = self.norm {
            same("NORM", norm.len(), h.point_count as usize)?;
            if (h.norm_front_probes > 0 && h.norm_front_probes < h.front_probes)
                || (h.norm_back_rays > 0 && h.norm_back_rays < h.back_rays)
            {
                return Err(err(format!(
                    "its normalisation used {} front probes and {} back rays, fewer than the samples' K = {} and M = {}: corrupt",
                    h.norm_front_probes, h.norm_back_rays, h.front_probes, h.back_rays
                )));
            }
            if let Some(i) = norm.iter().position(|r| {
                !r.front
                    .iter()
                    .chain(&r.back)
                    .all(|v| v.is_finite() && *v >= 0.0)
            }) {
                return Err(err(format!(
                    "section NORM: point {i} has a normalisation factor that is negative or not finite: corrupt; re-run skin-prepass"
                )));
            }
        }
        for (name, s, n) in [
            ("front", &self.front, h.front_sample_count),
            ("back", &self.back, h.back_sample_count),
        ] {
            let lens = [
                s.tri.len(),
                match s.bary {
                    Bary::Quantised(q) => q.len(),
                    Bary::Full(f) => f.len(),
                },
                match s.pdf {
                    Pdf::Quantised { q, .. } => q.len(),
                    Pdf::Full(f) => f.len(),
                },
            ];
            if lens.iter().any(|&l| l as u64 != n) {
                return Err(err(format!(
                    "the {name} sample sections disagree with the header's count {n}: corrupt"
                )));
            }
        }
        if SamplerKind::from_u32(h.sampler).is_none() {
            return Err(err(format!("names an unknown sampler {}", h.sampler)));
        }
        if PointsKind::from_header(h.points_kind, h.texel_res).is_none() {
            return Err(err(format!(
                "has shading points of unknown kind {} (texel_res {}): corrupt or newer",
                h.points_kind, h.texel_res
            )));
        }
        let nc = self.charts.len() as u32;
        if let Some(t) = self
            .tri_chart
            .iter()
            .position(|&c| c >= nc && c != NO_CHART)
        {
            return Err(err(format!(
                "triangle {t} names chart {} of {nc}: corrupt",
                self.tri_chart[t]
            )));
        }
        if let Some(t) = self
            .rest_uv
            .iter()
            .position(|uv| uv.iter().any(|x| !x.is_finite()))
        {
            return Err(err(format!(
                "rest triangle {t} has a non-finite uv: corrupt"
            )));
        }
        let np = self.points.len() as u32;
        if let Some(t) = self
            .rest_points
            .iter()
            .position(|c| c.iter().any(|&p| p >= np && p != NO_POINT))
        {
            return Err(err(format!(
                "rest triangle {t} names a shading point that does not exist: corrupt"
            )));
        }
        for (i, p) in self.points.iter().enumerate() {
            let fe = p.front_first as u64 + p.front_count as u64;
            let be = p.back_first as u64 + p.back_count as u64;
            let bad = fe > self.front.len() as u64
                || be > self.back.len() as u64
                || (p.chart >= nc && p.chart != NO_CHART)
                || (p.tri as usize >= nt)
                || !(p.u.is_finite() && p.v.is_finite() && p.b1.is_finite() && p.b2.is_finite());
            if bad {
                return Err(err(format!(
                    "point {i} refers to samples, a triangle or a chart that do not exist: corrupt"
                )));
            }
        }
        // A byte a triangle, 1 where no sample may lie (no chart), and a last 1 for any index
        // past the end: 18 kB for a head, which stays in L1 beside the streamed samples.
        let mut off_chart = vec![1u8; nt + 1];
        for (o, &c) in off_chart.iter_mut().zip(self.tri_chart) {
            *o = (c == NO_CHART) as u8;
        }
        let off_chart = off_chart.as_slice();
        for (name, s) in [("front", &self.front), ("back", &self.back)] {
            // Millions of samples: in parallel, the first bad one named as a serial scan would.
            let off_chart = |&t: &u32| off_chart[(t as usize).min(nt)] != 0;
            if let Some(i) = first_bad(s.tri, off_chart) {
                let t = s.tri[i];
                return Err(err(format!(
                    "{name} sample {i} lies on triangle {t}, which has no chart: corrupt"
                )));
            }
            if let Bary::Full(f) = s.bary {
                if let Some(i) = f
                    .iter()
                    .position(|b| !(b[0] >= 0.0 && b[1] >= 0.0 && b[0] + b[1] <= 1.0 + 1e-5))
                {
                    return Err(err(format!(
                        "{name} sample {i} has barycentrics {:?} outside its triangle: corrupt",
                        f[i]
                    )));
                }
            }
            if let Pdf::Full(f) = s.pdf {
                if let Some(i) = f.iter().position(|p| !(p.is_finite() && *p > 0.0)) {
                    return Err(err(format!(
                        "{name} sample {i} has density {}: corrupt",
                        f[i]
                    )));
                }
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
        for (n, v) in [
            (
                "front_pdf_log2",
                [h.front_pdf_log2_min, h.front_pdf_log2_step],
            ),
            ("back_pdf_log2", [h.back_pdf_log2_min, h.back_pdf_log2_step]),
        ] {
            if !v.iter().all(|x| x.is_finite()) || v[1] < 0.0 {
                return Err(err(format!("has a bad {n} scale: corrupt")));
            }
        }
        Ok(())
    }

    pub fn quantised(&self) -> bool {
        self.header.flags & FLAG_QUANTISED != 0
    }

    /// Where the shading points are (checked on parse).
    pub fn points_kind(&self) -> PointsKind {
        PointsKind::from_header(self.header.points_kind, self.header.texel_res)
            .unwrap_or(PointsKind::Vertices)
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

    /// The (u,v) of a point on rest triangle `tri` at barycentrics (b1, b2), in the affine form
    /// `uv0 + b1 (uv1 - uv0) + b2 (uv2 - uv0)` in f64 (what the pre-pass wrote).
    #[inline]
    pub fn rest_uv_at(&self, tri: u32, b1: f32, b2: f32) -> DVec2 {
        let u = &self.rest_uv[tri as usize];
        let a = DVec2::new(u[0] as f64, u[1] as f64);
        let b = DVec2::new(u[2] as f64, u[3] as f64);
        let c = DVec2::new(u[4] as f64, u[5] as f64);
        a + (b - a) * b1 as f64 + (c - a) * b2 as f64
    }

    /// A sample's (u,v) and chart.
    pub fn sample_uv(&self, s: &Samples, i: usize) -> (DVec2, u32) {
        let (b1, b2) = s.bary(i);
        let t = s.tri[i];
        (self.rest_uv_at(t, b1, b2), self.tri_chart[t as usize])
    }
}
