//! The ratio estimator's front mass by quadrature: the integral, over the rest surface around a
//! shading point, of what a front sample weighs under uniform light,
//!
//! `m_c(P) = ∫ R_c(|P - x|) Ca(P, x) [N . Nx > 0] dA(x)`, x on skin triangles with a uv chart
//! within `r_max` of P,
//!
//! which is the expectation of the MIS front estimator with E = 1 ([`crate::pass`]: the frame
//! multiplies its K-sample sum by `m / m_K`). The mass probes estimated it with N = 8 K more rays
//! a point, 82% of the pre-pass's rays and still noisy (1.8% per point on LeePerrySmith at
//! K = 128); the integrand is a smooth kernel over flat triangles, so an adaptive rule gets it
//! to about 1e-4 with no rays at all. On that head the slowest kernel reaches a third of it
//! (about 4 000 triangles facing P); beyond two mean free paths the rule takes whole BVH
//! subtrees at once ([`FarField`]).
//!
//! The rule: each triangle the point's ball reaches (a BVH ball query) is integrated with the
//! degree-2 rule `A (3/4 f(centroid) + 1/4 mean f(corners))` (exact for quadratics: there the
//! corner rule's error is -3 times the centroid rule's). Where the estimated error, a quarter of the two rules' difference, exceeds
//! [`TOLERANCE`] times `R_c(0)` times the area, the triangle is split into four at its edge
//! midpoints, recursively. Positions and normals are linear in barycentrics, so a sub-triangle
//! carries its corners' positions and un-normalised interpolated normals, and a midpoint or
//! centroid is their mean: the same `N x` a probe's hit gets from `Mesh::shading_normal`.
//! `N . Nx` is linear too before normalisation, so a triangle whose corners all face away is
//! skipped exactly, and one the domain's edge crosses is split at most [`CROSSING_DEPTH`] deep.
//! A sliver of a triangle inside the ball whose corners and centroid all lie outside it is
//! missed: it lies at `r_max`, where the slowest kernel is 1e-4 of its peak.
//!
//! Such a subtree gets a fixed rule of degree 2 over each of its triangles, swept sixteen lanes
//! at a time from a table of edge midpoints, with no splits and one leaf for the whole subtree.
//!
//! The same partition is the area sampler's proposal ([`crate::sampler::FrontSampler::Area`]):
//! asked for [`Leaf`]s, the quadrature also integrates over each final sub-triangle a proposal
//! `g_c`, the integrand with the domain widened to the facing margin (see [`proposal`]), and
//! records the sub-triangle with its three masses. The partition is fine where the kernel
//! varies, so a density constant on each leaf follows the kernel closely.

use crate::sampler::FACING_MARGIN;
pub use crate::trace::SUBTREE;
use crate::trace::{Tracer, Whole};
use glam::{DVec3, Vec3, Vec3A};
use skin_core::kernel::{KernelProfile, KERNEL_Y_MAX};
use skin_core::mesh::Mesh;
use skin_core::uv::{UvLayout, NO_CHART};

mod lanes;

/// A sub-triangle is split while its estimated error exceeds this fraction of `R_c(0)` times its
/// area. The estimate is the centroid rule's error, while the value kept is the degree-2 rule's,
/// far closer; and the sub-triangles' errors have both signs. Measured on LeePerrySmith (251
/// points, against a reference at tolerance 1e-5, 7 splits, every triangle the domain's edge
/// crosses split 6 deep): rms relative error of the mass 3.1e-5 red, 3.4e-5 green, 5.2e-5 blue
/// (worst 1.7e-4). Tests: `front_mass_on_a_plane_is_the_planar_kernel_mass`,
/// `front_mass_on_a_sphere_matches_the_one_dimensional_quadrature` (1e-3 and 2e-3).
pub const TOLERANCE: f32 = 1e-3;

/// The rule's settings: [`MassRule::DEFAULT`] is [`TOLERANCE`], [`MAX_DEPTH`] and
/// [`FarField::DEFAULT`]; a tighter one, with no far field, converges a reference (how the
/// default's error was measured).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassRule {
    pub tolerance: f32,
    pub max_depth: u32,
    /// Where the domain's edge crosses a sub-triangle: split it only where the integrand
    /// reaches this fraction of `R_c(0)` ([`CROSSING_LEVEL`]), at most this deep
    /// ([`CROSSING_DEPTH`]).
    pub crossing_level: f32,
    pub crossing_depth: u32,
    /// Take far, small BVH subtrees whole ([`FarField`]); `None`: every triangle by the
    /// adaptive rule.
    pub far_field: Option<FarField>,
}

impl MassRule {
    pub const DEFAULT: MassRule = MassRule {
        tolerance: TOLERANCE,
        max_depth: MAX_DEPTH,
        crossing_level: CROSSING_LEVEL,
        crossing_depth: CROSSING_DEPTH,
        far_field: Some(FarField::DEFAULT),
    };
}

/// The far-field rule. A BVH subtree whose nearest point is at least `near` mean free paths of
/// the slowest channel from P, that is at most `rho` of them from its centre to any corner and
/// whose triangles are at most `h` of them wide is integrated in one sweep with no splits: each
/// of its triangles by the edge-midpoint rule `A/3 (f(m01) + f(m12) + f(m20))`, exact for
/// quadratics, from a table of midpoints made once per pass (beyond `r_max` the integrand is 0,
/// as for any triangle the ball reaches). The sweep is sixteen lanes at a time over contiguous
/// memory, with no decisions, pieces or leaves per triangle. The subtree is one leaf of the area
/// sampler's proposal, whose draws pick its triangles by their own proposal masses, which the
/// sweep computes at the midpoints ([`FarRun`]).
///
/// Why: the slowest channel's ball reaches 9.2 mean free paths (99.9% of its mass), so most of
/// its area, and of the triangles the adaptive rule visits, lies far out, where little mass is:
/// beyond 2 mean free paths, 95% of the area and 41% of the mass. Each triangle there cost the
/// adaptive rule a table entry, a centroid, a decision and a leaf, and it split almost none:
/// beyond 2 mean free paths the kernel is smooth over a triangle (no cusp at P), so its error
/// estimate passes at once. A fixed rule of the same degree does the same work in a sweep.
/// A triangle of the subtree that the domain's edge crosses is left out of the sweep and cut at
/// the edge, as the adaptive rule does ([`CROSSING_LEVEL`]). The widest triangle `h` bounds the rule to
/// meshes fine enough for it, and `rho` the proposal's spread.
///
/// Measured (2026-12-18, one run each, a busy machine): on LeePerrySmith the adaptive rule's
/// triangles a point go from 3 953 to 1 079 (275 subtrees), the quadrature from 3.7 to 2.7 s;
/// on that head subdivided once (70 736 triangles) from 14 814 to 2 127 triangles and 57.9 to
/// 25.6 s without cutting the crossed triangles, about 35 s with. The masses against the
/// reference of [`CROSSING_LEVEL`], red rms: 3.06e-5 with the rule, 3.04e-5 without; on the
/// bust (test `far_field_rule_is_as_accurate_as_the_adaptive_rule`), 3.73e-5 against 3.71e-5.
///
/// Tried and dropped (2026-12-24): `near` at one mean free path. On LeePerrySmith the adaptive
/// rule's triangles a point went from 1 079 to 754 and the quadrature at K = 1024 from 1.17 to
/// 1.07 s, the masses as accurate (rms 4.0e-5 / 1.2e-4 / 2.8e-4 by channel against 3.9e-5 /
/// 1.2e-4 / 2.8e-4; the bust's 3.73e-5 -> 4.45e-5); but the area sampler's front error at a
/// few samples rose (skin-report on the squashed head: 0.3657 -> 0.3755 at K = 4, 0.2027 ->
/// 0.2131 at K = 8, the same to the fourth digit from K = 32). A subtree leaf spreads a tenth
/// of its draws by area ([`FAR_AREA_SHARE`]), which fits a kernel varying by e across it less
/// well than adaptive leaves do, and between one and two mean free paths lies much of the mass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FarField {
    /// The nearest a subtree may come to P, in mean free paths of the slowest channel.
    pub near: f32,
    /// The widest subtree, centre to farthest corner, in the same units: wider subtrees are
    /// fewer leaves, but the nearest test is on the centre less `rho`, so they start farther
    /// out.
    pub rho: f32,
    /// The longest triangle edge in a subtree, in the same units.
    pub h: f32,
}

impl FarField {
    pub const DEFAULT: FarField = FarField {
        near: 2.0,
        rho: 1.0,
        h: 1.0,
    };
}

/// The deepest split below a mesh triangle: 1/32 of its width. With `COARSE` (4), a kernel whose
/// mean free path is down to 1/128 of the triangles around P is resolved; a narrower one is left
/// to the probes ([`front_mass_quadrature`]).
pub const MAX_DEPTH: u32 = 5;

/// Evaluations of the integrand, summed over points: the quadrature's cost, for the counters.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MassStats {
    pub triangles: u64,
    /// Subtrees taken whole by the far-field rule ([`FarField`]).
    pub subtrees: u64,
    pub evaluations: u64,
    /// Points whose mass the quadrature could not resolve (`None`).
    pub unresolved: u64,
}

/// Per-thread scratch of the quadrature, reused point after point: the ball query's triangles,
/// the breadth-first rule's buffers, and for the plain rule the integrand at each mesh vertex
/// (shared by the triangles around it), valid where its stamp is the current point's.
#[derive(Default)]
pub struct MassScratch {
    /// The ball's BVH slots ([`Tracer::slots_in_ball`]).
    slots: Vec<u32>,
    /// The integrand and the proposal at each mesh vertex.
    at_vertex: Vec<(Vec3A, Vec3A)>,
    stamp: Vec<u32>,
    current: u32,
    /// The breadth-first rule's buffers.
    bfs: lanes::Scratch,
}

/// One final sub-triangle of the quadrature's partition around a point: the area sampler's unit
/// of proposal (module comment).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leaf {
    /// The mesh triangle it lies in; or [`SUBTREE`] with the index of a subtree the far-field
    /// rule took whole ([`MassMesh::subtree`]), drawn over its triangles ([`FarRun`]).
    pub tri: u32,
    /// Its corners, as barycentrics of `tri` (unused for a subtree).
    pub bary: [Vec3; 3],
    /// Its area at rest.
    pub area: f32,
    /// `∫ g_c dA` over it by the degree-2 rule, per channel ([`proposal`]); some channel's is > 0.
    pub g: Vec3,
    /// A subtree's triangles: `far_len` entries of [`Partition::far_g`] from `far_first` (none
    /// for a sub-triangle).
    pub far_first: u32,
    pub far_len: u32,
}

/// What the quadrature records around one point for the area sampler: the partition's leaves,
/// and for the triangles of its subtree leaves their proposal masses.
#[derive(Debug, Default, Clone)]
pub struct Partition {
    pub leaves: Vec<Leaf>,
    /// Per channel, `g_c(t)` over each triangle of each subtree leaf, the far-field sweep's
    /// midpoint rule, a leaf's triangles in one run ([`Leaf::far_first`]) in table order.
    pub far_g: [Vec<f32>; 3],
}

impl Partition {
    pub fn clear(&mut self) {
        self.leaves.clear();
        self.far_g.iter_mut().for_each(Vec::clear);
    }

    /// The triangles of subtree leaf `leaf` as the area sampler draws them, with the table's
    /// mesh triangles and areas.
    #[inline]
    pub fn far_run<'a>(&'a self, mm: &'a MassMesh, leaf: &Leaf) -> FarRun<'a> {
        let st = mm.subtree(leaf.tri & !SUBTREE);
        let at = mm.mids.start[st.first as usize] as usize;
        let range = at..at + leaf.far_len as usize;
        let first = leaf.far_first as usize;
        let g = std::array::from_fn(|c| &self.far_g[c][first..first + leaf.far_len as usize]);
        FarRun::new(
            g,
            &mm.mids.tri[range.clone()],
            &mm.mids.area[range],
            leaf.g,
            leaf.area,
        )
    }
}

/// The triangles of a subtree leaf, as the area sampler draws them: a draw of channel c that
/// picks the leaf picks triangle t with its share of the leaf,
/// `s_c(t) = (1 - FAR_AREA_SHARE) g_c(t) / G_c(leaf) + FAR_AREA_SHARE A_t / A(leaf)`,
/// then a point uniform in it.
///
/// `g_c(t)` is the triangle's own proposal mass, which the far-field sweep computes at its
/// midpoints anyway: the density within the subtree follows the kernel triangle by triangle, as
/// on the adaptive rule's leaves. The area part keeps every triangle's density above 0: a facing
/// sliver whose midpoints all missed the proposal would otherwise never be drawn, which would
/// bias the estimate. The masses are what the sweep writes, three floats a triangle, and a
/// draw sums the shares up to its uniform (a leaf holds 25 to 30 triangles on LeePerrySmith and
/// on it subdivided): the subdivided head's subtrees hold 22 000 triangles a point, most never
/// drawn at K = 128, and a first version that stored a running sum per triangle made its
/// quadrature slower; this one is as fast as drawing by area, within the noise.
///
/// Why not by area alone (the first far field's rule): the kernel varies by up to e across a
/// subtree a mean free path wide. Under uniform light on LeePerrySmith at K = 64 (1 326 points,
/// three seeds), the plain estimator's red noise was 0.0386 with no far field, 0.0440 drawing
/// by area, and is 0.0382 drawing by the shares (0.0379 with a 0.02 area part, 0.0387 with
/// 0.3); its draws rejected as facing away fell from 65 k to 35 k of 4.7 M at K = 512.
#[derive(Debug, Clone, Copy)]
pub struct FarRun<'a> {
    g: [&'a [f32]; 3],
    /// Each triangle's mesh triangle and area at rest.
    pub tri: &'a [u32],
    pub area: &'a [f32],
    /// Per channel, what `g_c(t)` and `A_t` are multiplied by in `s_c(t)`: a channel with no
    /// proposal over the leaf (which never picks it) spreads by area alone.
    by_g: [f32; 3],
    by_area: [f32; 3],
}

/// The part of a subtree leaf's draws spread by area over its triangles ([`FarRun`]).
pub const FAR_AREA_SHARE: f32 = 0.1;

impl<'a> FarRun<'a> {
    /// A run of triangles with proposal masses `g` (per channel) and areas `area`, whose leaf's
    /// totals are `leaf_g` and `leaf_area`.
    pub fn new(
        g: [&'a [f32]; 3],
        tri: &'a [u32],
        area: &'a [f32],
        leaf_g: Vec3,
        leaf_area: f32,
    ) -> FarRun<'a> {
        let a = FAR_AREA_SHARE;
        let has = |c: usize| leaf_g[c] > 0.0;
        FarRun {
            g,
            tri,
            area,
            by_g: std::array::from_fn(|c| if has(c) { (1.0 - a) / leaf_g[c] } else { 0.0 }),
            by_area: std::array::from_fn(|c| if has(c) { a } else { 1.0 } / leaf_area),
        }
    }

    pub fn len(&self) -> usize {
        self.tri.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tri.is_empty()
    }

    /// `s_c(k)`: channel `c`'s share of the leaf's draws that triangle `k` takes.
    #[inline]
    pub fn share(&self, k: usize, c: usize) -> f32 {
        self.g[c][k] * self.by_g[c] + self.area[k] * self.by_area[c]
    }

    /// The triangle holding `u` (`0 <= u < 1`) of channel `c`'s draws: the first whose running
    /// share exceeds `u`; the last where rounding leaves the total below `u` (its probability
    /// then differs from its share by that rounding, of the order of 1e-6).
    #[inline]
    pub fn pick(&self, c: usize, u: f32) -> usize {
        let mut acc = 0.0;
        for k in 0..self.len() {
            acc += self.share(k, c);
            if acc > u {
                return k;
            }
        }
        self.len().saturating_sub(1)
    }
}

/// The floor of the concave attenuation in the area sampler's proposal: where `Ca` is clamped to
/// 0 at rest, a pose can raise it, and a density of zero there would leave that light unsampled.
pub const PROPOSAL_CA_FLOOR: f32 = 0.25;

/// The area sampler's proposal at a point, per channel (module comment):
/// `g_c = R_c(|P - x|) [|P - x| <= r_max_c] max(Ca, PROPOSAL_CA_FLOOR) [N . Nx > -FACING_MARGIN]`.
/// Wider than the integrand's domain, `N . Nx > 0`, by the facing margin the MIS sampler keeps
/// for poses that turn a hit to face P ([`FACING_MARGIN`]); each channel only within its own
/// reach, as the MIS sampler's channel probes. What `Integrand::at` computes with its weight.
pub fn proposal(kernel: &KernelProfile, r: f32, ca: f32, facing: f32) -> Vec3A {
    if facing <= -FACING_MARGIN {
        return Vec3A::ZERO;
    }
    let reach = Vec3A::from(kernel.r_max_c).cmpge(Vec3A::splat(r));
    Vec3A::select(
        reach,
        kernel.eval_a(r) * ca.max(PROPOSAL_CA_FLOOR),
        Vec3A::ZERO,
    )
}

/// What the quadrature needs for one shading point, borrowed.
struct Integrand<'a> {
    p: Vec3A,
    n: Vec3A,
    kernel: &'a KernelProfile,
    r_max2: f32,
    /// Per channel `tolerance * R_c(0)`.
    tol: Vec3A,
    max_depth: u32,
    /// Per channel `crossing_level * R_c(0)`, and the crossing depth ([`MassRule`]).
    crossing_level: Vec3A,
    crossing_depth: u32,
    evaluations: u64,
    /// A sub-triangle at the deepest split was still too coarse for a channel it reaches.
    unresolved: bool,
    /// Where the area sampler's leaves go, when asked for; `tri` is the mesh triangle being
    /// integrated (by the recursive rule).
    leaves: Option<&'a mut Partition>,
    tri: u32,
    /// The far-field rule in this kernel's units (over the slowest channel's s): the nearest a
    /// subtree may come and its widest ([`FarField`]); `near` is infinite without the rule.
    far_near: f32,
    far_rho: f32,
    far_h: f32,
}

/// What the rule decides for a sub-triangle, given its corners and centroid value.
enum Step {
    /// Keep the degree-2 value.
    Done(Vec3A),
    /// Done, but the domain's edge crosses it: keep the degree-2 value over its facing part
    /// ([`Cut`]).
    Cut,
    /// Split at the edge midpoints.
    Split,
}

/// A sub-triangle's corners, borrowed (from the breadth-first rule's pool, say).
type Corners<'a> = [&'a Corner; 3];

/// A corner of a sub-triangle: position, un-normalised interpolated normal, barycentrics in its
/// mesh triangle, and the integrand and proposal there.
#[derive(Clone, Copy)]
struct Corner {
    x: Vec3A,
    n: Vec3A,
    b: Vec3A,
    f: Vec3A,
    g: Vec3A,
}

impl Integrand<'_> {
    /// The integrand at a point: a front sample's weight with E = 1 and unit density, as
    /// [`skin_core::model::front_scatter_sample`] computes it; 0 outside the domain. With it the
    /// area sampler's [`proposal`] when leaves are recorded (else 0).
    #[inline(always)]
    fn at(&mut self, x: Vec3A, n_raw: Vec3A, ng: Vec3A) -> (Vec3A, Vec3A) {
        self.evaluations += 1;
        let d = x - self.p;
        let d2 = d.length_squared();
        let record = self.leaves.is_some();
        // The sign of N . Nx is that of N . n_raw (normalising scales it by a positive number).
        if d2 > self.r_max2 || !record && self.n.dot(n_raw) <= 0.0 && n_raw != Vec3A::ZERO {
            return (Vec3A::ZERO, Vec3A::ZERO);
        }
        let nx = n_raw.try_normalize().unwrap_or(ng);
        let facing = self.n.dot(nx);
        if facing <= if record { -FACING_MARGIN } else { 0.0 } {
            return (Vec3A::ZERO, Vec3A::ZERO);
        }
        let r = d2.sqrt();
        let ca = self.concave_attenuation(d, r, facing);
        let f = if facing > 0.0 {
            self.kernel.eval_a(r) * ca
        } else {
            Vec3A::ZERO
        };
        let g = if record {
            proposal(self.kernel, r, ca, facing)
        } else {
            Vec3A::ZERO
        };
        (f, g)
    }

    #[inline(always)]
    fn corner(&mut self, x: Vec3A, n: Vec3A, b: Vec3A, ng: Vec3A) -> Corner {
        let (f, g) = self.at(x, n, ng);
        Corner { x, n, b, f, g }
    }

    /// The integrand on the facing part of a crossed sub-triangle ([`Cut`]), as the limit from
    /// inside: [`Self::at`] with `N . Nx` floored at 0 rather than the point dropped (on the edge
    /// itself it is 0).
    fn facing_limit(&mut self, x: Vec3A, n_raw: Vec3A, ng: Vec3A) -> Vec3A {
        self.evaluations += 1;
        let d = x - self.p;
        let d2 = d.length_squared();
        if d2 > self.r_max2 {
            return Vec3A::ZERO;
        }
        let facing = self.n.dot(n_raw.try_normalize().unwrap_or(ng)).max(0.0);
        let r = d2.sqrt();
        self.kernel.eval_a(r) * self.concave_attenuation(d, r, facing)
    }

    /// Ca(P, x) of `skin_core::model::concave_attenuation` (paper 3.1.0) for `d = x - P` at
    /// distance `r` and `facing = N . Nx`, with the distance it normalises `P - x` by shared
    /// with the kernel's (test `integrand_is_a_front_sample_with_unit_light`).
    #[inline(always)]
    fn concave_attenuation(&self, d: Vec3A, r: f32, facing: f32) -> f32 {
        let n_l = if r > 0.0 { -self.n.dot(d) / r } else { 0.0 };
        (1.0 - (1.0 - facing) * (1.0 - n_l) * 0.5).clamp(0.0, 1.0)
    }

    /// What the far-field rule does with subtree `i` ([`FarField`]): take it whole, skip it
    /// (nothing of the integrand or the proposal reaches it), or leave it to the walk.
    #[inline(always)]
    fn whole(&self, mm: &MassMesh, i: usize) -> Whole {
        let st = &mm.subtrees[i];
        if st.area <= 0.0 {
            return Whole::Skip;
        }
        // N's angle to the subtree's normal cone: the greatest and the least `N . n` over it,
        // cos(angle -+ cone) (1 inside the cone, -1 past its opposite).
        let (ca, cc) = (self.n.dot(st.axis), st.cos_cone);
        let (sa, sc) = (
            (1.0 - ca * ca).max(0.0).sqrt(),
            (1.0 - cc * cc).max(0.0).sqrt(),
        );
        let most = if ca >= cc { 1.0 } else { ca * cc + sa * sc };
        // Every vertex faces away (by the margin, when the proposal is recorded): so does every
        // point of its triangles ([`MassTriangle::reached`]).
        let lo = if self.leaves.is_some() {
            -FACING_MARGIN
        } else {
            0.0
        };
        if most <= lo {
            return Whole::Skip;
        }
        if st.rho > self.far_rho || st.h > self.far_h {
            return Whole::Enter;
        }
        let near = self.far_near + st.rho;
        if (st.c - self.p).length_squared() < near * near {
            return Whole::Enter;
        }
        Whole::Take
    }

    /// Record subtree `i`, which the far-field rule took, as a leaf with proposal mass `g`, and
    /// its `count` triangles, whose proposal masses the sweep appended to the partition's
    /// `far_g` ([`FarRun`]); whether it was recorded (if not, they are taken back).
    #[inline(always)]
    fn subtree_leaf(&mut self, i: u32, st: &Subtree, g: Vec3A, count: usize) -> bool {
        let Some(part) = self.leaves.as_deref_mut() else {
            return false;
        };
        let end = part.far_g[0].len();
        let first = end - count;
        if g.max_element() <= 0.0 || count == 0 {
            part.far_g.iter_mut().for_each(|v| v.truncate(first));
            return false;
        }
        part.leaves.push(Leaf {
            tri: SUBTREE | i,
            bary: [Vec3::ZERO; 3],
            area: st.area,
            g: g.into(),
            far_first: first as u32,
            far_len: count as u32,
        });
        true
    }

    /// Leaves recorded so far (0 when none are asked for).
    #[inline(always)]
    fn leaf_count(&self) -> usize {
        self.leaves.as_ref().map_or(0, |p| p.leaves.len())
    }

    /// Record a finished sub-triangle of mesh triangle `tri` as a leaf, with its proposal by the
    /// degree-2 rule; whether it was recorded (leaves asked for, and some proposal mass).
    #[inline(always)]
    fn leaf(&mut self, tri: u32, c: Corners, gc: Vec3A, area: f32) -> bool {
        let Some(part) = self.leaves.as_deref_mut() else {
            return false;
        };
        let g = (gc * 0.75 + (c[0].g + c[1].g + c[2].g) * (0.25 / 3.0)) * area;
        if g.max_element() <= 0.0 {
            return false;
        }
        part.leaves.push(Leaf {
            tri,
            bary: c.map(|k| Vec3::from(k.b)),
            area,
            g: g.into(),
            far_first: 0,
            far_len: 0,
        });
        true
    }

    /// Whether a sub-triangle is too coarse for its corners and centroid to be trusted: wider
    /// than a mean free path `1 / s_c` of a channel whose reach (`r_max_c`) it enters. Four
    /// values can miss the peak of a kernel much narrower than the triangle (P inside a coarse
    /// mesh's triangle, a fast blue channel); below that width the kernel is smooth over it.
    #[inline(always)]
    fn too_coarse(&self, c: Corners, h: f32) -> bool {
        let s = Vec3A::from(self.kernel.s);
        if (s * h).cmple(Vec3A::splat(COARSE)).all() {
            return false;
        }
        // Nearest the sub-triangle can come to P: from its first corner, less its width.
        let near = ((c[0].x - self.p).length() - h).max(0.0);
        ((s * h).cmpgt(Vec3A::splat(COARSE)) & (s * near).cmplt(Vec3A::splat(KERNEL_Y_MAX))).any()
    }

    /// The rule's decision for the sub-triangle `c` of area `area` and longest edge `h` at split
    /// depth `depth`, whose centroid value is `fc` (module comment); shared by the recursive rule
    /// and the breadth-first one ([`lanes`]).
    #[inline(always)]
    fn decide(&mut self, c: Corners, fc: Vec3A, area: f32, h: f32, depth: u32) -> Step {
        let fv = (c[0].f + c[1].f + c[2].f) * (1.0 / 3.0);
        // Degree 2: the centroid rule's error is a quarter of (vertex rule - centroid rule) on a
        // quadratic, so this combination is exact for quadratics; that quarter estimates the
        // error left.
        let q = (fc * 0.75 + fv * 0.25) * area;
        let err = (fv - fc).abs() * (0.25 * area);
        let crossing = {
            let side = |k: &Corner| self.n.dot(k.n) > 0.0;
            side(c[0]) != side(c[1]) || side(c[1]) != side(c[2])
        };
        let done = if crossing {
            // The error estimate never settles across the jump; what bounds the error is the
            // integrand's size there (see CROSSING_LEVEL).
            let fmax = c[0].f.max(c[1].f).max(c[2].f).max(fc);
            depth >= self.crossing_depth || fmax.cmple(self.crossing_level).all()
        } else {
            let coarse = self.too_coarse(c, h);
            if depth >= self.max_depth && coarse {
                // A kernel narrower than the deepest split resolves: the point's mass is left to
                // the caller (module comment).
                self.unresolved = true;
            }
            depth >= self.max_depth || (err.cmple(self.tol * area).all() && !coarse)
        };
        if !done {
            Step::Split
        } else if crossing {
            Step::Cut
        } else {
            Step::Done(q)
        }
    }

    /// The integral over the sub-triangle `c` of area `area` and longest edge `h` (module
    /// comment), depth first.
    fn integrate(&mut self, c: [Corner; 3], ng: Vec3A, area: f32, h: f32, depth: u32) -> Vec3A {
        let (fc, gc) = self.at(
            (c[0].x + c[1].x + c[2].x) * (1.0 / 3.0),
            c[0].n + c[1].n + c[2].n,
            ng,
        );
        let r = c.each_ref();
        match self.decide(r, fc, area, h, depth) {
            Step::Done(q) => {
                self.leaf(self.tri, r, gc, area);
                return q;
            }
            Step::Cut => {
                self.leaf(self.tri, r, gc, area);
                let cut = Cut::new(self.n, r, area);
                let at = cut.points.map(|(x, n)| self.facing_limit(x, n, ng));
                return cut.value(r, &at);
            }
            Step::Split => {}
        }
        let [m01, m12, m20] = midpoints(r).map(|(x, n, b)| self.corner(x, n, b, ng));
        // Splitting at the midpoints halves every edge.
        let (quarter, half) = (area * 0.25, h * 0.5);
        let d = depth + 1;
        self.integrate([c[0], m01, m20], ng, quarter, half, d)
            + self.integrate([m01, c[1], m12], ng, quarter, half, d)
            + self.integrate([m20, m12, c[2]], ng, quarter, half, d)
            + self.integrate([m01, m12, m20], ng, quarter, half, d)
    }
}

/// The facing part of a sub-triangle the domain's edge crosses, as one or two triangles, for
/// the degree-2 rule over it alone ([`CROSSING_LEVEL`]). `N . n` is linear over the
/// sub-triangle before normalising, so the edge is a straight line through it, cutting the two
/// sides it crosses where `N . n` is 0: the facing part is the triangle of the corner alone on
/// the facing side, or the quadrilateral of the two there (split along a diagonal). The
/// integrand is smooth over it, with its limit from inside on the edge.
///
/// `points` are where the rule needs new values: the two cuts, and the centroid of each
/// triangle (the second unused for a triangle alone, but evaluated so the count is fixed).
struct Cut {
    points: [(Vec3A, Vec3A); 4],
    /// The corner alone on its side, and whether it is the facing one.
    lone: usize,
    facing_lone: bool,
    /// The areas of the two triangles (the second 0 for a triangle alone).
    areas: [f32; 2],
}

impl Cut {
    fn new(n: Vec3A, c: Corners, area: f32) -> Cut {
        let d = c.map(|k| n.dot(k.n));
        let inside = d.map(|v| v > 0.0);
        let count = inside.iter().filter(|&&i| i).count();
        let lone = (0..3).find(|&i| inside[i] == (count == 1)).unwrap_or(0);
        let (j, k) = ((lone + 1) % 3, (lone + 2) % 3);
        // Side lone -> m meets the edge at fraction t of its length from the lone corner. A
        // caller's sign test can disagree with this one by a rounding where a corner's `N . n`
        // is 0: all three facing is then the whole triangle (t = 1 from corner 0), none of them
        // nothing.
        let cut = |m: usize| {
            let t = match count {
                3 => 1.0,
                0 => 0.0,
                _ => (d[lone] / (d[lone] - d[m])).clamp(0.0, 1.0),
            };
            let t = if t.is_finite() { t } else { 0.5 };
            (
                c[lone].x + (c[m].x - c[lone].x) * t,
                c[lone].n + (c[m].n - c[lone].n) * t,
                t,
            )
        };
        let (xj, nj, tj) = cut(j);
        let (xk, nk, tk) = cut(k);
        let third = 1.0 / 3.0;
        if count == 0 {
            return Cut {
                points: [(c[0].x, c[0].n); 4],
                lone,
                facing_lone: true,
                areas: [0.0; 2],
            };
        }
        if count == 1 || count == 3 {
            // The lone corner's triangle (lone, cut j, cut k): a fraction tj tk of the area.
            let centroid = ((c[lone].x + xj + xk) * third, c[lone].n + nj + nk);
            Cut {
                points: [(xj, nj), (xk, nk), centroid, centroid],
                lone,
                facing_lone: true,
                areas: [area * tj * tk, 0.0],
            }
        } else {
            // The quadrilateral j, k, cut k, cut j: triangle (j, k, cut k) holds 1 - tk of the
            // area, (j, cut k, cut j) tk (1 - tj).
            let a = ((c[j].x + c[k].x + xk) * third, c[j].n + c[k].n + nk);
            let b = ((c[j].x + xk + xj) * third, c[j].n + nk + nj);
            Cut {
                points: [(xj, nj), (xk, nk), a, b],
                lone,
                facing_lone: false,
                areas: [area * (1.0 - tk), area * tk * (1.0 - tj)],
            }
        }
    }

    /// The rule's value from the integrand at `points` (`at`, in their order; the limit from
    /// inside) and at the facing corners (`c[..].f`).
    fn value(&self, c: Corners, at: &[Vec3A; 4]) -> Vec3A {
        let (j, k) = ((self.lone + 1) % 3, (self.lone + 2) % 3);
        let rule = |centroid: Vec3A, corners: Vec3A, area: f32| {
            (centroid * 0.75 + corners * (0.25 / 3.0)) * area
        };
        let [fj, fk, fa, fb] = *at;
        if self.facing_lone {
            rule(fa, c[self.lone].f + fj + fk, self.areas[0])
        } else {
            rule(fa, c[j].f + c[k].f + fk, self.areas[0])
                + rule(fb, c[j].f + fk + fj, self.areas[1])
        }
    }
}

/// The edge midpoints 01, 12, 20 of a sub-triangle: position, un-normalised normal and
/// barycentrics, each the mean of its edge's ends (all three are linear over the triangle).
#[inline(always)]
fn midpoints(c: Corners) -> [(Vec3A, Vec3A, Vec3A); 3] {
    let mid = |a: &Corner, b: &Corner| ((a.x + b.x) * 0.5, (a.n + b.n) * 0.5, (a.b + b.b) * 0.5);
    [mid(c[0], c[1]), mid(c[1], c[2]), mid(c[2], c[0])]
}

/// The deepest split below a mesh triangle that the domain's edge (`N . Nx = 0`) crosses. There
/// the error estimate does not settle (the integrand jumps); a crossed sub-triangle that is done
/// is integrated over its facing part alone ([`CROSSING_LEVEL`]).
pub const CROSSING_DEPTH: u32 = 3;

/// A sub-triangle the domain's edge crosses is split only where the integrand reaches this
/// fraction of `R_c(0)`; where it is done, the rule cuts it at the edge (`Cut`) and integrates
/// the facing part alone, so what is left is the smooth part's error, which the split near P
/// bounds.
///
/// Why the cut: rules over the whole sub-triangle carry the jump, and a scanned head's noisy
/// normals make some 700 crossed triangles a point. Measured on LeePerrySmith (251 points,
/// against a reference at tolerance 1e-5, 7 splits, every crossed triangle split 6 deep): with
/// the whole sub-triangle's degree-2 value, the red mass was off by 1.2e-3 rms, 0.8% at worst;
/// cut at the edge, 3.0e-5 rms (worst 1.7e-4), green 3.4e-5, blue 5.2e-5, the same at 0.1 and
/// 0.3 (20% fewer evaluations at 0.3); with no split at all (1.0), blue worsens to 1.5e-4.
/// Earlier measurements (against a reference that shared the whole-triangle rule) could not see
/// the jump's error.
pub const CROSSING_LEVEL: f32 = 0.3;

/// A sub-triangle wider than this many mean free paths of a channel it reaches is split whatever
/// its error estimate says ([`Integrand::too_coarse`]).
const COARSE: f32 = 4.0;

/// What the quadrature needs of each mesh triangle, computed once per pass (a triangle is
/// integrated for thousands of points): its vertices, area, longest edge and geometric normal;
/// area 0 for a triangle outside the domain (not skin, no uv chart, or degenerate).
pub struct MassMesh {
    tris: Vec<MassTriangle>,
    /// Every BVH subtree, indexed as [`Tracer::subtree_slots`].
    subtrees: Vec<Subtree>,
    /// The far-field rule's midpoints, three per slot.
    mids: Midpoints,
    /// The mesh's vertex count (the plain rule's memo holds one value a vertex).
    vertices: usize,
}

/// A BVH subtree as the far-field rule sees it ([`FarField`]), over its triangles in the domain
/// (area > 0 in the table).
#[derive(Clone, Copy, Debug, Default)]
pub struct Subtree {
    /// The centre of its corners' bounding box.
    c: Vec3A,
    /// Greatest distance of a corner from `c`.
    rho: f32,
    /// Its longest triangle edge.
    h: f32,
    /// The axis of its vertex normals' cone, and the least cosine between it and a normal.
    axis: Vec3A,
    cos_cone: f32,
    /// Its triangles' area; 0: none in the domain.
    pub area: f32,
    /// Its slots in the table.
    pub first: u32,
    pub end: u32,
}

impl Subtree {
    fn of(tris: &[MassTriangle], first: u32, end: u32) -> Subtree {
        let run = &tris[first as usize..end as usize];
        let inside = || run.iter().filter(|t| t.area > 0.0);
        let area: f64 = inside().map(|t| t.area as f64).sum();
        // Also catches a NaN area.
        if area.is_nan() || area <= 0.0 {
            return Subtree::default();
        }
        let (lo, hi) = inside()
            .flat_map(|t| t.x)
            .fold((Vec3A::INFINITY, Vec3A::NEG_INFINITY), |(lo, hi), x| {
                (lo.min(x), hi.max(x))
            });
        let c = (lo + hi) * 0.5;
        let rho = inside()
            .flat_map(|t| t.x)
            .fold(0.0f32, |r, x| r.max(x.distance(c)));
        // The cone's axis: the mean of the unit vertex normals (a bound, not the tightest).
        let unit = |n: Vec3A| n.normalize_or_zero();
        let axis = unit(inside().flat_map(|t| t.n).map(unit).sum::<Vec3A>());
        let cos_cone = inside()
            .flat_map(|t| t.n)
            .map(|n| axis.dot(unit(n)))
            .fold(1.0f32, f32::min);
        Subtree {
            c,
            // Rounding: the corners lie within it.
            rho: rho * (1.0 + 1e-6),
            h: inside().fold(0.0f32, |h, t| h.max(t.h)),
            axis,
            cos_cone: if axis == Vec3A::ZERO {
                -1.0
            } else {
                cos_cone - 1e-6
            },
            area: area as f32,
            first,
            end,
        }
    }
}

/// The far-field rule's evaluation points ([`FarField`]): the three edge midpoints of each
/// triangle of the table (the BVH slots in the domain, in slot order, so that a subtree's are one
/// run), struct of arrays with a triangle a lane: `x[e][axis][t]` is midpoint `e` (01, 12, 20)
/// of table triangle `t`, whose three evaluations are then three vectors of the same lanes, and
/// its weight a third of its area. Each midpoint carries its interpolated normal (the mean of
/// its edge's two, or the geometric normal where that vanishes). Every array has a chunk's
/// entries of padding at the end (unit normals), so that a chunk of lanes always loads whole.
#[derive(Default)]
pub struct Midpoints {
    pub x: [[Vec<f32>; 3]; 3],
    pub n: [[Vec<f32>; 3]; 3],
    /// A third of the triangle's area.
    pub w: Vec<f32>,
    /// `start[i]`: the table triangle of slot `i`, or of the next slot in the domain
    /// (`slots + 1` entries; a slot outside the domain has none).
    pub start: Vec<u32>,
    /// Per triangle of the table, its corners' normals, `corner_n[3 corner + axis]`: where the
    /// domain's edge crosses it, the sweep leaves it to be cut there ([`CROSSING_LEVEL`]).
    pub corner_n: [Vec<f32>; 9],
    /// Per triangle of the table, its geometric normal by axis: what an evaluation falls back
    /// on where an interpolated normal vanishes, for the crossed triangles' cuts.
    pub ng: [Vec<f32>; 3],
    /// Per triangle of the table, its slot, its mesh triangle and its area.
    pub slot: Vec<u32>,
    pub tri: Vec<u32>,
    pub area: Vec<f32>,
}

#[derive(Clone, Copy)]
struct MassTriangle {
    /// Its mesh triangle and vertices.
    tri: u32,
    v: [u32; 3],
    area: f32,
    h: f32,
    ng: Vec3A,
    /// Its corners' positions and normals, here so that a point's sweep over the ball reads
    /// them in runs rather than gathering them from the mesh.
    x: [Vec3A; 3],
    n: [Vec3A; 3],
}

impl MassMesh {
    /// The table in the tracer's BVH slot order ([`Tracer::slots_in_ball`]); an unused slot is
    /// an entry of area 0.
    pub fn new(mesh: &Mesh, layout: &UvLayout, face_normals: &[Vec3], tracer: &Tracer) -> MassMesh {
        let tris = tracer
            .slot_triangles()
            .iter()
            .map(|&id| {
                let t = id as usize;
                if t >= mesh.triangles.len() {
                    return MassTriangle {
                        tri: 0,
                        v: [0; 3],
                        area: 0.0,
                        h: 0.0,
                        ng: Vec3A::ZERO,
                        x: [Vec3A::ZERO; 3],
                        n: [Vec3A::ZERO; 3],
                    };
                }
                let [a, b, c] = mesh.triangle_positions(t);
                let eligible = mesh.is_skin_triangle(t) && layout.tri_chart[t] != NO_CHART;
                let area = 0.5 * (b - a).cross(c - a).length();
                let h = (b - a).length().max((c - b).length()).max((a - c).length());
                let v = mesh.triangles[t];
                MassTriangle {
                    tri: id,
                    v,
                    area: if eligible && area > 0.0 { area } else { 0.0 },
                    h,
                    ng: face_normals[t].into(),
                    x: v.map(|v| mesh.positions[v as usize].into()),
                    n: v.map(|v| mesh.normals[v as usize].into()),
                }
            })
            .collect::<Vec<_>>();
        let subtrees = tracer
            .subtree_slots()
            .iter()
            .map(|&(first, end)| {
                let end = end.min(tris.len() as u32);
                if end > first {
                    Subtree::of(&tris, first, end)
                } else {
                    Subtree::default()
                }
            })
            .collect();
        let mut mids = Midpoints::default();
        for (slot, t) in tris.iter().enumerate() {
            mids.start.push(mids.w.len() as u32);
            if t.area <= 0.0 {
                continue;
            }
            mids.slot.push(slot as u32);
            mids.tri.push(t.tri);
            mids.area.push(t.area);
            mids.w.push(t.area / 3.0);
            for (i, v) in mids.corner_n.iter_mut().enumerate() {
                v.push(t.n[i / 3][i % 3]);
            }
            for (a, v) in mids.ng.iter_mut().enumerate() {
                v.push(t.ng[a]);
            }
            for (e, (a, b)) in [(0, 1), (1, 2), (2, 0)].into_iter().enumerate() {
                let x = (t.x[a] + t.x[b]) * 0.5;
                let n = (t.n[a] + t.n[b]) * 0.5;
                let n = if n.try_normalize().is_some() { n } else { t.ng };
                for k in 0..3 {
                    mids.x[e][k].push(x[k]);
                    mids.n[e][k].push(n[k]);
                }
            }
        }
        mids.start.push(mids.w.len() as u32);
        // A chunk of lanes may always load whole from where it starts: padding with unit
        // normals (+z), so that its lanes compute finite values for weight 0.
        let pad = |v: &mut Vec<f32>, value: f32| v.extend([value; lanes::W]);
        for (a, v) in mids.ng.iter_mut().enumerate() {
            pad(v, if a == 2 { 1.0 } else { 0.0 });
        }
        for e in 0..3 {
            for a in 0..3 {
                pad(&mut mids.x[e][a], 0.0);
                pad(&mut mids.n[e][a], if a == 2 { 1.0 } else { 0.0 });
                pad(
                    &mut mids.corner_n[3 * e + a],
                    if a == 2 { 1.0 } else { 0.0 },
                );
            }
        }
        pad(&mut mids.w, 0.0);
        MassMesh {
            tris,
            subtrees,
            mids,
            vertices: mesh.positions.len(),
        }
    }

    /// How many subtrees there are (every child of every BVH node, [`Tracer::subtree_slots`]).
    pub fn subtree_count(&self) -> usize {
        self.subtrees.len()
    }

    /// Subtree `i` ([`Tracer::subtree_slots`]).
    pub fn subtree(&self, i: u32) -> &Subtree {
        &self.subtrees[i as usize]
    }
}

/// `m_c(P)` per channel (module comment) for the point `p` with normal `n`; `None` where a
/// channel's kernel is narrower than [`MAX_DEPTH`] splits of a triangle near P resolve (a mean
/// free path below 1/128 of a triangle: extreme attenuations, or a far too coarse mesh), which
/// the pass then estimates with probes. With `leaves`, the partition's sub-triangles are
/// appended there with their proposal masses (module comment), resolved or not.
///
/// Breadth first, sixteen evaluations at a time (module `mass::lanes`);
/// [`front_mass_quadrature_plain`] is the same rule depth first, one evaluation at a time, which
/// it is tested against.
#[allow(clippy::too_many_arguments)]
pub fn front_mass_quadrature(
    mm: &MassMesh,
    tracer: &Tracer,
    kernel: &KernelProfile,
    p: Vec3,
    n: Vec3,
    rule: MassRule,
    scratch: &mut MassScratch,
    stats: &mut MassStats,
    leaves: Option<&mut Partition>,
) -> Option<Vec3> {
    let mut slots = std::mem::take(&mut scratch.slots);
    slots.clear();
    let f = Integrand::new(kernel, p, n, rule, leaves);
    tracer.ball_items(p, kernel.r_max, |i| f.whole(mm, i), &mut slots);
    let r = lanes::quadrature(f, mm, &slots, scratch, stats);
    scratch.slots = slots;
    r
}

/// [`front_mass_quadrature`] depth first, one evaluation at a time: the plain form of the rule,
/// the reference the breadth-first one is tested against (leaves in another order, the same
/// partition).
#[allow(clippy::too_many_arguments)]
pub fn front_mass_quadrature_plain(
    mm: &MassMesh,
    tracer: &Tracer,
    kernel: &KernelProfile,
    p: Vec3,
    n: Vec3,
    rule: MassRule,
    scratch: &mut MassScratch,
    stats: &mut MassStats,
    leaves: Option<&mut Partition>,
) -> Option<Vec3> {
    let MassScratch {
        slots,
        at_vertex,
        stamp,
        current,
        bfs,
    } = scratch;
    slots.clear();
    new_stamp(stamp, at_vertex, current, mm.vertices);
    let record = leaves.is_some();
    let mut f = Integrand::new(kernel, p, n, rule, leaves);
    tracer.ball_items(p, kernel.r_max, |i| f.whole(mm, i), slots);
    let n = f.n;
    let k = lanes::Consts::new(&f);
    bfs.crossed.clear();
    // In double: some 4 000 triangles' values, whose f32 sum would depend on its order to 1e-5.
    let mut sum = DVec3::ZERO;
    for &slot in slots.iter() {
        if slot & SUBTREE != 0 {
            let (q, _) = lanes::subtree(&mut f, &k, mm, slot & !SUBTREE, bfs);
            sum += Vec3::from(q).as_dvec3();
            stats.subtrees += 1;
            continue;
        }
        let tri = &mm.tris[slot as usize];
        let Some(away) = tri.reached(n, record) else {
            continue;
        };
        let t = tri.tri;
        f.tri = t;
        let mut c = [Corner::ZERO; 3];
        for k in 0..3 {
            let v = tri.v[k] as usize;
            let (x, nv) = (tri.x[k], tri.n[k]);
            if stamp[v] != *current {
                stamp[v] = *current;
                at_vertex[v] = f.at(x, nv, tri.ng);
            }
            let (fv, gv) = at_vertex[v];
            c[k] = Corner {
                x,
                n: nv,
                b: UNIT_BARY[k],
                f: fv,
                g: gv,
            };
        }
        if away {
            // Only the proposal's margin reaches it: one leaf, never split (nothing to integrate).
            let (_, gc) = f.at(
                (c[0].x + c[1].x + c[2].x) * (1.0 / 3.0),
                c[0].n + c[1].n + c[2].n,
                tri.ng,
            );
            f.leaf(t, c.each_ref(), gc, tri.area);
            continue;
        }
        sum += Vec3::from(f.integrate(c, tri.ng, tri.area, tri.h, 0)).as_dvec3();
        stats.triangles += 1;
    }
    sum += lanes::cut_crossed(&mut f, &k, mm, bfs);
    stats.evaluations += f.evaluations;
    if f.unresolved {
        stats.unresolved += 1;
        return None;
    }
    Some(sum.as_vec3())
}

/// The corners' barycentrics in their own triangle.
const UNIT_BARY: [Vec3A; 3] = [Vec3A::X, Vec3A::Y, Vec3A::Z];

impl Corner {
    const ZERO: Corner = Corner {
        x: Vec3A::ZERO,
        n: Vec3A::ZERO,
        b: Vec3A::ZERO,
        f: Vec3A::ZERO,
        g: Vec3A::ZERO,
    };
}

/// Start a new point in the per-vertex memo: a fresh stamp (sized to the mesh on first use).
fn new_stamp(
    stamp: &mut Vec<u32>,
    at_vertex: &mut Vec<(Vec3A, Vec3A)>,
    current: &mut u32,
    nv: usize,
) {
    if stamp.len() != nv {
        *stamp = vec![0; nv];
        *at_vertex = vec![(Vec3A::ZERO, Vec3A::ZERO); nv];
        *current = 0;
    }
    *current = current.wrapping_add(1);
    if *current == 0 {
        stamp.iter_mut().for_each(|s| *s = 0);
        *current = 1;
    }
}

impl MassTriangle {
    /// Whether the point's integrand or proposal reaches this triangle at all: `None` if not
    /// (outside the domain, or all three corners facing away from P, by the facing margin when
    /// leaves are recorded), else whether it faces away (only the proposal's margin reaches it).
    ///
    /// `N . Nx` is linear in barycentrics before Nx is normalised: a triangle whose three corners
    /// face away from P faces away everywhere and adds nothing. Normalising makes a negative
    /// `N . Nx` more negative (|Nx| <= 1 before), so one whose corners all face away by the
    /// facing margin has no point inside the proposal's domain either.
    #[inline(always)]
    fn reached(&self, n: Vec3A, record: bool) -> Option<bool> {
        if self.area == 0.0 {
            return None;
        }
        let side = self.n.map(|m| n.dot(m));
        let away = side.iter().all(|&d| d <= 0.0);
        if away && (!record || side.iter().all(|&d| d <= -FACING_MARGIN)) {
            return None;
        }
        Some(away)
    }
}

impl<'a> Integrand<'a> {
    fn new(
        kernel: &'a KernelProfile,
        p: Vec3,
        n: Vec3,
        rule: MassRule,
        leaves: Option<&'a mut Partition>,
    ) -> Integrand<'a> {
        Integrand {
            p: p.into(),
            n: n.into(),
            kernel,
            r_max2: kernel.r_max * kernel.r_max * (1.0 + 1e-5),
            tol: kernel.eval_a(0.0) * rule.tolerance,
            max_depth: rule.max_depth,
            crossing_level: kernel.eval_a(0.0) * rule.crossing_level,
            crossing_depth: rule.crossing_depth,
            evaluations: 0,
            unresolved: false,
            leaves,
            tri: 0,
            far_near: rule
                .far_field
                .map_or(f32::INFINITY, |r| r.near / kernel.s.min_element()),
            far_rho: rule
                .far_field
                .map_or(0.0, |r| r.rho / kernel.s.min_element()),
            far_h: rule.far_field.map_or(0.0, |r| r.h / kernel.s.min_element()),
        }
    }
}

/// `m_c` of every point in `points`, with the default rule: a tracer and triangle table built
/// for the call. For tests and tools; the pass shares its own tracer.
pub fn front_masses(
    mesh: &Mesh,
    layout: &UvLayout,
    points: &[crate::ShadingPoint],
    kernel: &KernelProfile,
) -> Vec<Option<Vec3>> {
    use rayon::prelude::*;
    let tracer = Tracer::new(mesh);
    let mm = MassMesh::new(mesh, layout, &crate::face_normals(mesh), &tracer);
    points
        .par_iter()
        .map_init(
            || (MassScratch::default(), MassStats::default()),
            |(scratch, stats), sp| {
                front_mass_quadrature(
                    &mm,
                    &tracer,
                    kernel,
                    sp.p,
                    sp.n,
                    MassRule::DEFAULT,
                    scratch,
                    stats,
                    None,
                )
            },
        )
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use skin_core::model::front_scatter_sample;

    /// The integrand is what a front sample weighs with E = 1 and unit density, at random points
    /// and normals (facing P or not, at P itself): the frame's formula, to f32 rounding.
    #[test]
    fn integrand_is_a_front_sample_with_unit_light() {
        let kernel = KernelProfile::new(Vec3::new(2.0, 5.0, 11.0));
        let (p, n) = (
            Vec3::new(0.1, -0.2, 0.3),
            Vec3::new(0.2, 0.1, 1.0).normalize(),
        );
        let mut f = Integrand {
            p: p.into(),
            n: n.into(),
            kernel: &kernel,
            r_max2: kernel.r_max * kernel.r_max,
            tol: Vec3A::ZERO,
            max_depth: 0,
            crossing_level: Vec3A::ZERO,
            crossing_depth: 0,
            evaluations: 0,
            unresolved: false,
            leaves: None,
            tri: 0,
            far_near: f32::INFINITY,
            far_rho: 0.0,
            far_h: 0.0,
        };
        let mut state = 0x2545_f491_u32;
        let mut u = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state as f32 / u32::MAX as f32 * 2.0 - 1.0
        };
        let mut nonzero = 0;
        for i in 0..2000 {
            let x = if i == 0 {
                p
            } else {
                p + Vec3::new(u(), u(), u()) * 1.5
            };
            let raw = Vec3::new(u(), u(), u()) + n * 0.7;
            let want = front_scatter_sample(p, n, x, raw.normalize(), Vec3::ONE, &kernel, 1.0);
            let want = if p.distance_squared(x) > f.r_max2 {
                Vec3::ZERO
            } else {
                want
            };
            let got = Vec3::from(f.at(x.into(), raw.into(), Vec3A::Z).0);
            assert!(
                (got - want).abs().max_element() <= 1e-5 * want.max_element().max(1e-3),
                "at {x}: {got} against {want}"
            );
            nonzero += (want.max_element() > 0.0) as u32;
        }
        assert!(nonzero > 500, "{nonzero}");
    }
}
