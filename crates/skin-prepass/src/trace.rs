//! Ray tracing for the pre-pass: an obvhs CWBVH over every triangle of the scene (skin and not:
//! another surface must still block, and be recognised by its surface ID), with a watertight
//! ray/triangle test (Woop, Benthin and Wald 2013). The triangle test bundled with obvhs is not
//! watertight: a probe aimed exactly through a shared edge or vertex could slip between two
//! triangles and be a silent miss, so the BVH is used for traversal only.
//!
//! Rays are two-sided. Triangles are stored in BVH leaf order so a leaf's triangles are adjacent
//! in memory.

use glam::{Vec3, Vec3A};
use obvhs::cwbvh::CwBvh;
use obvhs::ray::Ray;
use skin_core::mesh::Mesh;
use std::time::Duration;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub t: f32,
    /// Triangle index in the mesh.
    pub tri: u32,
    /// Barycentric weights of the triangle's three vertices.
    pub bary: Vec3,
}

pub struct Tracer {
    bvh: CwBvh,
    /// Triangle corners, indexed like `bvh.primitive_indices`.
    tris: Vec<[Vec3A; 3]>,
    ids: Vec<u32>,
    /// Scale-aware self-intersection offset for rays leaving the surface.
    pub epsilon: f32,
}

/// A direction obvhs traverses correctly: its CWBVH traversal picks the child order from the sign
/// bits of the direction and its inverse, and a negative zero component (what `-axis` gives for an
/// axis-aligned probe) sends the ray down the wrong octant and misses flat geometry entirely.
/// Adding +0.0 turns -0.0 into +0.0 and leaves every other value unchanged.
#[inline(always)]
fn canonical(dir: Vec3) -> Vec3A {
    Vec3A::from(dir + Vec3::ZERO)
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
        let tris: Vec<obvhs::triangle::Triangle> = (0..mesh.triangles.len())
            .map(|t| {
                let [a, b, c] = mesh.triangle_positions(t);
                obvhs::triangle::Triangle {
                    v0: a.into(),
                    v1: b.into(),
                    v2: c.into(),
                }
            })
            .collect();
        let mut params = obvhs::BvhBuildParams::very_slow_build();
        // Spatial pre-splits would list a triangle in several leaves, so an all-hits query would
        // report it twice; the probes need each triangle once.
        params.pre_split = false;
        let bvh =
            obvhs::cwbvh::builder::build_cwbvh_from_tris(&tris, params, &mut Duration::default());
        let ids = bvh.primitive_indices.clone();
        let tris = ids.iter().map(|&i| {
            let t = &tris[i as usize];
            [t.v0, t.v1, t.v2]
        });
        let tris = tris.collect();
        let (lo, hi) = mesh.bounds();
        let extent = (hi - lo).length();
        let magnitude = lo.abs().max(hi.abs()).max_element();
        Tracer {
            bvh,
            tris,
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
        let mut hit = obvhs::ray::RayHit::none();
        self.bvh
            .ray_traverse(Ray::new(o, d, tmin, tmax), &mut hit, |ray, id| {
                match shear.intersect(&self.tris[id], tmin, ray.tmax) {
                    Some((t, bary)) => {
                        let tri = self.ids[id];
                        let better = match best {
                            None => true,
                            Some(b) => t < b.t || (t == b.t && tri < b.tri),
                        };
                        if better {
                            best = Some(Hit { t, tri, bary });
                        }
                        // Returning t shrinks the ray; keep ties reachable by not shrinking past t.
                        t.next_up_f32()
                    }
                    None => f32::INFINITY,
                }
            });
        best
    }

    /// Every hit on the segment `org + t dir`, t in [tmin, tmax], sorted by t. A hit reported by two
    /// triangles that share the edge or vertex it lies on is kept once.
    pub fn all_hits(&self, org: Vec3, dir: Vec3, tmin: f32, tmax: f32, out: &mut HitList) {
        out.len = 0;
        let (o, d) = (Vec3A::from(org), canonical(dir));
        let shear = Shear::new(o, d);
        self.bvh
            .ray_traverse_anyhit(Ray::new(o, d, tmin, tmax), |_, id| {
                if let Some((t, bary)) = shear.intersect(&self.tris[id], tmin, tmax) {
                    if out.len < MAX_SEGMENT_HITS {
                        out.hits[out.len] = Hit {
                            t,
                            tri: self.ids[id],
                            bary,
                        };
                        out.len += 1;
                    } else {
                        out.overflow += 1;
                    }
                }
            });
        let hits = &mut out.hits[..out.len];
        hits.sort_unstable_by(|a, b| a.t.total_cmp(&b.t).then(a.tri.cmp(&b.tri)));
        // Drop edge/vertex duplicates: same point, reported by neighbouring triangles.
        let tol = 1e-6 * (tmax - tmin).abs().max(tmax.abs());
        let mut w = 0;
        for r in 0..out.len {
            if w > 0
                && (out.hits[r].t - out.hits[w - 1].t).abs() <= tol
                && on_boundary(out.hits[r].bary)
                && on_boundary(out.hits[w - 1].bary)
            {
                continue;
            }
            out.hits[w] = out.hits[r];
            w += 1;
        }
        out.len = w;
    }
}

/// Whether barycentrics lie on an edge or vertex of their triangle (within rounding).
fn on_boundary(b: Vec3) -> bool {
    b.min_element() <= 1e-5
}

trait NextUp {
    fn next_up_f32(self) -> f32;
}

impl NextUp for f32 {
    fn next_up_f32(self) -> f32 {
        if self.is_nan() || self == f32::INFINITY {
            return self;
        }
        if self == 0.0 {
            return f32::from_bits(1);
        }
        let bits = self.to_bits();
        f32::from_bits(if self > 0.0 { bits + 1 } else { bits - 1 })
    }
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
