//! Encoding [`CacheContents`] into the bytes of a `.skc` file (cache-format.md, "Layout").

use super::*;
use crate::SkinError;
use glam::Vec3;
use std::path::PathBuf;

/// What the pre-pass hands the writer.
#[derive(Debug, Clone)]
pub struct CacheContents {
    pub quantised: bool,
    pub sampler: SamplerKind,
    /// Where the shading points are.
    pub points: PointsKind,
    pub front_probes: u32,
    pub back_rays: u32,
    pub seed: u64,
    pub topology_hash: u64,
    pub layout_hash: u64,
    pub triangle_count: u32,
    pub vertex_count: u32,
    pub mm_per_unit: f32,
    pub attenuation: Vec3,
    pub r_max: f32,
    pub back_cone_deg: f32,
    pub front_enabled: bool,
    pub back_enabled: bool,
    pub point_records: Vec<PointRecord>,
    pub charts: Vec<ChartRecord>,
    /// Chart of every rest triangle (`uv::NO_CHART` for none).
    pub tri_chart: Vec<u32>,
    /// The three corner uvs of every rest triangle: the (u,v) of every sample is read here.
    pub rest_uv: Vec<[f32; 6]>,
    /// The shading point at each corner of every rest triangle (vertex caches; empty for texels).
    pub rest_points: Vec<[u32; 3]>,
    pub front: Vec<Sample>,
    pub back: Vec<Sample>,
    /// The ratio estimator's normalisation, one record per point, or empty for none.
    pub norm: Vec<NormRecord>,
    /// The probes and rays the normalisation's masses were estimated with (0 when `norm` is empty).
    pub norm_front_probes: u32,
    pub norm_back_rays: u32,
}

fn pad_to(buf: &mut Vec<u8>, align: usize) {
    while !buf.len().is_multiple_of(align) {
        buf.push(0);
    }
}

/// The log2 scale that spans exactly the densities present: (min, step).
fn pdf_scale(samples: &[Sample]) -> (f32, f32) {
    let (mut lmin, mut lmax) = (f32::INFINITY, f32::NEG_INFINITY);
    for s in samples {
        let l = s.pdf_uv.log2();
        lmin = lmin.min(l);
        lmax = lmax.max(l);
    }
    if !lmin.is_finite() {
        return (0.0, 1e-9);
    }
    (lmin, ((lmax - lmin) / 65535.0).max(1e-9))
}

/// The three sections of one sample set: triangles, barycentrics, densities.
fn sample_sections(samples: &[Sample], quantised: bool, scale: (f32, f32)) -> [(Vec<u8>, u32); 3] {
    let tri: Vec<u32> = samples.iter().map(|s| s.tri).collect();
    let tri = bytemuck::cast_slice(&tri).to_vec();
    if quantised {
        let bary: Vec<[u16; 2]> = samples.iter().map(|s| quantise_bary(s.b1, s.b2)).collect();
        let (lmin, step) = scale;
        let pdf: Vec<u16> = samples
            .iter()
            .map(|s| {
                ((s.pdf_uv.log2() - lmin) / step)
                    .round()
                    .clamp(0.0, 65535.0) as u16
            })
            .collect();
        [
            (tri, 4),
            (bytemuck::cast_slice(&bary).to_vec(), 4),
            (bytemuck::cast_slice(&pdf).to_vec(), 2),
        ]
    } else {
        let bary: Vec<[f32; 2]> = samples.iter().map(|s| [s.b1, s.b2]).collect();
        let pdf: Vec<f32> = samples.iter().map(|s| s.pdf_uv).collect();
        [
            (tri, 4),
            (bytemuck::cast_slice(&bary).to_vec(), 8),
            (bytemuck::cast_slice(&pdf).to_vec(), 4),
        ]
    }
}

impl CacheContents {
    /// Serialise to the bytes of a `.skc` file.
    pub fn encode(&self) -> Result<Vec<u8>, SkinError> {
        let total = self.front.len().max(self.back.len());
        if total > u32::MAX as usize {
            return Err(SkinError::Cache {
                path: PathBuf::new(),
                message: "more than 2^32 samples; split the character or lower --front/--back"
                    .into(),
            });
        }
        if let Some(bad) = self
            .front
            .iter()
            .chain(&self.back)
            .find(|s| !(s.pdf_uv.is_finite() && s.pdf_uv > 0.0))
        {
            return Err(SkinError::Cache {
                path: PathBuf::new(),
                message: format!(
                    "a sample has density {}: a pre-pass bug, please report it",
                    bad.pdf_uv
                ),
            });
        }
        if !self.norm.is_empty() && self.norm.len() != self.point_records.len() {
            return Err(SkinError::Cache {
                path: PathBuf::new(),
                message: format!(
                    "{} normalisation records for {} points: a pre-pass bug, please report it",
                    self.norm.len(),
                    self.point_records.len()
                ),
            });
        }
        if let Some(bad) = self
            .norm
            .iter()
            .flat_map(|r| r.front.iter().chain(&r.back))
            .find(|v| !(v.is_finite() && **v >= 0.0))
        {
            return Err(SkinError::Cache {
                path: PathBuf::new(),
                message: format!(
                    "a normalisation factor is {bad}: a pre-pass bug, please report it"
                ),
            });
        }
        let fscale = pdf_scale(&self.front);
        let bscale = pdf_scale(&self.back);
        let [ft, fb, fp] = sample_sections(&self.front, self.quantised, fscale);
        let [bt, bb, bp] = sample_sections(&self.back, self.quantised, bscale);
        let mut sections: Vec<([u8; 4], u32, Vec<u8>)> = vec![
            (
                TAG_POINTS,
                std::mem::size_of::<PointRecord>() as u32,
                bytemuck::cast_slice(&self.point_records).to_vec(),
            ),
            (
                TAG_CHARTS,
                std::mem::size_of::<ChartRecord>() as u32,
                bytemuck::cast_slice(&self.charts).to_vec(),
            ),
            (
                TAG_TRI_CHART,
                4,
                bytemuck::cast_slice(&self.tri_chart).to_vec(),
            ),
            (
                TAG_REST_UV,
                24,
                bytemuck::cast_slice(&self.rest_uv).to_vec(),
            ),
            (
                TAG_REST_POINTS,
                12,
                bytemuck::cast_slice(&self.rest_points).to_vec(),
            ),
            (TAG_FRONT_TRI, ft.1, ft.0),
            (TAG_FRONT_BARY, fb.1, fb.0),
            (TAG_FRONT_PDF, fp.1, fp.0),
            (TAG_BACK_TRI, bt.1, bt.0),
            (TAG_BACK_BARY, bb.1, bb.0),
            (TAG_BACK_PDF, bp.1, bp.0),
        ];
        let normalised =
            !self.norm.is_empty() && (self.norm_front_probes > 0 || self.norm_back_rays > 0);
        if normalised {
            sections.push((
                TAG_NORM,
                std::mem::size_of::<NormRecord>() as u32,
                bytemuck::cast_slice(&self.norm).to_vec(),
            ));
        }
        let table_size = sections.len() * std::mem::size_of::<SectionEntry>();
        let mut offset = (HEADER_SIZE + table_size).div_ceil(SECTION_ALIGN) * SECTION_ALIGN;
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
        let (points_kind, texel_res) = self.points.to_header();
        let mut header = Header {
            magic: MAGIC,
            version: VERSION,
            endian: ENDIAN_MARK,
            header_size: HEADER_SIZE as u32,
            flags,
            sampler: self.sampler as u32,
            points_kind,
            texel_res,
            front_probes: self.front_probes,
            back_rays: self.back_rays,
            section_count: sections.len() as u32,
            seed: self.seed,
            topology_hash: self.topology_hash,
            layout_hash: self.layout_hash,
            front_sample_count: self.front.len() as u64,
            back_sample_count: self.back.len() as u64,
            point_count: self.point_records.len() as u32,
            chart_count: self.charts.len() as u32,
            triangle_count: self.triangle_count,
            vertex_count: self.vertex_count,
            mm_per_unit: self.mm_per_unit,
            attenuation: self.attenuation.into(),
            r_max: self.r_max,
            back_cone_deg: self.back_cone_deg,
            front_pdf_log2_min: fscale.0,
            front_pdf_log2_step: fscale.1,
            back_pdf_log2_min: bscale.0,
            back_pdf_log2_step: bscale.1,
            header_crc: 0,
            norm_front_probes: if normalised {
                self.norm_front_probes
            } else {
                0
            },
            norm_back_rays: if normalised { self.norm_back_rays } else { 0 },
            reserved: 0,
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
