//! The pre-pass's acceleration structure: a 4-wide BVH whose nodes hold their four children's
//! boxes side by side (one SSE lane per child), so one node visit tests four boxes at once.
//!
//! obvhs builds the tree (PLOC with reinsertion, a binary BVH); this module collapses it to four
//! children per node, lays the nodes out depth first and the triangles in leaf order, and
//! traverses it. Why not obvhs's own CWBVH traversal: measured on LeePerrySmith's probes (chords
//! of 0.2 to 1 unit through a 1.5-unit-wide head) it cost ~850 ns a probe whatever the chord's
//! length, 58% of the pre-pass; the probes are short segments, and a traversal clipped to
//! `[tmin, tmax]` at every level with a fixed-size stack is several times cheaper.
//!
//! Robustness: boxes are padded outward by a few ulps of the scene's magnitude at build time, and
//! a box's far distance is enlarged by `1 + 4 eps` before the overlap test (the conservative
//! traversal of Ize 2013, pbrt-v4's `Bounds3::IntersectP`), so a hit the watertight triangle test
//! accepts is never culled by the box test rounding the other way. A zero direction component is
//! replaced by a tiny one in the box test only (its reciprocal stays finite, so `0 * inf` never
//! makes a NaN); the triangle test sees the true direction.

use glam::{BVec4A, Vec3, Vec3A, Vec4};
use std::time::Duration;

/// Four children's boxes, one lane each; `count[i]` is 0 for an inner child, the number of
/// triangles for a leaf child. An unused lane has the empty box (lo = +inf, hi = -inf), whose
/// entry distance is +inf and exit -inf for every direction, so it is never entered. 128 bytes:
/// two cache lines.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
struct Node4 {
    lo: [Vec4; 3],
    hi: [Vec4; 3],
    /// Inner child: its node index. Leaf child: its leaf index (its triangles are
    /// `primitive_indices[4 leaf .. 4 leaf + count]`).
    child: [u32; 4],
    count: [u32; 4],
}

/// The traversal stack's depth. A 4-wide node pushes at most 3 more entries than it pops, so this
/// bounds a tree of depth 42, far beyond any mesh this tool loads (2^84 triangles); the build
/// checks it anyway.
const STACK: usize = 128;

/// What [`Bvh4::for_each_in_ball`] (and the walk under every query) reports.
#[derive(Clone, Copy, Debug)]
pub enum BallItem {
    /// A child subtree (`4 node + lane`), offered whole.
    Subtree(usize),
    /// A leaf (index, triangle count), not taken whole.
    Leaf(usize, usize),
}

pub struct Bvh4 {
    nodes: Vec<Node4>,
    /// Four slots per leaf -> the caller's primitive index ([`NO_PRIMITIVE`] in a leaf's unused
    /// slots), so a caller can store its primitives as one 4-wide packet per leaf.
    pub primitive_indices: Vec<u32>,
    /// Number of primitives (triangles) the tree was built over.
    len: usize,
}

/// Per-ray constants of the box test.
#[derive(Clone, Copy)]
pub struct BoxRay {
    /// `-origin / direction` per axis, splatted: the slab distance is `plane * inv + org_inv`.
    org_inv: [Vec4; 3],
    inv: [Vec4; 3],
    /// Per axis: whether the near plane is the box's high side (negative direction).
    neg: [bool; 3],
}

impl BoxRay {
    pub fn new(org: Vec3A, dir: Vec3A) -> BoxRay {
        let safe = |d: f32| {
            if d.abs() < 1e-30 {
                1e-30f32.copysign(d + 0.0)
            } else {
                d
            }
        };
        let inv = [1.0 / safe(dir.x), 1.0 / safe(dir.y), 1.0 / safe(dir.z)];
        let o = [org.x, org.y, org.z];
        BoxRay {
            org_inv: std::array::from_fn(|a| Vec4::splat(-o[a] * inv[a])),
            inv: inv.map(Vec4::splat),
            neg: inv.map(|i| i < 0.0),
        }
    }
}

/// An unused slot of a leaf's four.
pub const NO_PRIMITIVE: u32 = u32::MAX;

/// Most triangles in one leaf: one SIMD packet.
pub const LEAF_SIZE: usize = 4;

/// Pad a box outward by this relative amount of the scene's magnitude: larger than the few ulps
/// the slab test can round by, far below any feature size.
const PAD: f32 = 1e-6;

impl Bvh4 {
    /// Build over triangles. The caller stores its primitives in `primitive_indices` order.
    pub fn build(tris: &[[Vec3; 3]]) -> Bvh4 {
        let len = tris.len();
        if len == 0 {
            return Bvh4 {
                nodes: Vec::new(),
                primitive_indices: Vec::new(),
                len,
            };
        }
        let obv: Vec<obvhs::triangle::Triangle> = tris
            .iter()
            .map(|t| obvhs::triangle::Triangle {
                v0: t[0].into(),
                v1: t[1].into(),
                v2: t[2].into(),
            })
            .collect();
        let mut params = obvhs::BvhBuildParams::medium_build();
        // Spatial pre-splits would list a triangle in several leaves, so an all-hits query would
        // report it twice; the probes need each triangle once.
        params.pre_split = false;
        params.max_prims_per_leaf = LEAF_SIZE as u32;
        params.collapse_traversal_cost = 1.5;
        let b2 = obvhs::bvh2::builder::build_bvh2_from_tris(&obv, params, &mut Duration::default());
        let magnitude = tris
            .iter()
            .flatten()
            .fold(0.0f32, |m, v| m.max(v.abs().max_element()));
        let pad = PAD * magnitude.max(f32::MIN_POSITIVE);

        let mut out = Bvh4 {
            nodes: Vec::with_capacity(b2.nodes.len() / 2 + 1),
            primitive_indices: Vec::with_capacity(len),
            len,
        };
        let root = &b2.nodes[0];
        if root.is_leaf() {
            // A tree of one leaf: a root node with that one child.
            out.nodes.push(empty_node());
            out.emit_child(&b2, tris, 0, 0, 0, pad, 0);
        } else {
            out.nodes.push(empty_node());
            out.fill(&b2, tris, 0, 0, pad, 1);
        }
        debug_assert_eq!(
            out.primitive_indices
                .iter()
                .filter(|&&i| i != NO_PRIMITIVE)
                .count(),
            len
        );
        out
    }

    /// Fill node `at` with the up-to-four descendants of binary node `n` (its two children, the
    /// largest inner one opened until there are four), recursing into inner ones.
    fn fill(
        &mut self,
        b2: &obvhs::bvh2::Bvh2,
        tris: &[[Vec3; 3]],
        n: usize,
        at: usize,
        pad: f32,
        depth: usize,
    ) {
        assert!(depth * 3 < STACK, "BVH deeper than the traversal stack");
        let first = b2.nodes[n].first_index as usize;
        let mut kids: Vec<usize> = vec![first, first + 1];
        while kids.len() < 4 {
            let open = kids
                .iter()
                .enumerate()
                .filter(|(_, &k)| !b2.nodes[k].is_leaf())
                .max_by(|a, b| {
                    b2.nodes[*a.1]
                        .aabb()
                        .half_area()
                        .total_cmp(&b2.nodes[*b.1].aabb().half_area())
                })
                .map(|(i, _)| i);
            let Some(i) = open else { break };
            let k = kids.swap_remove(i);
            let f = b2.nodes[k].first_index as usize;
            kids.push(f);
            kids.push(f + 1);
        }
        for (lane, &k) in kids.iter().enumerate() {
            self.emit_child(b2, tris, k, at, lane, pad, depth);
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn emit_child(
        &mut self,
        b2: &obvhs::bvh2::Bvh2,
        tris: &[[Vec3; 3]],
        k: usize,
        at: usize,
        lane: usize,
        pad: f32,
        depth: usize,
    ) {
        let node = &b2.nodes[k];
        let bb = node.aabb();
        for a in 0..3 {
            self.nodes[at].lo[a][lane] = bb.min[a] - pad;
            self.nodes[at].hi[a][lane] = bb.max[a] + pad;
        }
        if node.is_leaf() {
            let (f, c) = (node.first_index as usize, node.prim_count as usize);
            self.emit_prims(&b2.primitive_indices[f..f + c], tris, at, lane, pad, depth);
        } else {
            let idx = self.nodes.len();
            self.nodes.push(empty_node());
            self.nodes[at].child[lane] = idx as u32;
            self.nodes[at].count[lane] = 0;
            self.fill(b2, tris, k, idx, pad, depth + 1);
        }
    }

    /// Lane `lane` of node `at` becomes a leaf of `prims`, or, where obvhs left more than
    /// [`LEAF_SIZE`] in one leaf, a node over up to four runs of them (recursively).
    fn emit_prims(
        &mut self,
        prims: &[u32],
        tris: &[[Vec3; 3]],
        at: usize,
        lane: usize,
        pad: f32,
        depth: usize,
    ) {
        if prims.len() <= LEAF_SIZE {
            let start = (self.primitive_indices.len() / LEAF_SIZE) as u32;
            self.primitive_indices.extend_from_slice(prims);
            self.primitive_indices
                .extend(std::iter::repeat_n(NO_PRIMITIVE, LEAF_SIZE - prims.len()));
            self.nodes[at].child[lane] = start;
            self.nodes[at].count[lane] = prims.len() as u32;
            return;
        }
        assert!(depth * 3 < STACK, "BVH deeper than the traversal stack");
        let idx = self.nodes.len();
        self.nodes.push(empty_node());
        self.nodes[at].child[lane] = idx as u32;
        self.nodes[at].count[lane] = 0;
        let run = prims.len().div_ceil(4);
        for (l, chunk) in prims.chunks(run).enumerate() {
            let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
            for &p in chunk {
                for v in tris[p as usize] {
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
            for a in 0..3 {
                self.nodes[idx].lo[a][l] = lo[a] - pad;
                self.nodes[idx].hi[a][l] = hi[a] + pad;
            }
            self.emit_prims(chunk, tris, idx, l, pad, depth + 1);
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Which of node `n`'s children the segment `[tmin, tmax]` overlaps, and their entry distances.
    #[inline(always)]
    fn overlap(&self, n: &Node4, r: &BoxRay, tmin: f32, tmax: f32) -> (BVec4A, Vec4) {
        let slab = |a: usize| {
            let (near, far) = if r.neg[a] {
                (n.hi[a], n.lo[a])
            } else {
                (n.lo[a], n.hi[a])
            };
            (
                near * r.inv[a] + r.org_inv[a],
                far * r.inv[a] + r.org_inv[a],
            )
        };
        let (nx, fx) = slab(0);
        let (ny, fy) = slab(1);
        let (nz, fz) = slab(2);
        let t_near = nx.max(ny).max(nz).max(Vec4::splat(tmin));
        let t_far = fx.min(fy).min(fz).min(Vec4::splat(tmax)) * (1.0 + 4.0 * f32::EPSILON);
        (t_near.cmple(t_far), t_near)
    }

    /// Number of leaves (packets of [`LEAF_SIZE`] slots in `primitive_indices`).
    pub fn leaf_count(&self) -> usize {
        self.primitive_indices.len() / LEAF_SIZE
    }

    /// Call `leaf(index, count)` for every leaf whose box the segment overlaps, in no particular
    /// order. For all-hits queries.
    #[inline]
    pub fn for_each_leaf(
        &self,
        org: Vec3A,
        dir: Vec3A,
        tmin: f32,
        tmax: f32,
        leaf: impl FnMut(usize, usize),
    ) {
        self.traverse(org, dir, tmin, tmax, || {}, leaf);
    }

    /// The BVH slots under every child of every node, `first..end`, indexed `4 node + lane`
    /// (`(0, 0)` for an unused lane): the build numbers a subtree's leaves consecutively (depth
    /// first), so a subtree's triangles are one run of slots. What [`Self::for_each_in_ball`]'s
    /// subtrees refer to.
    pub fn subtree_slots(&self) -> Vec<(u32, u32)> {
        let mut out = vec![(0u32, 0u32); self.nodes.len() * 4];
        // Children come after their parents in `nodes`, so a reverse sweep sees them first.
        for (i, n) in self.nodes.iter().enumerate().rev() {
            for lane in 0..4 {
                let empty = n.lo[0][lane] > n.hi[0][lane];
                out[4 * i + lane] = if empty {
                    (0, 0)
                } else if n.count[lane] > 0 {
                    let first = n.child[lane] * LEAF_SIZE as u32;
                    (first, first + LEAF_SIZE as u32)
                } else {
                    let c = n.child[lane] as usize;
                    let kids = out[4 * c..4 * c + 4].iter().filter(|r| r.1 > r.0);
                    let first = kids.clone().map(|r| r.0).min().unwrap_or(0);
                    let end = kids.map(|r| r.1).max().unwrap_or(0);
                    (first, end)
                };
            }
        }
        out
    }

    /// Walk the children whose boxes overlap the ball of radius `r` around `center`, in no
    /// particular order: the triangles near a shading point, for the front mass's quadrature
    /// ([`crate::mass`]). The box test is four children at once, as the ray's. For every such
    /// child, `visit(BallItem::Subtree(4 node + lane))` is asked first, and where it returns
    /// true (it took the subtree as one piece, see [`Self::subtree_slots`]) the child is not
    /// entered; otherwise a leaf is reported as `BallItem::Leaf(index, count)` and an inner node
    /// is entered. A visitor that takes no subtree gets every leaf the ball reaches.
    pub fn for_each_in_ball(&self, center: Vec3A, r: f32, visit: impl FnMut(BallItem) -> bool) {
        let c = [
            Vec4::splat(center.x),
            Vec4::splat(center.y),
            Vec4::splat(center.z),
        ];
        let r2 = Vec4::splat(r * r);
        // Squared distance from the centre to each child's box (0 inside); an empty lane's
        // inverted box gives +inf, never entered.
        let overlaps = |n: &Node4| {
            let mut d2 = Vec4::ZERO;
            for (a, ca) in c.iter().enumerate() {
                let g = (n.lo[a] - *ca).max(Vec4::ZERO) + (*ca - n.hi[a]).max(Vec4::ZERO);
                d2 += g * g;
            }
            d2.cmple(r2).bitmask()
        };
        self.walk(overlaps, || {}, visit);
    }

    /// Nodes visited and triangles tested by an all-hits query of the segment: the profile the
    /// benchmarks report (the traversal of [`Bvh4::for_each_leaf`], counted).
    pub fn visit_counts(&self, org: Vec3A, dir: Vec3A, tmin: f32, tmax: f32) -> (u32, u32) {
        let (mut nodes, mut tris) = (0u32, 0u32);
        self.traverse(
            org,
            dir,
            tmin,
            tmax,
            || nodes += 1,
            |_, count| tris += count as u32,
        );
        (nodes, tris)
    }

    /// The all-hits traversal: `node()` at every node visited, `leaf(index, count)` at every leaf
    /// whose box the segment overlaps.
    #[inline(always)]
    fn traverse(
        &self,
        org: Vec3A,
        dir: Vec3A,
        tmin: f32,
        tmax: f32,
        node: impl FnMut(),
        mut leaf: impl FnMut(usize, usize),
    ) {
        let r = BoxRay::new(org, dir);
        let overlaps = |n: &Node4| self.overlap(n, &r, tmin, tmax).0.bitmask();
        self.walk(overlaps, node, |item| {
            if let BallItem::Leaf(index, count) = item {
                leaf(index, count);
            }
            false
        });
    }

    /// Depth-first walk in no particular order: at every node visited, `node()`, then for each
    /// child whose lane `overlaps` sets (a 4-bit mask), `visit(BallItem::Subtree(4 node +
    /// lane))`; where that returns false, an inner child is entered and a leaf reported as
    /// `visit(BallItem::Leaf(index, count))` (whose return is ignored).
    #[inline(always)]
    fn walk(
        &self,
        mut overlaps: impl FnMut(&Node4) -> u32,
        mut node: impl FnMut(),
        mut visit: impl FnMut(BallItem) -> bool,
    ) {
        if self.nodes.is_empty() {
            return;
        }
        let mut stack = [0u32; STACK];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let at = stack[sp] as usize;
            let n = &self.nodes[at];
            node();
            let mut mask = overlaps(n);
            while mask != 0 {
                let i = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                if visit(BallItem::Subtree(4 * at + i)) {
                    continue;
                }
                if n.count[i] == 0 {
                    stack[sp] = n.child[i];
                    sp += 1;
                } else {
                    visit(BallItem::Leaf(n.child[i] as usize, n.count[i] as usize));
                }
            }
        }
    }

    /// Visit leaves nearest first (by box entry), calling `leaf(index, count, tmax)` which returns
    /// the segment's new far end (the closest hit so far); subtrees entered beyond it are skipped.
    #[inline]
    pub fn closest_leaf(
        &self,
        org: Vec3A,
        dir: Vec3A,
        tmin: f32,
        mut tmax: f32,
        mut leaf: impl FnMut(usize, usize, f32) -> f32,
    ) {
        if self.nodes.is_empty() {
            return;
        }
        let r = BoxRay::new(org, dir);
        let mut stack = [(0u32, 0f32); STACK];
        let mut sp = 1;
        stack[0] = (0, tmin);
        while sp > 0 {
            sp -= 1;
            let (id, entry) = stack[sp];
            if entry > tmax {
                continue;
            }
            let n = &self.nodes[id as usize];
            let (hit, t_near) = self.overlap(n, &r, tmin, tmax);
            let mut mask = hit.bitmask();
            // Leaves first, nearest first; then inner children pushed farthest first so the
            // nearest is popped next.
            let mut inner: [(u32, f32); 4] = [(0, 0.0); 4];
            let mut ni = 0;
            let mut leaves: [(usize, f32); 4] = [(0, 0.0); 4];
            let mut nl = 0;
            while mask != 0 {
                let i = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                if n.count[i] == 0 {
                    inner[ni] = (n.child[i], t_near[i]);
                    ni += 1;
                } else {
                    leaves[nl] = (i, t_near[i]);
                    nl += 1;
                }
            }
            sort_small(&mut leaves[..nl], |a| a.1);
            for &(i, t) in &leaves[..nl] {
                if t <= tmax {
                    tmax = leaf(n.child[i] as usize, n.count[i] as usize, tmax);
                }
            }
            sort_small(&mut inner[..ni], |a| -a.1);
            for &e in &inner[..ni] {
                if e.1 <= tmax {
                    stack[sp] = e;
                    sp += 1;
                }
            }
        }
    }
}

/// Insertion sort of at most four entries by key, ascending.
#[inline(always)]
fn sort_small<T: Copy>(v: &mut [T], key: impl Fn(&T) -> f32) {
    for i in 1..v.len() {
        let mut j = i;
        while j > 0 && key(&v[j - 1]) > key(&v[j]) {
            v.swap(j - 1, j);
            j -= 1;
        }
    }
}

fn empty_node() -> Node4 {
    Node4 {
        lo: [Vec4::splat(f32::INFINITY); 3],
        hi: [Vec4::splat(f32::NEG_INFINITY); 3],
        child: [0; 4],
        count: [0; 4],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pseudo(i: u32) -> f32 {
        let mut x = i.wrapping_mul(0x9e37_79b9) ^ 0x85eb_ca6b;
        x ^= x >> 16;
        x = x.wrapping_mul(0x7feb_352d);
        x ^= x >> 15;
        (x >> 8) as f32 / (1 << 24) as f32
    }

    /// Random triangles; every leaf a segment can touch is reported, checked against brute force
    /// on the triangles' boxes: the tree never culls a box the segment enters.
    #[test]
    fn every_overlapped_box_is_visited() {
        let n = 500;
        let tris: Vec<[Vec3; 3]> = (0..n)
            .map(|i| {
                let c = Vec3::new(pseudo(i * 7), pseudo(i * 7 + 1), pseudo(i * 7 + 2)) * 10.0;
                let e = |k: u32| Vec3::new(pseudo(k), pseudo(k + 1), pseudo(k + 2)) * 0.6;
                [
                    c,
                    c + e(i * 7 + 3),
                    c + e(i * 7 + 4) * Vec3::new(1.0, -1.0, 1.0),
                ]
            })
            .collect();
        let bvh = Bvh4::build(&tris);
        assert_eq!(bvh.len(), n as usize);
        let mut seen = vec![0u32; n as usize];
        for q in 0..400u32 {
            let o = Vec3::new(
                pseudo(q * 5 + 9000),
                pseudo(q * 5 + 9001),
                pseudo(q * 5 + 9002),
            ) * 10.0;
            let d = (Vec3::new(pseudo(q * 5 + 9003), pseudo(q * 5 + 9004), 0.5) - 0.5).normalize();
            // Axis-aligned and negative-zero directions too.
            let d = match q % 4 {
                0 => -Vec3::Z,
                1 => Vec3::new(0.0, -1.0, 0.0),
                _ => d,
            };
            let len = 3.0;
            let mut visited = vec![false; n as usize];
            bvh.for_each_leaf(o.into(), d.into(), 0.0, len, |f, c| {
                for k in f * LEAF_SIZE..f * LEAF_SIZE + c {
                    visited[bvh.primitive_indices[k] as usize] = true;
                }
            });
            for (t, tri) in tris.iter().enumerate() {
                let lo = tri[0].min(tri[1]).min(tri[2]);
                let hi = tri[0].max(tri[1]).max(tri[2]);
                if segment_enters_box(o, d, len, lo, hi) {
                    assert!(
                        visited[t],
                        "query {q}: triangle {t}'s box entered but not visited"
                    );
                    seen[t] += 1;
                }
            }
        }
        assert!(
            seen.iter().filter(|&&s| s > 0).count() > 50,
            "the queries touched too few boxes to prove anything"
        );
    }

    /// A subtree's slots are one run (what the far-field rule's subtree ranges rely on), and a
    /// ball walk that takes some subtrees whole covers each slot of the plain ball walk exactly
    /// once: every child's leaves, found by descending it, tile its `subtree_slots` range; and
    /// over 200 balls, taking every third subtree offered, the taken ranges and the reported
    /// leaves hold every slot the walk reports when it takes none, none twice.
    #[test]
    fn subtrees_are_runs_of_slots_and_the_ball_walk_takes_them_whole() {
        let n = 700;
        let tris: Vec<[Vec3; 3]> = (0..n)
            .map(|i| {
                let c = Vec3::new(pseudo(i * 7), pseudo(i * 7 + 1), pseudo(i * 7 + 2)) * 10.0;
                let e = |k: u32| Vec3::new(pseudo(k), pseudo(k + 1), pseudo(k + 2)) * 0.6;
                [c, c + e(i * 7 + 3), c + e(i * 7 + 4)]
            })
            .collect();
        let bvh = Bvh4::build(&tris);
        let ranges = bvh.subtree_slots();
        // The leaves under child `lane` of node `at`, by descent.
        fn leaves(bvh: &Bvh4, at: usize, lane: usize, out: &mut Vec<u32>) {
            let n = &bvh.nodes[at];
            if n.count[lane] > 0 {
                out.push(n.child[lane]);
            } else {
                let c = n.child[lane] as usize;
                for l in 0..4 {
                    if bvh.nodes[c].lo[0][l] <= bvh.nodes[c].hi[0][l] {
                        leaves(bvh, c, l, out);
                    }
                }
            }
        }
        let mut checked = 0;
        for at in 0..bvh.nodes.len() {
            for lane in 0..4 {
                if bvh.nodes[at].lo[0][lane] > bvh.nodes[at].hi[0][lane] {
                    continue;
                }
                let mut l = Vec::new();
                leaves(&bvh, at, lane, &mut l);
                l.sort_unstable();
                let (first, end) = ranges[4 * at + lane];
                assert_eq!(first, l[0] * LEAF_SIZE as u32, "node {at} lane {lane}");
                assert_eq!(end, (l[l.len() - 1] + 1) * LEAF_SIZE as u32);
                assert!(l.windows(2).all(|w| w[1] == w[0] + 1), "node {at}: {l:?}");
                checked += 1;
            }
        }
        assert!(checked > 200, "{checked} subtrees");
        let mut taken_any = 0;
        for q in 0..200u32 {
            let c = Vec3::new(
                pseudo(q * 3 + 5000),
                pseudo(q * 3 + 5001),
                pseudo(q * 3 + 5002),
            );
            let (c, r) = (Vec3A::from(c * 10.0), 1.0 + 3.0 * pseudo(q + 7000));
            let mut want = Vec::new();
            bvh.for_each_in_ball(c, r, |item| {
                if let BallItem::Leaf(leaf, count) = item {
                    want.extend(leaf * LEAF_SIZE..leaf * LEAF_SIZE + count);
                }
                false
            });
            let mut cover = vec![0u32; bvh.nodes.len() * 4 * LEAF_SIZE];
            let mut offered = 0;
            bvh.for_each_in_ball(c, r, |item| match item {
                BallItem::Subtree(i) => {
                    offered += 1;
                    let take = offered % 3 == 0;
                    if take {
                        let (first, end) = ranges[i];
                        (first..end).for_each(|k| cover[k as usize] += 1);
                        taken_any += 1;
                    }
                    take
                }
                BallItem::Leaf(leaf, count) => {
                    (leaf * LEAF_SIZE..leaf * LEAF_SIZE + count).for_each(|k| cover[k] += 1);
                    false
                }
            });
            for &k in &want {
                assert_eq!(cover[k], 1, "ball {q}: slot {k} covered {} times", cover[k]);
            }
        }
        assert!(taken_any > 100, "{taken_any} subtrees taken");
    }

    /// Reference slab test in f64.
    fn segment_enters_box(o: Vec3, d: Vec3, len: f32, lo: Vec3, hi: Vec3) -> bool {
        let (mut t0, mut t1) = (0.0f64, len as f64);
        for a in 0..3 {
            let (o, d, lo, hi) = (o[a] as f64, d[a] as f64, lo[a] as f64, hi[a] as f64);
            if d == 0.0 {
                if o < lo || o > hi {
                    return false;
                }
                continue;
            }
            let (mut n, mut f) = ((lo - o) / d, (hi - o) / d);
            if n > f {
                std::mem::swap(&mut n, &mut f);
            }
            t0 = t0.max(n);
            t1 = t1.min(f);
        }
        t0 <= t1
    }
}
