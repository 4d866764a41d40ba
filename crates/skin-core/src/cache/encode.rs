//! Encoding [`CacheContents`] into the bytes of a `.skc` file (cache-format.md, "Layout").

use super::*;
use crate::uv::{Chart, NO_CHART};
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
    pub uv_fingerprint: u64,
    pub triangle_count: u32,
    pub vertex_count: u32,
    pub mm_per_unit: f32,
    pub attenuation: Vec3,
    pub r_max: f32,
    pub back_cone_deg: f32,
    pub front_enabled: bool,
    pub back_enabled: bool,
    pub point_records: Vec<PointRecord>,
    pub charts: Vec<Chart>,
    pub tri_chart: Vec<u32>,
    pub front: Vec<Sample>,
    pub back: Vec<Sample>,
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
                bytemuck::cast_slice(&self.point_records),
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
            points_kind: self.points.to_header().0,
            texel_res: self.points.to_header().1,
            front_probes: self.front_probes,
            back_rays: self.back_rays,
            section_count: sections.len() as u32,
            seed: self.seed,
            uv_fingerprint: self.uv_fingerprint,
            front_sample_count: self.front.len() as u64,
            back_sample_count: self.back.len() as u64,
            point_count: self.point_records.len() as u32,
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

fn quantise_unit(x: f64) -> u16 {
    (x.clamp(0.0, 1.0) * 65535.0).round() as u16
}

fn pad_to(buf: &mut Vec<u8>, align: usize) {
    while !buf.len().is_multiple_of(align) {
        buf.push(0);
    }
}
