//! From a cached (u,v) to a point on the frame mesh (the paper's getPoint, 4.4): per chart, a
//! uniform grid over the chart's UV box lists the triangles overlapping each cell; barycentrics
//! in UV pick the one that contains the uv, and the same barycentrics on the frame's positions
//! give the surface point. Uvs that no triangle contains fall back to a kd-tree (kiddo) over the
//! triangles' UV centroids, which finds the nearest triangles to snap to.
//!
//! Why a grid first: on LeePerrySmith (1.09 M samples) resolving through the kd-tree alone took
//! 838 ms (nearest-8 centroids, then a radius search), most of a frame's time; the grid answers
//! in one cell of a few triangles. Every lookup is restricted to the sample's chart, so mirrored halves
//! of a face, which share uvs, never swap.
//!
//! The result depends only on the UV layout, never on positions: frames that share a layout
//! resolve once and reuse it (`Resolution`).
//!
//! Hard cases:
//! - a uv on a shared edge is inside both triangles: the one with the larger smallest barycentric
//!   wins, ties to the lower index (deterministic);
//! - a uv just outside every triangle of its chart (a quantised uv on the chart's border, a
//!   rounding in the exporter) snaps to the nearest point of the nearest triangle if it is within
//!   [`SNAP_STEPS`] quantisation steps of the chart's UV box; beyond that it is unresolved and
//!   counted, and the sample contributes nothing;
//! - zero-area UV triangles belong to no chart and are never candidates; flipped triangles are
//!   their own charts.

use glam::{DVec2, Vec2, Vec3};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use rayon::prelude::*;
use skin_core::cache::CacheView;
use skin_core::mesh::Mesh;
use skin_core::uv::NO_CHART;

/// Snap tolerance, in 16-bit quantisation steps of the chart's UV box: 8 times the largest
/// rounding error of a quantised uv (half a step).
pub const SNAP_STEPS: f32 = 4.0;

/// A uv resolved to a triangle of the frame mesh and barycentrics in it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resolved {
    /// Triangle index, or `u32::MAX` when unresolved.
    pub tri: u32,
    pub b1: f32,
    pub b2: f32,
}

impl Resolved {
    pub const NONE: Resolved = Resolved {
        tri: u32::MAX,
        b1: 0.0,
        b2: 0.0,
    };

    pub fn is_resolved(&self) -> bool {
        self.tri != u32::MAX
    }

    pub fn bary(&self) -> Vec3 {
        Vec3::new(1.0 - self.b1 - self.b2, self.b1, self.b2)
    }
}

/// Triangles overlapping each cell of a uniform grid over a chart's UV box (CSR layout).
struct Grid {
    origin: Vec2,
    inv_cell: Vec2,
    nx: u32,
    ny: u32,
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    fn new(tri_uv: &[[Vec2; 3]], tris: &[u32]) -> Grid {
        let mut lo = Vec2::splat(f32::INFINITY);
        let mut hi = Vec2::splat(f32::NEG_INFINITY);
        for &t in tris {
            for p in tri_uv[t as usize] {
                lo = lo.min(p);
                hi = hi.max(p);
            }
        }
        let size = (hi - lo).max(Vec2::splat(1e-12));
        // About four cells per triangle (a triangle's box covers a few cells, so a cell then
        // lists about two triangles), at most 2048 cells a side. Measured on LeePerrySmith: one
        // cell per triangle spent 47% of a frame job testing candidates.
        let n = (4.0 * tris.len() as f32).sqrt().ceil().clamp(1.0, 2048.0);
        let aspect = (size.x / size.y).clamp(1e-3, 1e3).sqrt();
        let nx = (n * aspect).ceil().clamp(1.0, 2048.0) as u32;
        let ny = (n / aspect).ceil().clamp(1.0, 2048.0) as u32;
        let inv_cell = Vec2::new(nx as f32, ny as f32) / size;
        let cell_range = |t: u32| {
            let uv = tri_uv[t as usize];
            let a = ((uv[0].min(uv[1]).min(uv[2]) - lo) * inv_cell).floor();
            let b = ((uv[0].max(uv[1]).max(uv[2]) - lo) * inv_cell).floor();
            let x0 = (a.x.max(0.0) as u32).min(nx - 1);
            let y0 = (a.y.max(0.0) as u32).min(ny - 1);
            let x1 = (b.x.max(0.0) as u32).min(nx - 1);
            let y1 = (b.y.max(0.0) as u32).min(ny - 1);
            (x0, y0, x1, y1)
        };
        let mut count = vec![0u32; (nx * ny) as usize + 1];
        for &t in tris {
            let (x0, y0, x1, y1) = cell_range(t);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    count[(y * nx + x) as usize + 1] += 1;
                }
            }
        }
        for i in 1..count.len() {
            count[i] += count[i - 1];
        }
        let start = count.clone();
        let mut fill = count;
        let mut items = vec![0u32; start[start.len() - 1] as usize];
        for &t in tris {
            let (x0, y0, x1, y1) = cell_range(t);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let c = (y * nx + x) as usize;
                    items[fill[c] as usize] = t;
                    fill[c] += 1;
                }
            }
        }
        Grid {
            origin: lo,
            inv_cell,
            nx,
            ny,
            start,
            items,
        }
    }

    /// Triangles of the cell holding `uv` (empty outside the box).
    fn cell(&self, uv: Vec2) -> &[u32] {
        let g = (uv - self.origin) * self.inv_cell;
        if !(g.x >= 0.0 && g.y >= 0.0) {
            return &[];
        }
        let (x, y) = (g.x as u32, g.y as u32);
        // The box's far edge belongs to the last cell.
        let (x, y) = (
            if x == self.nx && g.x <= self.nx as f32 {
                x - 1
            } else {
                x
            },
            if y == self.ny && g.y <= self.ny as f32 {
                y - 1
            } else {
                y
            },
        );
        if x >= self.nx || y >= self.ny {
            return &[];
        }
        let c = (y * self.nx + x) as usize;
        &self.items[self.start[c] as usize..self.start[c + 1] as usize]
    }
}

struct ChartIndex {
    grid: Grid,
    tree: ImmutableKdTree<f32, u32, 2, 32>,
    /// Triangle index of each tree item.
    tris: Vec<u32>,
    /// Largest centroid-to-corner distance of the chart's triangles: any triangle containing a uv
    /// has its centroid within this radius of it.
    reach: f32,
    snap: f32,
}

/// The per-chart UV index of a mesh.
pub struct UvIndex {
    charts: Vec<Option<ChartIndex>>,
    tri_uv: Vec<[Vec2; 3]>,
}

/// How a lookup went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lookup {
    Inside,
    Snapped,
    Unresolved,
}

impl UvIndex {
    /// Build from the frame mesh's uvs and the cache's triangle-to-chart table.
    pub fn new(
        mesh: &Mesh,
        tri_chart: &[u32],
        chart_count: usize,
        chart_extent: &[f32],
    ) -> UvIndex {
        let tri_uv: Vec<[Vec2; 3]> = (0..mesh.triangles.len())
            .map(|t| mesh.triangle_uvs(t))
            .collect();
        let mut members: Vec<Vec<u32>> = vec![Vec::new(); chart_count];
        for (t, &c) in tri_chart.iter().enumerate() {
            if c != NO_CHART && (c as usize) < chart_count {
                members[c as usize].push(t as u32);
            }
        }
        let charts = members
            .into_par_iter()
            .enumerate()
            .map(|(c, tris)| {
                if tris.is_empty() {
                    return None;
                }
                let mut reach = 0.0_f32;
                let centroids: Vec<[f32; 2]> = tris
                    .iter()
                    .map(|&t| {
                        let uv = tri_uv[t as usize];
                        let g = (uv[0] + uv[1] + uv[2]) / 3.0;
                        for p in uv {
                            reach = reach.max(p.distance(g));
                        }
                        g.to_array()
                    })
                    .collect();
                let snap =
                    SNAP_STEPS / 65535.0 * chart_extent.get(c).copied().unwrap_or(1.0) + 1e-7;
                let grid = Grid::new(&tri_uv, &tris);
                Some(ChartIndex {
                    grid,
                    tree: ImmutableKdTree::new_from_slice(&centroids),
                    tris,
                    reach: reach * (1.0 + 1e-5) + 1e-7,
                    snap,
                })
            })
            .collect();
        UvIndex { charts, tri_uv }
    }

    /// Find `uv` among `chart`'s triangles: the grid cell's triangles first (every triangle that
    /// can contain the uv overlaps its cell, so a miss there is a true miss); then, to snap, every
    /// triangle whose centroid is within the chart's reach, from the kd-tree.
    pub fn lookup(&self, uv: DVec2, chart: u32) -> (Resolved, Lookup) {
        let Some(Some(ci)) = self.charts.get(chart as usize) else {
            return (Resolved::NONE, Lookup::Unresolved);
        };
        if let Some(r) = self.inside(ci.grid.cell(uv.as_vec2()).iter().copied(), uv) {
            return (r, Lookup::Inside);
        }
        let uv = uv.as_vec2();
        let q = uv.to_array();
        let r = ci.reach + ci.snap;
        let found = ci.tree.within_unsorted::<SquaredEuclidean>(&q, r * r);
        // Outside every triangle: nearest point of the nearest triangle, if close enough.
        let mut best: Option<(f32, u32, Vec3)> = None;
        for nb in &found {
            let t = ci.tris[nb.item as usize];
            let (d, b) = closest_on_triangle(self.tri_uv[t as usize], uv);
            if best.is_none_or(|(bd, bt, _)| d < bd || (d == bd && t < bt)) {
                best = Some((d, t, b));
            }
        }
        match best {
            Some((d, t, b)) if d <= ci.snap => (
                Resolved {
                    tri: t,
                    b1: b.y,
                    b2: b.z,
                },
                Lookup::Snapped,
            ),
            _ => (Resolved::NONE, Lookup::Unresolved),
        }
    }

    /// The candidate that contains `uv` best: largest smallest barycentric, ties to the lower
    /// triangle index.
    fn inside(&self, tris: impl Iterator<Item = u32>, uv: DVec2) -> Option<Resolved> {
        let mut best: Option<(f32, u32, Vec3)> = None;
        for t in tris {
            if let Some(b) = barycentric_f64(self.tri_uv[t as usize], uv) {
                let m = b.min_element();
                if m >= -1e-6 && best.is_none_or(|(bm, bt, _)| m > bm || (m == bm && t < bt)) {
                    best = Some((m, t, b));
                }
                // Clearly inside: no other triangle of a non-folded chart can contain the uv.
                if m > 1e-4 {
                    break;
                }
            }
        }
        best.map(|(_, t, b)| {
            let b = b.max(Vec3::ZERO);
            let b = b / b.element_sum();
            Resolved {
                tri: t,
                b1: b.y,
                b2: b.z,
            }
        })
    }
}

/// Barycentrics of `p` in a UV triangle, computed in f64: a full-precision cache's uv then
/// resolves to the pre-pass's hit to within f32 rounding of the barycentrics themselves.
fn barycentric_f64(uv: [Vec2; 3], p: DVec2) -> Option<Vec3> {
    let [a, b, c] = uv.map(|v| v.as_dvec2());
    let det = (b - a).perp_dot(c - a);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let l1 = (p - a).perp_dot(c - a) / det;
    let l2 = (b - a).perp_dot(p - a) / det;
    Some(glam::DVec3::new(1.0 - l1 - l2, l1, l2).as_vec3())
}

/// Distance from `p` to the 2-D triangle and the barycentrics of the closest point.
fn closest_on_triangle(uv: [Vec2; 3], p: Vec2) -> (f32, Vec3) {
    let mut best = (f32::INFINITY, Vec3::X);
    for k in 0..3 {
        let (a, b) = (uv[k], uv[(k + 1) % 3]);
        let ab = b - a;
        let len2 = ab.length_squared();
        let t = if len2 > 0.0 {
            ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = a + ab * t;
        let d = q.distance(p);
        if d < best.0 {
            let mut bary = [0.0; 3];
            bary[k] = 1.0 - t;
            bary[(k + 1) % 3] = t;
            best = (d, Vec3::from_array(bary));
        }
    }
    best
}

/// Counts of how the cache's samples resolved.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ResolveStats {
    pub inside: u64,
    pub snapped: u64,
    pub unresolved: u64,
}

impl ResolveStats {
    fn add(&mut self, l: Lookup) {
        match l {
            Lookup::Inside => self.inside += 1,
            Lookup::Snapped => self.snapped += 1,
            Lookup::Unresolved => self.unresolved += 1,
        }
    }
    fn merge(mut self, o: ResolveStats) -> ResolveStats {
        self.inside += o.inside;
        self.snapped += o.snapped;
        self.unresolved += o.unresolved;
        self
    }
}

/// Every cached uv resolved on one UV layout: reused by all frames that share it.
pub struct Resolution {
    pub points: Vec<Resolved>,
    pub front: Vec<Resolved>,
    pub back: Vec<Resolved>,
    /// How the front and back samples resolved.
    pub stats: ResolveStats,
    /// How the shading points resolved (texel points are looked up by uv, vertex points are not).
    pub point_stats: ResolveStats,
    pub fingerprint: u64,
}

impl Resolution {
    /// Resolve every point and sample of `cache` on `mesh` (whose layout the caller has checked).
    /// Vertex points need no lookup: they are the mesh's vertices.
    pub fn new(cache: &CacheView, mesh: &Mesh) -> Resolution {
        let extent: Vec<f32> = cache
            .charts
            .iter()
            .map(|c| (c.uv_max[0] - c.uv_min[0]).max(c.uv_max[1] - c.uv_min[1]))
            .collect();
        let index = UvIndex::new(mesh, cache.tri_chart, cache.charts.len(), &extent);
        // Vertex points: any incident triangle of the vertex, with the vertex's barycentric 1.
        let mut vtx_tri = vec![(u32::MAX, 0u8); mesh.positions.len()];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            for (k, &v) in tri.iter().enumerate() {
                if vtx_tri[v as usize].0 == u32::MAX {
                    vtx_tri[v as usize] = (t as u32, k as u8);
                }
            }
        }
        let chunk = 4096;
        let points: Vec<(Resolved, Lookup)> = cache
            .points
            .par_iter()
            .with_min_len(chunk)
            .map(|p| {
                if p.vertex != u32::MAX {
                    match vtx_tri.get(p.vertex as usize) {
                        Some(&(t, k)) if t != u32::MAX => {
                            let mut b = [0.0f32; 3];
                            b[k as usize] = 1.0;
                            (
                                Resolved {
                                    tri: t,
                                    b1: b[1],
                                    b2: b[2],
                                },
                                Lookup::Inside,
                            )
                        }
                        _ => (Resolved::NONE, Lookup::Unresolved),
                    }
                } else {
                    index.lookup(DVec2::new(p.u as f64, p.v as f64), p.chart)
                }
            })
            .collect();
        let front: Vec<(Resolved, Lookup)> = (0..cache.front_len())
            .into_par_iter()
            .with_min_len(chunk)
            .map(|i| {
                let (uv, chart) = cache.front_uv(i);
                index.lookup(uv, chart)
            })
            .collect();
        let back: Vec<(Resolved, Lookup)> = (0..cache.back_len())
            .into_par_iter()
            .with_min_len(chunk)
            .map(|i| {
                let s = cache.back(i);
                index.lookup(s.uv, s.chart)
            })
            .collect();
        let mut stats = ResolveStats::default();
        let split = |v: Vec<(Resolved, Lookup)>, stats: &mut ResolveStats| -> Vec<Resolved> {
            let s = v.par_iter().fold(ResolveStats::default, |mut a, (_, l)| {
                a.add(*l);
                a
            });
            *stats = stats.merge(s.reduce(ResolveStats::default, ResolveStats::merge));
            v.into_iter().map(|(r, _)| r).collect()
        };
        let mut point_stats = ResolveStats::default();
        let points = split(points, &mut point_stats);
        let front = split(front, &mut stats);
        let back = split(back, &mut stats);
        Resolution {
            points,
            front,
            back,
            stats,
            point_stats,
            fingerprint: cache.header.uv_fingerprint,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skin_core::uv::UvLayout;
    use skin_fixtures::shapes;

    fn index_for(mesh: &Mesh) -> (UvIndex, UvLayout) {
        let l = UvLayout::analyse(mesh, 64);
        let ext: Vec<f32> = l
            .charts
            .iter()
            .map(|c| (c.uv_max - c.uv_min).max_element())
            .collect();
        (UvIndex::new(mesh, &l.tri_chart, l.charts.len(), &ext), l)
    }

    #[test]
    fn every_interior_uv_resolves_to_its_own_triangle() {
        let m = shapes::uv_sphere(1.0, 24, 12);
        let (idx, l) = index_for(&m);
        for t in 0..m.triangles.len() {
            let uv = m.triangle_uvs(t);
            let b = Vec3::new(0.2, 0.3, 0.5);
            let p = uv[0] * b.x + uv[1] * b.y + uv[2] * b.z;
            let (r, how) = idx.lookup(p.as_dvec2(), l.tri_chart[t]);
            assert_eq!(how, Lookup::Inside);
            assert_eq!(r.tri, t as u32);
            assert!((r.bary() - b).abs().max_element() < 1e-4);
        }
    }

    #[test]
    fn near_misses_snap_and_far_ones_do_not() {
        let m = shapes::plane(1.0, 4);
        let (idx, l) = index_for(&m);
        // Just outside the chart's left border (uv in [0,1]): 1 quantisation step out.
        let (r, how) = idx.lookup(DVec2::new(-1.0 / 65535.0, 0.5), l.tri_chart[0]);
        assert_eq!(how, Lookup::Snapped);
        assert!(r.is_resolved());
        let (r, how) = idx.lookup(DVec2::new(-0.01, 0.5), l.tri_chart[0]);
        assert_eq!(how, Lookup::Unresolved);
        assert!(!r.is_resolved());
        // A chart that does not exist.
        assert_eq!(idx.lookup(DVec2::splat(0.5), 99).1, Lookup::Unresolved);
    }

    /// The rule the module states for a uv that several triangles contain: the larger smallest
    /// barycentric wins, ties go to the lower triangle index. At a grid vertex every incident
    /// triangle has smallest barycentric 0, so the lowest incident index must win; on an edge
    /// shared by two triangles, the lower of the two; a hair inside one of them, that one.
    #[test]
    fn shared_edges_and_vertices_follow_the_tie_break_rule() {
        let m = shapes::plane(1.0, 4);
        let (idx, l) = index_for(&m);
        let chart = l.tri_chart[0];
        // A grid vertex (uv 0.5, 0.5 is vertex (2, 2) of the 5 x 5 grid): up to six triangles.
        let v = 2 * 5 + 2;
        let lowest = (0..m.triangles.len())
            .find(|&t| m.triangles[t].contains(&v))
            .unwrap() as u32;
        let (r, how) = idx.lookup(DVec2::new(0.5, 0.5), chart);
        assert_eq!(how, Lookup::Inside);
        assert_eq!(r.tri, lowest, "vertex: not the lowest incident triangle");
        let [p0, p1, p2] = m.triangle_positions(r.tri as usize);
        let b = r.bary();
        assert!((p0 * b.x + p1 * b.y + p2 * b.z).distance(Vec3::ZERO) < 1e-6);
        // The diagonal edge of the first quad, between triangles 0 and 1: its midpoint.
        let uv = |t: usize, k: usize| m.uvs[m.triangles[t][k] as usize];
        let (a, c) = (uv(0, 0), uv(0, 2));
        assert!(
            m.triangles[1].contains(&m.triangles[0][0])
                && m.triangles[1].contains(&m.triangles[0][2])
        );
        let mid = ((a + c) * 0.5).as_dvec2();
        assert_eq!(idx.lookup(mid, chart).0.tri, 0, "edge: not the lower index");
        // Just inside triangle 1 (towards its third corner): triangle 1 has the larger smallest
        // barycentric and wins although 0 is the lower index.
        let inward = (uv(1, 2).as_dvec2() - mid) * 1e-3;
        assert_eq!(
            idx.lookup(mid + inward, chart).0.tri,
            1,
            "interior: not the containing triangle"
        );
    }
}
