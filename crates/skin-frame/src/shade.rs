//! The camera image: rasterise the deformed mesh (z-buffer, perspective-correct attributes,
//! optional supersampling), then shade every pixel with the reflection terms (paper 2.1) and the
//! scatter S interpolated from the shading points (paper 3.1.1, 3.2.1):
//! `C = mix(D, albedo S, front_mix) + Is (1 + Fr)` on skin, `C = D + Is (1 + Fr)` elsewhere.
//!
//! S comes from the shading points: barycentrically from the three vertices' points for vertex
//! points; for texel points by a bilinear lookup in the texel grid, among the texels of the
//! pixel's own chart (so mirrored halves do not bleed into each other).
//!
//! The visible surface ([`visible_surface`]) is rasterised before the scatter, so that a frame
//! whose only output is the image shades only the points the image reads ([`points_seen`]).

use crate::lighting::Lighting;
use crate::materials::{perturb, GltfMaterials};
use crate::raster::{look_at, perspective, rasterize, GBuffer, View};
use crate::resolve::CornerWeights;
use crate::scatter::PointScatter;
use crate::texture::Texture;
use glam::{Vec2, Vec3};
use rayon::prelude::*;
use skin_core::cache::CacheView;
use skin_core::mesh::Mesh;
use skin_core::model::{blinn, fresnel_dielectric};
use skin_core::scene::{Camera, Material};

/// A linear RGB image, row-major, y down.
#[derive(Clone)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<Vec3>,
}

/// The camera as a raster view, with near and far planes fitted to the mesh.
pub fn camera_view(cam: &Camera, mesh: &Mesh, spp: u32) -> View {
    let eye = Vec3::from(cam.position);
    let target = Vec3::from(cam.target);
    let up = Vec3::from(cam.up).normalize_or(Vec3::Y);
    let (lo, hi) = mesh.bounds();
    let radius = (hi - lo).length() * 0.5;
    let dist = eye.distance((lo + hi) * 0.5);
    let far = (dist + radius) * 1.01 + 1e-6;
    let near = (dist - radius).max(far * 1e-5);
    View {
        view: look_at(eye, target, up),
        proj: perspective(
            cam.fov_deg.to_radians(),
            cam.width as f32 / cam.height as f32,
            near,
            far,
        ),
        width: cam.width * spp,
        height: cam.height * spp,
    }
}

/// A camera that frames the whole mesh from +Z (used when neither the scene nor the glTF has one).
pub fn framing_camera(mesh: &Mesh) -> Camera {
    let (lo, hi) = mesh.bounds();
    let c = (lo + hi) * 0.5;
    let r = (hi - lo).length() * 0.5;
    let fov: f32 = 35.0;
    let d = r / (fov.to_radians() * 0.5).sin();
    Camera {
        position: (c + Vec3::Z * d).into(),
        target: c.into(),
        up: [0.0, 1.0, 0.0],
        fov_deg: fov,
        width: 512,
        height: 512,
    }
}

/// Maps and constants of the material, resolved for shading.
pub struct MaterialMaps<'a> {
    pub material: &'a Material,
    pub color_map: Option<&'a Texture>,
    pub specular_map: Option<&'a Texture>,
    /// The glTF materials: albedo where the scene file gives none, and normal maps.
    pub gltf: Option<&'a GltfMaterials>,
}

/// Where S comes from at a pixel.
pub enum ScatterSource<'a> {
    /// S per mesh vertex (vertex points on the rest topology); vertices without a point have
    /// S = 0 and are not skin.
    Vertex(Vec<Vec3>),
    /// S per corner of every frame triangle (vertex points on another tessellation, mapped
    /// through the cached points' UV triangulation).
    Corners(Vec<[Vec3; 3]>),
    /// Texel points: the cache's point list (sorted by texel, then chart) and S per point.
    Texel {
        cache: &'a CacheView<'a>,
        scatter: Vec<Vec3>,
        res: u32,
    },
    /// The scene switched both scatter terms off.
    None,
}

impl ScatterSource<'_> {
    fn at(&self, mesh: &Mesh, tri: usize, b: Vec3, uv: Vec2, chart: u32) -> Option<Vec3> {
        match self {
            ScatterSource::None => None,
            ScatterSource::Vertex(sv) => {
                let [i, j, k] = mesh.triangles[tri];
                Some(sv[i as usize] * b.x + sv[j as usize] * b.y + sv[k as usize] * b.z)
            }
            ScatterSource::Corners(c) => {
                let c = &c[tri];
                Some(c[0] * b.x + c[1] * b.y + c[2] * b.z)
            }
            ScatterSource::Texel {
                cache,
                scatter,
                res,
            } => {
                let mut acc = Vec3::ZERO;
                let mut wsum = 0.0;
                for (texel, w) in texel_taps(uv, *res) {
                    if let Some(p) = find_texel_point(cache, *res, texel, chart) {
                        acc += scatter[p] * w;
                        wsum += w;
                    }
                }
                Some(if wsum > 0.0 { acc / wsum } else { Vec3::ZERO })
            }
        }
    }
}

/// The texels of the bilinear lookup at `uv` in a `res x res` grid, with their weights; taps
/// outside the grid or of no weight are left out.
fn texel_taps(uv: Vec2, res: u32) -> impl Iterator<Item = (u32, f32)> {
    let n = res as f32;
    let x = uv.x * n - 0.5;
    let y = uv.y * n - 0.5;
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    [
        (0, 0, (1.0 - fx) * (1.0 - fy)),
        (1, 0, fx * (1.0 - fy)),
        (0, 1, (1.0 - fx) * fy),
        (1, 1, fx * fy),
    ]
    .into_iter()
    .filter_map(move |(dx, dy, w)| {
        let (ix, iy) = (x0 as i64 + dx, y0 as i64 + dy);
        let outside = ix < 0 || iy < 0 || ix >= res as i64 || iy >= res as i64;
        (!outside && w > 0.0).then(|| ((iy as u32) * res + ix as u32, w))
    })
}

/// How the image finds S at a pixel from the shading points: what a [`ScatterSource`] will hold,
/// known before the scatter has run.
#[derive(Clone, Copy)]
pub enum PointLookup<'a> {
    /// [`ScatterSource::Vertex`].
    Vertex,
    /// [`ScatterSource::Corners`], with the corners' cached points and weights.
    Corners(&'a [[CornerWeights; 3]]),
    /// [`ScatterSource::Texel`] in a `res x res` grid.
    Texel(u32),
}

/// The camera's visible surface: per camera sample, the nearest triangle and its barycentrics.
pub fn visible_surface(mesh: &Mesh, view: &View) -> GBuffer {
    let (clip, depth) = view.project(&mesh.positions, &mesh.triangles);
    rasterize(&clip, &depth, view.width, view.height)
}

/// Which shading points the image reads: those S is interpolated from at some camera sample of
/// `g` on a skin triangle, by the same lookup [`render`] makes (`lookup`). A frame whose only
/// output is the image scatters at these alone: the rest (the back of the head, under the chin,
/// inside the mouth) would be computed to be thrown away. Each point's own sums do not depend on
/// which others are computed, so the image is the same bit for bit.
pub fn points_seen(
    g: &GBuffer,
    mesh: &Mesh,
    cache: &CacheView,
    lookup: PointLookup,
    tri_chart: &[u32],
) -> Vec<bool> {
    let mut seen = vec![false; cache.points.len()];
    match lookup {
        PointLookup::Vertex | PointLookup::Corners(_) => {
            let mut seen_tri = vec![false; mesh.triangles.len()];
            for &t in &g.tri {
                if let Some(s) = seen_tri.get_mut(t as usize) {
                    *s = true;
                }
            }
            let skin_seen = |t: usize| seen_tri[t] && mesh.is_skin_triangle(t);
            match lookup {
                PointLookup::Corners(corners) => {
                    for (t, tri) in corners.iter().enumerate() {
                        if !skin_seen(t) {
                            continue;
                        }
                        for &(p, _) in tri.iter().flatten() {
                            if let Some(s) = seen.get_mut(p as usize) {
                                *s = true;
                            }
                        }
                    }
                }
                _ => {
                    let mut seen_vertex = vec![false; mesh.positions.len()];
                    for (t, tri) in mesh.triangles.iter().enumerate() {
                        if skin_seen(t) {
                            for &v in tri {
                                seen_vertex[v as usize] = true;
                            }
                        }
                    }
                    for (s, rec) in seen.iter_mut().zip(cache.points.iter()) {
                        *s = seen_vertex
                            .get(rec.vertex as usize)
                            .copied()
                            .unwrap_or(false);
                    }
                }
            }
        }
        PointLookup::Texel(res) => {
            // The texel points a pixel's bilinear lookup reads, found as `render` finds them.
            let found: Vec<Vec<u32>> = g
                .tri
                .par_chunks(g.width.max(1) as usize)
                .enumerate()
                .map(|(y, row)| {
                    let mut found = Vec::new();
                    for (x, &t) in row.iter().enumerate() {
                        let t = t as usize;
                        if t >= mesh.triangles.len() || !mesh.is_skin_triangle(t) {
                            continue;
                        }
                        let bi = g.bary[y * g.width as usize + x];
                        let b = Vec3::new(1.0 - bi[0] - bi[1], bi[0], bi[1]);
                        let [ua, ub, uc] = mesh.triangle_uvs(t);
                        let uv = ua * b.x + ub * b.y + uc * b.z;
                        let chart = tri_chart.get(t).copied().unwrap_or(u32::MAX);
                        for (texel, _) in texel_taps(uv, res) {
                            if let Some(p) = find_texel_point(cache, res, texel, chart) {
                                found.push(p as u32);
                            }
                        }
                    }
                    found
                })
                .collect();
            for p in found.into_iter().flatten() {
                seen[p as usize] = true;
            }
        }
    }
    seen
}

/// Index of the texel point for (texel, chart), by binary search on the cache's point order.
pub fn find_texel_point(cache: &CacheView, res: u32, texel: u32, chart: u32) -> Option<usize> {
    let key = |i: usize| {
        let p = &cache.points[i];
        let ix = ((p.u * res as f32) as u32).min(res - 1);
        let iy = ((p.v * res as f32) as u32).min(res - 1);
        (iy * res + ix, p.chart)
    };
    let (mut lo, mut hi) = (0usize, cache.points.len());
    while lo < hi {
        let mid = (lo + hi) / 2;
        if key(mid) < (texel, chart) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    (lo < cache.points.len() && key(lo) == (texel, chart)).then_some(lo)
}

/// S per vertex from vertex points (S = front_tint front + back_tint back).
pub fn vertex_scatter(
    mesh: &Mesh,
    cache: &CacheView,
    points: &[PointScatter],
    front_tint: Vec3,
    back_tint: Vec3,
) -> Vec<Vec3> {
    let mut sv = vec![Vec3::ZERO; mesh.positions.len()];
    for (rec, ps) in cache.points.iter().zip(points) {
        if let Some(v) = sv.get_mut(rec.vertex as usize) {
            *v = skin_core::model::Composition::scatter(ps.front, ps.back, front_tint, back_tint);
        }
    }
    sv
}

/// S at every corner of every frame triangle from the corners' cached points and weights.
pub fn corner_scatter(
    corners: &[[crate::resolve::CornerWeights; 3]],
    points: &[PointScatter],
    front_tint: Vec3,
    back_tint: Vec3,
) -> Vec<[Vec3; 3]> {
    let sv: Vec<Vec3> = points
        .iter()
        .map(|p| skin_core::model::Composition::scatter(p.front, p.back, front_tint, back_tint))
        .collect();
    corners
        .par_iter()
        .map(|tri| {
            tri.map(|w| {
                w.iter()
                    .filter(|(p, _)| *p != skin_core::cache::NO_POINT)
                    .map(|&(p, x)| sv[p as usize] * x)
                    .sum()
            })
        })
        .collect()
}

/// Shade the frame's visible surface `g` (from [`visible_surface`] with the same view). `tri_chart`
/// is the cache chart of every frame triangle.
#[allow(clippy::too_many_arguments)]
pub fn render(
    mesh: &Mesh,
    view: &View,
    g: &GBuffer,
    eye: Vec3,
    spp: u32,
    lighting: &Lighting,
    maps: &MaterialMaps,
    scatter: &ScatterSource,
    tri_chart: &[u32],
) -> Image {
    let m = maps.material;
    let albedo_c = m.albedo_or_default();
    let w = view.width as usize;
    let mut hi = vec![Vec3::ZERO; g.tri.len()];
    hi.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            let i = y * w + x;
            let t = g.tri[i];
            if t == u32::MAX {
                continue;
            }
            let t = t as usize;
            let b = Vec3::new(
                1.0 - g.bary[i][0] - g.bary[i][1],
                g.bary[i][0],
                g.bary[i][1],
            );
            let p = mesh.point_at(t, b);
            let [ua, ub, uc] = mesh.triangle_uvs(t);
            let uv = ua * b.x + ub * b.y + uc * b.z;
            let v = (eye - p).normalize_or(Vec3::Z);
            let mut n = mesh.shading_normal(t, b);
            let gm = maps.gltf.and_then(|g| g.of_triangle(mesh, t));
            let [i0, i1, i2] = mesh.triangles[t];
            let uv1 = if mesh.uv1.is_empty() {
                uv
            } else {
                let u = &mesh.uv1;
                u[i0 as usize] * b.x + u[i1 as usize] * b.y + u[i2 as usize] * b.z
            };
            // A normal map bends the normal of the reflection terms only (D, Is, Fresnel); S
            // comes from the shading points, whose geometry it never touches.
            if let Some((nm, scale)) = gm.and_then(|g| g.normal.as_ref()) {
                if !mesh.normal_tangents.is_empty() {
                    let nt = &mesh.normal_tangents;
                    let tan = nt[i0 as usize] * b.x + nt[i1 as usize] * b.y + nt[i2 as usize] * b.z;
                    let tan = tan.truncate().extend(nt[i0 as usize].w);
                    n = perturb(n, tan, nm.sample(uv, uv1), *scale);
                }
            }
            if n.dot(v) < 0.0 {
                n = -n; // the back of a thin surface (an ear) seen from behind
            }
            let albedo = match (maps.color_map, gm) {
                (Some(c), _) => c.sample(uv),
                (None, Some(g)) if !m.overrides_albedo() => g.albedo(uv, uv1),
                _ => albedo_c,
            };
            let ks = m.ks * maps.specular_map.map_or(1.0, |s| s.sample(uv).x);
            let mut direct = Vec3::ZERO;
            let mut spec = Vec3::ZERO;
            lighting.for_each_light(p, n, |inc| {
                direct += inc.radiance * n.dot(inc.l).max(0.0);
                if ks > 0.0 {
                    spec += inc.radiance * blinn(n, v, inc.l, m.shininess);
                }
            });
            let e =
                skin_core::model::illumination(lighting.ka, lighting.ambient, lighting.kd, direct);
            let d = albedo * e;
            let (is, fr) = if ks > 0.0 {
                (spec * ks, fresnel_dielectric(n.dot(v), m.ior))
            } else {
                (Vec3::ZERO, 0.0)
            };
            let skin = mesh.is_skin_triangle(t);
            let scatter_here = if skin {
                scatter.at(
                    mesh,
                    t,
                    b,
                    uv,
                    tri_chart.get(t).copied().unwrap_or(u32::MAX),
                )
            } else {
                None
            };
            let c = match scatter_here {
                Some(sc) => d.lerp(albedo * sc, m.front_mix) + is * (1.0 + fr),
                None => d + is * (1.0 + fr),
            };
            *out = if c.is_finite() { c } else { Vec3::ZERO };
        }
    });
    downsample(hi, view.width, view.height, spp)
}

/// The image at one sample per pixel: the `spp x spp` camera samples of each pixel averaged
/// (at 1 spp the samples are the image, moved, not copied).
fn downsample(hi: Vec<Vec3>, w: u32, h: u32, spp: u32) -> Image {
    if spp <= 1 {
        return Image {
            width: w,
            height: h,
            pixels: hi,
        };
    }
    let (ow, oh) = (w / spp, h / spp);
    let inv = 1.0 / (spp * spp) as f32;
    let pixels = (0..(ow * oh) as usize)
        .into_par_iter()
        .map(|i| {
            let (x, y) = ((i as u32 % ow) * spp, (i as u32 / ow) * spp);
            let mut acc = Vec3::ZERO;
            for dy in 0..spp {
                for dx in 0..spp {
                    acc += hi[((y + dy) * w + x + dx) as usize];
                }
            }
            acc * inv
        })
        .collect();
    Image {
        width: ow,
        height: oh,
        pixels,
    }
}
