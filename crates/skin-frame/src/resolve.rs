//! From the cache's samples to points of the frame mesh (the paper's getPoint, 4.4).
//!
//! A cached sample is a (u,v) on the rest pose's UV layout, stored as the rest triangle and
//! barycentrics that give it. Two ways to find it on a frame mesh:
//! - **same topology** (the frame's topology hash is the cache's: the rest triangles, moved):
//!   the rest (triangle, barycentrics) are the frame's, with no lookup (a decode of the records);
//! - **by (u,v)** (any other tessellation with the cache's UV charts: subdivided, renumbered,
//!   re-exported): the frame's charts are matched to the cache's ([`skin_core::uv::match_charts`]),
//!   then each sample's uv is looked up among the frame triangles of its chart: a uniform grid
//!   over the chart's UV box lists the triangles overlapping each cell; barycentrics in UV pick
//!   the one that contains the uv. Uvs that no triangle contains (a hair outside a chart's border,
//!   from the other tessellation's rounding) snap to the nearest triangle found by a kd-tree
//!   (kiddo) over the triangles' UV centroids, within [`SNAP_STEPS`] 16-bit steps of the chart's
//!   box; beyond that they are unresolved, counted, and contribute nothing.
//!
//! Every lookup is restricted to the sample's chart, so mirrored halves of a face, which share
//! uvs, never swap. The result depends only on the UV layout, never on positions: frames that
//! share a layout resolve once and reuse it ([`Resolution`]).
//!
//! Vertex shading points on another tessellation also need S at the frame's own surface: every
//! corner of every frame triangle finds the rest UV triangle (of its chart) containing its uv,
//! and S there is the barycentric mix of the three cached points at that rest triangle's corners
//! (`corners`): the cached points' own UV triangulation, never across a seam or a mirror line.
//!
//! Hard cases:
//! - a uv on a shared edge is inside both triangles: the one with the larger smallest barycentric
//!   wins, ties to the lower index (deterministic);
//! - zero-area UV triangles belong to no chart and are never candidates; flipped triangles are
//!   their own charts.

use glam::{DVec2, Vec2, Vec3};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use rayon::prelude::*;
use skin_core::cache::{CacheView, Samples, NO_POINT};
use skin_core::mesh::Mesh;
use skin_core::uv::{match_charts, topology_hash, ChartSignature, UvLayout, NO_CHART};
use skin_core::SkinError;
use std::path::Path;

/// Snap tolerance, in 16-bit steps of the chart's UV box (6e-5 of it): far above the rounding of
/// a re-tessellation's interpolated uvs (1e-7), far below a texel.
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

/// A sample set on the frame mesh, struct of arrays in the cache's order: the frame triangle
/// (`u32::MAX`: unresolved), the barycentrics (b1, b2) there, and `1 / pdf_uv`.
#[derive(Debug, Clone, Default)]
pub struct SampleSet {
    pub tri: Vec<u32>,
    pub bary: Vec<[f32; 2]>,
    pub inv_pdf: Vec<f32>,
    /// Back hits on another tessellation: per sample, the factor that turns the frame
    /// triangle's longest edge into the rest triangle's tessellation scale,
    /// `sqrt(uv area of the rest triangle / uv area of the frame triangle)`, so that the contact
    /// floor of [`skin_core::model::BackCone::hit_density`] is the same length the pre-pass used
    /// (without it a mesh subdivided once floors contacts at half the distance, and weights them
    /// four times). Empty means 1 (the rest topology, and front samples).
    pub floor_scale: Vec<f32>,
}

impl SampleSet {
    /// See [`Self::floor_scale`].
    #[inline]
    pub fn floor_scale(&self, j: usize) -> f32 {
        self.floor_scale.get(j).copied().unwrap_or(1.0)
    }
}

/// How the frame mesh was addressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Addressing {
    /// The rest pose's triangles: samples used as they are.
    SameTopology,
    /// Another tessellation of the same UV charts: every uv looked up.
    ByUv,
}

/// A frame-triangle corner's S: up to three cached points and their weights.
pub type CornerWeights = [(u32, f32); 3];

/// Every cached point and sample on one frame mesh's layout: reused by all frames that share it.
pub struct Resolution {
    pub addressing: Addressing,
    pub points: Vec<Resolved>,
    pub front: SampleSet,
    pub back: SampleSet,
    /// How the front and back samples resolved.
    pub stats: ResolveStats,
    /// How the shading points resolved.
    pub point_stats: ResolveStats,
    /// The cache chart of every frame triangle (`NO_CHART` for none).
    pub tri_chart: Vec<u32>,
    /// Vertex caches on another tessellation: per frame triangle, per corner, the cached points
    /// S is interpolated from (see the module comment). None on the rest topology, where S is
    /// per vertex.
    pub corners: Option<Vec<[CornerWeights; 3]>>,
}

/// The UV triangle of rest triangle `t`.
fn rest_tri_uv(cache: &CacheView, t: u32) -> [Vec2; 3] {
    let u = &cache.rest_uv[t as usize];
    [
        Vec2::new(u[0], u[1]),
        Vec2::new(u[2], u[3]),
        Vec2::new(u[4], u[5]),
    ]
}

/// Decode a sample set for the rest topology: the records as they are, densities inverted.
fn decode_same(s: &Samples) -> SampleSet {
    let n = s.len();
    let idx: Vec<usize> = (0..n).collect();
    let bary = idx.par_iter().with_min_len(4096).map(|&i| {
        let (b1, b2) = s.bary(i);
        [b1, b2]
    });
    let inv_pdf = idx.par_iter().with_min_len(4096).map(|&i| 1.0 / s.pdf(i));
    SampleSet {
        tri: s.tri.to_vec(),
        bary: bary.collect(),
        inv_pdf: inv_pdf.collect(),
        floor_scale: Vec::new(),
    }
}

impl Resolution {
    /// Address every point and sample of `cache` on `mesh`, or refuse a mesh whose UV layout is
    /// not the cache's (`mesh_path` and `cache_path` name the files in the error).
    pub fn new(
        cache: &CacheView,
        mesh: &Mesh,
        cache_path: &Path,
        mesh_path: &Path,
    ) -> Result<Resolution, SkinError> {
        let same = topology_hash(mesh) == cache.header.topology_hash
            && mesh.triangles.len() == cache.header.triangle_count as usize;
        if same {
            return Ok(Resolution::same_topology(cache));
        }
        let layout = UvLayout::charts_only(mesh);
        let sig: Vec<ChartSignature> = cache
            .charts
            .iter()
            .map(|c| ChartSignature {
                uv_min: Vec2::from(c.uv_min),
                uv_max: Vec2::from(c.uv_max),
                flipped: c.flags & skin_core::uv::CHART_FLIPPED != 0,
                uv_area: c.uv_area,
                uv_centroid: Vec2::from(c.uv_centroid),
                centroid: Vec3::from(c.rest_centroid),
            })
            .collect();
        let map = match_charts(&sig, &layout).map_err(|detail| SkinError::LayoutMismatch {
            cache: cache_path.to_path_buf(),
            mesh: mesh_path.to_path_buf(),
            detail: format!("the mesh's UV layout is not the cache's: {detail}"),
        })?;
        let tri_chart: Vec<u32> = layout
            .tri_chart
            .iter()
            .map(|&c| {
                if c == NO_CHART {
                    NO_CHART
                } else {
                    map[c as usize]
                }
            })
            .collect();
        Ok(Resolution::by_uv(cache, mesh, tri_chart))
    }

    /// The rest topology: records decoded, nothing looked up.
    fn same_topology(cache: &CacheView) -> Resolution {
        let points = cache
            .points
            .iter()
            .map(|p| Resolved {
                tri: p.tri,
                b1: p.b1,
                b2: p.b2,
            })
            .collect::<Vec<_>>();
        let (front, back) = rayon::join(|| decode_same(&cache.front), || decode_same(&cache.back));
        let n = (front.tri.len() + back.tri.len()) as u64;
        Resolution {
            addressing: Addressing::SameTopology,
            point_stats: ResolveStats {
                inside: points.len() as u64,
                ..Default::default()
            },
            points,
            front,
            back,
            stats: ResolveStats {
                inside: n,
                ..Default::default()
            },
            tri_chart: cache.tri_chart.to_vec(),
            corners: None,
        }
    }

    /// Another tessellation: every point and sample looked up by its (u,v) in its chart.
    fn by_uv(cache: &CacheView, mesh: &Mesh, tri_chart: Vec<u32>) -> Resolution {
        let extent: Vec<f32> = cache
            .charts
            .iter()
            .map(|c| (c.uv_max[0] - c.uv_min[0]).max(c.uv_max[1] - c.uv_min[1]))
            .collect();
        let index = UvIndex::new(mesh, &tri_chart, cache.charts.len(), &extent);
        let chunk = 4096;
        let points: Vec<(Resolved, Lookup)> = cache
            .points
            .par_iter()
            .with_min_len(256)
            .map(|p| {
                index.lookup(
                    cache.rest_uv_at(p.tri, p.b1, p.b2),
                    cache.tri_chart[p.tri as usize],
                )
            })
            .collect();
        let uv_area = |t: [Vec2; 3]| 0.5 * (t[1] - t[0]).perp_dot(t[2] - t[0]).abs();
        let resolve_set = |s: &Samples, with_floor: bool| -> (SampleSet, ResolveStats) {
            let out: Vec<(Resolved, Lookup, f32, f32)> = (0..s.len())
                .into_par_iter()
                .with_min_len(chunk)
                .map(|i| {
                    let (uv, chart) = cache.sample_uv(s, i);
                    let rest = rest_tri_uv(cache, s.tri[i]);
                    let (r, l) = index.lookup_near(uv, chart, Some(rest));
                    let mut scale = 1.0;
                    if with_floor && r.is_resolved() {
                        let frame = uv_area(mesh.triangle_uvs(r.tri as usize));
                        let q = (uv_area(rest) / frame).sqrt();
                        if q.is_finite() && q > 0.0 {
                            scale = q;
                        }
                    }
                    (r, l, 1.0 / s.pdf(i), scale)
                })
                .collect();
            let mut st = ResolveStats::default();
            let mut set = SampleSet {
                tri: Vec::with_capacity(out.len()),
                bary: Vec::with_capacity(out.len()),
                inv_pdf: Vec::with_capacity(out.len()),
                floor_scale: Vec::with_capacity(if with_floor { out.len() } else { 0 }),
            };
            for (r, l, ip, scale) in out {
                st.add(l);
                set.tri.push(r.tri);
                set.bary.push([r.b1, r.b2]);
                set.inv_pdf.push(ip);
                if with_floor {
                    set.floor_scale.push(scale);
                }
            }
            (set, st)
        };
        let ((front, fs), (back, bs)) = rayon::join(
            || resolve_set(&cache.front, false),
            || resolve_set(&cache.back, true),
        );
        let mut point_stats = ResolveStats::default();
        let points: Vec<Resolved> = points
            .into_iter()
            .map(|(r, l)| {
                point_stats.add(l);
                r
            })
            .collect();
        // S at the frame's own corners, from the cached points' UV triangulation (vertex caches).
        let corners = (!cache.rest_points.is_empty()).then(|| {
            let rest_uv: Vec<[Vec2; 3]> = cache
                .rest_uv
                .iter()
                .map(|u| {
                    [
                        Vec2::new(u[0], u[1]),
                        Vec2::new(u[2], u[3]),
                        Vec2::new(u[4], u[5]),
                    ]
                })
                .collect();
            let rest_index =
                UvIndex::from_uvs(rest_uv, cache.tri_chart, cache.charts.len(), &extent);
            (0..mesh.triangles.len())
                .into_par_iter()
                .with_min_len(256)
                .map(|t| {
                    let chart = tri_chart[t];
                    let uvs = mesh.triangle_uvs(t);
                    std::array::from_fn(|k| {
                        if chart == NO_CHART {
                            return [(NO_POINT, 0.0); 3];
                        }
                        let (r, _) = rest_index.lookup(uvs[k].as_dvec2(), chart);
                        if !r.is_resolved() {
                            return [(NO_POINT, 0.0); 3];
                        }
                        let pts = cache.rest_points[r.tri as usize];
                        let b = r.bary();
                        let mut w = [(pts[0], b.x), (pts[1], b.y), (pts[2], b.z)];
                        let sum: f32 = w.iter().filter(|x| x.0 != NO_POINT).map(|x| x.1).sum();
                        for x in &mut w {
                            x.1 = if x.0 == NO_POINT || sum <= 0.0 {
                                0.0
                            } else {
                                x.1 / sum
                            };
                        }
                        w
                    })
                })
                .collect()
        });
        Resolution {
            addressing: Addressing::ByUv,
            points,
            front,
            back,
            stats: fs.merge(bs),
            point_stats,
            tri_chart,
            corners,
        }
    }
}

#[cfg(test)]
mod tests;
