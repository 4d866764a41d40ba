//! The parallel pass over the shading points: front probes and back rays for each, gathered in
//! point order so the output does not depend on the thread count; and the rest-pose estimates
//! straight from the traced hits (what the cache must reproduce at rest).

use crate::points::{shading_points, ShadingPoint};
use crate::sampler::{
    self, back_cone, front_mis, front_paper, BackHit, Counters, FrontHit, FrontSampler,
    ShadingBasis, Surface,
};
use crate::trace::{HitList, Tracer};
use crate::PrepassParams;
use glam::Vec3;
use rayon::prelude::*;
use skin_core::kernel::KernelProfile;
use skin_core::mesh::Mesh;
use skin_core::model::{back_scatter_sample, front_scatter_sample};
use skin_core::uv::UvLayout;
use std::time::Instant;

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
    let cone = skin_core::model::BackCone::new(params.back_cone_deg);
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
                let fr = ShadingBasis::new(sp.p, sp.n, sp.dpdu);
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
                back_cone(&surf, &fr, &cone, m, seed, &mut c.back, &mut c.cnt);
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
    let kernel = KernelProfile::new(s);
    let mut sum = Vec3::ZERO;
    for h in hits {
        let t = h.tri as usize;
        let (x, nx) = (mesh.point_at(t, h.bary), mesh.shading_normal(t, h.bary));
        sum += front_scatter_sample(sp.p, sp.n, x, nx, e(x, nx), &kernel, 1.0 / h.pdf_area);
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
