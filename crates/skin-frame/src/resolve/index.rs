//! The per-chart UV index of a frame mesh: a uniform grid over each chart's UV box listing the
//! triangles that overlap each cell, and a kd-tree of the triangles' UV centroids for snapping
//! (see the parent module's comment for the lookup rules and the hard cases).

use super::{Resolved, SNAP_STEPS};
use glam::{DVec2, Vec2, Vec3};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use rayon::prelude::*;
use skin_core::mesh::Mesh;
use skin_core::uv::NO_CHART;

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
    /// Build from a mesh's uvs and the cache chart of each of its triangles.
    pub fn new(
        mesh: &Mesh,
        tri_chart: &[u32],
        chart_count: usize,
        chart_extent: &[f32],
    ) -> UvIndex {
        let tri_uv: Vec<[Vec2; 3]> = (0..mesh.triangles.len())
            .map(|t| mesh.triangle_uvs(t))
            .collect();
        UvIndex::from_uvs(tri_uv, tri_chart, chart_count, chart_extent)
    }

    /// Build from UV triangles (the cache's rest UV triangles, or a frame mesh's) and the chart of
    /// each.
    pub fn from_uvs(
        tri_uv: Vec<[Vec2; 3]>,
        tri_chart: &[u32],
        chart_count: usize,
        chart_extent: &[f32],
    ) -> UvIndex {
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
        self.lookup_near(uv, chart, None)
    }

    /// [`Self::lookup`], with a hint for a chart that folds onto itself (a pleat of its UVs, so
    /// that two triangles of one chart contain the uv): the UV triangle of the rest triangle the
    /// sample lay on. The candidate whose UV centroid is nearest that triangle wins (inside it:
    /// distance 0), which picks the right layer on any refinement of the rest mesh.
    pub fn lookup_near(
        &self,
        uv: DVec2,
        chart: u32,
        hint: Option<[Vec2; 3]>,
    ) -> (Resolved, Lookup) {
        let Some(Some(ci)) = self.charts.get(chart as usize) else {
            return (Resolved::NONE, Lookup::Unresolved);
        };
        if let Some(r) = self.inside(ci.grid.cell(uv.as_vec2()).iter().copied(), uv, hint) {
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
    /// triangle index. With a hint (the rest UV triangle the sample lay on), candidates whose UV
    /// centroid lies in or nearest that triangle come first: in a fold of the chart (two layers of
    /// one chart over the uv) that picks the right layer.
    fn inside(
        &self,
        tris: impl Iterator<Item = u32>,
        uv: DVec2,
        hint: Option<[Vec2; 3]>,
    ) -> Option<Resolved> {
        // (distance of the centroid from the hint, -smallest barycentric, triangle): least wins.
        let mut best: Option<(f32, f32, u32, Vec3)> = None;
        let mut clear = false;
        for t in tris {
            if let Some(b) = barycentric_f64(self.tri_uv[t as usize], uv) {
                let m = b.min_element();
                if m < -1e-6 {
                    continue;
                }
                let d = match hint {
                    Some(h) => {
                        let u = self.tri_uv[t as usize];
                        closest_on_triangle(h, (u[0] + u[1] + u[2]) / 3.0).0
                    }
                    None => 0.0,
                };
                let key = (d, -m, t);
                if best.is_none_or(|(bd, bm, bt, _)| key < (bd, bm, bt)) {
                    best = Some((d, -m, t, b));
                }
                // Clearly inside, with nothing to choose between layers: no other triangle of a
                // chart without folds contains the uv.
                if m > 1e-4 && hint.is_none() {
                    clear = true;
                    break;
                }
            }
        }
        let _ = clear;
        let best = best.map(|(_, m, t, b)| (-m, t, b));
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
