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

use crate::lanes::W as LANES;
use crate::raster::{look_at, orthographic, perspective, rasterize_depth, DepthMap, View};
use glam::{Vec3, Vec4};
use rayon::prelude::*;
use skin_core::mesh::Mesh;
use skin_core::scene::{Light, LightKind};
use std::sync::Arc;

/// Map resolution for directional and spot lights; point lights get six faces of half this.
pub const DEFAULT_SHADOW_RES: u32 = 2048;

struct ShadowFace {
    view: View,
    /// Rows 0, 1 and 3 of `view.view_proj()`, kept: a lookup runs per vertex and per exactly lit
    /// sample, and needs the clip x, y and w.
    clip_rows: [[f32; 4]; 3],
    /// The view matrix's z row: linear depth is `-(z_row . (x, 1))`.
    z_row: [f32; 4],
    depth: DepthMap,
    /// World size of one texel: at unit depth for a perspective face, absolute for orthographic.
    texel: f32,
    ortho: bool,
}

impl ShadowFace {
    /// Rasterise `mesh` into a face, into `buffer` (a previous frame's map, recycled: a fresh
    /// 16 MB allocation costs more in page faults than rasterising it).
    fn render(spec: FaceSpec, mesh: &Mesh, buffer: DepthMap) -> ShadowFace {
        let FaceSpec { view, texel, ortho } = spec;
        let (clip, depth) = view.project(&mesh.positions, &mesh.triangles);
        let depth = rasterize_depth(&clip, &depth, view.width, view.height, buffer);
        let vp = view.view_proj();
        ShadowFace {
            view,
            clip_rows: [0, 1, 3].map(|r| vp.row(r).to_array()),
            z_row: view.view.row(2).to_array(),
            depth,
            texel,
            ortho,
        }
    }

    #[inline(always)]
    fn texel_at(&self, depth: f32) -> f32 {
        if self.ortho {
            self.texel
        } else {
            self.texel * depth.max(0.0)
        }
    }

    /// Fraction of the 3 x 3 texel neighbourhood that sees `x` (1 = lit). Points outside the map
    /// are lit (nothing there could shadow them: the map covers the whole mesh), and so is every
    /// point of a face nothing was drawn into (its map is empty).
    fn visibility(&self, x: Vec3, n: Vec3, cos: f32) -> f32 {
        if self.depth.texels.is_empty() {
            return 1.0;
        }
        let (px, py, reference, inside) = self.probe(x.to_array(), n.to_array(), cos);
        if inside {
            self.pcf(px, py, reference)
        } else {
            1.0
        }
    }

    /// [`Self::visibility`] on the lanes in `need` (the others are left as they were): the
    /// probes' arithmetic on all the lanes at once, then each lane's texels.
    #[inline(always)]
    fn visibility_lanes(
        &self,
        x: &[[f32; LANES]; 3],
        n: &[[f32; LANES]; 3],
        cos: &[f32; LANES],
        need: u32,
        v: &mut [f32; LANES],
    ) {
        let empty = self.depth.texels.is_empty();
        let (mut px, mut py, mut reference) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
        let mut inside = [0u32; LANES];
        for j in 0..LANES {
            let (a, b, r, i) = self.probe(
                [x[0][j], x[1][j], x[2][j]],
                [n[0][j], n[1][j], n[2][j]],
                cos[j],
            );
            (px[j], py[j], reference[j], inside[j]) = (a, b, r, i as u32);
        }
        let mut left = need;
        while left != 0 {
            let j = left.trailing_zeros() as usize;
            left &= left - 1;
            v[j] = if inside[j] != 0 && !empty {
                self.pcf(px[j], py[j], reference[j])
            } else {
                1.0
            };
        }
    }

    /// Where a lookup of `x` (normal `n`, `cos` its `N.L`) reads the map: the texel column and
    /// row (floored), the depth it compares with the texels (offset along the normal and biased
    /// by the slope, both in texels), and whether it reads the map at all (in front of the
    /// light, within a texel of the map). Plain arithmetic with no branch, written out in one
    /// order, so that [`Self::visibility_lanes`] vectorises it and agrees with
    /// [`Self::visibility`] bit for bit.
    #[inline(always)]
    fn probe(&self, x: [f32; 3], n: [f32; 3], cos: f32) -> (f32, f32, f32, bool) {
        let cos = cos.clamp(1e-4, 1.0);
        let sin = (1.0 - cos * cos).sqrt();
        let slope = (sin / cos).min(10.0);
        let z = &self.z_row;
        let d0 = -(z[0] * x[0] + z[1] * x[1] + z[2] * x[2] + z[3]);
        let off = self.texel_at(d0) * (1.0 + sin);
        let y = [x[0] + n[0] * off, x[1] + n[1] * off, x[2] + n[2] * off];
        let row = |r: &[f32; 4]| r[0] * y[0] + r[1] * y[1] + r[2] * y[2] + r[3];
        let [rx, ry, rw] = &self.clip_rows;
        let (qx, qy, qw) = (row(rx), row(ry), row(rw));
        let (w, h) = (self.view.width as f32, self.view.height as f32);
        let px = ((qx / qw * 0.5 + 0.5) * w).floor();
        let py = ((0.5 - qy / qw * 0.5) * h).floor();
        let inside = (qw > 0.0) & !((px < -1.0) | (py < -1.0) | (px > w) | (py > h));
        let d = -(z[0] * y[0] + z[1] * y[1] + z[2] * y[2] + z[3]);
        let bias = (1.5 + slope) * self.texel_at(d);
        (px, py, d - bias, inside)
    }

    /// The 3 x 3 percentage-closer filter around texel (`px`, `py`), clamped to the map: the
    /// fraction of texels no nearer to the light than `reference`.
    #[inline]
    fn pcf(&self, px: f32, py: f32, reference: f32) -> f32 {
        let depth = &self.depth.texels;
        let (w, h) = (self.view.width as i64, self.view.height as i64);
        let (px, py) = (px as i64, py as i64);
        // Inside the map by a texel (nearly every lookup): each row's three texels and the one
        // after them in one 16-byte load and one comparison, the fourth lane masked off. The
        // same count as the clamped loop below, which handles the border.
        if px >= 1 && py >= 1 && px + 3 <= w && py + 2 <= h {
            let mut lit = 0u32;
            for dy in -1..=1 {
                let at = (py + dy) as usize * w as usize + (px - 1) as usize;
                let row = Vec4::from_slice(&depth[at..at + 4]);
                lit += (row.cmpge(Vec4::splat(reference)).bitmask() & 0b111).count_ones();
            }
            return lit as f32 / 9.0;
        }
        self.pcf_clamped(px, py, reference) as f32 / 9.0
    }

    /// The texels of the 3 x 3 filter no nearer to the light than `reference`, each read with
    /// its column and row clamped to the map (what [`Self::pcf`] does at the border).
    fn pcf_clamped(&self, px: i64, py: i64, reference: f32) -> u32 {
        let depth = &self.depth.texels;
        let (w, h) = (self.view.width as i64, self.view.height as i64);
        let xs = [-1, 0, 1].map(|dx| (px + dx).clamp(0, w - 1) as usize);
        let mut lit = 0u32;
        for dy in -1..=1 {
            let row = &depth[(py + dy).clamp(0, h - 1) as usize * w as usize..];
            for &sx in &xs {
                lit += (reference <= row[sx]) as u32;
            }
        }
        lit
    }
}

/// Where a shadow face looks from, before it is rendered.
#[derive(Clone, Copy)]
struct FaceSpec {
    view: View,
    /// World size of one texel (see [`ShadowFace::texel`]).
    texel: f32,
    ortho: bool,
}

/// Shadow maps kept from one frame to the next (the [`crate::Renderer`] holds one): a face whose
/// light and mesh have not moved is reused as it is, and any other face's buffer is recycled.
#[derive(Default)]
pub struct ShadowCache {
    /// Per light index, per face: the key it was rendered for, and the face.
    faces: Vec<Vec<(u64, Arc<ShadowFace>)>>,
    /// Faces reused unchanged by the last [`Lighting::with_cache`].
    pub reused: usize,
}

/// A hash of everything a light's shadow faces depend on: the light, the map resolution and
/// every vertex position (bit for bit).
fn face_key(light: &Light, res: u32, mesh_hash: u64, face: usize) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    mesh_hash.hash(&mut h);
    res.hash(&mut h);
    face.hash(&mut h);
    format!("{:?}", light.kind).hash(&mut h);
    for v in light
        .position
        .iter()
        .chain(&light.direction)
        .chain(std::iter::once(&light.cone_deg))
    {
        v.to_bits().hash(&mut h);
    }
    h.finish()
}

/// A hash of the mesh's positions and triangles, for [`face_key`].
fn mesh_hash(mesh: &Mesh) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    bytemuck::cast_slice::<Vec3, u32>(&mesh.positions).hash(&mut h);
    bytemuck::cast_slice::<[u32; 3], u32>(&mesh.triangles).hash(&mut h);
    h.finish()
}

struct LightSetup {
    light: Light,
    /// Unit direction (directional and spot lights), spot cone cosines, radiance: what
    /// [`Light::toward`] and [`Light::radiance`] compute, kept for the per-sample lookups.
    dir: Vec3,
    cos_outer: f32,
    cos_inner: f32,
    radiance: Vec3,
    shadow: Vec<Arc<ShadowFace>>,
}

impl LightSetup {
    /// As [`Light::toward`]: unit direction from `x` to the light and the spot factor.
    #[inline]
    fn toward(&self, x: Vec3) -> (Vec3, f32) {
        match self.light.kind {
            LightKind::Directional => (-self.dir, 1.0),
            LightKind::Point => (
                (Vec3::from(self.light.position) - x).normalize_or_zero(),
                1.0,
            ),
            LightKind::Spot => {
                let l = (Vec3::from(self.light.position) - x).normalize_or_zero();
                let c = (-l).dot(self.dir);
                let t = ((c - self.cos_outer) / (self.cos_inner - self.cos_outer).max(1e-6))
                    .clamp(0.0, 1.0);
                (l, t * t * (3.0 - 2.0 * t))
            }
        }
    }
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
        Lighting::with_cache(
            lights,
            mesh,
            ambient,
            ka,
            kd,
            shadow_res,
            &mut ShadowCache::default(),
        )
    }

    /// [`Lighting::new`], reusing the faces of `cache` whose light and mesh have not moved and
    /// recycling the others' buffers; leaves this frame's faces in `cache`.
    pub fn with_cache(
        lights: &[Light],
        mesh: &Mesh,
        ambient: Vec3,
        ka: f32,
        kd: f32,
        shadow_res: u32,
        cache: &mut ShadowCache,
    ) -> Lighting {
        let (lo, hi) = mesh.bounds();
        let centre = (lo + hi) * 0.5;
        let radius = ((hi - lo).length() * 0.5).max(1e-6);
        let mh = mesh_hash(mesh);
        cache.faces.resize_with(lights.len(), Vec::new);
        cache.faces.truncate(lights.len());
        let old: Vec<Vec<(u64, Arc<ShadowFace>)>> =
            cache.faces.iter_mut().map(std::mem::take).collect();
        let reused = std::sync::atomic::AtomicUsize::new(0);
        let rendered: Vec<Vec<(u64, Arc<ShadowFace>)>> = lights
            .par_iter()
            .zip(old)
            .map(|(l, old)| {
                let specs = if l.shadows {
                    shadow_faces(l, centre, radius, shadow_res)
                } else {
                    Vec::new()
                };
                let mut prev: Vec<Option<(u64, Arc<ShadowFace>)>> =
                    old.into_iter().map(Some).collect();
                prev.resize_with(specs.len(), || None);
                specs
                    .into_par_iter()
                    .zip(prev)
                    .enumerate()
                    .map(|(f, (spec, prev))| {
                        let key = face_key(l, shadow_res, mh, f);
                        match prev {
                            Some((k, face)) if k == key => {
                                reused.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                                (key, face)
                            }
                            prev => {
                                // The previous frame's buffer, if nothing else holds its face.
                                let buffer = prev
                                    .and_then(|(_, face)| Arc::try_unwrap(face).ok())
                                    .map(|face| face.depth)
                                    .unwrap_or_default();
                                (key, Arc::new(ShadowFace::render(spec, mesh, buffer)))
                            }
                        }
                    })
                    .collect()
            })
            .collect();
        cache.reused = reused.into_inner();
        let lights = lights
            .iter()
            .zip(rendered)
            .enumerate()
            .map(|(li, (l, faces))| {
                let shadow = faces.iter().map(|(_, f)| f.clone()).collect();
                cache.faces[li] = faces;
                LightSetup {
                    light: l.clone(),
                    dir: Vec3::from(l.direction).normalize_or(Vec3::NEG_Z),
                    cos_outer: l.cone_deg.to_radians().cos(),
                    cos_inner: (0.9 * l.cone_deg).to_radians().cos(),
                    radiance: l.radiance(),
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
            let (l, spot) = s.toward(x);
            if spot <= 0.0 || n.dot(l) <= 0.0 {
                continue;
            }
            let v = self.visibility(i, x, n, l);
            if v > 0.0 {
                f(Incident {
                    l,
                    radiance: s.radiance * (v * spot),
                });
            }
        }
    }

    /// E(x), a signature of how each shadowed light sees x, and which lights x faces. The
    /// signature has two bits per light (the first 16 shadowed lights): 0 unlit (shadowed), 1
    /// partly lit (inside a shadow map's filter: a shadow edge), 2 fully lit, 3 turned away
    /// (`N.L <= 0` or outside a spot's cone: no light whatever the visibility). Three vertices
    /// that agree on each light's visibility (turned-away ones saying nothing about it) have
    /// visibility that vertex interpolation reproduces; any other triangle straddles a shadow
    /// edge ([`Self::triangle_signature`]). The facing mask has bit `i` set where light `i` (the
    /// first 32 lights, shadowed or not) reaches x with `N.L > 0` inside its cone: three vertices
    /// with different masks straddle a terminator ([`Self::terminators`]).
    pub fn irradiance_and_signature(&self, x: Vec3, n: Vec3) -> (Vec3, u32, u32) {
        let mut direct = Vec3::ZERO;
        let (mut sig, mut facing) = (0u32, 0u32);
        let mut k = 0;
        for (i, s) in self.lights.iter().enumerate() {
            let (l, spot) = s.toward(x);
            let shadowed = !s.shadow.is_empty();
            let class = if spot <= 0.0 || n.dot(l) <= 0.0 {
                3
            } else {
                if i < 32 {
                    facing |= 1 << i;
                }
                let v = self.visibility(i, x, n, l);
                if v > 0.0 {
                    direct += s.radiance * (v * spot) * n.dot(l);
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
            facing,
        )
    }

    /// The lights (bit `i` for light `i`, the first 32) whose terminator or cone edge crosses a
    /// triangle whose vertices have these facing masks ([`Self::irradiance_and_signature`]) and
    /// that light it (`sig` its [`Self::triangle_signature`]: a shadowed light its corners agree
    /// is unlit gives no light on either side). There `max(0, N.L)` has a kink inside the
    /// triangle, and interpolating its values at the corners overestimates the light on the lit
    /// side of the kink and puts light on the dark side, where there is none (the scatter
    /// interpolates such a light's signed cosine instead and clamps it at the sample,
    /// [`Self::signed_cosine`]). On the densely scanned LeePerrySmith head under the bench's
    /// three lights, about a sixth of the triangles straddle one. Lights past the 32nd are not in
    /// the mask: their terminators are interpolated.
    pub fn terminators(&self, f: [u32; 3], sig: u32) -> u32 {
        let differ = (f[0] ^ f[1]) | (f[1] ^ f[2]);
        if differ == 0 {
            return 0;
        }
        let mut k = 0;
        let mut unlit = 0u32;
        for (i, s) in self.lights.iter().enumerate().take(32) {
            if !s.shadow.is_empty() {
                if k < 16 && (sig >> (2 * k)) & 3 == 0 {
                    unlit |= 1 << i;
                }
                k += 1;
            }
        }
        differ & !unlit
    }

    /// Light `i`'s signed cosine at `x` (shading normal `n`): its spot factor times `N.L`, not
    /// clamped at 0, so that across a terminator it varies linearly (exactly so for a
    /// directional light: interpolated over a triangle it is `m.L`, `m` the interpolated
    /// normal) where its clamped value has a kink.
    pub fn signed_cosine(&self, i: usize, x: Vec3, n: Vec3) -> f32 {
        let (l, spot) = self.lights[i].toward(x);
        spot * n.dot(l)
    }

    /// `kd Lp` of light `i`: its diffuse irradiance per unit of (unshadowed) cosine.
    pub fn diffuse_radiance(&self, i: usize) -> Vec3 {
        self.lights[i].radiance * self.kd
    }

    /// The number of shadowed lights: past 16 a signature has no bits for them, and
    /// [`Self::irradiance_known`] looks them up everywhere.
    pub fn shadowed_lights(&self) -> usize {
        self.lights.iter().filter(|s| !s.shadow.is_empty()).count()
    }

    /// A triangle's signature from its three vertices': per shadowed light the visibility they
    /// agree on, unlit (0) or fully lit (2), else partly lit (1: look it up). A vertex turned
    /// away from the light (3) says nothing of visibility and is left out of the agreement: a
    /// triangle across a terminator with its lit vertices fully lit is fully lit (the light goes
    /// to zero there through `N.L`, as it does for an unshadowed light; the scatter evaluates
    /// such a triangle's terminators at each sample, [`Self::terminators`]), and one
    /// turned away at all three vertices is unlit. Only a real shadow edge
    /// (lit against shadowed, or partly lit) is looked up. With it [`Self::irradiance_known`]
    /// looks up only the lights whose shadow edge crosses the triangle, however many others
    /// light it; a triangle signature holds no 3.
    pub fn triangle_signature(s: [u32; 3]) -> u32 {
        let mut sig = 0;
        for k in 0..16 {
            // Past the last light any vertex classes (their bits are zero), every class is 0
            // (unlit, agreed): nothing more to set. Two shadowed lights take two rounds, not 16.
            if (s[0] | s[1] | s[2]) >> (2 * k) == 0 {
                break;
            }
            let (mut seen, mut class) = (false, 0);
            for c in s.map(|x| (x >> (2 * k)) & 3) {
                if c == 3 {
                    continue;
                }
                if c == 1 || (seen && c != class) {
                    class = 1;
                    break;
                }
                (seen, class) = (true, c);
            }
            sig |= class << (2 * k);
        }
        sig
    }

    /// The signature that says every shadowed light is partly lit: with it
    /// [`Self::irradiance_known`] looks every one of them up, as [`Self::irradiance`] does.
    pub const LOOK_UP_ALL: u32 = 0x5555_5555;

    /// Whether a signature from [`Self::irradiance_and_signature`] has a partly lit light.
    pub fn signature_has_edge(sig: u32) -> bool {
        // A light's two bits are 01 (partly lit): low bit set, high bit clear.
        const LOW: u32 = 0x5555_5555;
        sig & !(sig >> 1) & LOW != 0
    }

    /// E(x) with each shadowed light's visibility taken from a triangle's signature
    /// ([`Self::triangle_signature`]) where it says fully lit or unlit, and looked up in the
    /// shadow map only where it says partly lit: the lights whose shadow edge crosses the
    /// triangle (and on a triangle crossed by more than two terminators, none). A light the
    /// vertices agree is unlit costs nothing, not even
    /// its direction: the rim light behind a face is unlit over most of it (LeePerrySmith,
    /// 12-frame sequence, scatter medians of 6 alternating runs: 32 -> 26.5 ms, images the same
    /// bit for bit).
    pub fn irradiance_known(&self, x: Vec3, n: Vec3, sig: u32) -> Vec3 {
        let mut direct = Vec3::ZERO;
        let mut k = 0;
        for (i, s) in self.lights.iter().enumerate() {
            let shadowed = !s.shadow.is_empty();
            let class = if !shadowed {
                2
            } else {
                let c = if k < 16 { (sig >> (2 * k)) & 3 } else { 1 };
                k += 1;
                c
            };
            if class == 0 {
                continue; // unlit where the triangle's vertices agree: no direction needed
            }
            let (l, spot) = s.toward(x);
            let cos = n.dot(l);
            let lit = spot > 0.0 && cos > 0.0;
            let v = match class {
                2 => 1.0,
                _ if lit => self.visibility(i, x, n, l),
                _ => 0.0,
            };
            if lit && v > 0.0 {
                direct += s.radiance * (v * spot) * cos;
            }
        }
        skin_core::model::illumination(self.ka, self.ambient, self.kd, direct)
    }

    /// [`Self::irradiance_known`] on a chunk of lanes ([`crate::lanes::W`]), its shadow lookups
    /// included: the scatter's samples across a shadow edge, queued until a chunk is waiting.
    /// `x` the sample points, `n` their unit shading normals, `sig` their triangles'
    /// signatures, all component by component; E into `e`, in the lanes in `mask` only. The
    /// light directions, cosines and the lookups' arithmetic run lane-parallel (plain loops
    /// over the lanes, inlined into the scatter's loops and compiled with them: AVX-512 or AVX2
    /// where the CPU has it, see [`crate::lanes`]); each
    /// lookup's nine texels are read lane by lane, and a cube map's face is chosen lane by lane.
    /// One sample at a time this path took a quarter of the front scatter's time on
    /// LeePerrySmith for its 5% of the samples.
    #[inline(always)]
    pub fn irradiance_known_lanes(
        &self,
        x: &[[f32; LANES]; 3],
        n: &[[f32; LANES]; 3],
        sig: &[u32; LANES],
        mask: u32,
        e: &mut [[f32; LANES]; 3],
    ) {
        // Plain f32 arrays and selects, one loop per light kind: a `Vec3` or a branch on the
        // kind inside the lane loop kept it scalar.
        let mut direct = [[0.0f32; LANES]; 3];
        let mut k = 0;
        for (i, s) in self.lights.iter().enumerate() {
            // Per lane, as the scalar's classes: fully lit (every unshadowed light), partly lit
            // (looked up), or unlit where the triangle's vertices agree.
            let (mut lit, mut part) = (mask, 0u32);
            if !s.shadow.is_empty() {
                lit = 0;
                for (j, g) in sig.iter().enumerate() {
                    let c = if k < 16 { (g >> (2 * k)) & 3 } else { 1 };
                    lit |= ((c == 2) as u32) << j;
                    part |= ((c == 1) as u32) << j;
                }
                k += 1;
                (lit, part) = (lit & mask, part & mask);
                if lit | part == 0 {
                    continue; // unlit in every lane asked for (a rim light behind the face)
                }
            }
            let mut on = [0.0f32; LANES];
            for (j, o) in on.iter_mut().enumerate() {
                *o = if (lit >> j) & 1 != 0 { 1.0 } else { 0.0 };
            }
            // Spot factor times N.L where the light reaches the lane (0 elsewhere), N.L, and the
            // unit direction to the light.
            let (mut w, mut cos) = ([0.0f32; LANES], [0.0f32; LANES]);
            let mut l = [[0.0f32; LANES]; 3];
            let [dx, dy, dz] = s.dir.to_array();
            match s.light.kind {
                LightKind::Directional => {
                    for j in 0..LANES {
                        cos[j] = -(n[0][j] * dx + n[1][j] * dy + n[2][j] * dz);
                        w[j] = if cos[j] > 0.0 { cos[j] } else { 0.0 };
                    }
                    l = [[-dx; LANES], [-dy; LANES], [-dz; LANES]];
                }
                LightKind::Point | LightKind::Spot => {
                    let [px, py, pz] = s.light.position;
                    let spot_light = s.light.kind == LightKind::Spot;
                    let (outer, width) = (s.cos_outer, (s.cos_inner - s.cos_outer).max(1e-6));
                    for j in 0..LANES {
                        // Vec3::normalize_or_zero, lane by lane.
                        let (lx, ly, lz) = (px - x[0][j], py - x[1][j], pz - x[2][j]);
                        let rcp = 1.0 / (lx * lx + ly * ly + lz * lz).sqrt();
                        let rcp = if (rcp <= f32::MAX) & (rcp > 0.0) {
                            rcp
                        } else {
                            0.0
                        };
                        let (lx, ly, lz) = (lx * rcp, ly * rcp, lz * rcp);
                        let t = ((-(lx * dx + ly * dy + lz * dz) - outer) / width).clamp(0.0, 1.0);
                        let spot = if spot_light {
                            t * t * (3.0 - 2.0 * t)
                        } else {
                            1.0
                        };
                        cos[j] = n[0][j] * lx + n[1][j] * ly + n[2][j] * lz;
                        w[j] = if (spot > 0.0) & (cos[j] > 0.0) {
                            spot * cos[j]
                        } else {
                            0.0
                        };
                        (l[0][j], l[1][j], l[2][j]) = (lx, ly, lz);
                    }
                }
            }
            // The partly lit lanes the light reaches: their visibility from the map.
            let mut need = 0u32;
            for (j, w) in w.iter().enumerate() {
                need |= ((*w > 0.0) as u32) << j;
            }
            need &= part;
            if need != 0 {
                if let [face] = s.shadow.as_slice() {
                    face.visibility_lanes(x, n, &cos, need, &mut on);
                } else {
                    let mut left = need;
                    while left != 0 {
                        let j = left.trailing_zeros() as usize;
                        left &= left - 1;
                        let at = |a: &[[f32; LANES]; 3]| Vec3::new(a[0][j], a[1][j], a[2][j]);
                        on[j] = self.visibility(i, at(x), at(n), at(&l));
                    }
                }
            }
            let r = s.radiance;
            for j in 0..LANES {
                let w = on[j] * w[j];
                direct[0][j] += r.x * w;
                direct[1][j] += r.y * w;
                direct[2][j] += r.z * w;
            }
        }
        let a = self.ambient * self.ka;
        for c in 0..3 {
            for j in 0..LANES {
                let v = a[c] + direct[c][j] * self.kd;
                e[c][j] = if (mask >> j) & 1 != 0 { v } else { e[c][j] };
            }
        }
    }

    /// E(x) = ka La + kd sum_l Lp_l V_l max(0, N.L_l) (the paper's ambient and diffuse functions).
    pub fn irradiance(&self, x: Vec3, n: Vec3) -> Vec3 {
        let mut direct = Vec3::ZERO;
        self.for_each_light(x, n, |inc| direct += inc.radiance * n.dot(inc.l).max(0.0));
        skin_core::model::illumination(self.ka, self.ambient, self.kd, direct)
    }
}

/// The faces of a light's shadow map, each covering the mesh's bounding sphere: one
/// orthographic face for a directional light; for a point or spot light outside the sphere, one
/// perspective face fitted to it ([`fitted_face`]; a spot's only where that is narrower than
/// its cone); else one face for a spot of up to 80 degrees, a cube of six for a point light or a
/// wider spot.
fn shadow_faces(l: &Light, centre: Vec3, radius: f32, res: u32) -> Vec<FaceSpec> {
    let dir = Vec3::from(l.direction).normalize_or(Vec3::NEG_Z);
    let pos = Vec3::from(l.position);
    let cube_res = (res / 2).max(16);
    if l.kind != LightKind::Directional {
        // The texels the light had: a spot's one map of `res`, a cube's faces of `res / 2`.
        let cube = l.kind == LightKind::Point || l.cone_deg > 80.0;
        let r = if cube { cube_res } else { res };
        if let Some((face, fov)) = fitted_face(pos, centre, radius, r) {
            if cube || fov < (2.0 * l.cone_deg).to_radians() {
                return vec![face];
            }
        }
    }
    match l.kind {
        LightKind::Directional => {
            let eye = centre - dir * (2.0 * radius);
            let view = View {
                view: look_at(eye, centre, up_for(dir)),
                proj: orthographic(-radius, radius, -radius, radius, 0.0, 4.0 * radius),
                width: res,
                height: res,
            };
            vec![FaceSpec {
                view,
                texel: 2.0 * radius / res as f32,
                ortho: true,
            }]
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
            vec![FaceSpec {
                view,
                texel: 2.0 * (fov * 0.5).tan() / res as f32,
                ortho: false,
            }]
        }
        // Point lights, and spots too wide for one frustum: a cube map.
        _ => {
            let far = pos.distance(centre) + radius;
            let near = (far * 1e-4).max(1e-6);
            let r = cube_res;
            let axes = [
                (Vec3::X, Vec3::NEG_Y),
                (Vec3::NEG_X, Vec3::NEG_Y),
                (Vec3::Y, Vec3::Z),
                (Vec3::NEG_Y, Vec3::NEG_Z),
                (Vec3::Z, Vec3::NEG_Y),
                (Vec3::NEG_Z, Vec3::NEG_Y),
            ];
            axes.iter()
                .map(|&(a, up)| {
                    // A hair over 90 degrees so the 3x3 filter at a face's edge stays on the face.
                    let fov = 92.0_f32.to_radians();
                    let view = View {
                        view: look_at(pos, pos + a, up),
                        proj: perspective(fov, 1.0, near, far),
                        width: r,
                        height: r,
                    };
                    FaceSpec {
                        view,
                        texel: 2.0 * (fov * 0.5).tan() / r as f32,
                        ortho: false,
                    }
                })
                .collect()
        }
    }
}

/// An up vector for a view along `d`: +Y, or +Z where `d` is nearly vertical.
fn up_for(d: Vec3) -> Vec3 {
    if d.y.abs() > 0.99 {
        Vec3::Z
    } else {
        Vec3::Y
    }
}

/// One perspective face from a light at `pos` outside the bounding sphere (`centre`,
/// `radius`), aimed at its centre, its field of view the cone tangent to the sphere (with four
/// texels to spare for the 3 x 3 filter): with its field of view, or `None` for a light inside
/// or nearly inside the sphere.
///
/// Why: a cube face spans 92 degrees whatever the mesh, so a light at distance `D` from a
/// character of bounding radius `r` spent a face's texels over 2 tan(46 deg) / (2 tan(asin(r /
/// D))), about `D / r` times the character's width: a key light 2 m from a head of 0.15 m
/// radius put the head in 1/14 of a face, and its nose's shadow in a few texels. Fitted, a face
/// of the same texels holds the character whole. On the frame bench's head (radius 6.4, the
/// point light 12.4 away) texels are 1.7 times finer and the lighting phase costs the same
/// (12-frame sequence, alternating runs). A point light keeps its faces' resolution
/// (`res / 2`): at a full `res` the bench's lighting phase took half as long again.
fn fitted_face(pos: Vec3, centre: Vec3, radius: f32, res: u32) -> Option<(FaceSpec, f32)> {
    let to = centre - pos;
    let d = to.length();
    if d.is_nan() || d <= 1.05 * radius {
        return None;
    }
    let fov = 2.0 * (radius / d).asin() * (1.0 + 4.0 / res as f32);
    let far = d + radius;
    let near = (d - radius).max(far * 1e-4);
    let view = View {
        view: look_at(pos, centre, up_for(to / d)),
        proj: perspective(fov, 1.0, near, far),
        width: res,
        height: res,
    };
    Some((
        FaceSpec {
            view,
            texel: 2.0 * (fov * 0.5).tan() / res as f32,
            ortho: false,
        },
        fov,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use skin_fixtures::shapes;

    /// A point light outside the mesh gets one map fitted to the mesh's bounding sphere, every
    /// vertex inside it; one inside the sphere a cube of six; a narrow spot keeps its own cone
    /// where that is the narrower.
    #[test]
    fn point_lights_outside_the_mesh_get_one_fitted_face() {
        let m = shapes::uv_sphere(1.0, 32, 16);
        let light = |kind, position: [f32; 3], cone_deg| Light {
            kind,
            position,
            direction: [0.0, 0.0, -1.0],
            cone_deg,
            ..Light::default()
        };
        let faces = |l: Light| Lighting::new(&[l], &m, Vec3::ZERO, 1.0, 1.0, 512).shadow_maps();
        assert_eq!(faces(light(LightKind::Point, [0.0, 0.0, 10.0], 0.0)), 1);
        assert_eq!(faces(light(LightKind::Point, [0.0, 0.0, 0.5], 0.0)), 6);
        assert_eq!(faces(light(LightKind::Spot, [0.0, 0.0, 0.5], 120.0)), 6);
        assert_eq!(faces(light(LightKind::Spot, [0.0, 0.0, 10.0], 2.0)), 1);
        let (lo, hi) = m.bounds();
        let (centre, radius) = ((lo + hi) * 0.5, (hi - lo).length() * 0.5);
        let (face, fov) = fitted_face(Vec3::new(0.0, 0.0, 10.0), centre, radius, 512).unwrap();
        assert!(fov < 25f32.to_radians(), "{}", fov.to_degrees());
        let vp = face.view.view_proj();
        for p in &m.positions {
            let q = vp * p.extend(1.0);
            let ndc = q.truncate() / q.w;
            assert!(
                q.w > 0.0 && ndc.x.abs() < 1.0 && ndc.y.abs() < 1.0,
                "{p} at {ndc}"
            );
            assert!(ndc.z.abs() <= 1.0 + 1e-4, "{p} depth {}", ndc.z);
        }
    }

    #[test]
    fn triangle_signatures_keep_only_what_the_vertices_agree_on() {
        // Per light, two bits: light 0 fully lit at all three (2), light 1 unlit at one vertex
        // (0, 2, 2), light 2 partly lit at one (1), light 3 unlit at all three (0).
        let v = |l1: u32, l2: u32| 2 | (l1 << 2) | (l2 << 4);
        let sig = Lighting::triangle_signature([v(0, 2), v(2, 1), v(2, 2)]);
        assert_eq!(sig & 3, 2, "agreed fully lit is kept");
        assert_eq!((sig >> 2) & 3, 1, "a disagreement is looked up");
        assert_eq!((sig >> 4) & 3, 1, "partly lit is looked up");
        assert_eq!((sig >> 6) & 3, 0, "agreed unlit is kept");
        // A single light seen by three vertices: classes (a, b, c) -> the triangle's class.
        let one = |c: [u32; 3]| Lighting::triangle_signature(c) & 3;
        assert_eq!(
            one([2, 2, 3]),
            2,
            "a terminator with lit vertices is lit, not an edge"
        );
        assert_eq!(one([0, 3, 3]), 0, "shadowed and turned away is unlit");
        assert_eq!(one([3, 3, 3]), 0, "turned away at every vertex is unlit");
        assert_eq!(
            one([0, 2, 3]),
            1,
            "a shadow edge stays an edge across a terminator"
        );
        assert_eq!(one([3, 1, 3]), 1, "partly lit is looked up");
        // The last of 16 shadowed lights, partly lit at one vertex, the others unlit: still an
        // edge (the loop stops only where no vertex has a class left).
        let last = Lighting::triangle_signature([1 << 30, 0, 0]);
        assert_eq!(last, 1 << 30);
        assert!(Lighting::signature_has_edge(last));
        assert!(Lighting::signature_has_edge(sig));
        assert!(!Lighting::signature_has_edge(0b10_00_10));
        assert!(!Lighting::signature_has_edge(0));
    }

    /// The filter's row loads count what the clamped texel loop counts, at every texel of a map
    /// (the border, where the loads would leave the row or the map, included) and past it, with
    /// references equal to texels (ties count as lit), between them, and against infinite
    /// (empty) texels. Reading a row's fourth texel unmasked, or the fast path one column
    /// further right, fails it.
    #[test]
    fn filter_rows_count_what_the_clamped_loop_counts() {
        let m = shapes::plane(2.0, 4);
        let light = Light {
            kind: LightKind::Directional,
            direction: [0.0, 0.0, -1.0],
            ..Light::default()
        };
        let mut lit = Lighting::new(&[light], &m, Vec3::ZERO, 1.0, 1.0, 24);
        let face = Arc::get_mut(&mut lit.lights[0].shadow[0]).expect("the only owner");
        let (w, h) = (face.view.width as i64, face.view.height as i64);
        let mut state = 0x9e37_79b9u32;
        for t in face.depth.texels.iter_mut() {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            *t = if state.is_multiple_of(7) {
                f32::INFINITY
            } else {
                (state % 16) as f32 * 0.25
            };
        }
        let mut fast = 0;
        for py in -1..=h {
            for px in -1..=w {
                for reference in [0.0, 0.5, 0.6, 1.25, 2.0, 3.75, 4.0, f32::INFINITY] {
                    let got = face.pcf(px as f32, py as f32, reference);
                    let want = face.pcf_clamped(px, py, reference) as f32 / 9.0;
                    assert_eq!(got, want, "texel ({px}, {py}), reference {reference}");
                    fast += (px >= 1 && py >= 1 && px + 3 <= w && py + 2 <= h) as u32;
                }
            }
        }
        assert!(fast > 1000, "{fast} lookups took the row loads");
    }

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
