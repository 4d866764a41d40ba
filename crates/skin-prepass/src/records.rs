//! From rest-pose hits to cache records: each front hit's uv, chart and density in UV-area
//! measure (`pdf_uv = pdf_area * dA/dUV`), each back hit's uv and chart; and the precision
//! the records need.

use crate::pass::PrepassResult;
use crate::PrepassParams;
use glam::{DVec2, Vec3};
use rayon::prelude::*;
use skin_core::cache::{CacheContents, PointRecord, Sample};
use skin_core::mesh::Mesh;
use skin_core::uv::{UvLayout, NO_CHART};

/// Distance, in scene units, by which 16-bit quantised uvs move a sample on `mesh`, for all but 1%
/// of the surface: half a quantisation step of the chart's UV box on each axis (sqrt(2)/2 of a
/// step in all) times the triangle's largest length-per-uv edge stretch, taken at the 99th
/// percentile by 3-D area (samples land in proportion to area; a scan's few near-degenerate UV
/// triangles would otherwise decide alone).
pub fn quantisation_error(mesh: &Mesh, layout: &UvLayout) -> f32 {
    let mut items: Vec<(f32, f32)> = Vec::new(); // (error, area)
    for t in 0..mesh.triangles.len() {
        let c = layout.tri_chart[t];
        if c == NO_CHART {
            continue;
        }
        let ch = &layout.charts[c as usize];
        let step =
            (ch.uv_max - ch.uv_min).max_element() / 65535.0 * std::f32::consts::FRAC_1_SQRT_2;
        let p = mesh.triangle_positions(t);
        let uv = mesh.triangle_uvs(t);
        let mut stretch = 0.0f32;
        for k in 0..3 {
            let duv = uv[(k + 1) % 3].distance(uv[k]);
            if duv > 0.0 {
                stretch = stretch.max(p[(k + 1) % 3].distance(p[k]) / duv);
            }
        }
        items.push((step * stretch, mesh.triangle_area(t)));
    }
    items.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f32 = items.iter().map(|i| i.1).sum();
    let mut acc = 0.0;
    for (e, a) in &items {
        acc += a;
        if acc >= 0.99 * total {
            return *e;
        }
    }
    items.last().map_or(0.0, |i| i.0)
}

/// Whether quantised records are accurate enough for attenuation `s`. Rounding moves a sample by
/// at most `e` (above), which changes the fastest channel's `exp(-s r)` by a factor `exp(+-s e)`:
/// zero-mean noise of relative size `s e / sqrt(3)` per sample, plus a bias of order
/// `(s e)^2 / 2`. Quantised records are used while `s_max * e <= 0.1` (noise at most 6% per
/// sample, far below the Monte Carlo noise of any K, bias at most 0.5%). LeePerrySmith at 18 mm
/// per unit: 0.011. A kernel narrower than the step (s = 1e6 per unit on a 2-unit plane: ~10)
/// makes the weights explode (front reaches 19 where it should be 1) and needs full precision.
pub fn quantisation_safe(mesh: &Mesh, layout: &UvLayout, s: Vec3) -> bool {
    s.max_element() * quantisation_error(mesh, layout) <= 0.1
}

/// dA/dUV of triangle `t`: 3-D area per unit of UV area.
pub fn area_per_uv(mesh: &Mesh, t: usize) -> f32 {
    mesh.triangle_area(t) / mesh.triangle_uv_area(t).abs()
}

/// The hit's uv, in f64 and in the affine form `uv0 + b1 (uv1 - uv0) + b2 (uv2 - uv0)`, which does
/// not depend on the first weight: inverting it in f64 (the frame pass's resolution) gives back the
/// pre-pass's own `(b1, b2)`, so a full-precision cache resolves to the traced hit bit for bit.
fn interpolate_uv(mesh: &Mesh, t: usize, b: Vec3) -> DVec2 {
    let [a, bb, c] = mesh.triangle_uvs(t).map(|v| v.as_dvec2());
    a + (bb - a) * b.y as f64 + (c - a) * b.z as f64
}

/// Turn rest-pose hits into cache contents: each front hit's uv, chart and
/// `pdf_uv = pdf_area * dA/dUV`, each back hit's uv and chart.
pub fn cache_contents(
    mesh: &Mesh,
    layout: &UvLayout,
    result: &PrepassResult,
    params: &PrepassParams,
) -> CacheContents {
    let front: Vec<Sample> = result
        .front
        .par_iter()
        .map(|h| {
            let t = h.tri as usize;
            Sample {
                uv: interpolate_uv(mesh, t, h.bary),
                chart: layout.tri_chart[t],
                pdf_uv: h.pdf_area * area_per_uv(mesh, t),
            }
        })
        .collect();
    let back: Vec<Sample> = result
        .back
        .par_iter()
        .map(|h| {
            let t = h.tri as usize;
            Sample {
                uv: interpolate_uv(mesh, t, h.bary),
                chart: layout.tri_chart[t],
                pdf_uv: 1.0,
            }
        })
        .collect();
    let point_records = result
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| PointRecord {
            u: p.uv.x,
            v: p.uv.y,
            chart: p.chart,
            vertex: p.vertex,
            front_first: result.front_ranges[i].0,
            front_count: result.front_ranges[i].1,
            back_first: result.back_ranges[i].0,
            back_count: result.back_ranges[i].1,
        })
        .collect();
    let kernel = params.kernel();
    CacheContents {
        quantised: params.quantised,
        sampler: params.sampler_kind(),
        points: params.points,
        front_probes: params.effective_front(),
        back_rays: params.effective_back(),
        seed: params.seed,
        uv_fingerprint: layout.fingerprint,
        triangle_count: mesh.triangles.len() as u32,
        vertex_count: mesh.positions.len() as u32,
        mm_per_unit: params.mm_per_unit,
        attenuation: params.attenuation,
        r_max: kernel.r_max,
        back_cone_deg: params.back_cone_deg,
        front_enabled: params.front_enabled,
        back_enabled: params.back_enabled,
        point_records,
        charts: layout.charts.clone(),
        tri_chart: layout.tri_chart.clone(),
        front,
        back,
    }
}
