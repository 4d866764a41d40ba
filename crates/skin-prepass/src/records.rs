//! From rest-pose hits to cache records: each hit's rest triangle and barycentrics (its (u,v)
//! address) and density in UV-area measure (`pdf_uv = pdf_area * dA/dUV`), the charts with the
//! signatures other tessellations are matched by, the rest UV triangles; and the precision the
//! records need.

use crate::pass::PrepassResult;
use crate::PrepassParams;
use glam::Vec3;
use rayon::prelude::*;
use skin_core::cache::{CacheContents, ChartRecord, PointRecord, PointsKind, Sample, NO_POINT};
use skin_core::mesh::Mesh;
use skin_core::uv::{UvLayout, NO_CHART};

/// Distance, in scene units, by which 16-bit quantised barycentrics move a sample on `mesh`,
/// for all but 1% of the surface: half a step (1/131070) on each of the two stored weights,
/// times the triangle's longest edge (sqrt(2)/2 of a step along the worst direction), taken at
/// the 99th percentile by 3-D area (samples land in proportion to area; a scan's few huge
/// triangles would otherwise decide alone). LeePerrySmith: about 4e-7 units.
pub fn quantisation_error(mesh: &Mesh, layout: &UvLayout) -> f32 {
    let mut items: Vec<(f32, f32)> = Vec::new(); // (error, area)
    for t in 0..mesh.triangles.len() {
        if layout.tri_chart[t] == NO_CHART {
            continue;
        }
        let p = mesh.triangle_positions(t);
        let edge = (0..3)
            .map(|k| p[k].distance(p[(k + 1) % 3]))
            .fold(0.0f32, f32::max);
        items.push((
            edge / 65535.0 * std::f32::consts::FRAC_1_SQRT_2,
            mesh.triangle_area(t),
        ));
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
/// sample, far below the Monte Carlo noise of any K, bias at most 0.5%). A kernel narrower than
/// a triangle's 1/65535 (s = 1e6 per unit on a 2-unit plane of 8 quads: s e = 5) needs full
/// precision.
pub fn quantisation_safe(mesh: &Mesh, layout: &UvLayout, s: Vec3) -> bool {
    s.max_element() * quantisation_error(mesh, layout) <= 0.1
}

/// dA/dUV of triangle `t`: 3-D area per unit of UV area.
pub fn area_per_uv(mesh: &Mesh, t: usize) -> f32 {
    mesh.triangle_area(t) / mesh.triangle_uv_area(t).abs()
}

/// The cache's chart records: the layout's charts with the signature a frame mesh's charts are
/// matched by.
pub fn chart_records(layout: &UvLayout) -> Vec<ChartRecord> {
    layout
        .charts
        .iter()
        .map(|c| ChartRecord {
            uv_min: c.uv_min.into(),
            uv_max: c.uv_max.into(),
            flags: c.flags,
            triangle_count: c.triangle_count,
            uv_area: c.uv_area,
            uv_centroid: c.uv_centroid.into(),
            rest_centroid: c.centroid.into(),
        })
        .collect()
}

/// A rest-pose hit as a cache record: its rest triangle, barycentrics and
/// `pdf_uv = pdf_area * dA/dUV` (a back hit's `pdf_area` is its ray's density carried onto the
/// surface).
#[inline]
pub fn rest_sample(mesh: &Mesh, tri: u32, bary: Vec3, pdf_area: f32) -> Sample {
    Sample {
        tri,
        b1: bary.y,
        b2: bary.z,
        pdf_uv: pdf_area * area_per_uv(mesh, tri as usize),
    }
}

/// Turn rest-pose hits into cache contents: each hit as [`rest_sample`] makes it, and the
/// tables of [`cache_tables`].
pub fn cache_contents(
    mesh: &Mesh,
    layout: &UvLayout,
    result: &PrepassResult,
    params: &PrepassParams,
) -> CacheContents {
    let mut contents = cache_tables(mesh, layout, result, params);
    contents.front = result
        .front
        .par_iter()
        .map(|h| rest_sample(mesh, h.tri, h.bary, h.pdf_area))
        .collect();
    contents.back = result
        .back
        .par_iter()
        .map(|h| rest_sample(mesh, h.tri, h.bary, h.pdf_area))
        .collect();
    contents
}

/// The cache contents but the samples (`front` and `back` left empty, for
/// [`CacheContents::encode_samples`] to take from where the pass made them,
/// [`crate::pass::Traced::into_samples`]): the points with their ranges (`result`'s own),
/// charts, rest uvs and corner points, the normalisation, and the header's settings.
pub fn cache_tables(
    mesh: &Mesh,
    layout: &UvLayout,
    result: &PrepassResult,
    params: &PrepassParams,
) -> CacheContents {
    let point_records: Vec<PointRecord> = result
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| PointRecord {
            u: p.uv.x,
            v: p.uv.y,
            chart: p.chart,
            vertex: p.vertex,
            tri: p.tri,
            b1: p.bary.y,
            b2: p.bary.z,
            front_first: result.front_ranges[i].0,
            front_count: result.front_ranges[i].1,
            back_first: result.back_ranges[i].0,
            back_count: result.back_ranges[i].1,
            reserved: 0,
        })
        .collect();
    let rest_uv: Vec<[f32; 6]> = (0..mesh.triangles.len())
        .map(|t| {
            let [a, b, c] = mesh.triangle_uvs(t);
            [a.x, a.y, b.x, b.y, c.x, c.y]
        })
        .collect();
    // Vertex points: the point at each corner, for S interpolated over the points' own UV
    // triangulation on another tessellation.
    let rest_points = match params.points {
        PointsKind::Vertices => {
            let mut point_of = vec![NO_POINT; mesh.positions.len()];
            for (i, p) in result.points.iter().enumerate() {
                if p.vertex != u32::MAX {
                    point_of[p.vertex as usize] = i as u32;
                }
            }
            mesh.triangles
                .iter()
                .map(|t| t.map(|v| point_of[v as usize]))
                .collect()
        }
        PointsKind::Texels(_) => Vec::new(),
    };
    let kernel = params.kernel();
    let charts = chart_records(layout);
    CacheContents {
        quantised: params.quantised,
        sampler: params.sampler_kind(),
        points: params.points,
        front_probes: params.effective_front(),
        back_rays: params.effective_back(),
        seed: params.seed,
        topology_hash: layout.topology_hash,
        layout_hash: skin_core::uv::layout_hash(&layout.charts),
        triangle_count: mesh.triangles.len() as u32,
        vertex_count: mesh.positions.len() as u32,
        mm_per_unit: params.mm_per_unit,
        attenuation: params.attenuation,
        r_max: kernel.r_max,
        back_cone_deg: params.back_cone_deg,
        front_enabled: params.front_enabled,
        back_enabled: params.back_enabled,
        point_records,
        charts,
        tri_chart: layout.tri_chart.clone(),
        rest_uv,
        rest_points,
        front: Vec::new(),
        back: Vec::new(),
        norm: result.norm.clone(),
        norm_front_probes: params.norm_front_probes(),
        norm_back_rays: params.norm_back_rays(),
    }
}
