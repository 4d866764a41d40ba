//! Finding the sample points of one shading point: front scatter by probing the surface around P
//! (paper 3.1.0, or importance sampling of the kernel with MIS), or by drawing points on the
//! surface from the kernel's own partition of it (the area sampler, no rays); back scatter by a
//! cone of rays through the object (paper 3.2.0).
//!
//! Each kept front sample carries its density in area measure `pdf_area` at the rest-pose hit, so
//! that `front(P) = 1/K sum f(x)/pdf_area(x)` over the K probes (a probe may keep several hits, or
//! none). The cache converts it to UV-area measure.

use crate::mass::{FarRun, Leaf, Partition};
use crate::trace::{HitList, Tracer};
use glam::Vec3;
use skin_core::kernel::KernelProfile;
use skin_core::model::BackCone;
use skin_core::uv::NO_CHART;
use skin_core::{mesh::Mesh, uv::UvLayout};
use std::f32::consts::PI;
use std::ops::Range;

/// Which way of finding front samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrontSampler {
    /// Paper 3.1.0: uniform points on the tangent disk, probed along -N; `reprobe` fires a second
    /// ray along +N where the first hit faces away (3.1.0), without it the sample is dropped (4.1).
    Paper { reprobe: bool },
    /// Kernel-importance-sampled radius, projection along N, B1 or B2, all hits kept, MIS weights
    /// over axes and channels (as pbrt-v4's BSSRDF probe and Cycles' disk sampling).
    Mis,
    /// No rays: points drawn on the rest surface itself, from the front mass quadrature's
    /// partition of the ball around P ([`crate::mass`]), each sub-triangle with the probability
    /// of its share of the kernel ([`AreaProposal`], [`front_area`]).
    Area,
}

/// The MIS sampler keeps front hits that face away from P at rest (`N . Nx <= 0`, outside the
/// rest pose's domain) while `N . Nx > -FACING_MARGIN`, up to 14.5 degrees past perpendicular.
///
/// Why: the domain is decided again on every frame (`N' . Nx' > 0` on the deformed mesh), and a
/// pose turns some hits near the boundary to face P. Dropped at rest, they leave the frame no
/// sample where the deformed domain has grown: a bias no K removes. Measured on LeePerrySmith
/// squashed 15%, K = 1024, exact irradiance, against K = 8192 traced on the squash: front error
/// 0.0254 with those hits dropped, 0.0186 with this margin, 0.0186 keeping every facing-away
/// hit; two seeds of the cached front differ by 0.0252, so the remaining error is the noise of
/// the two estimates (the 0.018 bias is gone). Margins of 0.05 and 0.1 gave 0.0212 and 0.0194.
/// The cost: 8% more front samples (1.5% at 0.05, 52% keeping all). At rest the frame gives
/// such a sample no weight (it faces away there), so still frames are unchanged, and the ratio
/// estimator's masses (rest pose) do not count it either. A deformation that turns normals by
/// more than about 15 degrees relative to P's still loses some of the grown domain.
pub const FACING_MARGIN: f32 = 0.25;

/// Projection axis probabilities of the MIS sampler: N, B1, B2.
pub const AXIS_PROB: [f32; 3] = [0.5, 0.25, 0.25];

/// The shading basis at P: the normal and the paper's tangent-plane basis B1 = dPdu, B2 = N x B1
/// (3.1.0). (`Frame` is reserved for an animation frame.)
#[derive(Debug, Clone, Copy)]
pub struct ShadingBasis {
    pub p: Vec3,
    pub n: Vec3,
    pub b1: Vec3,
    pub b2: Vec3,
}

impl ShadingBasis {
    pub fn new(p: Vec3, n: Vec3, dpdu: Vec3) -> ShadingBasis {
        let b1 = (dpdu - n * n.dot(dpdu))
            .try_normalize()
            .unwrap_or_else(|| n.any_orthonormal_vector());
        ShadingBasis {
            p,
            n,
            b1,
            b2: n.cross(b1),
        }
    }

    fn axes(&self) -> [Vec3; 3] {
        [self.n, self.b1, self.b2]
    }
}

/// A kept front sample at rest: where it is, and its density.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrontHit {
    pub tri: u32,
    pub bary: Vec3,
    pub pdf_area: f32,
}

/// A back ray's skin hit, and the density in area measure with which the cone's uniform rays
/// produce it: `(1/Omega) |ng . w| / t^2` (solid angle carried onto the surface it hit; the
/// cosine floored, see [`BackCone::area_density`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BackHit {
    pub tri: u32,
    pub bary: Vec3,
    pub pdf_area: f32,
}

/// Why samples were kept or not, summed over points. Every probe or ray lands in exactly one
/// bucket per hit it considers.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Counters {
    pub rays: u64,
    pub front_probes: u64,
    pub front_kept: u64,
    /// Of the area sampler's draws, those placed on a subtree the quadrature's far-field rule
    /// took whole ([`crate::mass::FarField`]).
    pub far_draws: u64,
    pub back_rays: u64,
    pub back_kept: u64,
    /// Probes or back rays that hit nothing (back misses still count in the back mean as zero).
    pub miss: u64,
    /// Hits on a surface that is not skin (the paper's surface ID test).
    pub other_surface: u64,
    /// Front hits with N.Nx <= 0, facing away from P: outside the front-scatter domain (3.1.0's
    /// "other side"). Not only concavities: the far side of a thin convex ear counts here too.
    /// The MIS sampler keeps those within [`FACING_MARGIN`] (counted in `front_kept` and
    /// `kept_facing_away` instead).
    pub facing_away: u64,
    /// MIS front samples kept although they face away from P at rest, within [`FACING_MARGIN`]
    /// (a subset of `front_kept`): a pose can turn them to face P.
    pub kept_facing_away: u64,
    /// Hits on zero-UV-area triangles, which a uv cannot address.
    pub degenerate_uv: u64,
    /// Paper-sampler hits farther than r_max from P (outside the integration domain).
    pub out_of_range: u64,
    /// Hits beyond the fixed per-segment capacity (dropped; should be 0).
    pub overflow: u64,
    /// Second rays along +N fired by the paper sampler's re-probe.
    pub reprobes: u64,
    /// MIS probes fired along each axis (N, B1, B2).
    pub probes_by_axis: [u64; 3],
    /// MIS front samples kept from each axis's probes (N, B1, B2).
    pub kept_by_axis: [u64; 3],
    /// Rays fired for the ratio estimator's masses (front probes and back rays beyond K and M;
    /// nothing they hit is kept, and they are in no other bucket).
    pub norm_rays: u64,
    /// Triangles the front mass's quadrature integrated over, and its integrand evaluations
    /// ([`crate::mass`]), summed over points.
    pub mass_triangles: u64,
    /// Subtrees the quadrature's far-field rule took whole ([`crate::mass::FarField`]).
    pub mass_subtrees: u64,
    pub mass_evaluations: u64,
    /// Points whose mass the quadrature could not resolve, estimated with
    /// [`crate::QUADRATURE_FALLBACK_F`] times K probes instead.
    pub mass_unresolved: u64,
    /// Points that took the quadrature of the point before them, at the same place with the
    /// same normal (a seam's copies of one vertex: [`crate::pass`]); not in the sums above.
    pub mass_shared: u64,
}

impl Counters {
    pub fn add(&mut self, o: &Counters) {
        self.rays += o.rays;
        self.front_probes += o.front_probes;
        self.front_kept += o.front_kept;
        self.far_draws += o.far_draws;
        self.back_rays += o.back_rays;
        self.back_kept += o.back_kept;
        self.miss += o.miss;
        self.other_surface += o.other_surface;
        self.facing_away += o.facing_away;
        self.kept_facing_away += o.kept_facing_away;
        self.degenerate_uv += o.degenerate_uv;
        self.out_of_range += o.out_of_range;
        self.overflow += o.overflow;
        self.reprobes += o.reprobes;
        self.norm_rays += o.norm_rays;
        self.mass_triangles += o.mass_triangles;
        self.mass_subtrees += o.mass_subtrees;
        self.mass_evaluations += o.mass_evaluations;
        self.mass_unresolved += o.mass_unresolved;
        self.mass_shared += o.mass_shared;
        for a in 0..3 {
            self.probes_by_axis[a] += o.probes_by_axis[a];
            self.kept_by_axis[a] += o.kept_by_axis[a];
        }
    }
}

/// Everything a probe needs to look at, borrowed for the whole pass.
pub struct Surface<'a> {
    pub mesh: &'a Mesh,
    pub layout: &'a UvLayout,
    pub tracer: &'a Tracer,
    /// Geometric normal per triangle.
    pub face_normals: &'a [Vec3],
    /// The quadrature's triangle table, where the area sampler draws on its subtree leaves.
    pub mass: Option<&'a crate::mass::MassMesh>,
}

/// Low-discrepancy numbers: Owen-scrambled Sobol (Burley 2020), one scramble per shading point.
#[inline]
fn rng(index: u32, dim: u32, seed: u32) -> f32 {
    sobol_burley::sample(index, dim, seed)
}

/// Dimensions 0 to 3 of [`rng`] at once: the same numbers (the crate's four lanes compute
/// `sample(index, 0..4, seed)`), for a quarter of the scrambling's cost.
#[inline]
fn rng4(index: u32, seed: u32) -> [f32; 4] {
    sobol_burley::sample_4d(index, 0, seed)
}

/// Seed of one shading point: a hash of the run's seed and the point's index (never of the thread).
pub fn point_seed(seed: u64, point: u32) -> u32 {
    let mut x = seed ^ ((point as u64) << 32 | point as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    x ^= x >> 30;
    x = x.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x ^= x >> 27;
    x = x.wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^= x >> 31;
    x as u32
}

/// Classification of one hit for the front domain: skin, addressable by uv, facing P's side.
enum Verdict {
    /// In the domain; it carries the shading normal there.
    Keep(Vec3),
    OtherSurface,
    Degenerate,
    /// `N . Nx <= 0`: the hit faces away from P (a fold, or the far side of a thin ear). It
    /// carries `N . Nx`.
    FacingAway(f32),
}

impl Surface<'_> {
    fn classify(&self, fr: &ShadingBasis, tri: u32, bary: Vec3) -> Verdict {
        let t = tri as usize;
        if !self.mesh.is_skin_triangle(t) {
            return Verdict::OtherSurface;
        }
        if self.layout.tri_chart[t] == NO_CHART {
            return Verdict::Degenerate;
        }
        let nx = self.mesh.shading_normal(t, bary);
        let c = fr.n.dot(nx);
        if c <= 0.0 {
            return Verdict::FacingAway(c);
        }
        Verdict::Keep(nx)
    }

    fn point_on(&self, tri: u32, bary: Vec3) -> Vec3 {
        self.mesh.point_at(tri as usize, bary)
    }
}

/// Density in area measure of the MIS sampler producing surface point `x` with geometric normal
/// `ng`: the one-sample mixture over axes a (probability AXIS_PROB) and channels c (probability
/// [`KernelProfile::channel_prob`]) of
/// `p_disk,c(r_a(x)) |ng . a|`, with `r_a` the distance from P to x in the plane normal to a.
/// This is the balance heuristic over all six strategies.
pub fn mis_pdf(fr: &ShadingBasis, kernel: &KernelProfile, x: Vec3, ng: Vec3) -> f32 {
    let d = x - fr.p;
    let d2 = d.length_squared();
    if d2 > kernel.r_max * kernel.r_max * (1.0 + 1e-5) {
        return 0.0;
    }
    // Channel c's probes only reach its own ball.
    let reach = Vec3::from_array(std::array::from_fn(|c| {
        (d2 <= kernel.r_max_c[c] * kernel.r_max_c[c] * (1.0 + 1e-5)) as u32 as f32
    }));
    let mut pdf = 0.0;
    for (a, pa) in fr.axes().iter().zip(AXIS_PROB) {
        let along = d.dot(*a);
        let r = (d - *a * along).length();
        let mut pc = 0.0;
        for c in 0..3 {
            pc += kernel.channel_prob[c] * reach[c] * kernel.pdf_r(c, r);
        }
        pdf += pa * pc * ng.dot(*a).abs();
    }
    pdf
}

/// One probe of the MIS sampler: the projection axis (0 = N, 1 = B1, 2 = B2) and the segment
/// `org + t dir`, t in [0, len].
#[derive(Debug, Clone, Copy)]
pub struct MisProbe {
    pub axis: usize,
    pub org: Vec3,
    pub dir: Vec3,
    pub len: f32,
}

/// Probe `i` of a point: an axis by [`AXIS_PROB`], a channel by [`KernelProfile::channel_prob`],
/// a radius from that channel's kernel ([`KernelProfile::sample_r`]) and a uniform angle on the
/// disk normal to the axis; the segment is the chord of the channel's ball through the disk point, so every point on
/// it is within `r_max_c` of P and every surface point within `r_max_c` projects onto the disk.
#[inline]
pub fn mis_probe(fr: &ShadingBasis, kernel: &KernelProfile, i: u32, seed: u32) -> MisProbe {
    let axes = fr.axes();
    let [u_axis, u_r, u_phi, u_ch] = rng4(i, seed);
    let axis = if u_axis < AXIS_PROB[0] {
        0
    } else if u_axis < AXIS_PROB[0] + AXIS_PROB[1] {
        1
    } else {
        2
    };
    let q = kernel.channel_prob;
    let ch = if u_ch < q[0] {
        0
    } else if u_ch < q[0] + q[1] {
        1
    } else {
        2
    };
    let rc = kernel.r_max_c[ch];
    let r = kernel.sample_r(ch, u_r);
    let (sin, cos) = (2.0 * PI * u_phi).sin_cos();
    let a = axes[axis];
    let (t1, t2) = (axes[(axis + 1) % 3], axes[(axis + 2) % 3]);
    let disk = fr.p + (t1 * cos + t2 * sin) * r;
    let h = (rc * rc - r * r).max(0.0).sqrt();
    MisProbe {
        axis,
        org: disk + a * h,
        dir: -a,
        len: 2.0 * h,
    }
}

/// Front samples of one point with `sampler`: [`front_mis`], [`front_paper`] or [`front_area`]
/// (which draws from `proposal`, built for this point) over `probes`. `mass` is passed to the
/// area sampler, which adds its kept samples' mass to it; the others leave it alone.
#[allow(clippy::too_many_arguments)]
pub fn front_samples(
    surf: &Surface,
    fr: &ShadingBasis,
    kernel: &KernelProfile,
    sampler: FrontSampler,
    proposal: &mut AreaProposal,
    probes: Range<u32>,
    seed: u32,
    hits: &mut HitList,
    out: &mut Vec<FrontHit>,
    cnt: &mut Counters,
    mass: Option<&mut Vec3>,
) {
    match sampler {
        FrontSampler::Mis => front_mis(surf, fr, kernel, probes, seed, hits, out, cnt),
        FrontSampler::Paper { reprobe } => {
            front_paper(surf, fr, kernel, probes, seed, reprobe, out, cnt)
        }
        FrontSampler::Area => front_area(surf, fr, kernel, proposal, probes, seed, out, cnt, mass),
    }
}

/// The area sampler's density over the surface around one point: the front mass quadrature's
/// leaves ([`Leaf`], sub-triangles of the rest mesh), and per channel the running sum of their
/// proposal masses `G_c` ([`crate::mass::proposal`]: the kernel with the concave attenuation,
/// over the domain widened by the facing margin).
///
/// A draw picks a channel c with probability `q_c` ([`area_channel_share`], renormalised over
/// the channels that have mass), a leaf with probability
/// `G_c(leaf) / G_c`, and a point uniform in the leaf. Its density in area measure is the
/// mixture `sum_c q_c G_c(leaf) / (G_c A_leaf)`: the balance heuristic over the channels, as
/// [`mis_pdf`] is over axes and channels, constant on a leaf. Where the kernel varies the
/// partition is fine (that is what the quadrature refines for), so the density follows
/// `R_c Ca` closely and a sample's weight `f / pdf` barely varies: at rest each draw is almost
/// the mass itself. No ray is fired and every draw lands on the surface. A leaf can also be a
/// whole BVH subtree of the far field ([`crate::mass::FarField`], beyond two mean free paths,
/// where the kernel varies by at most e across one): the draw then picks one of its triangles by
/// the triangle's share of channel c's proposal ([`FarRun`]), with the residue of the
/// leaf's pick as the uniform, and a point uniform in it; the density is the same formula with
/// `G_c(leaf)` times the triangle's share `s_c(t)` and the triangle's area,
/// `sum_c q_c G_c(leaf) s_c(t) / (G_c A_t)`: exact by construction, whatever the shares are.
///
/// Unbiased over the domain the frame integrates (within `r_max`, facing P within the facing
/// margin): every leaf reached carries density, and a draw outside the domain (a leaf's corner
/// beyond `r_max`, or its point facing away past the margin) counts as zero. A sliver whose four
/// quadrature points all miss the domain gets no leaf, as the quadrature misses it.
#[derive(Debug, Default, Clone)]
pub struct AreaProposal {
    /// The quadrature's leaves, and the triangles of its subtree leaves.
    pub partition: Partition,
    /// Per channel, `cdf[c][j]` is the sum of `G_c` over leaves `0..j` (`leaves.len() + 1`
    /// entries). In f64: a head's point has ~10 000 leaves, whose small masses f32 would round
    /// away against the total.
    cdf: [Vec<f64>; 3],
    /// Per channel the draw probability: `channel_prob` renormalised over channels with mass.
    q: [f32; 3],
    /// The draws' leaf picks, reused point after point ([`front_area`]).
    picks: Picks,
    /// The kept samples whose mass [`front_area`] sums ([`kept_mass`]).
    kept: KeptSamples,
}

/// The kept samples facing P at rest, as lanes: position, normal and inverse density, padded
/// with zeros to whole lanes ([`kept_mass`]).
#[derive(Debug, Default, Clone)]
struct KeptSamples {
    x: [Vec<f32>; 3],
    n: [Vec<f32>; 3],
    w: Vec<f32>,
    len: usize,
}

impl KeptSamples {
    fn clear(&mut self) {
        self.x.iter_mut().chain(&mut self.n).for_each(Vec::clear);
        self.w.clear();
        self.len = 0;
    }

    fn push(&mut self, x: Vec3, n: Vec3, w: f32) {
        for a in 0..3 {
            self.x[a].push(x[a]);
            self.n[a].push(n[a]);
        }
        self.w.push(w);
        self.len += 1;
    }

    /// Zeros to the next whole lane array (weight 0: they add nothing and are not summed), as
    /// [`kept_mass`] reads them; padding twice pads once.
    fn pad(&mut self) {
        let to = self.len.div_ceil(KEPT_LANES) * KEPT_LANES;
        self.x
            .iter_mut()
            .chain(&mut self.n)
            .for_each(|v| v.resize(to, 0.0));
        self.w.resize(to, 0.0);
    }
}

/// Lanes of [`kept_mass`]: one AVX-512 register of `f32`.
const KEPT_LANES: usize = 16;

/// Adds to `mass` the kept samples' weights under uniform light,
/// `front_scatter_sample(P, N, x, Nx, 1, kernel, 1 / pdf)`, in their order: the frame's rest
/// sum with E = 1, the ratio estimator's denominator ([`crate::pass`]). The weights are the
/// scalar formula's, operation for operation in lanes (the same `exp`, square roots and
/// divisions, no fused multiply-adds), and summed one by one in order, so the sum is the scalar
/// loop's bit for bit (test `kept_mass_in_lanes_is_the_scalar_sum`), and so is the cache. Why
/// in lanes: evaluated sample by sample as it was kept, the weight (a square root, a division
/// and three `exp`) was a third of the area sampler's time. On LeePerrySmith at K = 1024 (six
/// alternating runs): 4.86 -> 5.19 M front samples kept a second.
fn kept_mass(fr: &ShadingBasis, kernel: &KernelProfile, k: &mut KeptSamples, mass: &mut Vec3) {
    k.pad();
    let consts = KeptConsts {
        p: fr.p.to_array(),
        n: fr.n.to_array(),
        norm: kernel.eval(0.0).to_array(),
        s: kernel.s.to_array(),
    };
    kept_mass_widest(&consts, k, mass);
}

/// [`kept_mass`]'s constants, by channel for the lanes.
struct KeptConsts {
    p: [f32; 3],
    n: [f32; 3],
    /// `R_c(0)`: the kernel is `R_c(0) exp(-s_c r)`.
    norm: [f32; 3],
    s: [f32; 3],
}

skin_core::widest_simd_fn! {
    /// [`kept_mass_lanes`] in the widest SIMD the CPU has.
    fn kept_mass_widest(c: &KeptConsts, k: &KeptSamples, mass: &mut Vec3) {
        kept_mass_lanes(c, k, mass)
    }
}

/// The body of each copy of [`kept_mass_widest`]: [`front_scatter_sample`] and
/// [`skin_core::model::concave_attenuation`] written out per lane.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // one index over several arrays: the vectorised form
fn kept_mass_lanes(c: &KeptConsts, k: &KeptSamples, mass: &mut Vec3) {
    const W: usize = KEPT_LANES;
    let lanes = |v: &[f32], at: usize| -> [f32; W] {
        let mut out = [0.0; W];
        out.copy_from_slice(&v[at..at + W]);
        out
    };
    let dot = |a: [f32; 3], b: [f32; 3]| (a[0] * b[0]) + (a[1] * b[1]) + (a[2] * b[2]);
    let mut at = 0;
    while at < k.len {
        let x: [[f32; W]; 3] = std::array::from_fn(|a| lanes(&k.x[a], at));
        let nx: [[f32; W]; 3] = std::array::from_fn(|a| lanes(&k.n[a], at));
        let w = lanes(&k.w, at);
        let mut out = [[0.0f32; W]; 3];
        for l in 0..W {
            let xl = [x[0][l], x[1][l], x[2][l]];
            let nl = [nx[0][l], nx[1][l], nx[2][l]];
            let facing = dot(c.n, nl);
            // P - x, its length (`distance`), and `normalize_or_zero` of it.
            let d = [c.p[0] - xl[0], c.p[1] - xl[1], c.p[2] - xl[2]];
            let r = dot(d, d).sqrt();
            let rcp = 1.0 / r;
            let ok = rcp.is_finite() & (rcp > 0.0);
            let toward = d.map(|v| if ok { v * rcp } else { 0.0 });
            #[allow(clippy::manual_clamp)]
            let ca = (1.0 - (1.0 - facing) * (1.0 - dot(c.n, toward)) * 0.5)
                .max(0.0)
                .min(1.0);
            let cw = ca * w[l];
            for ch in 0..3 {
                let kc = c.norm[ch] * skin_core::fastmath::exp1(c.s[ch] * -r);
                out[ch][l] = if facing > 0.0 { kc * cw } else { 0.0 };
            }
        }
        for l in 0..W.min(k.len - at) {
            *mass += Vec3::new(out[0][l], out[1][l], out[2][l]);
        }
        at += W;
    }
}

/// Where [`front_area`] finds its draws' leaves before it places them: each draw's uniforms,
/// the draws in the order of their leaf uniform, and each draw's leaf and residue.
///
/// Why: a leaf found by a binary search over the channel's running sums was fourteen dependent
/// loads, about half of the area sampler's time at K = 1024 (a point of LeePerrySmith has some
/// 3 400 leaves, 27 kB of sums a channel, in L2). The first K points of the Sobol sequence put
/// one leaf uniform in each of K equal intervals, so a counting sort by interval orders the
/// draws by it in two passes; taken in that order, each channel's targets rise, and each
/// search gallops on from the channel's last leaf: a few leaves a step, in the same cache
/// lines. The leaf found is the binary search's ([`find_leaf_from`]), so the samples, their
/// order and the cache are the same byte for byte (checked at K = 64, 1000 and 1024). On
/// LeePerrySmith at K = 1024 (six alternating runs): 4.39 -> 4.84 M front samples kept a
/// second, the area sampler's own time from a fifth of the pass's to an eighth.
#[derive(Debug, Default, Clone)]
struct Picks {
    u: Vec<[f32; 4]>,
    order: Vec<u32>,
    start: Vec<u32>,
    /// Each draw's leaf, the residue of its pick, its channel.
    leaf: Vec<(u32, f32, u8)>,
}

/// The first leaf j with `cdf[j + 1] > target` (`n`, the leaf count, where none is): what
/// `cdf[1..].partition_point(|&v| v <= target)` finds, searched from leaf `from` by galloping
/// (steps of 1, 2, 4, ... then a binary search in the last step), backwards by a binary search
/// where the target lies before `from`.
#[inline]
fn find_leaf_from(cdf: &[f64], target: f64, from: usize) -> usize {
    let n = cdf.len() - 1;
    let from = from.min(n);
    if from > 0 && cdf[from] > target {
        return cdf[1..=from].partition_point(|&v| v <= target);
    }
    // Every leaf before `lo` ends at or below the target.
    let (mut lo, mut step) = (from, 1);
    let hi = loop {
        let hi = lo + step;
        if hi >= n || cdf[hi + 1] > target {
            break hi.min(n);
        }
        lo = hi + 1;
        step *= 2;
    };
    lo + cdf[lo + 1..=hi].partition_point(|&v| v <= target)
}

/// How the area sampler splits its draws between the channels' proposals: in proportion to
/// `1 / s_c^2`, none below [`AREA_SHARE_MIN`]; on skin about 0.79 / 0.11 / 0.10.
///
/// Why not the MIS sampler's `1 / sqrt(s)` (0.49 / 0.30 / 0.21): a draw of any channel weighs
/// for all three (the mixture density), and the fast channels' kernels lie inside the slow
/// one's, so red's draws near P serve blue too, while only red's reach its far footprint, where
/// the light varies most (shadows, terminators). A MIS probe's hits are not split that way: a
/// red probe's long chord keeps more hits than a blue one's, so its effective share is larger
/// than its probes'. Measured on the frame bench's squashed LeePerrySmith at K = 512, M = 64
/// against K = 8192 (image / front relative RMSE, seed 0): 0.49 / 0.30 / 0.21 gives 0.0210 /
/// 0.0220, 0.65 / 0.2 / 0.15 gives 0.0192 / 0.0208, 0.75 / 0.15 / 0.10 gives 0.0177 / 0.0194,
/// 0.8 / 0.1 / 0.1 gives 0.0178 / 0.0198, 0.85 / 0.1 / 0.05 gives 0.0175 / 0.0205 (blue pays);
/// the MIS sampler 0.0198 / 0.0225 with 16% more samples. The floor keeps every channel sampled
/// in its own right however far apart the attenuations are.
pub fn area_channel_share(s: Vec3) -> [f32; 3] {
    KernelProfile::shares(s, 2.0, AREA_SHARE_MIN)
}

/// The least share of the area sampler's draws a channel gets ([`area_channel_share`]).
pub const AREA_SHARE_MIN: f32 = 0.1;

impl AreaProposal {
    /// Prepare the draws from `self.leaves` (filled by the quadrature for this point).
    pub fn build(&mut self, kernel: &KernelProfile) {
        let leaves = &self.partition.leaves;
        for c in 0..3 {
            let cdf = &mut self.cdf[c];
            cdf.clear();
            cdf.reserve(leaves.len() + 1);
            let mut acc = 0.0f64;
            cdf.push(0.0);
            for l in leaves {
                acc += l.g[c] as f64;
                cdf.push(acc);
            }
        }
        let have = |c: usize| self.total(c) > 0.0;
        let base = area_channel_share(kernel.s);
        let share: f32 = (0..3).filter(|&c| have(c)).map(|c| base[c]).sum();
        self.q = std::array::from_fn(|c| {
            if have(c) && share > 0.0 {
                base[c] / share
            } else {
                0.0
            }
        });
    }

    fn total(&self, c: usize) -> f64 {
        self.cdf[c].last().copied().unwrap_or(0.0)
    }

    /// Whether any channel has mass to draw from.
    pub fn is_empty(&self) -> bool {
        self.q.iter().all(|&q| q == 0.0)
    }

    /// The channel a draw with channel uniform `u` takes: the first with mass whose share holds
    /// `u` (the last one if rounding leaves `u` above their sum).
    #[inline]
    fn channel(&self, u: f32) -> usize {
        let (mut ch, mut acc) = (0, 0.0);
        for (c, &q) in self.q.iter().enumerate() {
            if q > 0.0 {
                ch = c;
                acc += q;
                if u < acc {
                    break;
                }
            }
        }
        ch
    }

    /// Draws `probes` of the point's Sobol sequence: their uniforms, channels and leaves, into
    /// `self.picks` in draw order ([`Picks`]). Dimensions: 3 the channel, 1 the leaf.
    fn pick_leaves(&mut self, probes: Range<u32>, seed: u32) {
        let mut p = std::mem::take(&mut self.picks);
        let m = probes.len();
        p.u.clear();
        p.u.extend(probes.map(|i| rng4(i, seed)));
        // A counting sort of the draws by which of m equal intervals their leaf uniform is in.
        let bucket = |u: &[f32; 4]| ((u[1] * m as f32) as usize).min(m.saturating_sub(1));
        p.start.clear();
        p.start.resize(m + 1, 0);
        for u in &p.u {
            p.start[bucket(u) + 1] += 1;
        }
        for b in 0..m {
            p.start[b + 1] += p.start[b];
        }
        p.order.clear();
        p.order.resize(m, 0);
        for (k, u) in p.u.iter().enumerate() {
            let at = &mut p.start[bucket(u)];
            p.order[*at as usize] = k as u32;
            *at += 1;
        }
        p.leaf.clear();
        p.leaf.resize(m, (0, 0.0, 0));
        let mut from = [0usize; 3];
        for &k in &p.order {
            let [_, u1, _, u_ch] = p.u[k as usize];
            let ch = self.channel(u_ch);
            let (j, rest) = self.pick_from(ch, u1, &mut from[ch]);
            p.leaf[k as usize] = (j as u32, rest, ch as u8);
        }
        self.picks = p;
    }

    /// The leaf holding `u` of channel `c`'s mass: `cdf[j] <= u G_c < cdf[j + 1]`, so a leaf
    /// with no mass in `c` is never picked for it.
    #[cfg(test)]
    fn pick(&self, c: usize, u: f32) -> usize {
        self.pick_from(c, u, &mut 0).0
    }

    /// [`Self::pick`], and where `u` fell within the leaf's share, a fresh uniform in [0, 1)
    /// (what places a draw among a subtree leaf's triangles, keeping the stratification);
    /// searched from leaf `*from` ([`find_leaf_from`]), which it sets to the leaf found.
    #[inline]
    fn pick_from(&self, c: usize, u: f32, from: &mut usize) -> (usize, f32) {
        let cdf = &self.cdf[c];
        let target = u as f64 * self.total(c);
        let j = find_leaf_from(cdf, target, *from);
        *from = j;
        // u < 1 keeps j in range; rounding at the top falls back to the last leaf with mass.
        let n = self.partition.leaves.len();
        let j = if j < n {
            j
        } else {
            (0..n).rev().find(|&j| cdf[j + 1] > cdf[j]).unwrap_or(0)
        };
        let width = cdf.get(j + 1).copied().unwrap_or(0.0) - cdf.get(j).copied().unwrap_or(0.0);
        let rest = if width > 0.0 {
            ((target - cdf[j]) / width).clamp(0.0, 1.0 - f64::EPSILON) as f32
        } else {
            0.5
        };
        (j, rest.min(1.0 - f32::EPSILON / 2.0))
    }

    /// The mixture's density on leaf `j`, in area measure (the type comment), for a
    /// sub-triangle; on a subtree leaf's triangles it is [`Self::far_pdf`].
    pub fn pdf(&self, j: usize) -> f32 {
        (self.mixture(j, |_| 1.0) / self.partition.leaves[j].area as f64) as f32
    }

    /// The mixture's density on triangle `k` of subtree leaf `j`, whose triangles are `run`
    /// (the type comment).
    pub fn far_pdf(&self, j: usize, run: &FarRun, k: usize) -> f32 {
        let p = self.mixture(j, |c| run.share(k, c) as f64);
        (p / run.area[k] as f64) as f32
    }

    /// `sum_c q_c G_c(leaf j) / G_c`, each channel's term times `share(c)`.
    #[inline]
    fn mixture(&self, j: usize, share: impl Fn(usize) -> f64) -> f64 {
        let mut p = 0.0f64;
        for c in 0..3 {
            if self.q[c] > 0.0 {
                let leaf = (self.cdf[c][j + 1] - self.cdf[c][j]) / self.total(c);
                p += self.q[c] as f64 * leaf * share(c);
            }
        }
        p
    }
}

/// The point of `leaf` that two uniforms map to, as barycentrics of its mesh triangle: uniform in
/// area over the leaf (the square-root warp; the leaf is an affine image of its triangle).
#[inline]
fn point_in_leaf(leaf: &Leaf, u0: f32, u1: f32) -> Vec3 {
    point_in_corners(&leaf.bary, u0, u1)
}

/// The point of the triangle with corners `bary` (barycentrics) that two uniforms map to,
/// uniform in area ([`point_in_leaf`]).
#[inline]
fn point_in_corners(bary: &[Vec3; 3], u0: f32, u1: f32) -> Vec3 {
    let su = u0.sqrt();
    let (a, b) = (1.0 - su, u1 * su);
    let w = bary[0] * a + bary[1] * b + bary[2] * (1.0 - a - b);
    // Rounding can leave a weight at -1e-8 on the triangle's edge, which the cache rejects
    // (its records must lie in their triangle): clamp and renormalise.
    let w = w.max(Vec3::ZERO);
    w / w.element_sum()
}

/// Front samples of one point, area sampler ([`AreaProposal`], which must be built for this
/// point): draws `probes` of the point's Sobol sequence, as [`front_mis`] numbers its probes.
/// Dimensions: 3 the channel, 1 the leaf, 0 and 2 the point in the leaf. Appends kept samples to
/// `out`; a draw outside the domain is counted and keeps nothing. With `mass`, adds to it the
/// kept samples' weights under uniform light, as [`crate::pass::front_mass`] sums them (in the
/// same order, from the same position and normal, so the same value bit for bit), while their
/// position and normal are at hand: summed afterwards, they were found again from the mesh.
#[allow(clippy::too_many_arguments)]
pub fn front_area(
    surf: &Surface,
    fr: &ShadingBasis,
    kernel: &KernelProfile,
    proposal: &mut AreaProposal,
    probes: Range<u32>,
    seed: u32,
    out: &mut Vec<FrontHit>,
    cnt: &mut Counters,
    mass: Option<&mut Vec3>,
) {
    let r_max2 = kernel.r_max * kernel.r_max * (1.0 + 1e-5);
    let draws = probes.len() as u64;
    cnt.front_probes += draws;
    if proposal.is_empty() {
        cnt.miss += draws;
        return;
    }
    proposal.pick_leaves(probes, seed);
    let mut kept = std::mem::take(&mut proposal.kept);
    kept.clear();
    draw_leaves(
        surf,
        fr,
        r_max2,
        proposal,
        out,
        cnt,
        mass.is_some().then_some(&mut kept),
    );
    if let Some(m) = mass {
        kept_mass(fr, kernel, &mut kept, m);
    }
    proposal.kept = kept;
}

/// The body of [`front_area`]: a point in each draw's leaf (picked already), kept or counted;
/// with `kept`, each kept sample facing P at rest is recorded there for its mass.
fn draw_leaves(
    surf: &Surface,
    fr: &ShadingBasis,
    r_max2: f32,
    proposal: &AreaProposal,
    out: &mut Vec<FrontHit>,
    cnt: &mut Counters,
    mut kept: Option<&mut KeptSamples>,
) {
    for (&[u0, _, u2, _], &(j, rest, ch)) in proposal.picks.u.iter().zip(&proposal.picks.leaf) {
        let (j, ch) = (j as usize, ch as usize);
        let leaf = &proposal.partition.leaves[j];
        let (tri, bary, pdf) = if leaf.far_len > 0 {
            // A subtree the far-field rule took whole: a triangle by its share of the channel's
            // proposal, a point uniform in it.
            // (Only the quadrature makes leaves, and it runs on the surface's table.)
            let Some(mm) = surf.mass else {
                cnt.out_of_range += 1;
                continue;
            };
            cnt.far_draws += 1;
            let run = proposal.partition.far_run(mm, leaf);
            let k = run.pick(ch, rest);
            let bary = point_in_corners(&[Vec3::X, Vec3::Y, Vec3::Z], u0, u2);
            (run.tri[k], bary, proposal.far_pdf(j, &run, k))
        } else {
            (leaf.tri, point_in_leaf(leaf, u0, u2), proposal.pdf(j))
        };
        let x = surf.point_on(tri, bary);
        if x.distance_squared(fr.p) > r_max2 {
            cnt.out_of_range += 1;
            continue;
        }
        if !(pdf > 0.0 && pdf.is_finite()) {
            cnt.out_of_range += 1;
            continue;
        }
        let keep = |turnable: bool, out: &mut Vec<FrontHit>, cnt: &mut Counters| {
            out.push(FrontHit {
                tri,
                bary,
                pdf_area: pdf,
            });
            cnt.front_kept += 1;
            cnt.kept_facing_away += turnable as u64;
        };
        match surf.classify(fr, tri, bary) {
            Verdict::Keep(nx) => {
                keep(false, out, cnt);
                if let Some(k) = kept.as_deref_mut() {
                    k.push(x, nx, 1.0 / pdf);
                }
            }
            // Facing away at rest: its weight is zero (front_scatter_sample's domain).
            Verdict::FacingAway(c) if c > -FACING_MARGIN => keep(true, out, cnt),
            Verdict::OtherSurface => cnt.other_surface += 1,
            Verdict::Degenerate => cnt.degenerate_uv += 1,
            Verdict::FacingAway(_) => cnt.facing_away += 1,
        }
    }
}

/// Front samples of one point, MIS sampler: the probes numbered `probes` of the point's Sobol
/// sequence (`0..K` for the cache's samples; `K..N` continue the same sequence for the ratio
/// estimator's mass, see [`crate::pass`]). Appends kept hits to `out`.
#[allow(clippy::too_many_arguments)]
pub fn front_mis(
    surf: &Surface,
    fr: &ShadingBasis,
    kernel: &KernelProfile,
    probes: Range<u32>,
    seed: u32,
    hits: &mut HitList,
    out: &mut Vec<FrontHit>,
    cnt: &mut Counters,
) {
    for i in probes {
        let MisProbe {
            axis,
            org,
            dir,
            len,
        } = mis_probe(fr, kernel, i, seed);
        cnt.front_probes += 1;
        cnt.probes_by_axis[axis] += 1;
        cnt.rays += 1;
        surf.tracer.all_hits(org, dir, 0.0, len, hits);
        cnt.overflow += hits.overflow as u64;
        hits.overflow = 0;
        if hits.len == 0 {
            cnt.miss += 1;
            continue;
        }
        for hit in hits.as_slice() {
            match surf.classify(fr, hit.tri, hit.bary) {
                Verdict::Keep(_) => keep_mis_hit(surf, fr, kernel, hit, axis, false, out, cnt),
                Verdict::FacingAway(c) if c > -FACING_MARGIN => {
                    keep_mis_hit(surf, fr, kernel, hit, axis, true, out, cnt)
                }
                Verdict::OtherSurface => cnt.other_surface += 1,
                Verdict::Degenerate => cnt.degenerate_uv += 1,
                Verdict::FacingAway(_) => cnt.facing_away += 1,
            }
        }
    }
}

/// Keep one MIS hit as a front sample with its density (`turnable`: it faces away from P at rest,
/// within [`FACING_MARGIN`]).
#[allow(clippy::too_many_arguments)]
#[inline]
fn keep_mis_hit(
    surf: &Surface,
    fr: &ShadingBasis,
    kernel: &KernelProfile,
    hit: &crate::trace::Hit,
    axis: usize,
    turnable: bool,
    out: &mut Vec<FrontHit>,
    cnt: &mut Counters,
) {
    let x = surf.point_on(hit.tri, hit.bary);
    let pdf = mis_pdf(fr, kernel, x, surf.face_normals[hit.tri as usize]);
    if pdf > 0.0 && pdf.is_finite() {
        out.push(FrontHit {
            tri: hit.tri,
            bary: hit.bary,
            pdf_area: pdf,
        });
        cnt.front_kept += 1;
        cnt.kept_by_axis[axis] += 1;
        cnt.kept_facing_away += turnable as u64;
    } else {
        // Grazing hit with |ng . a| = 0 for every axis: has no density, cannot be weighted.
        cnt.out_of_range += 1;
    }
}

/// Front samples of one point, the paper's sampler (3.1.0): uniform on the tangent disk of radius
/// r_max, a probe along -N from just above the plane; with `reprobe`, a hit facing away is
/// replaced by the first hit of a ray along +N from the disk point. `probes` as for [`front_mis`].
///
/// Density of a kept hit: `|N . ng| / (pi r_max^2)` (the uniform disk density carried onto the
/// surface). It is exact for surfaces that are single-valued over the tangent plane (flat, convex);
/// on folds it is the paper's approximation.
#[allow(clippy::too_many_arguments)]
pub fn front_paper(
    surf: &Surface,
    fr: &ShadingBasis,
    kernel: &KernelProfile,
    probes: Range<u32>,
    seed: u32,
    reprobe: bool,
    out: &mut Vec<FrontHit>,
    cnt: &mut Counters,
) {
    let area = PI * kernel.r_max * kernel.r_max;
    let lift = surf.tracer.epsilon.max(1e-4 * kernel.r_max);
    for i in probes {
        let r = kernel.r_max * rng(i, 0, seed).sqrt();
        let phi = 2.0 * PI * rng(i, 1, seed);
        let disk = fr.p + (fr.b1 * phi.cos() + fr.b2 * phi.sin()) * r;
        cnt.front_probes += 1;
        cnt.rays += 1;
        let mut hit = surf
            .tracer
            .closest(disk + fr.n * lift, -fr.n, 0.0, kernel.r_max + lift);
        let mut verdict = hit.map(|h| surf.classify(fr, h.tri, h.bary));
        if reprobe && matches!(verdict, Some(Verdict::FacingAway(_)) | None) {
            // 3.1.0: the plane cut into a concave surface; the point it represents lies above.
            cnt.reprobes += 1;
            cnt.rays += 1;
            if let Some(h2) = surf.tracer.closest(disk, fr.n, 0.0, kernel.r_max) {
                hit = Some(h2);
                verdict = Some(surf.classify(fr, h2.tri, h2.bary));
            }
        }
        match (hit, verdict) {
            (Some(h), Some(Verdict::Keep(_))) => {
                let x = surf.point_on(h.tri, h.bary);
                if x.distance_squared(fr.p) > kernel.r_max * kernel.r_max {
                    cnt.out_of_range += 1;
                    continue;
                }
                let cos = fr.n.dot(surf.face_normals[h.tri as usize]).abs();
                if cos <= 0.0 {
                    cnt.out_of_range += 1;
                    continue;
                }
                out.push(FrontHit {
                    tri: h.tri,
                    bary: h.bary,
                    pdf_area: cos / area,
                });
                cnt.front_kept += 1;
            }
            (_, Some(Verdict::OtherSurface)) => cnt.other_surface += 1,
            (_, Some(Verdict::Degenerate)) => cnt.degenerate_uv += 1,
            (_, Some(Verdict::FacingAway(_))) => cnt.facing_away += 1,
            _ => cnt.miss += 1,
        }
    }
}

/// Back-scatter rays of one point (paper 3.2.0): `m` directions uniform in solid angle in the cone
/// around -N, from P; the first hit is kept if it is skin and addressable. Misses and other
/// surfaces are not stored: they count as zero in the mean over all `m` rays. `rays` numbers
/// them in the point's sequence, as `probes` does for [`front_mis`].
#[allow(clippy::too_many_arguments)]
pub fn back_cone(
    surf: &Surface,
    fr: &ShadingBasis,
    cone: &BackCone,
    rays: Range<u32>,
    seed: u32,
    out: &mut Vec<BackHit>,
    cnt: &mut Counters,
) {
    let eps = surf.tracer.epsilon;
    for i in rays {
        // Dimensions 8.. keep the back rays independent of the front probes of the same point.
        let w = cone.sample(rng(i, 8, seed), rng(i, 9, seed), -fr.n);
        cnt.back_rays += 1;
        cnt.rays += 1;
        match surf.tracer.closest(fr.p, w, eps, f32::INFINITY) {
            None => cnt.miss += 1,
            Some(h) => {
                let t = h.tri as usize;
                let x = surf.point_on(h.tri, h.bary);
                let [a, b, c] = surf.mesh.triangle_positions(t);
                let edge = (b - a).length().max((c - b).length()).max((a - c).length());
                let pdf_area = cone
                    .hit_density(fr.p, x, surf.face_normals[t], edge)
                    .map_or(0.0, |d| d.0);
                if !surf.mesh.is_skin_triangle(t) {
                    cnt.other_surface += 1;
                } else if surf.layout.tri_chart[t] == NO_CHART {
                    cnt.degenerate_uv += 1;
                } else if !(pdf_area.is_finite() && pdf_area > 0.0) {
                    // A hit grazing its triangle edge-on has no density to reweight by.
                    cnt.out_of_range += 1;
                } else {
                    out.push(BackHit {
                        tri: h.tri,
                        bary: h.bary,
                        pdf_area,
                    });
                    cnt.back_kept += 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kept samples' mass summed in lanes ([`kept_mass`]) is the scalar loop's,
    /// `sum front_scatter_sample(P, N, x, Nx, 1, kernel, w)` in order, bit for bit: for 0 to 100
    /// samples (whole lanes, a partial last one), positions within a mean free path of the slow
    /// channel with one at P itself (no direction to P) and one 1e-30 from it, normals facing
    /// P, turned away and edge-on; in every SIMD copy the CPU has. Dot products with fused
    /// multiply-adds, or the lanes summed apart before the total (mutations), fail it.
    #[test]
    fn kept_mass_in_lanes_is_the_scalar_sum() {
        use skin_core::fastmath::{set_simd_limit, simd_level, SimdLevel};
        use skin_core::model::front_scatter_sample;
        let kernel = KernelProfile::new(Vec3::new(1.5, 4.0, 9.0));
        let p = Vec3::new(0.3, -0.2, 0.5);
        let fr = ShadingBasis::new(p, Vec3::new(0.2, 0.9, -0.1).normalize(), Vec3::X);
        let mut state = 0x9e37_79b9_u32;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state as f32 / u32::MAX as f32
        };
        let widest = simd_level();
        for count in [0usize, 1, 15, 16, 17, 100] {
            let mut kept = KeptSamples::default();
            let mut want = Vec3::ZERO;
            for i in 0..count {
                // Within a slow mean free path, so that no sample's weight drowns the others'
                // rounding.
                let x = match i {
                    3 => p,
                    4 => p + Vec3::splat(1e-30),
                    _ => p + (Vec3::new(next(), next(), next()) - 0.5) * (2.0 / 1.5),
                };
                let n = match i % 5 {
                    0 => fr.n,
                    1 => -fr.n,
                    2 => fr.n.cross(Vec3::X).normalize(),
                    _ => (Vec3::new(next(), next(), next()) - 0.5).normalize(),
                };
                let w = if i == 3 || i == 4 { 1e-3 } else { 0.5 + next() };
                kept.push(x, n, w);
                want += front_scatter_sample(fr.p, fr.n, x, n, Vec3::ONE, &kernel, w);
            }
            for level in [SimdLevel::Baseline, SimdLevel::Avx2, SimdLevel::Avx512] {
                if level > widest {
                    continue;
                }
                set_simd_limit(level);
                let mut got = Vec3::ZERO;
                kept_mass(&fr, &kernel, &mut kept, &mut got);
                set_simd_limit(SimdLevel::Avx512);
                assert_eq!(
                    got.to_array().map(f32::to_bits),
                    want.to_array().map(f32::to_bits),
                    "{count} samples, the {level:?} copy: {got} against {want}"
                );
            }
        }
    }

    /// The galloping leaf search ([`find_leaf_from`]) finds what a binary search over the whole
    /// running sums finds, from any starting leaf: on running sums with runs of empty leaves
    /// (equal sums, which a search must pass over), for targets at every sum exactly, between
    /// sums, below the first and at or above the total, from every leaf and one past the last.
    /// Two mutations fail it: a gallop that stops one leaf short, and a target before `from`
    /// given the leaf before `from` instead of a search.
    #[test]
    fn galloping_leaf_search_is_the_binary_search() {
        let mut state = 0x2545_f491_u32;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state
        };
        for n in [1usize, 2, 3, 7, 64, 300] {
            let mut cdf = vec![0.0f64];
            for _ in 0..n {
                // A third of the leaves empty, the rest of masses spread over six decades.
                let r = next();
                let g = if r % 3 == 0 {
                    0.0
                } else {
                    10f64.powf(-(((r >> 8) % 6000) as f64) / 1000.0)
                };
                cdf.push(cdf.last().copied().unwrap_or(0.0) + g);
            }
            let total = cdf[n];
            let mut targets = vec![-1.0, 0.0, total, total * 2.0];
            for w in cdf.windows(2) {
                targets.extend([w[0], w[1], 0.5 * (w[0] + w[1])]);
            }
            for _ in 0..200 {
                targets.push(total * (next() as f64 / u32::MAX as f64));
            }
            for &t in &targets {
                let want = cdf[1..].partition_point(|&v| v <= t);
                for from in 0..=n + 1 {
                    assert_eq!(
                        find_leaf_from(&cdf, t, from),
                        want,
                        "{n} leaves, target {t}, from {from}"
                    );
                }
            }
        }
    }

    /// Three leaves, one with no green mass, and a subtree leaf of three triangles whose shares
    /// differ by channel: the mixture's density integrates to one over the leaves and the
    /// subtree's triangles, and inverting each channel's running sum at evenly spaced u picks
    /// every leaf in proportion to its mass in that channel (to one draw in N), never a leaf
    /// without any; within the subtree, the triangle whose running share passes u.
    #[test]
    fn area_proposal_is_a_normalised_mixture_and_picks_by_mass() {
        let kernel = KernelProfile::new(Vec3::new(1.0, 2.0, 4.0));
        let leaf = |tri: u32, area: f32, g: Vec3| Leaf {
            tri,
            bary: [Vec3::X, Vec3::Y, Vec3::Z],
            area,
            g,
            far_first: 0,
            far_len: 0,
        };
        // A subtree leaf of three triangles, whose shares differ by channel (green has no
        // proposal on the second, blue none on the leaf at all).
        let (g, tris, areas) = (
            [[0.25, 0.1, 0.15], [0.2, 0.0, 0.8], [0.0; 3]],
            [7, 8, 9],
            [1.0, 2.0, 0.5],
        );
        let leaf_g = Vec3::new(0.5, 1.0, 0.0);
        let mut p = AreaProposal {
            partition: Partition {
                leaves: vec![
                    leaf(0, 0.5, Vec3::new(1.0, 2.0, 0.5)),
                    leaf(1, 2.0, Vec3::new(3.0, 0.0, 0.25)),
                    leaf(2, 0.1, Vec3::new(1e-6, 2.0, 0.25)),
                    Leaf {
                        far_first: 0,
                        far_len: 3,
                        ..leaf(crate::mass::SUBTREE, 3.5, leaf_g)
                    },
                ],
                far_g: g.map(|v| v.to_vec()),
            },
            ..Default::default()
        };
        p.build(&kernel);
        let parts = &p.partition;
        let run = FarRun::new(g.each_ref().map(|v| &v[..]), &tris, &areas, leaf_g, 3.5);
        let total: f32 = (0..3).map(|j| p.pdf(j) * parts.leaves[j].area).sum::<f32>()
            + (0..3)
                .map(|k| p.far_pdf(3, &run, k) * areas[k])
                .sum::<f32>();
        assert!((total - 1.0).abs() < 1e-6, "{total}");
        for c in 0..3 {
            let sum: f32 = (0..3).map(|k| run.share(k, c)).sum();
            assert!((sum - 1.0).abs() < 1e-6, "channel {c}: shares sum to {sum}");
        }
        // Red: 0.9 * 0.25 / 0.5 + 0.1 * 1 / 3.5; blue spreads by area alone.
        assert!((run.share(0, 0) - (0.45 + 0.1 / 3.5)).abs() < 1e-6);
        assert!((run.share(1, 2) - 2.0 / 3.5).abs() < 1e-6);
        let n = 100_000;
        for c in 0..3 {
            let mut count = [0u32; 4];
            for i in 0..n {
                count[p.pick(c, (i as f32 + 0.5) / n as f32)] += 1;
            }
            let sum: f32 = parts.leaves.iter().map(|l| l.g[c]).sum();
            for (j, l) in parts.leaves.iter().enumerate() {
                let want = l.g[c] / sum * n as f32;
                assert!(
                    (count[j] as f32 - want).abs() <= 1.0,
                    "channel {c} leaf {j}: {} draws for {want}",
                    count[j]
                );
            }
        }
        assert_eq!(p.pick(1, 0.999_999), 3);
        assert_eq!(p.pick(1, 0.3), 0);
        // Within the subtree: the first triangle whose running share passes u.
        let red0 = run.share(0, 0);
        assert_eq!(run.pick(0, 0.0), 0);
        assert_eq!(run.pick(0, red0 * 0.999), 0);
        assert_eq!(run.pick(0, red0 * 1.001), 1);
        assert_eq!(run.pick(2, 0.999_999), 2);
        assert!(!p.is_empty());
        p.partition.clear();
        p.build(&kernel);
        assert!(p.is_empty());
    }

    /// The area sampler's split: `1 / s^2` normalised, the floor raising every channel below it
    /// (here both fast ones), a third each for equal channels, and always a sum of one.
    #[test]
    fn area_shares_follow_one_over_s_squared_above_the_floor() {
        let q = area_channel_share(Vec3::new(1.0, 3.0, 6.0));
        assert!(
            (Vec3::from(q) - Vec3::new(0.8, 0.1, 0.1))
                .abs()
                .max_element()
                < 1e-5,
            "{q:?}"
        );
        let q = area_channel_share(Vec3::new(1.0, 1.5, 1.5));
        // 1 : 0.444 : 0.444, no floor reached.
        assert!(
            (q[0] / q[1] - 2.25).abs() < 1e-4 && q[1] > AREA_SHARE_MIN,
            "{q:?}"
        );
        let q = area_channel_share(Vec3::splat(4.0));
        assert!(q.iter().all(|q| (q - 1.0 / 3.0).abs() < 1e-6), "{q:?}");
        let q = area_channel_share(Vec3::new(1.0, 1e3, 1e6));
        assert!((q.iter().sum::<f32>() - 1.0).abs() < 1e-6 && q[2] >= AREA_SHARE_MIN * 0.999);
    }

    /// A point in a leaf is uniform over it: on a 256 x 256 grid of the two uniforms, each
    /// barycentric of the unit leaf has the uniform triangle's mean 1/3 and second moment 1/6
    /// (to 1e-3: the grid's midpoint rule), and the leaf's corners map through.
    #[test]
    fn a_point_in_a_leaf_is_uniform_over_it() {
        let unit = Leaf {
            tri: 0,
            bary: [Vec3::X, Vec3::Y, Vec3::Z],
            area: 1.0,
            g: Vec3::ONE,
            far_first: 0,
            far_len: 0,
        };
        let n = 256;
        let (mut m1, mut m2) = (Vec3::ZERO, Vec3::ZERO);
        for i in 0..n {
            for j in 0..n {
                let u = |k: u32| (k as f32 + 0.5) / n as f32;
                let b = point_in_leaf(&unit, u(i), u(j));
                assert!((b.element_sum() - 1.0).abs() < 1e-6 && b.min_element() >= -1e-6);
                m1 += b;
                m2 += b * b;
            }
        }
        let (m1, m2) = (m1 / (n * n) as f32, m2 / (n * n) as f32);
        assert!(
            (m1 - Vec3::splat(1.0 / 3.0)).abs().max_element() < 1e-3,
            "{m1}"
        );
        assert!(
            (m2 - Vec3::splat(1.0 / 6.0)).abs().max_element() < 1e-3,
            "{m2}"
        );
        // A sub-leaf: the same warp carried through its corners.
        let sub = Leaf {
            bary: [
                Vec3::new(0.5, 0.5, 0.0),
                Vec3::new(0.0, 0.5, 0.5),
                Vec3::new(0.5, 0.0, 0.5),
            ],
            ..unit
        };
        for ((u0, u1), k) in [((0.0, 0.5), 0), ((1.0, 1.0), 1), ((1.0, 0.0), 2)] {
            let b = point_in_leaf(&sub, u0, u1);
            assert!((b - sub.bary[k]).abs().max_element() < 1e-6, "{b}");
        }
        // Every weight >= 0 and the stored pair's sum <= 1, as the cache requires of a record
        // (a weight of -1.5e-8 was written once, by rounding on a triangle's edge): a million
        // pairs of uniforms up to 1 - 2^-24 (the largest a Sobol sample takes), half of them
        // with u1 within 2^-20 of it, where `1 - a - b` can round below zero; on a sub-leaf with
        // two corners on an edge.
        let edge_leaf = Leaf {
            bary: [
                Vec3::new(0.126_598_6, 0.873_401_4, 0.0),
                Vec3::new(0.0, 1.0, 0.0),
                Vec3::new(0.3, 0.0, 0.7),
            ],
            ..unit
        };
        let mut state = 0x9e37_79b9_u32;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            (state >> 8) as f32 / (1u32 << 24) as f32
        };
        for i in 0..1_000_000 {
            let leaf = if i % 2 == 0 { &sub } else { &edge_leaf };
            let u0 = next();
            let u1 = if i % 4 < 2 {
                (1.0 - next() * 2f32.powi(-20)).min(1.0 - 2f32.powi(-24))
            } else {
                next()
            };
            let b = point_in_leaf(leaf, u0, u1);
            assert!(
                b.min_element() >= 0.0 && b.y + b.z <= 1.0 + 1e-6,
                "{b} at {u0}, {u1}"
            );
        }
    }
}
