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

use glam::{Vec2, Vec3};
use rayon::prelude::*;
use skin_core::cache::{CacheView, Samples, NO_POINT};
use skin_core::mesh::Mesh;
use skin_core::uv::{match_charts, topology_hash, ChartSignature, UvLayout, NO_CHART};
use skin_core::SkinError;
use std::borrow::Cow;
use std::path::Path;

mod index;
pub use index::{Lookup, UvIndex};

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
    /// The samples on the frame mesh, for [`Addressing::ByUv`]. On the rest topology they are
    /// the cache's records as they are, and these stay empty: the packing reads the mapped
    /// records directly (no copy of some 16 bytes a sample), and [`Resolution::samples`] decodes
    /// them for whoever wants them as arrays.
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
pub fn decode_same(s: &Samples) -> SampleSet {
    let n = s.len();
    let (mut bary, mut inv_pdf) = (Vec::new(), Vec::new());
    rayon::join(
        || {
            (0..n)
                .into_par_iter()
                .with_min_len(8192)
                .map(|i| {
                    let (b1, b2) = s.bary(i);
                    [b1, b2]
                })
                .collect_into_vec(&mut bary)
        },
        || {
            (0..n)
                .into_par_iter()
                .with_min_len(8192)
                .map(|i| 1.0 / s.pdf(i))
                .collect_into_vec(&mut inv_pdf)
        },
    );
    SampleSet {
        tri: s.tri.to_vec(),
        bary,
        inv_pdf,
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
        Self::with_topology_hash(cache, mesh, topology_hash(mesh), cache_path, mesh_path)
    }

    /// [`Resolution::new`] for a mesh whose [`topology_hash`] the caller has computed already
    /// (the renderer has, to tell whether the last frame's resolution still holds).
    pub fn with_topology_hash(
        cache: &CacheView,
        mesh: &Mesh,
        hash: u64,
        cache_path: &Path,
        mesh_path: &Path,
    ) -> Result<Resolution, SkinError> {
        let same = hash == cache.header.topology_hash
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

    /// The front or back samples on the frame mesh as arrays: borrowed where the resolution holds
    /// them (another tessellation), decoded from the cache on the rest topology.
    pub fn samples<'a>(&'a self, cache: &CacheView, back: bool) -> Cow<'a, SampleSet> {
        let (set, records) = if back {
            (&self.back, &cache.back)
        } else {
            (&self.front, &cache.front)
        };
        match self.addressing {
            Addressing::SameTopology => Cow::Owned(decode_same(records)),
            Addressing::ByUv => Cow::Borrowed(set),
        }
    }

    /// The rest topology: nothing looked up, nothing copied.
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
        let n = (cache.front.len() + cache.back.len()) as u64;
        let (front, back) = (SampleSet::default(), SampleSet::default());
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
