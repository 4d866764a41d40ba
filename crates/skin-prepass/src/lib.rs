//! `skin-prepass`: trace a character's rest pose once and cache, for every shading point, the
//! (u,v) of its front- and back-scatter sample points (paper 4.3, 4.4: cacheFrontScatter).
//!
//! - [`trace`]: the BVH and the watertight ray test.
//! - [`sampler`]: the front samplers (paper 3.1.0 and MIS) and the back-scatter cone (3.2.0).
//! - this module: shading points, the parallel pass over them, and the conversion of rest-pose
//!   hits into cache records (uv, chart, pdf in UV-area measure).
//!
//! The pass is deterministic: each point draws its numbers from a Sobol sequence scrambled by a
//! hash of the run's seed and the point's index, and results are gathered in point order, so the
//! same inputs and seed give the same bytes whatever the thread count.

pub mod sampler;
pub mod trace;

use glam::{DVec2, Vec2, Vec3};
use rayon::prelude::*;
use sampler::{
    back_cone, front_mis, front_paper, BackHit, Counters, Frame, FrontHit, FrontSampler, Kernel,
    Surface,
};
use skin_core::cache::{CacheContents, PointRecord, Sample, SamplerKind};
use skin_core::mesh::Mesh;
use skin_core::model::{back_scatter_sample, front_scatter_sample};
use skin_core::scene::Scene;
use skin_core::uv::{for_each_texel_in_triangle, UvLayout, NO_CHART};
use std::collections::HashMap;
use std::time::Instant;
use trace::{HitList, Tracer};

/// Where shading points are placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointsMode {
    /// One per vertex of a skin primitive.
    Vertices,
    /// Centres of the covered texels of an N x N grid over the unit UV square.
    Texels(u32),
}

impl std::str::FromStr for PointsMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "vertices" {
            return Ok(PointsMode::Vertices);
        }
        if let Some(n) = s.strip_prefix("texels:") {
            let n: u32 = n.parse().map_err(|_| {
                format!("`{s}`: expected texels:N with N a whole number, e.g. texels:512")
            })?;
            if !(1..=16384).contains(&n) {
                return Err(format!("`{s}`: N must be between 1 and 16384"));
            }
            return Ok(PointsMode::Texels(n));
        }
        Err(format!("`{s}`: expected `vertices` or `texels:N`"))
    }
}

/// Everything that decides the pass's output.
#[derive(Debug, Clone)]
pub struct PrepassParams {
    pub points: PointsMode,
    pub front_probes: u32,
    pub back_rays: u32,
    pub sampler: FrontSampler,
    pub seed: u64,
    /// 8-byte quantised records (default) or 24-byte full-precision ones.
    pub quantised: bool,
    pub mm_per_unit: f32,
    /// s per channel per scene unit.
    pub attenuation: Vec3,
    pub back_cone_deg: f32,
    pub front_enabled: bool,
    pub back_enabled: bool,
}

impl PrepassParams {
    pub fn from_scene(scene: &Scene) -> PrepassParams {
        PrepassParams {
            points: PointsMode::Vertices,
            front_probes: 64,
            back_rays: 32,
            sampler: FrontSampler::Mis,
            seed: 0,
            quantised: true,
            mm_per_unit: scene.mm_per_unit,
            attenuation: scene.attenuation_per_unit(),
            back_cone_deg: scene.material.back_cone_deg,
            front_enabled: scene.material.front,
            back_enabled: scene.material.back,
        }
    }

    pub fn kernel(&self) -> Kernel {
        Kernel::new(self.attenuation)
    }

    /// Probes actually fired: none for a term the scene switches off.
    pub fn effective_front(&self) -> u32 {
        if self.front_enabled {
            self.front_probes
        } else {
            0
        }
    }

    pub fn effective_back(&self) -> u32 {
        if self.back_enabled {
            self.back_rays
        } else {
            0
        }
    }

    pub fn sampler_kind(&self) -> SamplerKind {
        match self.sampler {
            FrontSampler::Mis => SamplerKind::Mis,
            FrontSampler::Paper { reprobe: true } => SamplerKind::Paper,
            FrontSampler::Paper { reprobe: false } => SamplerKind::PaperNoReprobe,
        }
    }
}

/// A shading point on the rest mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadingPoint {
    pub p: Vec3,
    pub n: Vec3,
    pub dpdu: Vec3,
    pub uv: Vec2,
    pub chart: u32,
    /// Mesh vertex, or u32::MAX for a texel point.
    pub vertex: u32,
    pub tri: u32,
}

/// The pass's result at rest: every kept hit, grouped by point.
#[derive(Debug, Clone, Default)]
pub struct PrepassResult {
    pub points: Vec<ShadingPoint>,
    /// (first, count) into `front` and `back` for each point.
    pub front_ranges: Vec<(u32, u32)>,
    pub back_ranges: Vec<(u32, u32)>,
    pub front: Vec<FrontHit>,
    pub back: Vec<BackHit>,
    pub counters: Counters,
    /// Seconds spent tracing (the parallel loop), BVH build excluded.
    pub trace_seconds: f64,
    pub bvh_seconds: f64,
}

impl PrepassResult {
    pub fn front_of(&self, i: usize) -> &[FrontHit] {
        let (a, n) = self.front_ranges[i];
        &self.front[a as usize..(a + n) as usize]
    }
    pub fn back_of(&self, i: usize) -> &[BackHit] {
        let (a, n) = self.back_ranges[i];
        &self.back[a as usize..(a + n) as usize]
    }
}

/// Geometric normal of every triangle.
pub fn face_normals(mesh: &Mesh) -> Vec<Vec3> {
    (0..mesh.triangles.len())
        .map(|t| mesh.geometric_normal(t))
        .collect()
}

/// Place the shading points (each point's uv first, as cacheFrontScatter does).
pub fn shading_points(mesh: &Mesh, layout: &UvLayout, mode: PointsMode) -> Vec<ShadingPoint> {
    match mode {
        PointsMode::Vertices => {
            // First incident triangle of each vertex that has a chart, else any incident triangle.
            let mut incident = vec![(u32::MAX, u32::MAX); mesh.positions.len()];
            for (t, tri) in mesh.triangles.iter().enumerate() {
                if !mesh.is_skin_triangle(t) {
                    continue;
                }
                for &v in tri {
                    let e = &mut incident[v as usize];
                    if e.0 == u32::MAX {
                        e.0 = t as u32;
                    }
                    if e.1 == u32::MAX && layout.tri_chart[t] != NO_CHART {
                        e.1 = t as u32;
                    }
                }
            }
            let mut out = Vec::new();
            for (v, &(any, charted)) in incident.iter().enumerate() {
                if any == u32::MAX {
                    continue; // not on a skin triangle
                }
                let tri = if charted != u32::MAX { charted } else { any };
                out.push(ShadingPoint {
                    p: mesh.positions[v],
                    n: mesh.normals[v],
                    dpdu: mesh.tangents[v],
                    uv: mesh.uvs[v],
                    chart: layout.tri_chart[tri as usize],
                    vertex: v as u32,
                    tri,
                });
            }
            out
        }
        PointsMode::Texels(n) => {
            let mut seen: HashMap<(u32, u32), ()> = HashMap::new();
            let mut out = Vec::new();
            for t in 0..mesh.triangles.len() {
                let chart = layout.tri_chart[t];
                if chart == NO_CHART {
                    continue;
                }
                for_each_texel_in_triangle(
                    mesh.triangle_uvs(t),
                    Vec2::ZERO,
                    Vec2::ONE,
                    n,
                    |ix, iy, b| {
                        let texel = (iy as u32) * n + ix as u32;
                        if seen.insert((texel, chart), ()).is_some() {
                            return;
                        }
                        let [a, bb, c] = mesh.triangle_positions(t);
                        let nrm = mesh.shading_normal(t, b);
                        out.push(ShadingPoint {
                            p: a * b.x + bb * b.y + c * b.z,
                            n: nrm,
                            dpdu: mesh.tangent_at(t, b, nrm),
                            uv: Vec2::new(
                                (ix as f32 + 0.5) / n as f32,
                                (iy as f32 + 0.5) / n as f32,
                            ),
                            chart,
                            vertex: u32::MAX,
                            tri: t as u32,
                        });
                    },
                );
            }
            // Texel order (then chart) keeps a scatter map's neighbours adjacent in the file.
            out.sort_by_key(|p| {
                let ix = (p.uv.x * n as f32) as u32;
                let iy = (p.uv.y * n as f32) as u32;
                (iy * n + ix, p.chart)
            });
            out
        }
    }
}

/// Points per parallel work item: big enough to amortise scheduling, small enough to balance.
const CHUNK: usize = 64;

/// Trace every shading point's samples. `progress` is called with the number of points finished.
pub fn run(
    mesh: &Mesh,
    layout: &UvLayout,
    params: &PrepassParams,
    progress: &(dyn Fn(u64) + Sync),
) -> PrepassResult {
    let points = shading_points(mesh, layout, params.points);
    run_points(mesh, layout, points, params, progress)
}

/// Trace the samples of the given shading points (`params.points` is not consulted).
pub fn run_points(
    mesh: &Mesh,
    layout: &UvLayout,
    points: Vec<ShadingPoint>,
    params: &PrepassParams,
    progress: &(dyn Fn(u64) + Sync),
) -> PrepassResult {
    let t0 = Instant::now();
    let tracer = Tracer::new(mesh);
    let bvh_seconds = t0.elapsed().as_secs_f64();
    let normals = face_normals(mesh);
    let surf = Surface {
        mesh,
        layout,
        tracer: &tracer,
        face_normals: &normals,
    };
    let kernel = params.kernel();
    let cone = params.back_cone_deg.to_radians();
    let (k, m) = (params.effective_front(), params.effective_back());

    struct Chunk {
        front: Vec<FrontHit>,
        back: Vec<BackHit>,
        fr: Vec<(u32, u32)>,
        br: Vec<(u32, u32)>,
        cnt: Counters,
    }
    let t1 = Instant::now();
    let chunks: Vec<Chunk> = points
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(ci, pts)| {
            let mut c = Chunk {
                front: Vec::with_capacity(pts.len() * k as usize),
                back: Vec::with_capacity(pts.len() * m as usize),
                fr: Vec::with_capacity(pts.len()),
                br: Vec::with_capacity(pts.len()),
                cnt: Counters::default(),
            };
            let mut hits = HitList::default();
            for (j, sp) in pts.iter().enumerate() {
                let idx = (ci * CHUNK + j) as u32;
                let seed = sampler::point_seed(params.seed, idx);
                let fr = Frame::new(sp.p, sp.n, sp.dpdu);
                let f0 = c.front.len() as u32;
                match params.sampler {
                    FrontSampler::Mis => front_mis(
                        &surf,
                        &fr,
                        &kernel,
                        k,
                        seed,
                        &mut hits,
                        &mut c.front,
                        &mut c.cnt,
                    ),
                    FrontSampler::Paper { reprobe } => front_paper(
                        &surf,
                        &fr,
                        &kernel,
                        k,
                        seed,
                        reprobe,
                        &mut c.front,
                        &mut c.cnt,
                    ),
                }
                c.fr.push((f0, c.front.len() as u32 - f0));
                let b0 = c.back.len() as u32;
                back_cone(&surf, &fr, cone, m, seed, &mut c.back, &mut c.cnt);
                c.br.push((b0, c.back.len() as u32 - b0));
            }
            progress(pts.len() as u64);
            c
        })
        .collect();
    let trace_seconds = t1.elapsed().as_secs_f64();

    let mut out = PrepassResult {
        points,
        trace_seconds,
        bvh_seconds,
        ..Default::default()
    };
    let nf: usize = chunks.iter().map(|c| c.front.len()).sum();
    let nb: usize = chunks.iter().map(|c| c.back.len()).sum();
    out.front.reserve_exact(nf);
    out.back.reserve_exact(nb);
    for c in chunks {
        let (fo, bo) = (out.front.len() as u32, out.back.len() as u32);
        out.front_ranges
            .extend(c.fr.iter().map(|&(a, n)| (a + fo, n)));
        out.back_ranges
            .extend(c.br.iter().map(|&(a, n)| (a + bo, n)));
        out.front.extend(c.front);
        out.back.extend(c.back);
        out.counters.add(&c.cnt);
    }
    out
}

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
    let points = result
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
        points_kind: match params.points {
            PointsMode::Vertices => 0,
            PointsMode::Texels(_) => 1,
        },
        texel_res: match params.points {
            PointsMode::Vertices => 0,
            PointsMode::Texels(n) => n,
        },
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
        points,
        charts: layout.charts.clone(),
        tri_chart: layout.tri_chart.clone(),
        front,
        back,
    }
}

/// front(P) at rest from the traced hits, without any uv round trip:
/// `1/K sum E(x) R(|P-x|) Ca / pdf_area` (paper 3.1 with the normalised kernel). `e` gives the
/// illumination at a surface point and normal.
pub fn rest_front(
    mesh: &Mesh,
    sp: &ShadingPoint,
    hits: &[FrontHit],
    k: u32,
    s: Vec3,
    e: impl Fn(Vec3, Vec3) -> Vec3,
) -> Vec3 {
    if k == 0 {
        return Vec3::ZERO;
    }
    let mut sum = Vec3::ZERO;
    for h in hits {
        let t = h.tri as usize;
        let (x, nx) = (mesh.point_at(t, h.bary), mesh.shading_normal(t, h.bary));
        sum += front_scatter_sample(sp.p, sp.n, x, nx, e(x, nx), s, 1.0 / h.pdf_area);
    }
    sum / k as f32
}

/// back(P) at rest, before Kb: the mean over the `m` rays of `E(x_w) exp(-s |P - x_w|)`.
pub fn rest_back(
    mesh: &Mesh,
    sp: &ShadingPoint,
    hits: &[BackHit],
    m: u32,
    s: Vec3,
    e: impl Fn(Vec3, Vec3) -> Vec3,
) -> Vec3 {
    if m == 0 {
        return Vec3::ZERO;
    }
    let mut sum = Vec3::ZERO;
    for h in hits {
        let t = h.tri as usize;
        let x = mesh.point_at(t, h.bary);
        sum += back_scatter_sample(sp.p, x, e(x, mesh.shading_normal(t, h.bary)), s);
    }
    sum / m as f32
}
