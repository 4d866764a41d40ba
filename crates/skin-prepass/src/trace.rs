//! Ray tracing for the pre-pass: a 4-wide BVH ([`crate::bvh`]) over every triangle of the scene
//! (skin and not: another surface must still block, and be recognised by its surface ID), with a
//! watertight ray/triangle test (Woop, Benthin and Wald 2013), so a probe aimed exactly through a
//! shared edge or vertex can never slip between two triangles and be a silent miss.
//!
//! Rays are two-sided. Triangles are stored in BVH leaf order, a leaf's (up to four) as one
//! struct-of-arrays packet, so one leaf costs one 4-wide test.

use crate::bvh::{BallItem, Bvh4, LEAF_SIZE, NO_PRIMITIVE};
use glam::{Vec3, Vec3A, Vec4};
use skin_core::mesh::Mesh;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub t: f32,
    /// Triangle index in the mesh.
    pub tri: u32,
    /// Barycentric weights of the triangle's three vertices.
    pub bary: Vec3,
}

/// The flag of a whole subtree among [`Tracer::ball_items`]' items.
pub const SUBTREE: u32 = 1 << 31;

/// What [`Tracer::ball_items`] does with a subtree the ball reaches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Whole {
    /// Report it as one item.
    Take,
    /// Leave it out: nothing in it is wanted.
    Skip,
    /// Walk into it.
    Enter,
}

pub struct Tracer {
    bvh: Bvh4,
    /// One packet of up to four triangles per BVH leaf, in leaf order.
    packets: Vec<Packet>,
    /// Mesh triangle of each packet slot (`bvh.primitive_indices`).
    ids: Vec<u32>,
    /// Scale-aware self-intersection offset for rays leaving the surface.
    pub epsilon: f32,
}

/// The direction with negative zeros made positive (adding +0.0 changes no other value), so the
/// shear's axis choice and the box test's near-plane choice agree for an axis-aligned probe.
#[inline(always)]
fn canonical(dir: Vec3) -> Vec3A {
    Vec3A::from(dir + Vec3::ZERO)
}

/// A leaf's triangles side by side: `v[corner][axis]` holds that coordinate of the corner for the
/// four slots. Unused slots hold NaN, which fails every comparison of the test.
#[derive(Clone, Copy)]
struct Packet {
    v: [[Vec4; 3]; 3],
}

impl Packet {
    fn corners(&self, lane: usize) -> [Vec3A; 3] {
        self.v
            .map(|c| Vec3A::new(c[0][lane], c[1][lane], c[2][lane]))
    }
}

/// Per-ray constants of the watertight test: the axis permutation and shear that map the ray to
/// +z through the origin.
struct Shear {
    org: Vec3A,
    k: [usize; 3],
    s: [f32; 3],
}

impl Shear {
    fn new(org: Vec3A, dir: Vec3A) -> Shear {
        let a = dir.abs();
        let kz = if a.x > a.y {
            if a.x > a.z {
                0
            } else {
                2
            }
        } else if a.y > a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        if dir[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        Shear {
            org,
            k: [kx, ky, kz],
            s: [dir[kx] / dir[kz], dir[ky] / dir[kz], 1.0 / dir[kz]],
        }
    }

    /// Returns (t, barycentrics) for a hit with t in [tmin, tmax].
    #[inline(always)]
    fn intersect(&self, v: &[Vec3A; 3], tmin: f32, tmax: f32) -> Option<(f32, Vec3)> {
        let [kx, ky, kz] = self.k;
        let [sx, sy, sz] = self.s;
        let a = v[0] - self.org;
        let b = v[1] - self.org;
        let c = v[2] - self.org;
        let ax = a[kx] - sx * a[kz];
        let ay = a[ky] - sy * a[kz];
        let bx = b[kx] - sx * b[kz];
        let by = b[ky] - sy * b[kz];
        let cx = c[kx] - sx * c[kz];
        let cy = c[ky] - sy * c[kz];
        let mut u = cx * by - cy * bx;
        let mut vv = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || vv == 0.0 || w == 0.0 {
            // On an edge in single precision: decide it in double, so two triangles sharing the
            // edge agree on who owns the ray (the watertightness guarantee).
            u = (cx as f64 * by as f64 - cy as f64 * bx as f64) as f32;
            vv = (ax as f64 * cy as f64 - ay as f64 * cx as f64) as f32;
            w = (bx as f64 * ay as f64 - by as f64 * ax as f64) as f32;
        }
        if (u < 0.0 || vv < 0.0 || w < 0.0) && (u > 0.0 || vv > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + vv + w;
        if det == 0.0 {
            return None;
        }
        let t_scaled = u * (sz * a[kz]) + vv * (sz * b[kz]) + w * (sz * c[kz]);
        let t = t_scaled / det;
        if !(t >= tmin && t <= tmax) {
            return None;
        }
        // The first weight is 1 - the others, so the three sum to 1 exactly: a point or uv
        // interpolated with them then lies on the triangle's plane, not scaled off it by the
        // rounding of three independent divisions (which at |p| ~ 1 moves it by ~1e-7, enough
        // for exp(-s r) of a fast channel to notice).
        let inv = 1.0 / det;
        let (b1, b2) = (vv * inv, w * inv);
        Some((t, Vec3::new(1.0 - b1 - b2, b1, b2)))
    }
}

impl Shear {
    /// The watertight test on a packet's four triangles at once (the same arithmetic as
    /// [`Shear::intersect`], lane by lane): calls `hit(lane, t, bary)` for each slot hit with t in
    /// [tmin, tmax]. A lane whose edge function is exactly zero (a ray through an edge or vertex)
    /// is decided by the scalar test, which redoes it in double precision.
    #[inline(always)]
    fn intersect4(
        &self,
        p: &Packet,
        lanes: u32,
        tmin: f32,
        tmax: f32,
        mut hit: impl FnMut(usize, f32, Vec3),
    ) {
        let [kx, ky, kz] = self.k;
        let (ox, oy, oz) = (
            Vec4::splat(self.org[kx]),
            Vec4::splat(self.org[ky]),
            Vec4::splat(self.org[kz]),
        );
        let (sx, sy, sz) = (
            Vec4::splat(self.s[0]),
            Vec4::splat(self.s[1]),
            Vec4::splat(self.s[2]),
        );
        let rel = |c: usize| (p.v[c][kx] - ox, p.v[c][ky] - oy, p.v[c][kz] - oz);
        let (a_x, a_y, a_z) = rel(0);
        let (b_x, b_y, b_z) = rel(1);
        let (c_x, c_y, c_z) = rel(2);
        let ax = a_x - sx * a_z;
        let ay = a_y - sy * a_z;
        let bx = b_x - sx * b_z;
        let by = b_y - sy * b_z;
        let cx = c_x - sx * c_z;
        let cy = c_y - sy * c_z;
        let u = cx * by - cy * bx;
        let v = ax * cy - ay * cx;
        let w = bx * ay - by * ax;
        let zero = Vec4::ZERO;
        let on_edge = (u.cmpeq(zero) | v.cmpeq(zero) | w.cmpeq(zero)).bitmask() & lanes;
        let inside = (u.cmpge(zero) & v.cmpge(zero) & w.cmpge(zero))
            | (u.cmple(zero) & v.cmple(zero) & w.cmple(zero));
        let det = u + v + w;
        let t_scaled = u * (sz * a_z) + v * (sz * b_z) + w * (sz * c_z);
        let t = t_scaled / det;
        let ok = inside & det.cmpne(zero) & t.cmpge(Vec4::splat(tmin)) & t.cmple(Vec4::splat(tmax));
        let mut mask = ok.bitmask() & lanes & !on_edge;
        if mask != 0 {
            let inv = Vec4::ONE / det;
            let (b1, b2) = (v * inv, w * inv);
            while mask != 0 {
                let i = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                hit(i, t[i], Vec3::new(1.0 - b1[i] - b2[i], b1[i], b2[i]));
            }
        }
        let mut edge = on_edge;
        while edge != 0 {
            let i = edge.trailing_zeros() as usize;
            edge &= edge - 1;
            if let Some((t, bary)) = self.intersect(&p.corners(i), tmin, tmax) {
                hit(i, t, bary);
            }
        }
    }
}

/// At most this many hits are kept along one probe segment; more are counted as overflow.
pub const MAX_SEGMENT_HITS: usize = 24;

/// A fixed-capacity list of hits, reused across probes so the hot loop does not allocate.
pub struct HitList {
    pub hits: [Hit; MAX_SEGMENT_HITS],
    pub len: usize,
    pub overflow: u32,
}

impl Default for HitList {
    fn default() -> Self {
        HitList {
            hits: [Hit {
                t: 0.0,
                tri: 0,
                bary: Vec3::ZERO,
            }; MAX_SEGMENT_HITS],
            len: 0,
            overflow: 0,
        }
    }
}

impl HitList {
    pub fn as_slice(&self) -> &[Hit] {
        &self.hits[..self.len]
    }
}

impl Tracer {
    pub fn new(mesh: &Mesh) -> Tracer {
        let corners: Vec<[Vec3; 3]> = (0..mesh.triangles.len())
            .map(|t| mesh.triangle_positions(t))
            .collect();
        let bvh = Bvh4::build(&corners);
        let ids = bvh.primitive_indices.clone();
        let packets = ids
            .chunks(LEAF_SIZE)
            .map(|slots| {
                let mut v = [[Vec4::splat(f32::NAN); 3]; 3];
                for (lane, &id) in slots.iter().enumerate() {
                    if id != NO_PRIMITIVE {
                        for (c, corner) in corners[id as usize].iter().enumerate() {
                            for a in 0..3 {
                                v[c][a][lane] = corner[a];
                            }
                        }
                    }
                }
                Packet { v }
            })
            .collect();
        let (lo, hi) = mesh.bounds();
        let extent = (hi - lo).length();
        let magnitude = lo.abs().max(hi.abs()).max_element();
        Tracer {
            bvh,
            packets,
            ids,
            epsilon: 1e-5 * extent + 64.0 * f32::EPSILON * magnitude,
        }
    }

    /// The closest hit with t in [tmin, tmax]. Ties (a ray through a shared edge) go to the lower
    /// triangle index, so the answer does not depend on traversal order.
    pub fn closest(&self, org: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Option<Hit> {
        let (o, d) = (Vec3A::from(org), canonical(dir));
        let shear = Shear::new(o, d);
        let mut best: Option<Hit> = None;
        self.bvh.closest_leaf(o, d, tmin, tmax, |leaf, count, far| {
            let mut far = far;
            let lanes = (1u32 << count) - 1;
            shear.intersect4(&self.packets[leaf], lanes, tmin, far, |lane, t, bary| {
                let tri = self.ids[leaf * LEAF_SIZE + lane];
                let better = match best {
                    None => true,
                    Some(b) => t < b.t || (t == b.t && tri < b.tri),
                };
                if better {
                    best = Some(Hit { t, tri, bary });
                    // Shrink the segment to t itself (not below it), so a tie at exactly t in
                    // another leaf is still reached and the lower index can win.
                    far = far.min(t);
                }
            });
            far
        });
        best
    }

    /// Every hit on the segment `org + t dir`, t in [tmin, tmax], sorted by t. A hit reported by two
    /// triangles that share the edge or vertex it lies on is kept once.
    pub fn all_hits(&self, org: Vec3, dir: Vec3, tmin: f32, tmax: f32, out: &mut HitList) {
        out.len = 0;
        let (o, d) = (Vec3A::from(org), canonical(dir));
        let shear = Shear::new(o, d);
        self.bvh.for_each_leaf(o, d, tmin, tmax, |leaf, count| {
            let lanes = (1u32 << count) - 1;
            shear.intersect4(&self.packets[leaf], lanes, tmin, tmax, |lane, t, bary| {
                if out.len < MAX_SEGMENT_HITS {
                    out.hits[out.len] = Hit {
                        t,
                        tri: self.ids[leaf * LEAF_SIZE + lane],
                        bary,
                    };
                    out.len += 1;
                } else {
                    out.overflow += 1;
                }
            });
        });
        out.sort_and_dedupe((tmax - tmin).abs().max(tmax.abs()));
    }

    /// The BVH slots of every triangle that may come within `r` of `center` (its leaf's box
    /// does; a caller tests the triangle itself), appended to `out` in no particular order, each
    /// once. [`Tracer::slot_triangles`] maps a slot to its mesh triangle; a table kept in slot
    /// order is read in runs, since a leaf's triangles, and neighbouring leaves, are neighbours.
    pub fn slots_in_ball(&self, center: Vec3, r: f32, out: &mut Vec<u32>) {
        self.ball_items(center, r, |_| Whole::Enter, out);
    }

    /// [`Self::slots_in_ball`] with whole subtrees decided at once: `subtree(index)` (index into
    /// [`Self::subtree_slots`]) takes one, appended as `SUBTREE | index`, skips one (nothing of
    /// it appended) or enters it. The other slots are appended as they are, in the walk's order
    /// (neighbours near each other).
    pub fn ball_items(
        &self,
        center: Vec3,
        r: f32,
        mut subtree: impl FnMut(usize) -> Whole,
        out: &mut Vec<u32>,
    ) {
        self.bvh
            .for_each_in_ball(Vec3A::from(center), r, |item| match item {
                BallItem::Subtree(i) => match subtree(i) {
                    Whole::Take => {
                        out.push(SUBTREE | i as u32);
                        true
                    }
                    Whole::Skip => true,
                    Whole::Enter => false,
                },
                BallItem::Leaf(leaf, count) => {
                    let first = (leaf * LEAF_SIZE) as u32;
                    out.extend(first..first + count as u32);
                    false
                }
            });
    }

    /// The BVH slots under every subtree ([`Bvh4::subtree_slots`]).
    pub fn subtree_slots(&self) -> Vec<(u32, u32)> {
        self.bvh.subtree_slots()
    }

    /// The mesh triangle in each BVH slot ([`NO_PRIMITIVE`] in a leaf's unused slots).
    pub fn slot_triangles(&self) -> &[u32] {
        &self.ids
    }

    /// BVH nodes visited and triangles tested by [`Tracer::all_hits`] on this segment.
    pub fn visit_counts(&self, org: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> (u32, u32) {
        self.bvh
            .visit_counts(Vec3A::from(org), canonical(dir), tmin, tmax)
    }
}

impl HitList {
    /// Sort by t (then triangle) and drop edge/vertex duplicates: the same point reported by
    /// neighbouring triangles that share the edge or vertex it lies on. `scale` sets the t
    /// tolerance (1e-6 of it).
    pub fn sort_and_dedupe(&mut self, scale: f32) {
        let hits = &mut self.hits[..self.len];
        hits.sort_unstable_by(|a, b| a.t.total_cmp(&b.t).then(a.tri.cmp(&b.tri)));
        let tol = 1e-6 * scale;
        let mut w = 0;
        for r in 0..self.len {
            if w > 0
                && (self.hits[r].t - self.hits[w - 1].t).abs() <= tol
                && on_boundary(self.hits[r].bary)
                && on_boundary(self.hits[w - 1].bary)
            {
                continue;
            }
            self.hits[w] = self.hits[r];
            w += 1;
        }
        self.len = w;
    }
}

/// Whether barycentrics lie on an edge or vertex of their triangle (within rounding).
fn on_boundary(b: Vec3) -> bool {
    b.min_element() <= 1e-5
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec2;
    use skin_core::mesh::Primitive;

    /// A flat grid of n x n quads on z = 0, each split into two triangles.
    pub fn grid(n: usize) -> Mesh {
        let mut m = Mesh::default();
        for j in 0..=n {
            for i in 0..=n {
                let uv = Vec2::new(i as f32 / n as f32, j as f32 / n as f32);
                m.positions
                    .push(Vec3::new(uv.x * 2.0 - 1.0, uv.y * 2.0 - 1.0, 0.0));
                m.uvs.push(uv);
                m.normals.push(Vec3::Z);
            }
        }
        let idx = |i: usize, j: usize| (j * (n + 1) + i) as u32;
        for j in 0..n {
            for i in 0..n {
                m.triangles
                    .push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
                m.triangles
                    .push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            }
        }
        m.tri_primitive = vec![0; m.triangles.len()];
        m.primitives.push(Primitive {
            label: "grid".into(),
            mesh_name: "grid".into(),
            material_name: String::new(),
            is_skin: true,
            first_vertex: 0,
            vertex_count: m.positions.len() as u32,
            first_triangle: 0,
            triangle_count: m.triangles.len() as u32,
            material: None,
        });
        m.compute_tangents();
        m
    }

    /// Rays aimed exactly at shared edges and vertices of the grid (and at the diagonal edges)
    /// never slip through, and an all-hits query reports the point once.
    #[test]
    fn rays_through_shared_edges_and_vertices_always_hit_once() {
        let n = 8;
        let m = grid(n);
        let tr = Tracer::new(&m);
        let mut list = HitList::default();
        let mut count = 0;
        for j in 1..n {
            for i in 1..n {
                let x = i as f32 / n as f32 * 2.0 - 1.0;
                let y = j as f32 / n as f32 * 2.0 - 1.0;
                let h = 0.5 / n as f32;
                for p in [
                    Vec3::new(x, y, 0.0),
                    Vec3::new(x + h, y, 0.0),
                    Vec3::new(x, y + h, 0.0),
                    Vec3::new(x + h, y + h, 0.0),
                ] {
                    for dir in [Vec3::NEG_Z, Vec3::new(0.3, -0.2, -1.0).normalize()] {
                        let org = p - dir * 1.0;
                        let hit = tr.closest(org, dir, 0.0, 2.0);
                        assert!(hit.is_some(), "slipped through at {p}");
                        assert!((hit.unwrap().t - 1.0).abs() < 1e-5);
                        tr.all_hits(org, dir, 0.0, 2.0, &mut list);
                        assert_eq!(list.len, 1, "at {p}: {:?}", list.as_slice());
                        count += 1;
                    }
                }
            }
        }
        assert!(count > 300);
    }

    /// The ball query returns every triangle with a corner inside the ball (each once), and
    /// nothing whose leaf box is out of reach.
    #[test]
    fn ball_query_finds_every_triangle_near_the_centre() {
        let m = grid(16);
        let tr = Tracer::new(&m);
        let mut out = Vec::new();
        for (c, r) in [
            (Vec3::new(0.1, -0.2, 0.0), 0.3),
            (Vec3::new(-0.9, 0.9, 0.05), 0.15),
            (Vec3::new(0.0, 0.0, 0.5), 0.6),
            (Vec3::new(0.0, 0.0, 2.0), 0.5),
        ] {
            out.clear();
            tr.slots_in_ball(c, r, &mut out);
            for slot in out.iter_mut() {
                *slot = tr.slot_triangles()[*slot as usize];
            }
            let mut sorted = out.clone();
            sorted.sort_unstable();
            sorted.dedup();
            assert_eq!(sorted.len(), out.len(), "a triangle reported twice");
            for t in 0..m.triangles.len() {
                let near = m.triangle_positions(t).iter().any(|p| p.distance(c) <= r);
                if near {
                    assert!(out.contains(&(t as u32)), "triangle {t} missed at {c}, {r}");
                }
            }
            if c.z > 1.0 {
                assert!(out.is_empty(), "{} triangles out of reach", out.len());
            }
        }
    }

    #[test]
    fn misses_outside_and_beyond_tmax() {
        let m = grid(2);
        let tr = Tracer::new(&m);
        assert!(tr
            .closest(Vec3::new(1.5, 0.0, 1.0), Vec3::NEG_Z, 0.0, 10.0)
            .is_none());
        assert!(tr
            .closest(Vec3::new(0.1, 0.1, 1.0), Vec3::NEG_Z, 0.0, 0.5)
            .is_none());
        // Two-sided: from below too.
        assert!(tr
            .closest(Vec3::new(0.1, 0.1, -1.0), Vec3::Z, 0.0, 2.0)
            .is_some());
    }

    /// A direction with negative zero components (what `-axis` gives) traverses like any other.
    #[test]
    fn negative_zero_directions_hit() {
        let m = grid(4);
        let tr = Tracer::new(&m);
        let dir = -Vec3::Z; // (-0.0, -0.0, -1.0)
        assert!(dir.x.is_sign_negative());
        assert!(tr
            .closest(Vec3::new(0.1, 0.2, 1.0), dir, 0.0, 2.0)
            .is_some());
        let mut list = HitList::default();
        tr.all_hits(Vec3::new(0.1, 0.2, 1.0), dir, 0.0, 2.0, &mut list);
        assert_eq!(list.len, 1);
    }
}
