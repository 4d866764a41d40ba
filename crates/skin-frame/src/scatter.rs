//! Front and back scatter of every shading point on a frame, from the cache, with no ray
//! tracing (paper 4.4, "Frame n"): each cached sample is found on the frame mesh by its resolved
//! (triangle, barycentrics) and weighted by the frame's own geometry.
//!
//! Front, per point (paper 3.1 with the normalised kernel):
//! `front(P') = 1/K sum E(x') R(|P' - x'|) Ca(P', x') (dA'/dUV)(x') / pdf_uv`.
//! The `dA'/dUV` factor is the frame triangle's area per unit of UV area: a cheek stretched to
//! twice its rest area carries twice the light per sample, which the paper's method (a plain sum
//! over sample points) ignores. `s` is the scene's attenuation at frame time, which may differ
//! from the one the cache was sampled for.
//!
//! Back, per point (paper 3.2): `back(P') = Kb(uv) 1/M sum E(x'_w) exp(-s |P' - x'_w|)`.

use crate::lighting::Lighting;
use crate::resolve::{Resolution, Resolved};
use crate::texture::Texture;
use glam::{Vec2, Vec3};
use rayon::prelude::*;
use skin_core::cache::CacheView;
use skin_core::kernel::KernelProfile;
use skin_core::mesh::Mesh;
use skin_core::model::{back_scatter_sample, front_scatter_sample};

/// Where E(x) at a sample point comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IrradianceMode {
    /// Evaluated at the mesh's vertices, interpolated at each sample (default).
    Vertex,
    /// Evaluated at every sample point.
    Exact,
}

/// The frame mesh's geometry as the scatter needs it.
pub struct FrameSurface<'a> {
    pub mesh: &'a Mesh,
    /// dA/dUV per triangle (0 for zero-UV-area triangles, which no sample lies on).
    pub area_per_uv: Vec<f32>,
    pub lighting: &'a Lighting,
    /// E at every vertex, in `IrradianceMode::Vertex`.
    pub vertex_e: Option<Vec<Vec3>>,
}

impl<'a> FrameSurface<'a> {
    pub fn new(mesh: &'a Mesh, lighting: &'a Lighting, mode: IrradianceMode) -> FrameSurface<'a> {
        let area_per_uv = (0..mesh.triangles.len())
            .into_par_iter()
            .map(|t| {
                let uva = mesh.triangle_uv_area(t).abs();
                if uva > 0.0 {
                    mesh.triangle_area(t) / uva
                } else {
                    0.0
                }
            })
            .collect();
        let vertex_e = match mode {
            IrradianceMode::Vertex => Some(
                mesh.positions
                    .par_iter()
                    .zip(&mesh.normals)
                    .map(|(p, n)| lighting.irradiance(*p, *n))
                    .collect(),
            ),
            IrradianceMode::Exact => None,
        };
        FrameSurface {
            mesh,
            area_per_uv,
            lighting,
            vertex_e,
        }
    }

    /// Position and shading normal at a resolved sample.
    #[inline]
    pub fn point(&self, r: Resolved) -> (Vec3, Vec3) {
        let (t, b) = (r.tri as usize, r.bary());
        (self.mesh.point_at(t, b), self.mesh.shading_normal(t, b))
    }

    #[inline]
    fn irradiance(&self, r: Resolved, x: Vec3, n: Vec3) -> Vec3 {
        match &self.vertex_e {
            Some(e) => {
                let [i, j, k] = self.mesh.triangles[r.tri as usize];
                let b = r.bary();
                e[i as usize] * b.x + e[j as usize] * b.y + e[k as usize] * b.z
            }
            None => self.lighting.irradiance(x, n),
        }
    }
}

/// front and back of one shading point, as the model defines them: before tints and mix, back
/// including Kb. `p` is on the frame mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointScatter {
    pub uv: Vec2,
    pub p: Vec3,
    pub n: Vec3,
    pub front: Vec3,
    pub back: Vec3,
    pub resolved: bool,
}

/// What to evaluate.
pub struct ScatterParams<'a> {
    /// s per channel per scene unit, at frame time.
    pub s: Vec3,
    pub front: bool,
    pub back: bool,
    /// Kb = blocking * blocking_map(uv).
    pub blocking: f32,
    pub blocking_map: Option<&'a Texture>,
}

/// Front and back of every cached shading point on this frame.
pub fn scatter_points(
    cache: &CacheView,
    res: &Resolution,
    surf: &FrameSurface,
    params: &ScatterParams,
) -> Vec<PointScatter> {
    let k = cache.header.front_probes;
    let m = cache.header.back_rays;
    let s = params.s;
    let kernel = KernelProfile::new(s);
    cache
        .points
        .par_iter()
        .with_min_len(64)
        .enumerate()
        .map(|(i, rec)| {
            let uv = Vec2::new(rec.u, rec.v);
            let pr = res.points[i];
            if !pr.is_resolved() {
                return PointScatter {
                    uv,
                    p: Vec3::ZERO,
                    n: Vec3::Z,
                    front: Vec3::ZERO,
                    back: Vec3::ZERO,
                    resolved: false,
                };
            }
            let (p, n) = surf.point(pr);
            let mut front = Vec3::ZERO;
            if params.front && k > 0 {
                let range = rec.front_first as usize..(rec.front_first + rec.front_count) as usize;
                for j in range {
                    let r = res.front[j];
                    if !r.is_resolved() {
                        continue;
                    }
                    let (x, nx) = surf.point(r);
                    if n.dot(nx) <= 0.0 {
                        continue; // outside the domain on this frame: skip the lighting too
                    }
                    let pdf_uv = cache.front_pdf(j);
                    let w = surf.area_per_uv[r.tri as usize] / pdf_uv;
                    front +=
                        front_scatter_sample(p, n, x, nx, surf.irradiance(r, x, nx), &kernel, w);
                }
                front /= k as f32;
            }
            let mut back = Vec3::ZERO;
            if params.back && m > 0 {
                let range = rec.back_first as usize..(rec.back_first + rec.back_count) as usize;
                for j in range {
                    let r = res.back[j];
                    if !r.is_resolved() {
                        continue;
                    }
                    let (x, nx) = surf.point(r);
                    back += back_scatter_sample(p, x, surf.irradiance(r, x, nx), s);
                }
                let kb = params.blocking * params.blocking_map.map_or(1.0, |t| t.sample(uv).x);
                back *= kb / m as f32;
            }
            PointScatter {
                uv,
                p,
                n,
                front,
                back,
                resolved: true,
            }
        })
        .collect()
}
