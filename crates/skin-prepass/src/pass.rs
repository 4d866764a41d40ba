//! The parallel pass over the shading points: front probes and back rays for each, gathered in
//! point order so the output does not depend on the thread count; and the rest-pose estimates
//! straight from the traced hits (what the cache must reproduce at rest).
//!
//! The ratio estimator's normalisation (cache section NORM). Much of front scatter's noise at a
//! few tens of samples is not the light varying between samples but the weights
//! `R(d) Ca / pdf` varying: on a curved, bounded surface they do not sum to the kernel's mass.
//! With E = 1 the same K samples estimate that mass, `m_K = 1/K sum R Ca / pdf`. The frame
//! multiplies its K-sample sum by `m / m_K` per channel, with `m` the mass itself: the classic
//! ratio estimator with the rest-pose weights as the auxiliary variable. At rest it is a weighted
//! mean of the samples' E times `m`, so it cannot exceed `max E m`, and under uniform light it is
//! E m exactly. Its bias is O(1/K) (the ratio of two correlated means).
//!
//! Where `m` comes from ([`FrontNorm`]): by default it is integrated ([`crate::mass`]: adaptive
//! quadrature over the rest mesh, to ~1e-4, no rays, a cost independent of K). With
//! `--norm-front F` it is estimated instead, as `m_N` from N = F K probes continuing the point's
//! Sobol sequence (`K..N`, geometry only, nothing kept; the K stored samples included).
//!
//! Back scatter can get the same with `exp(-s d)` over the cone's rays (`norm_back`), but it is
//! off by default: back transmittance is heavy-tailed, and the gain is small for its rays (see
//! [`crate::DEFAULT_NORM_BACK`]).

use crate::mass::{front_mass_quadrature, MassMesh, MassRule, MassScratch, MassStats};
use crate::points::{shading_points, ShadingPoint};
use crate::records::rest_sample;
use crate::sampler::{
    self, back_cone, front_samples, AreaProposal, BackHit, Counters, FrontHit, FrontSampler,
    ShadingBasis, Surface,
};
use crate::trace::{HitList, Tracer};
use crate::{FrontNorm, PrepassParams};
use glam::Vec3;
use rayon::prelude::*;
use skin_core::cache::{NormRecord, Sample, SampleParts};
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
    /// Per point, the ratio estimator's `m_N / m_K` (see the module comment); empty when the
    /// normalisation is off.
    pub norm: Vec<NormRecord>,
    pub counters: Counters,
    /// Seconds spent tracing (the parallel loop), BVH build excluded.
    pub trace_seconds: f64,
    /// Of those, the front mass's quadrature ([`crate::mass`]): its time summed over the
    /// threads, divided by their number (0 without it). Rays per second leave it out.
    pub mass_seconds: f64,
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
    trace(mesh, layout, params, progress).into_result()
}

/// Trace the samples of the given shading points (`params.points` is not consulted).
pub fn run_points(
    mesh: &Mesh,
    layout: &UvLayout,
    points: Vec<ShadingPoint>,
    params: &PrepassParams,
    progress: &(dyn Fn(u64) + Sync),
) -> PrepassResult {
    trace_points(mesh, layout, points, params, progress).into_result()
}

/// [`run`] with the samples left where the pass made them ([`Traced`]).
pub fn trace(
    mesh: &Mesh,
    layout: &UvLayout,
    params: &PrepassParams,
    progress: &(dyn Fn(u64) + Sync),
) -> Traced {
    let points = shading_points(mesh, layout, params.points);
    trace_points(mesh, layout, points, params, progress)
}

/// The points' samples as the pass made them, a chunk of points at a time (in the pass's
/// spatial order), with everything else of the result (`head`: points, ranges in point order,
/// normalisation, counters, times; no samples). [`Traced::into_result`] gathers the samples
/// into point order; [`Traced::into_samples`] makes them cache records chunk by chunk, for the
/// encoder to read in point order where they are ([`skin_core::cache::SampleParts`]): no
/// second copy of every sample, the pre-pass's peak memory (module `skin_prepass`,
/// [`crate::PEAK_BYTES_PER_SAMPLE`]).
pub struct Traced {
    head: PrepassResult,
    chunks: Vec<Chunk>,
    /// Per point, its place in the pass's order: point `i` is the `at[i] % CHUNK`-th of chunk
    /// `at[i] / CHUNK`.
    at: Vec<u32>,
}

/// One parallel work item's output: its points' samples and ranges in the pass's order.
struct Chunk {
    front: Vec<FrontHit>,
    back: Vec<BackHit>,
    fr: Vec<(u32, u32)>,
    br: Vec<(u32, u32)>,
    norm: Vec<NormRecord>,
    cnt: Counters,
    mass_time: std::time::Duration,
}

/// The point at place `at` of the pass's order: its chunk, and its run of samples there,
/// (first, count) in the ranges `set` picks (`fr` or `br`).
fn run_of(chunks: &[Chunk], at: u32, set: impl Fn(&Chunk) -> &[(u32, u32)]) -> (usize, u32, u32) {
    let c = at as usize / CHUNK;
    let (first, count) = set(&chunks[c])[at as usize % CHUNK];
    (c, first, count)
}

/// The rest-pose samples as cache records, chunk by chunk, and each point's run of them in
/// point order ([`Traced::into_samples`]).
pub struct RestSamples {
    front: Vec<Vec<Sample>>,
    back: Vec<Vec<Sample>>,
    /// Per point: its chunk, and (first, count) there.
    front_runs: Vec<(usize, u32, u32)>,
    back_runs: Vec<(usize, u32, u32)>,
}

impl RestSamples {
    /// The front and back sets in point order, as runs for the encoder.
    pub fn parts(&self) -> (SampleParts<'_>, SampleParts<'_>) {
        fn parts<'a>(store: &'a [Vec<Sample>], runs: &[(usize, u32, u32)]) -> SampleParts<'a> {
            let slice = |&(c, first, count): &(usize, u32, u32)| {
                &store[c][first as usize..(first + count) as usize]
            };
            SampleParts::new(runs.iter().map(slice).collect())
        }
        (
            parts(&self.front, &self.front_runs),
            parts(&self.back, &self.back_runs),
        )
    }
}

impl Traced {
    /// The result with every point's samples gathered into point order.
    pub fn into_result(self) -> PrepassResult {
        let Traced {
            head: mut out,
            chunks,
            at,
        } = self;
        // Each point's run of samples in its chunk, in point order.
        fn runs<'a, T>(
            at: &[u32],
            chunks: &'a [Chunk],
            ranges: fn(&Chunk) -> &[(u32, u32)],
            samples: fn(&Chunk) -> &[T],
        ) -> Vec<&'a [T]> {
            at.iter()
                .map(|&n| {
                    let (c, first, count) = run_of(chunks, n, ranges);
                    &samples(&chunks[c])[first as usize..(first + count) as usize]
                })
                .collect()
        }
        out.front = concat_parallel(&runs(&at, &chunks, |c| &c.fr, |c| &c.front));
        out.back = concat_parallel(&runs(&at, &chunks, |c| &c.br, |c| &c.back));
        out
    }

    /// The result without its samples (`front` and `back` empty, the ranges theirs in point
    /// order), and the samples as cache records ([`crate::records::rest_sample`]), made chunk by
    /// chunk, each chunk's hits freed as its records are made.
    pub fn into_samples(self, mesh: &Mesh) -> (PrepassResult, RestSamples) {
        let Traced { head, chunks, at } = self;
        let runs = |set: fn(&Chunk) -> &[(u32, u32)]| -> Vec<(usize, u32, u32)> {
            at.iter().map(|&n| run_of(&chunks, n, set)).collect()
        };
        let (front_runs, back_runs) = (runs(|c| &c.fr), runs(|c| &c.br));
        let (front, back): (Vec<Vec<Sample>>, Vec<Vec<Sample>>) = chunks
            .into_par_iter()
            .map(|c| {
                let front: Vec<Sample> = c
                    .front
                    .iter()
                    .map(|h| rest_sample(mesh, h.tri, h.bary, h.pdf_area))
                    .collect();
                drop(c.front);
                let back = c
                    .back
                    .iter()
                    .map(|h| rest_sample(mesh, h.tri, h.bary, h.pdf_area))
                    .collect();
                (front, back)
            })
            .unzip();
        let samples = RestSamples {
            front,
            back,
            front_runs,
            back_runs,
        };
        (head, samples)
    }
}

/// The pass itself ([`trace`]).
fn trace_points(
    mesh: &Mesh,
    layout: &UvLayout,
    points: Vec<ShadingPoint>,
    params: &PrepassParams,
    progress: &(dyn Fn(u64) + Sync),
) -> Traced {
    let t0 = Instant::now();
    let tracer = Tracer::new(mesh);
    let bvh_seconds = t0.elapsed().as_secs_f64();
    let normals = face_normals(mesh);
    let kernel = params.kernel();
    let cone = skin_core::model::BackCone::new(params.back_cone_deg);
    let (k, m) = (params.effective_front(), params.effective_back());
    let (nk, nm) = (params.norm_front_rays(), params.norm_back_rays());
    let quadrature = params.norm_front == FrontNorm::Quadrature && k > 0;
    let normalised = nk > 0 || nm > 0 || quadrature;
    // The area sampler draws from the quadrature's partition, so it runs the quadrature first
    // whatever the mass comes from.
    let area = params.sampler == FrontSampler::Area && k > 0;
    let mass_mesh = (quadrature || area).then(|| MassMesh::new(mesh, layout, &normals, &tracer));
    let surf = Surface {
        mesh,
        layout,
        tracer: &tracer,
        face_normals: &normals,
        mass: mass_mesh.as_ref(),
    };

    let t1 = Instant::now();
    let (order, leader) = spatial_order(&points);
    let chunks: Vec<Chunk> = order
        .par_chunks(CHUNK)
        .map(|pts| {
            let mut c = Chunk {
                front: Vec::with_capacity(pts.len() * k as usize),
                back: Vec::with_capacity(pts.len() * m as usize),
                fr: Vec::with_capacity(pts.len()),
                br: Vec::with_capacity(pts.len()),
                norm: Vec::with_capacity(if normalised { pts.len() } else { 0 }),
                cnt: Counters::default(),
                mass_time: std::time::Duration::ZERO,
            };
            let mut hits = HitList::default();
            // The mass probes' hits, reused point after point; their counters are kept apart so
            // that the kept-sample statistics describe the cache.
            let (mut extra_front, mut extra_back) = (Vec::new(), Vec::new());
            let mut scratch = MassScratch::default();
            let mut mass_stats = MassStats::default();
            let mut mass_time = std::time::Duration::ZERO;
            let mut norm_cnt = Counters::default();
            let mut proposal = AreaProposal::default();
            // The place and normal the quadrature last ran for, and what it gave.
            let mut last: Option<(Coincident, Option<Vec3>)> = None;
            // The point before, where its samples may be copied: its place and its counters.
            let mut last_point: Option<(Coincident, Counters)> = None;
            for &idx in pts {
                let sp = &points[idx as usize];
                let here = Coincident::of(sp);
                // A copy of the point before it at the same place: the same seed (below), the
                // same quadrature, and the area sampler's draws and the back cone depend on
                // nothing else (not on the tangent, which a seam's copies do not share), so its
                // samples, factors and counters are the other's.
                if let (Some((at, pc)), Some(&(f0, fc)), Some(&(b0, bc))) =
                    (&last_point, c.fr.last(), c.br.last())
                {
                    if *at == here {
                        let (f, b) = (c.front.len() as u32, c.back.len() as u32);
                        c.front.extend_from_within(f0 as usize..(f0 + fc) as usize);
                        c.back.extend_from_within(b0 as usize..(b0 + bc) as usize);
                        c.fr.push((f, fc));
                        c.br.push((b, bc));
                        if let Some(&rec) = c.norm.last() {
                            c.norm.push(rec);
                        }
                        c.cnt.add(pc);
                        c.cnt.mass_shared += 1;
                        // As the shared quadrature below counts it.
                        if let Some((_, None)) = last {
                            mass_stats.unresolved += 1;
                        }
                        continue;
                    }
                }
                // Seeded by the index of the first point at its place (its own, mostly),
                // whatever order the points are taken in: with the area sampler (the default) a
                // vertex's copies along a uv seam get the same samples, so the surface shades
                // the same on both sides of the seam (independent samples left the seam's noise
                // on it as a line at a few samples). MIS probes also follow the point's tangent,
                // which the copies do not share: theirs share only their random numbers.
                let seed = sampler::point_seed(params.seed, leader[idx as usize]);
                let fr = ShadingBasis::new(sp.p, sp.n, sp.dpdu);
                let shared = match last {
                    Some((at, m)) if (quadrature || area) && at == here => Some(m),
                    _ => None,
                };
                let exact = if let Some(m) = shared {
                    // The quadrature is a function of the place and the normal alone: the
                    // point before this one, at the same place, left its mass and its
                    // partition (the proposal, built) for this one to draw from.
                    c.cnt.mass_shared += 1;
                    mass_stats.unresolved += m.is_none() as u64;
                    m.filter(|_| quadrature)
                } else if quadrature || area {
                    let t = Instant::now();
                    proposal.partition.clear();
                    let m = front_mass_quadrature(
                        mass_mesh.as_ref().expect("built when the quadrature is on"),
                        &tracer,
                        &kernel,
                        sp.p,
                        sp.n,
                        MassRule::DEFAULT,
                        &mut scratch,
                        &mut mass_stats,
                        area.then_some(&mut proposal.partition),
                    );
                    if area {
                        proposal.build(&kernel);
                    }
                    mass_time += t.elapsed();
                    last = Some((here, m));
                    m.filter(|_| quadrature)
                } else {
                    None
                };
                // A point the quadrature cannot resolve gets the mass probes instead.
                let probes = if quadrature {
                    k.saturating_mul(crate::QUADRATURE_FALLBACK_F)
                } else {
                    nk
                };
                // The kept samples' own mass (the ratio's denominator): the area sampler sums it
                // as it keeps them.
                let want_kept = normalised && (exact.is_some() || probes > 0);
                let mut kept_inline = (want_kept && area).then_some(Vec3::ZERO);
                // This point's counters, kept for a copy of it.
                let mut pc = Counters::default();
                let f0 = c.front.len() as u32;
                front_samples(
                    &surf,
                    &fr,
                    &kernel,
                    params.sampler,
                    &mut proposal,
                    0..k,
                    seed,
                    &mut hits,
                    &mut c.front,
                    &mut pc,
                    kept_inline.as_mut(),
                );
                c.fr.push((f0, c.front.len() as u32 - f0));
                let b0 = c.back.len() as u32;
                back_cone(&surf, &fr, &cone, 0..m, seed, &mut c.back, &mut pc);
                c.br.push((b0, c.back.len() as u32 - b0));
                c.cnt.add(&pc);
                // Copies are made of the area sampler's points whose factors need no more rays
                // (those are counted apart, in `norm_cnt`); the others are traced again.
                let copyable = params.sampler == FrontSampler::Area
                    && nm == 0
                    && !(want_kept && exact.is_none());
                last_point = copyable.then_some((here, pc));
                if !normalised {
                    continue;
                }
                let mut rec = NormRecord::IDENTITY;
                if want_kept {
                    let kept = kept_inline
                        .unwrap_or_else(|| front_mass(mesh, sp, &c.front[f0 as usize..], &kernel));
                    rec.front = match exact {
                        Some(m) => mass_ratio(m, 1, kept, k),
                        None => {
                            extra_front.clear();
                            front_samples(
                                &surf,
                                &fr,
                                &kernel,
                                params.sampler,
                                &mut proposal,
                                k..probes,
                                seed,
                                &mut hits,
                                &mut extra_front,
                                &mut norm_cnt,
                                None,
                            );
                            let extra = front_mass(mesh, sp, &extra_front, &kernel);
                            mass_ratio(kept + extra, probes, kept, k)
                        }
                    }
                    .into();
                }
                if nm > 0 {
                    extra_back.clear();
                    back_cone(
                        &surf,
                        &fr,
                        &cone,
                        m..nm,
                        seed,
                        &mut extra_back,
                        &mut norm_cnt,
                    );
                    let s = params.attenuation;
                    let kept = back_mass(mesh, sp, &c.back[b0 as usize..], s);
                    let extra = back_mass(mesh, sp, &extra_back, s);
                    rec.back = mass_ratio(kept + extra, nm, kept, m).into();
                }
                c.norm.push(rec);
            }
            c.cnt.norm_rays += norm_cnt.rays;
            c.cnt.mass_triangles += mass_stats.triangles;
            c.cnt.mass_subtrees += mass_stats.subtrees;
            c.cnt.mass_evaluations += mass_stats.evaluations;
            c.cnt.mass_unresolved += mass_stats.unresolved;
            c.mass_time = mass_time;
            progress(pts.len() as u64);
            c
        })
        .collect();
    let trace_seconds = t1.elapsed().as_secs_f64();
    let mass_thread_seconds: f64 = chunks.iter().map(|c| c.mass_time.as_secs_f64()).sum();

    let mut out = PrepassResult {
        points,
        trace_seconds,
        mass_seconds: (mass_thread_seconds / rayon::current_num_threads() as f64)
            .min(trace_seconds),
        bvh_seconds,
        ..Default::default()
    };
    out.front_ranges.reserve_exact(out.points.len());
    out.back_ranges.reserve_exact(out.points.len());
    // Back into the points' own order: point `order[n]` is the `n % CHUNK`-th of chunk
    // `n / CHUNK`. The ranges are running sums (cheap, serial); the samples stay in their
    // chunks ([`Traced`]).
    let mut at = vec![0u32; out.points.len()];
    for (n, &i) in order.iter().enumerate() {
        at[i as usize] = n as u32;
    }
    let (mut f_at, mut b_at) = (0u32, 0u32);
    for &n in &at {
        let c = &chunks[n as usize / CHUNK];
        let j = n as usize % CHUNK;
        let ((_, fc), (_, bc)) = (c.fr[j], c.br[j]);
        out.front_ranges.push((f_at, fc));
        out.back_ranges.push((b_at, bc));
        (f_at, b_at) = (f_at + fc, b_at + bc);
        if let Some(r) = c.norm.get(j) {
            out.norm.push(*r);
        }
    }
    for c in &chunks {
        out.counters.add(&c.cnt);
    }
    Traced {
        head: out,
        chunks,
        at,
    }
}

/// `parts` concatenated in order, in parallel: the output zeroed by parallel tasks (where its
/// pages fault in), each part copied into its own slice of it by another.
fn concat_parallel<T: Copy + Default + Send + Sync>(parts: &[&[T]]) -> Vec<T> {
    let total = parts.iter().map(|p| p.len()).sum();
    let mut out: Vec<T> = (0..total)
        .into_par_iter()
        .with_min_len(1 << 14)
        .map(|_| T::default())
        .collect();
    let mut slices: Vec<&mut [T]> = Vec::with_capacity(parts.len());
    let mut rest = &mut out[..];
    for p in parts {
        let (part, tail) = std::mem::take(&mut rest).split_at_mut(p.len());
        slices.push(part);
        rest = tail;
    }
    slices
        .into_par_iter()
        .zip(parts.par_iter())
        .with_min_len(64)
        .for_each(|(to, from)| to.copy_from_slice(from));
    out
}

/// The order the pass takes the points in: along a Morton curve through their positions
/// ([`skin_core::spatial::morton_order`]). A thread takes consecutive points, whose r_max balls
/// then overlap nearly whole, so the triangles the front mass quadrature reads for one are still
/// in the core's cache for the next: a scan's vertex order jumps across the head.
///
/// Points at the same place with the same normal ([`Coincident`]) follow the first of them in
/// the curve's order, one after another: the pass runs the quadrature once for them all. They
/// are the copies of a vertex along uv seams, each a shading point of its own (its own uv and
/// chart, its own samples): 435 of LeePerrySmith's 9 279 points, 1 438 of the Fox's 1 728 (a
/// low-poly rig whose every face has its own uvs). The order changes nothing in the cache
/// (module comment). Also returned: each point's leader, the first point at its place (by
/// index), whose seed it takes.
fn spatial_order(points: &[ShadingPoint]) -> (Vec<u32>, Vec<u32>) {
    let p: Vec<Vec3> = points.iter().map(|sp| sp.p).collect();
    let curve = skin_core::spatial::morton_order(&p);
    // Each point's next at its place (u32::MAX: none), the first of each place marked.
    let mut first_at: std::collections::HashMap<Coincident, u32> =
        std::collections::HashMap::with_capacity(points.len());
    let mut next = vec![u32::MAX; points.len()];
    let mut tail: Vec<u32> = (0..points.len() as u32).collect();
    let mut leads = vec![true; points.len()];
    for (i, sp) in points.iter().enumerate() {
        let i = i as u32;
        let head = *first_at.entry(Coincident::of(sp)).or_insert(i);
        if head != i {
            next[tail[head as usize] as usize] = i;
            tail[head as usize] = i;
            leads[i as usize] = false;
        }
    }
    let mut order = Vec::with_capacity(points.len());
    let mut leader: Vec<u32> = (0..points.len() as u32).collect();
    for &i in curve.iter().filter(|&&i| leads[i as usize]) {
        let mut at = i;
        while at != u32::MAX {
            order.push(at);
            leader[at as usize] = i;
            at = next[at as usize];
        }
    }
    (order, leader)
}

/// A shading point's place and normal, bit for bit: what the front mass quadrature and its
/// partition depend on (with the mesh and the kernel, the same for every point of a pass).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct Coincident([u32; 6]);

impl Coincident {
    fn of(sp: &ShadingPoint) -> Coincident {
        let [x, y, z] = sp.p.to_array().map(f32::to_bits);
        let [a, b, c] = sp.n.to_array().map(f32::to_bits);
        Coincident([x, y, z, a, b, c])
    }
}

/// The front kernel's mass over `hits`: `sum R(|P-x|) Ca / pdf_area` with E = 1, the sum the
/// frame's estimator makes at rest with uniform light (not divided by the probe count).
pub fn front_mass(
    mesh: &Mesh,
    sp: &ShadingPoint,
    hits: &[FrontHit],
    kernel: &KernelProfile,
) -> Vec3 {
    hits.iter()
        .map(|h| {
            let t = h.tri as usize;
            let (x, nx) = (mesh.point_at(t, h.bary), mesh.shading_normal(t, h.bary));
            front_scatter_sample(sp.p, sp.n, x, nx, Vec3::ONE, kernel, 1.0 / h.pdf_area)
        })
        .sum()
}

/// The back cone's transmittance over `hits`: `sum exp(-s |P-x|)` with E = 1 (the rest weight is
/// 1), not divided by the ray count.
fn back_mass(mesh: &Mesh, sp: &ShadingPoint, hits: &[BackHit], s: Vec3) -> Vec3 {
    hits.iter()
        .map(|h| back_scatter_sample(sp.p, mesh.point_at(h.tri as usize, h.bary), Vec3::ONE, s))
        .sum()
}

/// `m_N / m_K` per channel from the two sums and their probe counts; 1 where the K samples carry
/// no mass (their sum is then zero whatever it is multiplied by).
fn mass_ratio(sum_n: Vec3, n: u32, sum_k: Vec3, k: u32) -> Vec3 {
    let (mn, mk) = (sum_n / n as f32, sum_k / k as f32);
    Vec3::select(mk.cmpgt(Vec3::ZERO), mn / mk, Vec3::ONE)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::{cache_contents, cache_tables};

    /// The cache encoded from the samples where the pass made them ([`Traced::into_samples`],
    /// as `skin-prepass` writes it) is byte for byte the cache encoded from the result gathered
    /// into point order ([`Traced::into_result`], `cache_contents`): on the bust, vertex points
    /// and texels, quantised and full, with the ratio estimator's records, on one thread and on
    /// three (chunks done in another order). Mutations that fail it: a point's run taken from
    /// another chunk, or the back runs taken from the front ranges.
    #[test]
    fn the_cache_from_the_chunks_is_the_cache_from_point_order() {
        let mesh = skin_fixtures::shapes::bust();
        let layout = UvLayout::analyse(&mesh, 256);
        let scene = skin_core::scene::Scene::default();
        for (points, quantised) in [
            (crate::PointsKind::Vertices, true),
            (crate::PointsKind::Texels(48), false),
        ] {
            let mut params = PrepassParams::from_scene(&scene);
            (params.points, params.quantised) = (points, quantised);
            (params.front_probes, params.back_rays) = (48, 8);
            let mut caches = Vec::new();
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let (classic, lean) = pool.install(|| {
                    let result = trace(&mesh, &layout, &params, &|_| {}).into_result();
                    let classic = cache_contents(&mesh, &layout, &result, &params)
                        .encode()
                        .unwrap();
                    let (head, samples) =
                        trace(&mesh, &layout, &params, &|_| {}).into_samples(&mesh);
                    assert!(head.front.is_empty() && head.back.is_empty());
                    assert_eq!(head.norm.len(), head.points.len());
                    let (front, back) = samples.parts();
                    assert_eq!(
                        (front.len(), back.len()),
                        (result.front.len(), result.back.len())
                    );
                    let lean = cache_tables(&mesh, &layout, &head, &params)
                        .encode_samples(&front, &back)
                        .unwrap();
                    (classic, lean)
                });
                assert!(
                    classic == lean,
                    "{points:?}, {threads} threads: the bytes differ"
                );
                caches.push(lean);
            }
            assert!(
                caches[0] == caches[1],
                "{points:?}: the thread count changed the cache"
            );
            assert!(caches[0].len() > 100_000);
        }
    }
}
