//! The front mass quadrature breadth first, its integrand sixteen evaluations at a time.
//!
//! The depth-first rule ([`super::front_mass_quadrature_plain`]) evaluates one point, decides,
//! and recurses: some 14 000 scalar evaluations a point on LeePerrySmith, each a normalisation,
//! two square roots and three `exp`, were most of the pre-pass. Here the ball's triangles go in
//! blocks of [`BLOCK`] (in the ball query's order, so a block is a patch of the surface): the
//! first level takes the block's triangles whole in lanes, corners, centroid and decision
//! ([`first_level`]), and most are done there; the rest go on level by level, every
//! sub-triangle's centroid, the decisions (the same [`Integrand::decide`]), and the midpoints of
//! those that split, each batch in lanes of [`W`] with plain loops the compiler vectorises (an
//! AVX-512 and an AVX2 copy, each where the CPU has it). The evaluation points and the
//! decisions are the plain rule's, so the partition and the leaves are the same; only the order
//! of the sum (and of the leaves, level by level within a block) differs.

use super::{
    midpoints, Corner, Cut, Integrand, Leaf, MassMesh, MassScratch, MassStats, Midpoints, Step,
    COARSE, PROPOSAL_CA_FLOOR, SUBTREE, UNIT_BARY,
};
use crate::sampler::FACING_MARGIN;
use glam::{DVec3, Vec3, Vec3A};
use skin_core::fastmath::exp1;
use skin_core::kernel::KERNEL_Y_MAX;
use skin_core::widest_simd_fn;
use std::ops::Range;

/// Lanes of one batch of evaluations: sixteen, one AVX-512 register of `f32` (the same in every
/// copy, so that the quadrature does not depend on the CPU). On LeePerrySmith at K = 1024 (six
/// alternating runs) the quadrature took 1.31 s with eight lanes and 1.13 s with sixteen in the
/// AVX-512 copy, 1.40 and 1.41 s in the AVX2 one.
pub const W: usize = 16;

/// Triangles of the ball per block: enough sub-triangles at every level to fill the lanes,
/// few enough that a block's pieces stay in the first cache levels.
const BLOCK: usize = 128;

/// A sub-triangle waiting for its centroid: its corners (indices into the point's corner pool,
/// [`Scratch::pool`], so that a split writes three new corners, not twelve), area and longest
/// edge, its triangle's slot in the [`MassMesh`]; `away` if only the proposal's margin reaches it (one leaf, no split).
#[derive(Clone, Copy)]
struct Piece {
    c: [u32; 3],
    area: f32,
    h: f32,
    slot: u32,
    /// Its mesh triangle's place among the block's (the leaves are put back in that order).
    root: u32,
    away: bool,
}

/// A point to evaluate: position, un-normalised normal, and the geometric normal it falls back
/// to where that normal vanishes.
#[derive(Clone, Copy)]
struct EvalPoint {
    x: Vec3A,
    n: Vec3A,
    ng: Vec3A,
}

/// The breadth-first rule's buffers, reused point after point.
#[derive(Default)]
pub struct Scratch {
    /// Every corner of the point's sub-triangles: each mesh triangle's three (barycentrics are
    /// per triangle), then the midpoints of each split.
    pool: Vec<Corner>,
    /// The block's triangles, for the first level.
    first: Vec<First>,
    /// Triangles the first level's lanes have done, over every point (for tests).
    lane_done: u64,
    cur: Vec<Piece>,
    next: Vec<Piece>,
    pts: Vec<EvalPoint>,
    vals: Vec<(Vec3A, Vec3A)>,
    split: Vec<u32>,
    /// The level's crossed sub-triangles done ([`Cut`], with their corners in the pool) and
    /// the points their facing parts need.
    cuts: Vec<(Cut, [u32; 3])>,
    cut_pts: Vec<EvalPoint>,
    /// The crossed triangles the far-field sweep leaves to [`cut_crossed`], as places in the
    /// far-field table ([`Midpoints`]).
    pub(super) crossed: Vec<u32>,
    /// The block's leaves' roots, and a buffer to reorder them by it.
    leaf_root: Vec<u32>,
    leaf_buf: Vec<Leaf>,
    root_start: Vec<u32>,
}

/// The integrand's constants, by channel, for the lanes.
pub(super) struct Consts {
    p: [f32; 3],
    n: [f32; 3],
    r_max2: f32,
    /// `N . Nx` must exceed this: 0, or minus the facing margin when leaves are recorded.
    lo: f32,
    record: bool,
    norm: [f32; 3],
    s: [f32; 3],
    r_max_c: [f32; 3],
}

impl Consts {
    /// `N . (x, y, z)`, summed in one fixed order: the sweep's side test of a corner and the
    /// lane cut's fractions along its sides must agree exactly on which corners face P.
    #[inline(always)]
    fn n_dot(&self, x: f32, y: f32, z: f32) -> f32 {
        self.n[0] * x + self.n[1] * y + self.n[2] * z
    }

    pub(super) fn new(f: &Integrand) -> Consts {
        let record = f.leaves.is_some();
        Consts {
            p: f.p.to_array(),
            n: f.n.to_array(),
            r_max2: f.r_max2,
            lo: if record { -FACING_MARGIN } else { 0.0 },
            record,
            norm: f.kernel.eval_a(0.0).to_array(),
            s: f.kernel.s.to_array(),
            r_max_c: f.kernel.r_max_c.to_array(),
        }
    }
}

/// The whole quadrature of one point over the ball's triangles `tris` (see
/// [`super::front_mass_quadrature`]).
pub(super) fn quadrature(
    f: Integrand,
    mm: &MassMesh,
    slots: &[u32],
    scratch: &mut MassScratch,
    stats: &mut MassStats,
) -> Option<Vec3> {
    quadrature_with(f, mm, slots, scratch, stats, true)
}

/// [`quadrature`], with its first level in lanes or (`first_in_lanes` false, for the test that
/// the two are the same) every triangle taken through the pieces.
fn quadrature_with(
    mut f: Integrand,
    mm: &MassMesh,
    slots: &[u32],
    scratch: &mut MassScratch,
    stats: &mut MassStats,
    first_in_lanes: bool,
) -> Option<Vec3> {
    let MassScratch { bfs: s, .. } = scratch;
    s.pool.clear();
    s.crossed.clear();
    let record = f.leaves.is_some();
    let k = Consts::new(&f);
    let n = f.n;
    // In double, as the plain rule's.
    let mut sum = DVec3::ZERO;
    for block in slots.chunks(BLOCK) {
        s.cur.clear();
        s.first.clear();
        s.leaf_root.clear();
        let first_leaf = f.leaf_count();
        // The block's items in order: its triangles and the subtrees taken whole, whose leaves
        // the block's are put back in the order of.
        let mut roots = 0u32;
        for &slot in block {
            if slot & SUBTREE != 0 {
                // The far-field rule: the whole subtree at once (super::FarField).
                let (q, recorded) = subtree(&mut f, &k, mm, slot & !SUBTREE, s);
                sum += Vec3::from(q).as_dvec3();
                if recorded {
                    s.leaf_root.push(roots);
                }
                roots += 1;
                stats.subtrees += 1;
                continue;
            }
            let tri = &mm.tris[slot as usize];
            let Some(away) = tri.reached(n, record) else {
                continue;
            };
            stats.triangles += !away as u64;
            s.first.push(First {
                slot,
                root: roots,
                away,
            });
            roots += 1;
        }
        // The first level in lanes; what it leaves (the crossed, the coarse, those that split)
        // goes on as pieces.
        let first = first_level(&mut f, &k, mm, s, first_in_lanes);
        sum += levels(&mut f, &k, mm, s, first);
        if let Some(part) = f.leaves.as_deref_mut() {
            by_root(&mut part.leaves[first_leaf..], roots as usize, s);
        }
    }
    sum += cut_crossed(&mut f, &k, mm, s);
    stats.evaluations += f.evaluations;
    if f.unresolved {
        stats.unresolved += 1;
        return None;
    }
    Some(sum.as_vec3())
}

/// A triangle of the block for the first level: its slot in the [`MassMesh`], its place among
/// the block's items, and whether only the proposal's margin reaches it ([`Piece`]).
#[derive(Clone, Copy)]
struct First {
    slot: u32,
    root: u32,
    away: bool,
}

/// The first level of the rule over the block's triangles (`s.first`), [`W`] at a time: their
/// corners and centroids evaluated in lanes, and the decision for each whole triangle. Most
/// are done there: the value and the leaf made from the lanes, in the block's order, with no
/// pieces, no corner pool and no scalar decision. The others (crossed by the domain's edge, or
/// to be split) go on to [`levels`] as pieces at depth 0, their corners' values pooled; there
/// the scalar rule decides them again and goes on as before. A corner is evaluated for each
/// triangle that reaches it rather than once per vertex: four evaluations a triangle rather
/// than about 1.5, in lanes, which cost less than the per-vertex memo and its gathers did.
///
/// Measured on LeePerrySmith (`mm_per_unit` 18, K = 1024, six alternating runs): 72% of the
/// triangles reached are done here (13% are crossed, 15% split); the quadrature went from 1.08
/// to 1.04 s and the pass from 5.76 to 5.84 M front samples kept a second. Less than hoped: the
/// pieces' bookkeeping was a smaller part of the quadrature than the far-field sweep, the ball
/// query and the crossed triangles, which this leaves as they were.
///
/// The lanes decide as [`Integrand::decide`] at depth 0, operation for operation (`N . n` and
/// lengths as glam's dot sums them, [`Consts::n_dot`]): a triangle is done when no corner is on
/// the other side of the domain's edge, every channel's error estimate is within the
/// tolerance, and [`Integrand::too_coarse`] says no. The values, the leaves, their order and
/// the sum's order are the scalar rule's, so the caches are byte for byte those of the pieces
/// alone (test `lane_first_level_is_the_scalar_rule`).
fn first_level(
    f: &mut Integrand,
    k: &Consts,
    mm: &MassMesh,
    s: &mut Scratch,
    in_lanes: bool,
) -> DVec3 {
    let mut sum = DVec3::ZERO;
    // With no split allowed every triangle is done at once, by rules the lanes do not follow.
    let lanes = in_lanes && f.max_depth > 0;
    let tol = f.tol.to_array();
    let mut out = FirstLanes::default();
    for chunk in s.first.chunks(W) {
        first_lanes(k, &tol, mm, chunk, &mut out);
        f.evaluations += 4 * chunk.len() as u64;
        for (l, t) in chunk.iter().enumerate() {
            let tri = &mm.tris[t.slot as usize];
            let done = lanes && out.done[l];
            if t.away || done {
                if done && !t.away {
                    s.lane_done += 1;
                    sum += DVec3::new(out.q[0][l] as f64, out.q[1][l] as f64, out.q[2][l] as f64);
                }
                if let Some(part) = f.leaves.as_deref_mut() {
                    let g = Vec3::new(out.leaf_g[0][l], out.leaf_g[1][l], out.leaf_g[2][l]);
                    // As `Integrand::leaf`: a leaf with some proposal mass.
                    if g.max_element() > 0.0 {
                        part.leaves.push(Leaf {
                            tri: tri.tri,
                            bary: UNIT_BARY.map(Vec3::from),
                            area: tri.area,
                            g,
                            far_first: 0,
                            far_len: 0,
                        });
                        s.leaf_root.push(t.root);
                    }
                }
                continue;
            }
            let first = s.pool.len() as u32;
            for c in 0..3 {
                let at = |v: &[[[f32; W]; 3]; 4]| Vec3A::new(v[c][0][l], v[c][1][l], v[c][2][l]);
                s.pool.push(Corner {
                    x: tri.x[c],
                    n: tri.n[c],
                    b: UNIT_BARY[c],
                    f: at(&out.f),
                    g: at(&out.g),
                });
            }
            s.cur.push(Piece {
                c: [first, first + 1, first + 2],
                area: tri.area,
                h: tri.h,
                slot: t.slot,
                root: t.root,
                away: false,
            });
        }
    }
    sum
}

/// What [`first_lanes`] computes for a chunk of triangles, a triangle a lane.
struct FirstLanes {
    /// The integrand and the proposal at the corners (0, 1, 2) and the centroid (3), by channel.
    f: [[[f32; W]; 3]; 4],
    g: [[[f32; W]; 3]; 4],
    /// The degree-2 value, and the leaf's proposal mass (`Integrand::leaf`).
    q: [[f32; W]; 3],
    leaf_g: [[f32; W]; 3],
    /// Done at depth 0 (see [`first_level`]).
    done: [bool; W],
}

impl Default for FirstLanes {
    fn default() -> FirstLanes {
        FirstLanes {
            f: [[[0.0; W]; 3]; 4],
            g: [[[0.0; W]; 3]; 4],
            q: [[0.0; W]; 3],
            leaf_g: [[0.0; W]; 3],
            done: [false; W],
        }
    }
}

widest_simd_fn! {
    /// [`first_lanes_body`] in the widest SIMD the CPU has.
    fn first_lanes(
        k: &Consts,
        tol: &[f32; 3],
        mm: &MassMesh,
        chunk: &[First],
        out: &mut FirstLanes,
    ) {
        first_lanes_body(k, tol, mm, chunk, out)
    }
}

/// The first level's lanes over `chunk` (at most [`W`] triangles; unused lanes are finite and
/// dropped): `Integrand::decide`'s arithmetic at depth 0 in the same order, with `tol` its
/// per-channel tolerance (`Integrand::tol`).
#[inline(always)]
fn first_lanes_body(
    k: &Consts,
    tol: &[f32; 3],
    mm: &MassMesh,
    chunk: &[First],
    out: &mut FirstLanes,
) {
    let mut x = [[[0.0f32; W]; 3]; 4];
    let mut n = [[[0.0f32; W]; 3]; 4];
    let mut ng = [[0.0f32; W]; 3];
    let (mut area, mut h) = ([0.0f32; W], [0.0f32; W]);
    for l in 0..W {
        let Some(t) = chunk.get(l) else {
            for corner in n.iter_mut() {
                corner[2][l] = 1.0;
            }
            ng[2][l] = 1.0;
            continue;
        };
        let tri = &mm.tris[t.slot as usize];
        for c in 0..3 {
            for a in 0..3 {
                x[c][a][l] = tri.x[c][a];
                n[c][a][l] = tri.n[c][a];
            }
        }
        for (a, axis) in ng.iter_mut().enumerate() {
            axis[l] = tri.ng[a];
        }
        area[l] = tri.area;
        h[l] = tri.h;
    }
    // The centroid as the pieces make it: the mean of the corners, the sum of their normals.
    for a in 0..3 {
        for l in 0..W {
            x[3][a][l] = (x[0][a][l] + x[1][a][l] + x[2][a][l]) * (1.0 / 3.0);
            n[3][a][l] = n[0][a][l] + n[1][a][l] + n[2][a][l];
        }
    }
    for i in 0..4 {
        (out.f[i], out.g[i]) = at_lanes::<false>(k, &x[i], &n[i], &ng);
    }
    let (f, g) = (&out.f, &out.g);
    for l in 0..W {
        let side = |c: usize| k.n_dot(n[c][0][l], n[c][1][l], n[c][2][l]) > 0.0;
        let crossing = side(0) != side(1) || side(1) != side(2);
        // `Integrand::too_coarse`: the nearest the triangle can come to P, from its first
        // corner less its width (glam's length sums as `n_dot` does).
        let d: [f32; 3] = std::array::from_fn(|a| x[0][a][l] - k.p[a]);
        let near = ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - h[l]).max(0.0);
        let mut settled = !crossing;
        for c in 0..3 {
            let (sh, sn) = (k.s[c] * h[l], k.s[c] * near);
            settled &= !(sh > COARSE && sn < KERNEL_Y_MAX);
            let fv = (f[0][c][l] + f[1][c][l] + f[2][c][l]) * (1.0 / 3.0);
            let fc = f[3][c][l];
            out.q[c][l] = (fc * 0.75 + fv * 0.25) * area[l];
            let err = (fv - fc).abs() * (0.25 * area[l]);
            // Written so that a NaN is not settled (the scalar rule then splits).
            settled &= err <= tol[c] * area[l];
            out.leaf_g[c][l] = (g[3][c][l] * 0.75
                + (g[0][c][l] + g[1][c][l] + g[2][c][l]) * (0.25 / 3.0))
                * area[l];
        }
        out.done[l] = settled;
    }
}

/// The rule over one block's pieces (`s.cur`), level by level until none is left to split,
/// its sum continuing `first`'s: the first level's, the lanes' ([`first_level`]).
fn levels(f: &mut Integrand, k: &Consts, mm: &MassMesh, s: &mut Scratch, first: DVec3) -> DVec3 {
    let mut sum = first;
    let mut depth = 0;
    while !s.cur.is_empty() {
        s.pts.clear();
        let pool = &s.pool;
        s.pts.extend(s.cur.iter().map(|p| {
            let [a, b, c] = p.c.map(|i| &pool[i as usize]);
            EvalPoint {
                x: (a.x + b.x + c.x) * (1.0 / 3.0),
                n: a.n + b.n + c.n,
                ng: mm.tris[p.slot as usize].ng,
            }
        }));
        evaluate::<false>(k, &s.pts, &mut s.vals);
        f.evaluations += s.pts.len() as u64;
        // The decisions; a split's three midpoints are pooled now and evaluated together after.
        s.pts.clear();
        s.split.clear();
        s.next.clear();
        let first_mid = s.pool.len();
        for (i, p) in s.cur.iter().enumerate() {
            let (fc, gc) = s.vals[i];
            let c = p.c.map(|i| &s.pool[i as usize]);
            let tri = &mm.tris[p.slot as usize];
            let leaf = |f: &mut Integrand, root: &mut Vec<u32>| {
                if f.leaf(tri.tri, c, gc, p.area) {
                    root.push(p.root);
                }
            };
            if p.away {
                leaf(f, &mut s.leaf_root);
                continue;
            }
            match f.decide(c, fc, p.area, p.h, depth) {
                Step::Done(q) => {
                    sum += Vec3::from(q).as_dvec3();
                    leaf(f, &mut s.leaf_root);
                }
                Step::Cut => {
                    leaf(f, &mut s.leaf_root);
                    // Its facing part's new points are evaluated with the level's other cuts.
                    let cut = Cut::new(f.n, c, p.area);
                    let ng = tri.ng;
                    s.cut_pts
                        .extend(cut.points.iter().map(|&(x, n)| EvalPoint { x, n, ng }));
                    s.cuts.push((cut, p.c));
                }
                Step::Split => {
                    s.split.push(i as u32);
                    let ng = tri.ng;
                    for (x, n, b) in midpoints(c) {
                        s.pts.push(EvalPoint { x, n, ng });
                        s.pool.push(Corner {
                            x,
                            n,
                            b,
                            ..Corner::ZERO
                        });
                    }
                }
            }
        }
        add_cuts(f, k, s, &mut sum);
        evaluate::<false>(k, &s.pts, &mut s.vals);
        f.evaluations += s.pts.len() as u64;
        for (corner, &(fm, gm)) in s.pool[first_mid..].iter_mut().zip(&s.vals) {
            corner.f = fm;
            corner.g = gm;
        }
        for (j, &i) in s.split.iter().enumerate() {
            let p = s.cur[i as usize];
            let [c0, c1, c2] = p.c;
            let m = (first_mid + 3 * j) as u32;
            let (m01, m12, m20) = (m, m + 1, m + 2);
            // The children as `super::children` orders them; splitting at the midpoints halves
            // every edge.
            for c in [
                [c0, m01, m20],
                [m01, c1, m12],
                [m20, m12, c2],
                [m01, m12, m20],
            ] {
                s.next.push(Piece {
                    c,
                    area: p.area * 0.25,
                    h: p.h * 0.5,
                    ..p
                });
            }
        }
        std::mem::swap(&mut s.cur, &mut s.next);
        depth += 1;
    }
    sum
}

/// Put a block's leaves (made level by level) in the order of their mesh triangles in the block,
/// each triangle's coarser leaves first: a counting sort by `s.leaf_root`. The area sampler's
/// draws are stratified along the leaves' order, so it should walk the surface: level by level
/// it jumps across the block at every level, and the LeePerrySmith frame's front error at
/// K = 512 was 0.0230 that way, against 0.0219 in the plain rule's depth-first order.
fn by_root(leaves: &mut [Leaf], roots: usize, s: &mut Scratch) {
    debug_assert_eq!(leaves.len(), s.leaf_root.len());
    s.root_start.clear();
    s.root_start.resize(roots + 1, 0);
    for &r in &s.leaf_root {
        s.root_start[r as usize + 1] += 1;
    }
    for i in 0..roots {
        s.root_start[i + 1] += s.root_start[i];
    }
    s.leaf_buf.clear();
    s.leaf_buf.extend_from_slice(leaves);
    for (leaf, &r) in s.leaf_buf.iter().zip(&s.leaf_root) {
        let at = &mut s.root_start[r as usize];
        leaves[*at as usize] = *leaf;
        *at += 1;
    }
}

/// The integral of the integrand over subtree `i`, which the far-field rule takes whole
/// ([`super::FarField`]): the edge-midpoint rule over its triangles, [`W`] at a time. A triangle
/// the domain's edge crosses adds only its proposal here: its place in the table is appended
/// to `s.crossed`, for the caller to cut ([`Cut`], [`cut_crossed`]). Where leaves are recorded,
/// the subtree is one, with its triangles' proposal masses (`Integrand::subtree_leaf`); whether
/// it was.
pub(super) fn subtree(
    f: &mut Integrand,
    k: &Consts,
    mm: &MassMesh,
    i: u32,
    s: &mut Scratch,
) -> (Vec3A, bool) {
    let (m, st) = (&mm.mids, mm.subtree(i));
    let range = m.start[st.first as usize] as usize..m.start[st.end as usize] as usize;
    f.evaluations += 3 * range.len() as u64;
    let count = range.len();
    let out = f.leaves.as_deref_mut().map(|p| &mut p.far_g);
    let (q, g) = sweep(k, m, range, &mut s.crossed, out);
    let recorded = f.subtree_leaf(i, st, g, count);
    (q, recorded)
}

widest_simd_fn! {
    /// [`midpoint_sums`] in the widest SIMD the CPU has.
    fn sweep(
        k: &Consts,
        m: &Midpoints,
        range: Range<usize>,
        crossed: &mut Vec<u32>,
        tri_g: Option<&mut [Vec<f32>; 3]>,
    ) -> (Vec3A, Vec3A) {
        midpoint_sums(k, m, range, crossed, tri_g)
    }
}

/// `sum w f` and `sum w g` over the edge midpoints of the table's triangles `range` (the body
/// of each of [`sweep`]'s copies), a triangle a lane: `f` without the triangles
/// the domain's edge crosses (appended to `crossed`). Lanes past the range have weight 0. With
/// `tri_g`, each triangle's `sum w g` per channel is appended there too.
#[inline(always)]
fn midpoint_sums(
    k: &Consts,
    m: &Midpoints,
    range: Range<usize>,
    crossed: &mut Vec<u32>,
    mut tri_g: Option<&mut [Vec<f32>; 3]>,
) -> (Vec3A, Vec3A) {
    // Appended after what `tri_g` holds; with a whole last chunk's worth more, so that every
    // chunk stores all its lanes, cut back at the end.
    let base = tri_g.as_ref().map_or(0, |out| out[0].len());
    if let Some(out) = tri_g.as_deref_mut() {
        for v in out.iter_mut() {
            v.resize(base + range.len() + W, 0.0);
        }
    }
    let (mut sf, mut sg) = ([[0.0f32; W]; 3], [[0.0f32; W]; 3]);
    let mut t0 = range.start;
    while t0 < range.end {
        let len = (range.end - t0).min(W);
        // Each triangle's sides of the domain's edge at its corners; crossed ones keep their
        // proposal here and are cut for the integrand later.
        let mut inside = [0u32; W];
        for c in 0..3 {
            let axis = |a: usize| lanes_of(&m.corner_n[3 * c + a], t0);
            let (ax, ay, az) = (axis(0), axis(1), axis(2));
            for l in 0..W {
                inside[l] += (k.n_dot(ax[l], ay[l], az[l]) > 0.0) as u32;
            }
        }
        // Lanes past the chunk's end hold the next subtree's triangles or the padding (finite,
        // with unit normals): weight 0 drops them.
        let mut w = lanes_of(&m.w, t0);
        for (w, live) in w.iter_mut().zip(&LIVE[len]) {
            *w *= live;
        }
        let mut wf = [0.0f32; W];
        for l in 0..W {
            wf[l] = if inside[l] == 1 || inside[l] == 2 {
                0.0
            } else {
                w[l]
            };
        }
        for (l, &count) in inside.iter().enumerate().take(len) {
            if count == 1 || count == 2 {
                crossed.push((t0 + l) as u32);
            }
        }
        // The three midpoints, each a vector of the chunk's triangles.
        let (mut fs, mut gs) = ([[0.0f32; W]; 3], [[0.0f32; W]; 3]);
        for e in 0..3 {
            let x: [[f32; W]; 3] = std::array::from_fn(|a| lanes_of(&m.x[e][a], t0));
            let n: [[f32; W]; 3] = std::array::from_fn(|a| lanes_of(&m.n[e][a], t0));
            let (fl, gl) = at_lanes::<false>(k, &x, &n, &n);
            for c in 0..3 {
                for l in 0..W {
                    fs[c][l] += fl[c][l];
                    gs[c][l] += gl[c][l];
                }
            }
        }
        let mut wg = [[0.0f32; W]; 3];
        for c in 0..3 {
            for l in 0..W {
                sf[c][l] += wf[l] * fs[c][l];
                wg[c][l] = w[l] * gs[c][l];
                sg[c][l] += wg[c][l];
            }
        }
        if let Some(out) = tri_g.as_deref_mut() {
            let j = base + t0 - range.start;
            for c in 0..3 {
                out[c][j..j + W].copy_from_slice(&wg[c]);
            }
        }
        t0 += len;
    }
    if let Some(out) = tri_g {
        for v in out.iter_mut() {
            v.truncate(base + range.len());
        }
    }
    let total =
        |s: &[[f32; W]; 3]| Vec3A::from(std::array::from_fn::<f32, 3, _>(|c| s[c].iter().sum()));
    (total(&sf), total(&sg))
}

/// Lanes `at..at + W` of `v`: one fixed-size load (the table's arrays are padded for the last
/// chunk; a slice copy of a variable length is a call to memmove).
#[inline(always)]
fn lanes_of(v: &[f32], at: usize) -> [f32; W] {
    let mut out = [0.0; W];
    out.copy_from_slice(&v[at..at + W]);
    out
}

/// `LIVE[len][l]`: 1 for the first `len` lanes of a chunk, 0 past its end.
const LIVE: [[f32; W]; W + 1] = {
    let mut t = [[0.0; W]; W + 1];
    let mut len = 0;
    while len <= W {
        let mut l = 0;
        while l < len {
            t[len][l] = 1.0;
            l += 1;
        }
        len += 1;
    }
    t
};

/// The facing parts of the cuts queued in `s.cuts` (their new points in `s.cut_pts`, corners in
/// the pool), evaluated together with the integrand's limit on the edge and added to `sum` in
/// queue order; the queue is emptied. Shared by the adaptive rule's levels and
/// [`cut_crossed`].
fn add_cuts(f: &mut Integrand, k: &Consts, s: &mut Scratch, sum: &mut DVec3) {
    evaluate::<true>(k, &s.cut_pts, &mut s.vals);
    f.evaluations += s.cut_pts.len() as u64;
    for ((cut, corners), at) in s.cuts.iter().zip(s.vals.chunks_exact(4)) {
        let c = corners.map(|i| &s.pool[i as usize]);
        *sum += Vec3::from(cut.value(c, &[at[0].0, at[1].0, at[2].0, at[3].0])).as_dvec3();
    }
    s.cuts.clear();
    s.cut_pts.clear();
}

/// The mass of whole triangles (`s.crossed`, places in the far-field table, which the sweeps
/// appended) the domain's edge crosses in subtrees the far-field rule took: each cut at the edge
/// and its facing part integrated, as the adaptive rule does a crossed triangle it does not
/// split ([`Cut`]; the far field's integrand is below [`super::CROSSING_LEVEL`]). Mass only:
/// their proposal is their subtree's leaf.
///
/// [`W`] triangles at a time, the cut itself in lanes ([`cut_lanes`]). On LeePerrySmith the
/// scan's bumpy normals leave some 620 such triangles a point, and cutting them one at a time
/// (a [`Cut`] each, its points pooled, transposed into lanes and back) was a quarter of the
/// quadrature's time: measured by sweeping them whole instead (wrong, 3e-4 rms), 0.77 of the
/// time, medians of 180 alternating batches of points.
pub(super) fn cut_crossed(f: &mut Integrand, k: &Consts, mm: &MassMesh, s: &mut Scratch) -> DVec3 {
    f.evaluations += CUT_POINTS as u64 * s.crossed.len() as u64;
    let sum = sweep_cuts(k, &mm.mids, &s.crossed);
    // The buffer goes back emptied, for the next point's sweeps.
    s.crossed.clear();
    sum
}

/// Points the lane-parallel cut evaluates a triangle: its facing corners (two slots), the two
/// cuts, the centroids of the facing part's one or two triangles.
const CUT_POINTS: usize = 6;

widest_simd_fn! {
    /// [`cut_lanes`] over the table triangles `crossed`, in the widest SIMD the CPU has.
    fn sweep_cuts(k: &Consts, m: &Midpoints, crossed: &[u32]) -> DVec3 {
        cut_lanes(k, m, crossed)
    }
}

/// [`Cut`] and its rule, a triangle a lane: which corner is alone is chosen lane by lane, and the
/// cuts, the points and their evaluations run on all the lanes. `N . n` is linear over the triangle, so
/// the domain's edge cuts the two sides at the corner alone on its side of it ("lone", `P0`; `P1`,
/// `P2` the next two in order) at fractions `tj`, `tk` of their lengths, and the facing part is the
/// triangle `P0, cj, ck` where the lone corner faces P (area `tj tk A`), else the quadrilateral
/// `P1, P2, ck, cj`, as the triangles `P1, P2, ck` (`(1 - tk) A`) and `P1, ck, cj` (`tk (1 - tj)
/// A`). Each is integrated by the degree-2 rule of the adaptive one, `A (3/4 f(centroid) + 1/4 mean
/// f(corners))`, with the integrand's limit from the facing side ([`Integrand::facing_limit`]: it
/// is 0 on the edge only through `N . Nx`, which the limit floors at 0). The corners' sides are
/// tested as the sweep tests them ([`Consts::n_dot`]), so every triangle here has
/// one or two corners facing; all three (a rounding) is the whole triangle, none is nothing, as
/// [`Cut`] does. The per-triangle values are summed in lanes, then in double. The same values as
/// [`Cut`]'s to rounding (test `lane_cuts_are_the_cut_rule`).
#[inline(always)]
fn cut_lanes(k: &Consts, m: &Midpoints, crossed: &[u32]) -> DVec3 {
    let mut acc = [[0.0f32; W]; 3];
    for chunk in crossed.chunks(W) {
        // The corners, positions and normals, by lane, from the far-field table the sweep has
        // just read rather than from the 232-byte triangle records. A corner is its two edges'
        // midpoints less the third (`x0 = m01 - m12 + m20`), to a few units of rounding of the
        // coordinates. An unused lane is a zero-area triangle of finite values.
        let mut cx = [[[0.0f32; W]; 3]; 3];
        let mut cn = [[[0.0f32; W]; 3]; 3];
        let mut ng = [[0.0f32; W]; 3];
        let mut area = [0.0f32; W];
        for l in 0..W {
            let Some(&t) = chunk.get(l) else {
                for c in cn.iter_mut() {
                    c[2][l] = 1.0;
                }
                ng[2][l] = 1.0;
                continue;
            };
            let t = t as usize;
            area[l] = m.area[t];
            for a in 0..3 {
                let [m01, m12, m20] = [m.x[0][a][t], m.x[1][a][t], m.x[2][a][t]];
                cx[0][a][l] = m01 - m12 + m20;
                cx[1][a][l] = m01 + m12 - m20;
                cx[2][a][l] = m12 + m20 - m01;
                for (c, corner) in cn.iter_mut().enumerate() {
                    corner[a][l] = m.corner_n[3 * c + a][t];
                }
                ng[a][l] = m.ng[a][t];
            }
        }
        // The side of each corner, as the sweep tests it.
        let mut d = [[0.0f32; W]; 3];
        for c in 0..3 {
            for l in 0..W {
                d[c][l] = k.n_dot(cn[c][0][l], cn[c][1][l], cn[c][2][l]);
            }
        }
        // The lone corner and the two after it, by lane.
        let mut p = [[[0.0f32; W]; 3]; 3];
        let mut pn = [[[0.0f32; W]; 3]; 3];
        let mut pd = [[0.0f32; W]; 3];
        let mut lone_facing = [false; W];
        let mut weight = [0.0f32; W];
        for l in 0..W {
            let inside = [d[0][l] > 0.0, d[1][l] > 0.0, d[2][l] > 0.0];
            let count = inside.iter().map(|&i| i as u32).sum::<u32>();
            // The corner alone on its side: the facing one of one, the away one of two; 0 when
            // all three agree.
            let alone = |i: usize| inside[i] == (count == 1);
            let lone = match count {
                1 | 2 => (0..3).find(|&i| alone(i)).unwrap_or(0),
                _ => 0,
            };
            lone_facing[l] = count == 1 || count == 3;
            weight[l] = if count == 0 { 0.0 } else { area[l] };
            for (r, c) in [lone, (lone + 1) % 3, (lone + 2) % 3]
                .into_iter()
                .enumerate()
            {
                for a in 0..3 {
                    p[r][a][l] = cx[c][a][l];
                    pn[r][a][l] = cn[c][a][l];
                }
                pd[r][l] = d[c][l];
            }
            // All three facing: the whole triangle, each cut at the far corner.
            if count == 3 {
                pd[0][l] = 1.0;
                pd[1][l] = 0.0;
                pd[2][l] = 0.0;
            }
        }
        // The cuts along P0 -> P1 and P0 -> P2.
        // The sides differ, so `d0 - dm` is not 0; a NaN (from a NaN normal) is 0.5, as in `Cut`.
        let frac = |d0: f32, dm: f32| {
            let t = d0 / (d0 - dm);
            if t.is_nan() {
                0.5
            } else {
                t.clamp(0.0, 1.0)
            }
        };
        let (mut tj, mut tk) = ([0.0f32; W], [0.0f32; W]);
        for l in 0..W {
            tj[l] = frac(pd[0][l], pd[1][l]);
            tk[l] = frac(pd[0][l], pd[2][l]);
        }
        // The points: the facing corners (P0, or P1 and P2), the cuts, the centroids. Plain
        // loops: `array::from_fn` around these became calls outside the AVX2 copy.
        let mut x = [[[0.0f32; W]; 3]; CUT_POINTS];
        let mut nr = [[[0.0f32; W]; 3]; CUT_POINTS];
        let third = 1.0 / 3.0;
        for a in 0..3 {
            for l in 0..W {
                let face = lone_facing[l];
                let (x0, x1, x2) = (p[0][a][l], p[1][a][l], p[2][a][l]);
                let (n0, n1, n2) = (pn[0][a][l], pn[1][a][l], pn[2][a][l]);
                let (xj, xk) = (x0 + (x1 - x0) * tj[l], x0 + (x2 - x0) * tk[l]);
                let (nj, nk) = (n0 + (n1 - n0) * tj[l], n0 + (n2 - n0) * tk[l]);
                x[0][a][l] = if face { x0 } else { x1 };
                nr[0][a][l] = if face { n0 } else { n1 };
                x[1][a][l] = x2;
                nr[1][a][l] = n2;
                x[2][a][l] = xj;
                nr[2][a][l] = nj;
                x[3][a][l] = xk;
                nr[3][a][l] = nk;
                x[4][a][l] = if face {
                    (x0 + xj + xk) * third
                } else {
                    (x1 + x2 + xk) * third
                };
                nr[4][a][l] = if face { n0 + nj + nk } else { n1 + n2 + nk };
                x[5][a][l] = (x1 + xk + xj) * third;
                nr[5][a][l] = n1 + nk + nj;
            }
        }
        let mut f = [[[0.0f32; W]; 3]; CUT_POINTS];
        for i in 0..CUT_POINTS {
            f[i] = at_lanes::<true>(k, &x[i], &nr[i], &ng).0;
        }
        let (q, e) = (0.75f32, 0.25f32 / 3.0);
        for c in 0..3 {
            for l in 0..W {
                let (f1, f2, fj, fk) = (f[0][c][l], f[1][c][l], f[2][c][l], f[3][c][l]);
                let (fa, fb) = (f[4][c][l], f[5][c][l]);
                let v = if lone_facing[l] {
                    (fa * q + (f1 + fj + fk) * e) * (weight[l] * tj[l] * tk[l])
                } else {
                    (fa * q + (f1 + f2 + fk) * e) * (weight[l] * (1.0 - tk[l]))
                        + (fb * q + (f1 + fk + fj) * e) * (weight[l] * tk[l] * (1.0 - tj[l]))
                };
                acc[c][l] += v;
            }
        }
    }
    let sum = |c: usize| acc[c].iter().map(|&v| v as f64).sum::<f64>();
    DVec3::new(sum(0), sum(1), sum(2))
}

/// The integrand and the proposal at every point of `pts`, into `out` (cleared first); with
/// `LIMIT`, the integrand alone as its limit from inside the facing side
/// ([`Integrand::facing_limit`], for [`Cut`]s; the proposal is then 0).
fn evaluate<const LIMIT: bool>(k: &Consts, pts: &[EvalPoint], out: &mut Vec<(Vec3A, Vec3A)>) {
    out.clear();
    out.reserve(pts.len());
    // One dispatch per kind: the SIMD copies are nested functions, which cannot take LIMIT.
    if LIMIT {
        evaluate_limits(k, pts, out)
    } else {
        evaluate_values(k, pts, out)
    }
}

widest_simd_fn! {
    /// [`evaluate_lanes`] with `LIMIT`, in the widest SIMD the CPU has.
    fn evaluate_limits(k: &Consts, pts: &[EvalPoint], out: &mut Vec<(Vec3A, Vec3A)>) {
        evaluate_lanes::<true>(k, pts, out)
    }
}

widest_simd_fn! {
    /// [`evaluate_lanes`] without `LIMIT`, in the widest SIMD the CPU has.
    fn evaluate_values(k: &Consts, pts: &[EvalPoint], out: &mut Vec<(Vec3A, Vec3A)>) {
        evaluate_lanes::<false>(k, pts, out)
    }
}

/// The body of each copy of [`evaluate_limits`] and [`evaluate_values`]: points transposed into lanes, evaluated, transposed back. A short last
/// chunk evaluates zeros in its unused lanes and drops them.
#[inline(always)]
fn evaluate_lanes<const LIMIT: bool>(k: &Consts, pts: &[EvalPoint], out: &mut Vec<(Vec3A, Vec3A)>) {
    for chunk in pts.chunks(W) {
        let mut x = [[0.0f32; W]; 3];
        let mut n = [[0.0f32; W]; 3];
        let mut ng = [[0.0f32; W]; 3];
        for (l, p) in chunk.iter().enumerate() {
            for a in 0..3 {
                x[a][l] = p.x[a];
                n[a][l] = p.n[a];
                ng[a][l] = p.ng[a];
            }
        }
        let (fl, gl) = at_lanes::<LIMIT>(k, &x, &n, &ng);
        for l in 0..chunk.len() {
            out.push((
                Vec3A::new(fl[0][l], fl[1][l], fl[2][l]),
                Vec3A::new(gl[0][l], gl[1][l], gl[2][l]),
            ));
        }
    }
}

/// `Integrand::at` on a chunk of lanes, branch-free: the same formula (its comments say why), with
/// selects for its early returns; with `LIMIT`, `Integrand::facing_limit` (and no proposal).
#[inline(always)]
#[allow(clippy::type_complexity)]
fn at_lanes<const LIMIT: bool>(
    k: &Consts,
    x: &[[f32; W]; 3],
    nr: &[[f32; W]; 3],
    ng: &[[f32; W]; 3],
) -> ([[f32; W]; 3], [[f32; W]; 3]) {
    let mut f = [[0.0f32; W]; 3];
    let mut g = [[0.0f32; W]; 3];
    for l in 0..W {
        let d = [x[0][l] - k.p[0], x[1][l] - k.p[1], x[2][l] - k.p[2]];
        let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let len = (nr[0][l] * nr[0][l] + nr[1][l] * nr[1][l] + nr[2][l] * nr[2][l]).sqrt();
        let inv = 1.0 / len;
        // `try_normalize`: the normal where its reciprocal length is finite and positive, else
        // the geometric normal.
        let ok = inv.is_finite() & (inv > 0.0);
        let nx: [f32; 3] = std::array::from_fn(|a| if ok { nr[a][l] * inv } else { ng[a][l] });
        let facing = k.n_dot(nx[0], nx[1], nx[2]);
        let facing = if LIMIT { facing.max(0.0) } else { facing };
        let valid = (d2 <= k.r_max2) & (LIMIT || facing > k.lo);
        let r = d2.sqrt();
        let along = k.n_dot(d[0], d[1], d[2]);
        let n_l = if r > 0.0 { -along / r } else { 0.0 };
        #[allow(clippy::manual_clamp)]
        let ca = (1.0 - (1.0 - facing) * (1.0 - n_l) * 0.5).max(0.0).min(1.0);
        let in_f = valid & (LIMIT || facing > 0.0);
        let ca_g = ca.max(PROPOSAL_CA_FLOOR);
        for c in 0..3 {
            let kc = k.norm[c] * exp1(-k.s[c] * r);
            f[c][l] = if in_f { kc * ca } else { 0.0 };
            g[c][l] = if !LIMIT & k.record & valid & (r <= k.r_max_c[c]) {
                kc * ca_g
            } else {
                0.0
            };
        }
    }
    (f, g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mass::{MassRule, MassStats, Partition};
    use skin_core::kernel::KernelProfile;

    /// The bust, its tracer and its quadrature tables.
    fn bust_tables() -> (skin_core::mesh::Mesh, crate::trace::Tracer, MassMesh) {
        let mesh = skin_fixtures::shapes::bust();
        let layout = skin_core::uv::UvLayout::analyse(&mesh, 256);
        let tracer = crate::trace::Tracer::new(&mesh);
        let mm = MassMesh::new(&mesh, &layout, &crate::face_normals(&mesh), &tracer);
        (mesh, tracer, mm)
    }

    /// The first level in lanes ([`first_level`]) decides and integrates as the pieces do: on
    /// the bust under a skin-like kernel (and under a fast one, whose blue mean free path is
    /// below a triangle's width, so that `too_coarse` is asked), at 41 vertices, with and without
    /// the area sampler's leaves, the quadrature with it gives the mass of the quadrature
    /// without it bit for bit, the same leaves in the same order with the same proposal masses,
    /// and the same counts but the evaluations. Most triangles must be done in the lanes (else
    /// the test would compare the pieces with themselves; measured 141 512 of 173 180).
    /// Mutations that fail it: the crossing test left out, the too-coarse test left out, the
    /// centroid weight 0.7, the leaf's corner weight 0.25 / 4.
    #[test]
    fn lane_first_level_is_the_scalar_rule() {
        let (mesh, tracer, mm) = bust_tables();
        let (mut sa, mut sb) = (MassScratch::default(), MassScratch::default());
        let (mut points, mut triangles) = (0, 0);
        for s in [Vec3::new(4.0, 9.0, 17.0), Vec3::new(20.0, 60.0, 400.0)] {
            let kernel = KernelProfile::new(s);
            for v in (0..mesh.positions.len()).step_by(mesh.positions.len() / 40) {
                let (p, n) = (mesh.positions[v], mesh.normals[v]);
                for record in [false, true] {
                    let (mut pa, mut pb) = (Partition::default(), Partition::default());
                    let (mut ta, mut tb) = (MassStats::default(), MassStats::default());
                    let run = |part: &mut Partition, t, scratch: &mut MassScratch, lanes| {
                        let mut slots = Vec::new();
                        let f = Integrand::new(
                            &kernel,
                            p,
                            n,
                            MassRule::DEFAULT,
                            record.then_some(part),
                        );
                        tracer.ball_items(p, kernel.r_max, |i| f.whole(&mm, i), &mut slots);
                        quadrature_with(f, &mm, &slots, scratch, t, lanes)
                    };
                    let a = run(&mut pa, &mut ta, &mut sa, true);
                    let b = run(&mut pb, &mut tb, &mut sb, false);
                    let bits = |m: Option<Vec3>| m.map(|m| m.to_array().map(f32::to_bits));
                    assert_eq!(bits(a), bits(b), "at vertex {v}, kernel {s}");
                    assert!(pa.leaves == pb.leaves, "leaves at vertex {v}, kernel {s}");
                    assert!(pa.far_g == pb.far_g, "far masses at vertex {v}");
                    let counts = |t: &MassStats| (t.triangles, t.subtrees, t.unresolved);
                    assert_eq!(counts(&ta), counts(&tb));
                    triangles += ta.triangles;
                    points += 1;
                }
            }
        }
        assert!(sb.bfs.lane_done == 0);
        println!(
            "{points} points, {triangles} triangles, {} done in lanes",
            sa.bfs.lane_done
        );
        assert!(
            sa.bfs.lane_done * 2 > triangles,
            "{} of {triangles} triangles done in lanes",
            sa.bfs.lane_done
        );
    }

    /// The lane-parallel cut ([`cut_lanes`]) is the cut rule of the adaptive one ([`Cut`], with
    /// the scalar integrand): on the bust's far-field table under a skin-like kernel, at six
    /// shading points, for every table triangle the domain's edge crosses as the sweep tests it,
    /// each triangle alone and all of them in chunks of [`W`]. The differences are rounding:
    /// the corners rebuilt from the midpoints, the corners' values taken as limits. Measured:
    /// at most 5e-8 of `R_c(0) A` a triangle; held to 1e-6, and the chunked sum to 1e-5 of the
    /// total. Mutations: the quadrilateral's first triangle weighted by the second's area, or the
    /// lone corner's triangle by one fraction squared, fail it.
    #[test]
    fn lane_cuts_are_the_cut_rule() {
        let (mesh, _, mm) = bust_tables();
        let kernel = KernelProfile::new(Vec3::new(4.0, 9.0, 17.0));
        let m = &mm.mids;
        let (mut checked, mut worst) = (0, 0.0f32);
        for v in (0..mesh.positions.len()).step_by(mesh.positions.len() / 6) {
            let mut part = Partition::default();
            let mut f = Integrand::new(
                &kernel,
                mesh.positions[v],
                mesh.normals[v],
                MassRule::DEFAULT,
                Some(&mut part),
            );
            let k = Consts::new(&f);
            let side = |t: usize, c: usize| {
                let n = |a: usize| m.corner_n[3 * c + a][t];
                k.n_dot(n(0), n(1), n(2)) > 0.0
            };
            let crossed: Vec<u32> = (0..m.slot.len())
                .filter(|&t| {
                    let inside = (0..3).filter(|&c| side(t, c)).count();
                    inside == 1 || inside == 2
                })
                .map(|t| t as u32)
                .collect();
            let mut total = DVec3::ZERO;
            for &t in &crossed {
                let tri = &mm.tris[m.slot[t as usize] as usize];
                let (want, _) = scalar_cut(&mut f, tri);
                let got = cut_lanes(&k, m, &[t]);
                let scale = kernel.eval_a(0.0) * tri.area;
                let err = ((Vec3A::from(got.as_vec3()) - want) / scale)
                    .abs()
                    .max_element();
                worst = worst.max(err);
                assert!(
                    err <= 1e-6,
                    "triangle {t}: {got} against {want} (scale {scale})"
                );
                total += got;
                checked += 1;
            }
            let chunked = cut_lanes(&k, m, &crossed);
            assert!(
                (chunked - total).abs().max_element() <= 1e-5 * total.max_element().max(1e-30),
                "{chunked} against {total}"
            );
        }
        println!("{checked} crossed triangles, worst {worst:.2e} of R(0) A");
        assert!(checked >= 100, "{checked} crossed triangles");
    }

    /// The crossed triangle `tri` cut by the adaptive rule's [`Cut`] with the scalar integrand:
    /// its value, and the cut.
    fn scalar_cut(f: &mut Integrand, tri: &crate::mass::MassTriangle) -> (Vec3A, Cut) {
        let corners: [Corner; 3] = std::array::from_fn(|c| Corner {
            x: tri.x[c],
            n: tri.n[c],
            b: super::super::UNIT_BARY[c],
            f: f.at(tri.x[c], tri.n[c], tri.ng).0,
            g: Vec3A::ZERO,
        });
        let c = corners.each_ref();
        let cut = Cut::new(f.n, c, tri.area);
        let at = cut.points.map(|(x, n)| f.facing_limit(x, n, tri.ng));
        (cut.value(c, &at), cut)
    }

    /// Where a cut point's interpolated normal vanishes, the lane cut falls back on the
    /// triangle's geometric normal, as [`Cut`] with the scalar integrand does: a plane whose
    /// vertex normals alternate between +z and -z along y, so that every crossed triangle's
    /// cuts fall halfway along an edge between opposite normals, where the normal is 0. The
    /// lane cut and the scalar rule agree to 1e-6 of `R_c(0) A` on each, and some hold mass
    /// (the fallback's facing side). Mutation: falling back on a midpoint's normal instead fails.
    #[test]
    fn lane_cuts_fall_back_on_the_geometric_normal() {
        let mut mesh = skin_fixtures::shapes::plane(2.0, 8);
        for (n, p) in mesh.normals.iter_mut().zip(&mesh.positions) {
            let row = ((p.y + 2.0) / 0.5).round() as i32;
            *n = if row % 2 == 0 { Vec3::Z } else { -Vec3::Z };
        }
        let layout = skin_core::uv::UvLayout::analyse(&mesh, 64);
        let tracer = crate::trace::Tracer::new(&mesh);
        let mm = MassMesh::new(&mesh, &layout, &crate::face_normals(&mesh), &tracer);
        let kernel = KernelProfile::new(Vec3::new(1.0, 2.0, 3.0));
        let m = &mm.mids;
        let mut f = Integrand::new(&kernel, Vec3::ZERO, Vec3::Z, MassRule::DEFAULT, None);
        let k = Consts::new(&f);
        let (mut checked, mut with_mass) = (0, 0);
        for t in 0..m.slot.len() {
            let tri = &mm.tris[m.slot[t] as usize];
            let inside = (0..3).filter(|&c| tri.n[c].z > 0.0).count();
            if inside == 0 || inside == 3 {
                continue;
            }
            let (want, cut) = scalar_cut(&mut f, tri);
            assert!(cut.points[..2].iter().all(|(_, n)| *n == Vec3A::ZERO));
            let got = Vec3A::from(cut_lanes(&k, m, &[t as u32]).as_vec3());
            let scale = kernel.eval_a(0.0) * tri.area;
            assert!(
                ((got - want) / scale).abs().max_element() <= 1e-6,
                "triangle {t}: {got} against {want}"
            );
            with_mass += (want.max_element() > 0.0) as u32;
            checked += 1;
        }
        assert!(
            checked >= 50 && with_mass > 0,
            "{checked} crossed, {with_mass} with mass"
        );
    }
}
