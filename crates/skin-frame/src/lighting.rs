//! Lighting at frame time, with no ray tracing: ambient plus point, spot and directional lights,
//! shadows from shadow maps rasterised from each shadowed light.
//!
//! Shadow maps store linear depth along the light's view axis. A lookup offsets the point along
//! its normal by `1 + sin(theta)` shadow-map texels (normal-offset shadows, theta the angle between
//! N and L) and compares against a bias of `1.5 + min(tan(theta), 10)` texels: the surface's own
//! depth changes by `tan(theta)` texels per texel, so the 3 x 3 filter's outer taps need that much
//! slack or grazing light paints acne (measured: 5% darkening of a plane at N.L = 0.2 with a
//! constant 1.5-texel bias). Contact shadows detach by at most a few texels. The filter is a 3 x 3
//! box of depth comparisons (PCF): shadow edges are soft over 3 texels, and analytic tests stay
//! that far from an edge.
//!
//! Only lights with `shadows = true` get a map, so a scene without shadowed lights rasterises
//! nothing here.

use crate::raster::{look_at, orthographic, perspective, rasterize, View};
use glam::Vec3;
use rayon::prelude::*;
use skin_core::mesh::Mesh;
use skin_core::scene::{Light, LightKind};

/// Map resolution for directional and spot lights; point lights get six faces of half this.
pub const DEFAULT_SHADOW_RES: u32 = 2048;

struct ShadowFace {
    view: View,
    depth: Vec<f32>,
    /// World size of one texel: at unit depth for a perspective face, absolute for orthographic.
    texel: f32,
    ortho: bool,
}

impl ShadowFace {
    fn render(view: View, texel: f32, ortho: bool, mesh: &Mesh) -> ShadowFace {
        let (clip, depth) = view.project(&mesh.positions, &mesh.triangles);
        let g = rasterize(&clip, &depth, view.width, view.height);
        ShadowFace {
            view,
            depth: g.depth,
            texel,
            ortho,
        }
    }

    fn texel_at(&self, depth: f32) -> f32 {
        if self.ortho {
            self.texel
        } else {
            self.texel * depth.max(0.0)
        }
    }

    /// Fraction of the 3 x 3 texel neighbourhood that sees `x` (1 = lit). Points outside the map
    /// are lit (nothing there could shadow them: the map covers the whole mesh).
    fn visibility(&self, x: Vec3, n: Vec3, cos: f32) -> f32 {
        let cos = cos.clamp(1e-4, 1.0);
        let sin = (1.0 - cos * cos).sqrt();
        let slope = (sin / cos).min(10.0);
        let d0 = -(self.view.view.transform_point3(x)).z;
        let t = self.texel_at(d0);
        let x = x + n * (t * (1.0 + sin));
        let q = self.view.view_proj() * x.extend(1.0);
        if q.w <= 0.0 {
            return 1.0;
        }
        let ndc = q.truncate() / q.w;
        let (w, h) = (self.view.width as i64, self.view.height as i64);
        let px = ((ndc.x * 0.5 + 0.5) * w as f32).floor() as i64;
        let py = ((0.5 - ndc.y * 0.5) * h as f32).floor() as i64;
        if px < -1 || py < -1 || px > w || py > h {
            return 1.0;
        }
        let d = -(self.view.view.transform_point3(x)).z;
        let bias = (1.5 + slope) * self.texel_at(d);
        let mut lit = 0.0;
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (sx, sy) = ((px + dx).clamp(0, w - 1), (py + dy).clamp(0, h - 1));
                if d - bias <= self.depth[(sy * w + sx) as usize] {
                    lit += 1.0;
                }
            }
        }
        lit / 9.0
    }
}

struct LightSetup {
    light: Light,
    shadow: Vec<ShadowFace>,
}

/// Lights with their shadow maps, ready to evaluate anywhere on the frame's surface.
pub struct Lighting {
    lights: Vec<LightSetup>,
    pub ambient: Vec3,
    pub ka: f32,
    pub kd: f32,
}

/// One light's contribution at a point: unit direction to the light, `Lp` times visibility and the
/// spot factor. `Lp` already has no falloff (the paper's point light).
#[derive(Debug, Clone, Copy)]
pub struct Incident {
    pub l: Vec3,
    pub radiance: Vec3,
}

impl Lighting {
    pub fn new(
        lights: &[Light],
        mesh: &Mesh,
        ambient: Vec3,
        ka: f32,
        kd: f32,
        shadow_res: u32,
    ) -> Lighting {
        let (lo, hi) = mesh.bounds();
        let centre = (lo + hi) * 0.5;
        let radius = ((hi - lo).length() * 0.5).max(1e-6);
        let lights = lights
            .par_iter()
            .map(|l| {
                let shadow = if l.shadows {
                    shadow_faces(l, mesh, centre, radius, shadow_res)
                } else {
                    Vec::new()
                };
                LightSetup {
                    light: l.clone(),
                    shadow,
                }
            })
            .collect();
        Lighting {
            lights,
            ambient,
            ka,
            kd,
        }
    }

    /// Shadow maps rendered (faces), for the summary.
    pub fn shadow_maps(&self) -> usize {
        self.lights.iter().map(|l| l.shadow.len()).sum()
    }

    pub fn light_count(&self) -> usize {
        self.lights.len()
    }

    /// Visibility of light `i` from `x` (normal `n` for the offset).
    fn visibility(&self, i: usize, x: Vec3, n: Vec3, l: Vec3) -> f32 {
        let s = &self.lights[i];
        match s.shadow.len() {
            0 => 1.0,
            1 => s.shadow[0].visibility(x, n, n.dot(l)),
            _ => {
                // Cube map: the face whose axis is the major axis of the direction from the light.
                let d = -l;
                let a = d.abs();
                let f = if a.x >= a.y && a.x >= a.z {
                    if d.x > 0.0 {
                        0
                    } else {
                        1
                    }
                } else if a.y >= a.z {
                    if d.y > 0.0 {
                        2
                    } else {
                        3
                    }
                } else if d.z > 0.0 {
                    4
                } else {
                    5
                };
                s.shadow[f].visibility(x, n, n.dot(l))
            }
        }
    }

    /// Calls `f` for every light that reaches `x` (normal `n`) with non-zero radiance.
    #[inline]
    pub fn for_each_light(&self, x: Vec3, n: Vec3, mut f: impl FnMut(Incident)) {
        for (i, s) in self.lights.iter().enumerate() {
            let (l, spot) = s.light.toward(x);
            if spot <= 0.0 || n.dot(l) <= 0.0 {
                continue;
            }
            let v = self.visibility(i, x, n, l);
            if v > 0.0 {
                f(Incident {
                    l,
                    radiance: s.light.radiance() * (v * spot),
                });
            }
        }
    }

    /// E(x) and a signature of how each shadowed light sees x: two bits per light (the first 16
    /// shadowed lights), 0 unlit, 1 partly lit (inside a shadow map's filter: a shadow edge), 2
    /// fully lit. Three vertices with the same signature and no partly lit light have visibility
    /// that vertex interpolation reproduces; any other triangle straddles a shadow edge.
    pub fn irradiance_and_signature(&self, x: Vec3, n: Vec3) -> (Vec3, u32) {
        let mut direct = Vec3::ZERO;
        let mut sig = 0u32;
        let mut k = 0;
        for (i, s) in self.lights.iter().enumerate() {
            let (l, spot) = s.light.toward(x);
            let shadowed = !s.shadow.is_empty();
            let class = if spot <= 0.0 || n.dot(l) <= 0.0 {
                0
            } else {
                let v = self.visibility(i, x, n, l);
                if v > 0.0 {
                    direct += s.light.radiance() * (v * spot) * n.dot(l);
                }
                if v >= 1.0 {
                    2
                } else if v > 0.0 {
                    1
                } else {
                    0
                }
            };
            if shadowed && k < 16 {
                sig |= class << (2 * k);
                k += 1;
            }
        }
        (
            skin_core::model::illumination(self.ka, self.ambient, self.kd, direct),
            sig,
        )
    }

    /// Whether a signature from [`Self::irradiance_and_signature`] has a partly lit light.
    pub fn signature_has_edge(sig: u32) -> bool {
        (0..16).any(|k| (sig >> (2 * k)) & 3 == 1)
    }

    /// E(x) = ka La + kd sum_l Lp_l V_l max(0, N.L_l) (the paper's ambient and diffuse functions).
    pub fn irradiance(&self, x: Vec3, n: Vec3) -> Vec3 {
        let mut direct = Vec3::ZERO;
        self.for_each_light(x, n, |inc| direct += inc.radiance * n.dot(inc.l).max(0.0));
        skin_core::model::illumination(self.ka, self.ambient, self.kd, direct)
    }
}

fn shadow_faces(l: &Light, mesh: &Mesh, centre: Vec3, radius: f32, res: u32) -> Vec<ShadowFace> {
    let dir = Vec3::from(l.direction).normalize_or(Vec3::NEG_Z);
    let pos = Vec3::from(l.position);
    let up_for = |d: Vec3| if d.y.abs() > 0.99 { Vec3::Z } else { Vec3::Y };
    match l.kind {
        LightKind::Directional => {
            let eye = centre - dir * (2.0 * radius);
            let view = View {
                view: look_at(eye, centre, up_for(dir)),
                proj: orthographic(-radius, radius, -radius, radius, 0.0, 4.0 * radius),
                width: res,
                height: res,
            };
            vec![ShadowFace::render(
                view,
                2.0 * radius / res as f32,
                true,
                mesh,
            )]
        }
        LightKind::Spot if l.cone_deg <= 80.0 => {
            let far = pos.distance(centre) + radius;
            let near = (far * 1e-4).max(1e-6);
            let fov = (2.0 * l.cone_deg).to_radians();
            let view = View {
                view: look_at(pos, pos + dir, up_for(dir)),
                proj: perspective(fov, 1.0, near, far),
                width: res,
                height: res,
            };
            vec![ShadowFace::render(
                view,
                2.0 * (fov * 0.5).tan() / res as f32,
                false,
                mesh,
            )]
        }
        // Point lights, and spots too wide for one frustum: a cube map.
        _ => {
            let far = pos.distance(centre) + radius;
            let near = (far * 1e-4).max(1e-6);
            let r = (res / 2).max(16);
            let axes = [
                (Vec3::X, Vec3::NEG_Y),
                (Vec3::NEG_X, Vec3::NEG_Y),
                (Vec3::Y, Vec3::Z),
                (Vec3::NEG_Y, Vec3::NEG_Z),
                (Vec3::Z, Vec3::NEG_Y),
                (Vec3::NEG_Z, Vec3::NEG_Y),
            ];
            axes.par_iter()
                .map(|&(a, up)| {
                    // A hair over 90 degrees so the 3x3 filter at a face's edge stays on the face.
                    let fov = 92.0_f32.to_radians();
                    let view = View {
                        view: look_at(pos, pos + a, up),
                        proj: perspective(fov, 1.0, near, far),
                        width: r,
                        height: r,
                    };
                    ShadowFace::render(view, 2.0 * (fov * 0.5).tan() / r as f32, false, mesh)
                })
                .collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skin_fixtures::shapes;

    #[test]
    fn a_sphere_shadows_the_plane_behind_it_and_not_itself() {
        // A sphere above a plane, light from above: the plane under the sphere is dark, the
        // plane far away and the sphere's lit cap are lit (no acne).
        let mut m = shapes::plane(4.0, 16);
        let s = shapes::uv_sphere(1.0, 48, 24);
        let base = m.positions.len() as u32;
        m.positions
            .extend(s.positions.iter().map(|p| *p + Vec3::new(0.0, 0.0, 2.0)));
        m.normals.extend(&s.normals);
        m.uvs.extend(&s.uvs);
        m.tangents.extend(&s.tangents);
        m.triangles
            .extend(s.triangles.iter().map(|t| t.map(|i| i + base)));
        m.tri_primitive
            .extend(std::iter::repeat_n(0, s.triangles.len()));
        for kind in [LightKind::Directional, LightKind::Point, LightKind::Spot] {
            let light = Light {
                kind,
                position: [0.0, 0.0, 10.0],
                direction: [0.0, 0.0, -1.0],
                cone_deg: 40.0,
                ..Light::default()
            };
            let lit = Lighting::new(&[light], &m, Vec3::ZERO, 1.0, 1.0, 1024);
            let under = lit.irradiance(Vec3::new(0.0, 0.0, 0.0), Vec3::Z);
            let far = lit.irradiance(Vec3::new(3.0, 3.0, 0.0), Vec3::Z);
            let top = lit.irradiance(Vec3::new(0.0, 0.0, 3.0), Vec3::Z);
            assert!(under.x < 0.01, "{kind:?}: under {under}");
            assert!(far.x > 0.5, "{kind:?}: far {far}");
            assert!(top.x > 0.99, "{kind:?}: top {top}");
            // The lit cap of the sphere, up to 60 degrees from the light: no self-shadowing acne.
            for k in 0..200 {
                let th = (k as f32 / 200.0) * 60f32.to_radians();
                let ph = k as f32 * 2.4;
                let n = Vec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
                let v = lit.irradiance(Vec3::new(0.0, 0.0, 2.0) + n, n);
                let want = n
                    .dot((Vec3::new(0.0, 0.0, 10.0) - (Vec3::new(0.0, 0.0, 2.0) + n)).normalize())
                    .max(0.0);
                let want = if kind == LightKind::Directional {
                    n.z
                } else {
                    want
                };
                assert!(v.x > 0.98 * want, "{kind:?}: acne at {n}: {v} vs {want}");
            }
        }
    }
}
