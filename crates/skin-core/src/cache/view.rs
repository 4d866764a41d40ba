//! The validating, zero-copy reader: every check cache-format.md lists runs before any record
//! is handed out.

use super::*;
use crate::uv::NO_CHART;
use crate::SkinError;
use std::path::Path;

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
        if PointsKind::from_header(h.points_kind, h.texel_res).is_none() {
            return Err(err(format!(
                "has shading points of unknown kind {} (texel_res {}): corrupt or newer",
                h.points_kind, h.texel_res
            )));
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

    /// Where the shading points are (checked on parse).
    pub fn points_kind(&self) -> PointsKind {
        PointsKind::from_header(self.header.points_kind, self.header.texel_res)
            .unwrap_or(PointsKind::Vertices)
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
