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
//! Back, per point (paper 3.2): `back(P') = Kb(uv) 1/M sum_hits E(x') exp(-s |P' - x'|) w`.
//! Under deformation a cached hit counts only if the direction from P' to x' is still inside the
//! cone around -N'; it is then reweighted by the change of variables from the rest pose's
//! density to the frame's: the rest rays were uniform in solid angle, which on the surface they
//! hit is the area density `(1/Omega) |cos theta| / d^2` (cached as `pdf_uv` with dA/dUV), so
//! `w = (1/Omega) |cos theta'| / d'^2 (dA'/dUV) / pdf_uv`, exactly 1 at rest. This keeps the
//! estimate of the frame's cone integral unbiased over the surface the rest rays reached (a hit
//! that leaves the cone is a miss; surface newly exposed to the cone is not sampled). The
//! alternative, the paper's plain mean (w = 1 for hits still in the cone), is biased by the
//! deformation's change of solid angle; [`BackWeighting::Plain`] keeps it for comparison.
//! The density's contact floor (hits nearer than a twentieth of their triangle's longest edge)
//! is measured at the rest tessellation's scale on any frame mesh (the frame triangle's edge
//! times `sqrt(rest uv area / frame uv area)`, see `SampleSet::floor_scale`), so that a
//! subdivided frame floors the same contacts at the same distance as the pre-pass did.
//!
//! Irradiance at the samples ([`IrradianceMode::Vertex`], the default): E from the frame's
//! vertices, interpolated ([`SampleIrradiance`]). On triangles that straddle a shadow edge
//! (their vertices see a shadowed light differently, or partly) E is evaluated at the sample
//! itself: each shadowed light whose visibility the triangle's three vertices agree on (all
//! unlit or all fully lit) keeps it, and only the others are looked up in their shadow maps (a
//! key light's shadow edge costs the key's lookups, not the rim's too). On triangles that
//! straddle a terminator (a light's `N.L`, or a spot's cone, changes sign across them) the
//! terminator's light is taken apart: its signed cosine is interpolated and clamped at the
//! sample ([`Terminator`]), which for a directional light is E evaluated at the sample.
//!
//! Interpolated E is renormalised with the shading normal: `E = A + (sum b_i E_i - A) / |m|`,
//! `A = ka La` the ambient term and `m = sum b_i N_i` the interpolated normal before its
//! normalisation. The direct light at a vertex is `N_i . L` times the light, and interpolating it
//! gives `m . L`, short of the `m . L / |m|` that evaluating at the sample gives, wherever the
//! corners' normals disagree (a scan's bumpy normals: `|m|` is 0.97 between normals 30 degrees
//! apart). Interpolated E was biased low there, and high across terminators, where it spreads
//! light past the kink of `max(0, N.L)`; on LeePerrySmith under the bench's three lights the two
//! biases put 0.0206 of relative RMSE into the image at K = 8192 (front 0.0119) against
//! evaluating every sample. With both corrected, 0.0023 (front 0.0009).

use crate::lighting::Lighting;
use crate::packed::PackedSamples;
use crate::resolve::{Resolution, Resolved};
use crate::texture::Texture;
use glam::{Vec2, Vec3, Vec3A, Vec4, Vec4Swizzles};
use rayon::prelude::*;
use skin_core::cache::{CacheView, NormRecord};
use skin_core::kernel::KernelProfile;
use skin_core::mesh::Mesh;
use skin_core::model::{back_scatter_sample, front_scatter_sample, BackCone};

/// Where E(x) at a sample point comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IrradianceMode {
    /// Evaluated at the mesh's vertices, interpolated at each sample, and evaluated exactly where
    /// interpolation is poor (see the module comment). The default.
    Vertex,
    /// Evaluated at every sample point.
    Exact,
    /// Vertex interpolation everywhere, even where it is poor (for comparison).
    VertexOnly,
}

/// How the irradiance at the samples on a triangle is found, in the vertex modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleIrradiance {
    /// Interpolated from the corners and renormalised (see the module comment).
    Interpolated,
    /// Interpolated, with the light of each terminator that crosses the triangle (one or two)
    /// taken apart: its signed cosine interpolated and clamped at the sample ([`Terminator`]).
    /// A triangle across a terminator with no shadow edge.
    Terminator,
    /// Evaluated at the sample, with lookups in the shadow maps of the lights whose shadow edge
    /// crosses the triangle (or of every shadowed light past the 16th), and with none on a
    /// triangle crossed by more than two terminators: one sample at a time.
    LookedUp,
}

/// No terminator: [`FrameSurface::terminator_of`] of a triangle that is not
/// [`SampleIrradiance::Terminator`], the place of an all-zero [`Terminator`] record, whose
/// correction is exactly zero. Every sample then adds its triangle's correction without a branch
/// (a sixth of the samples have one, scattered among the others: the branch on it was
/// mispredicted at every other one of those).
pub const NO_TERMINATOR: u32 = 0;

/// The terminators that cross one triangle, as the scatter corrects its interpolated E: for up
/// to two lights, the light's signed cosine `u` at each corner ([`Lighting::signed_cosine`]) and
/// its `kd Lp` (`r[k]`). An unused slot is zero.
///
/// Why: the corners' E hold each light's `kd Lp max(0, u_i)`, whose interpolation spreads light
/// past the terminator's kink; the sample's own is `kd Lp max(0, sum b_i u_i)` (before the
/// renormalisation by `1 / |m|` that all interpolated E gets). For a directional light that is
/// E evaluated at the sample exactly, `m.L / |m|`; for a point or spot light it leaves out only
/// the light direction's and the spot factor's variation over the triangle, second order in its
/// size, as the interpolation does everywhere else. It replaced evaluating every light at each
/// such sample, eight samples at a time after a queue (the README's notes of 2026-12-21 give
/// the times).
#[derive(Debug, Clone, Copy, Default)]
#[repr(C)]
pub struct Terminator {
    /// Per corner `(u_0, u_1, max(0, u_0), max(0, u_1))` of the two lights: one interpolation
    /// gives both sums of [`Self::correction`].
    pub corner: [Vec4; 3],
    pub r: [Vec3A; 2],
}

impl Terminator {
    /// What to add to interpolated E at barycentrics `b0, b1, b2`: per light
    /// `kd Lp (max(0, sum b_i u_i) - sum b_i max(0, u_i))`.
    #[inline(always)]
    pub fn correction(&self, b0: f32, b1: f32, b2: f32) -> Vec3A {
        let c = &self.corner;
        let sums = c[0] * b0 + c[1] * b1 + c[2] * b2;
        let d = sums.max(Vec4::ZERO) - sums.zwxy();
        self.r[0] * d.x + self.r[1] * d.y
    }
}

/// How back hits are weighted under deformation (see the module comment).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackWeighting {
    /// The change of variables from the rest density: unbiased. The default.
    #[default]
    Reweighted,
    /// The paper's plain mean over hits still inside the cone.
    Plain,
}

/// The frame mesh's geometry as the scatter needs it.
pub struct FrameSurface<'a> {
    pub mesh: &'a Mesh,
    /// dA/dUV per triangle (0 for zero-UV-area triangles, which no sample lies on).
    pub area_per_uv: Vec<f32>,
    /// Geometric normal per triangle.
    pub face_normal: Vec<Vec3>,
    /// Longest edge per triangle.
    pub edge: Vec<f32>,
    /// Per triangle, how the irradiance at its samples is found (all
    /// [`SampleIrradiance::LookedUp`] in exact mode, all interpolated in `VertexOnly`).
    pub sample_e: Vec<SampleIrradiance>,
    /// The ambient term `ka La` of E, which the renormalisation of interpolated E leaves alone.
    pub ambient_e: Vec3,
    /// Per triangle, the light signature its vertices agree on ([`Lighting::triangle_signature`]):
    /// which shadowed lights an exact evaluation on it must look up (every one in exact mode,
    /// [`Lighting::LOOK_UP_ALL`]; unused where E is interpolated).
    pub tri_sig: Vec<u32>,
    /// Per triangle, its place in `terminators` ([`NO_TERMINATOR`] unless
    /// [`SampleIrradiance::Terminator`]).
    pub terminator_of: Vec<u32>,
    /// The terminator records, the zero record of [`NO_TERMINATOR`] first.
    pub terminators: Vec<Terminator>,
    pub lighting: &'a Lighting,
    pub mode: IrradianceMode,
    /// E at every vertex, in the vertex modes.
    pub vertex_e: Option<Vec<Vec3>>,
}

impl<'a> FrameSurface<'a> {
    pub fn new(mesh: &'a Mesh, lighting: &'a Lighting, mode: IrradianceMode) -> FrameSurface<'a> {
        let nt = mesh.triangles.len();
        let per_tri: Vec<(f32, Vec3, f32)> = (0..nt)
            .into_par_iter()
            .with_min_len(1024)
            .map(|t| {
                let uva = mesh.triangle_uv_area(t).abs();
                let [a, b, c] = mesh.triangle_positions(t);
                let cr = (b - a).cross(c - a);
                let area = 0.5 * cr.length();
                let edge = (b - a).length().max((c - b).length()).max((a - c).length());
                (
                    if uva > 0.0 { area / uva } else { 0.0 },
                    cr.normalize_or(Vec3::Z),
                    edge,
                )
            })
            .collect();
        let none = || vec![NO_TERMINATOR; nt];
        let zero = || vec![Terminator::default()];
        let (vertex_e, sample_e, tri_sig, terminator_of, terminators) = match mode {
            IrradianceMode::Exact => (
                None,
                vec![SampleIrradiance::LookedUp; nt],
                vec![Lighting::LOOK_UP_ALL; nt],
                none(),
                zero(),
            ),
            IrradianceMode::VertexOnly => (
                Some(
                    vertex_irradiance(mesh, lighting)
                        .into_iter()
                        .map(|x| x.0)
                        .collect(),
                ),
                vec![SampleIrradiance::Interpolated; nt],
                vec![0; nt],
                none(),
                zero(),
            ),
            IrradianceMode::Vertex => {
                let es = vertex_irradiance(mesh, lighting);
                let past_signature = lighting.shadowed_lights() > 16;
                // Per triangle its signature, and the lights whose terminator crosses it.
                let (sig, crossing): (Vec<u32>, Vec<u32>) = mesh
                    .triangles
                    .par_iter()
                    .with_min_len(4096)
                    .map(|t| {
                        let sig = Lighting::triangle_signature(t.map(|v| es[v as usize].1));
                        (sig, lighting.terminators(t.map(|v| es[v as usize].2), sig))
                    })
                    .unzip();
                let mut how = Vec::with_capacity(nt);
                let mut terminator_of = Vec::with_capacity(nt);
                // Record 0 is the zero record of NO_TERMINATOR.
                let mut crossed = vec![u32::MAX];
                for (t, (&sig, &lights)) in sig.iter().zip(&crossing).enumerate() {
                    let h = if Lighting::signature_has_edge(sig) {
                        SampleIrradiance::LookedUp
                    } else if lights == 0 {
                        SampleIrradiance::Interpolated
                    } else if lights.count_ones() > 2 || past_signature {
                        SampleIrradiance::LookedUp
                    } else {
                        SampleIrradiance::Terminator
                    };
                    terminator_of.push(if h == SampleIrradiance::Terminator {
                        crossed.push(t as u32);
                        crossed.len() as u32 - 1
                    } else {
                        NO_TERMINATOR
                    });
                    how.push(h);
                }
                let terminators = crossed
                    .par_iter()
                    .with_min_len(1024)
                    .map(|&t| match t {
                        u32::MAX => Terminator::default(),
                        t => terminator(mesh, lighting, t as usize, crossing[t as usize]),
                    })
                    .collect();
                (
                    Some(es.into_iter().map(|x| x.0).collect()),
                    how,
                    sig,
                    terminator_of,
                    terminators,
                )
            }
        };
        FrameSurface {
            mesh,
            area_per_uv: per_tri.iter().map(|x| x.0).collect(),
            face_normal: per_tri.iter().map(|x| x.1).collect(),
            edge: per_tri.iter().map(|x| x.2).collect(),
            sample_e,
            ambient_e: lighting.ambient * lighting.ka,
            tri_sig,
            terminator_of,
            terminators,
            lighting,
            mode,
            vertex_e,
        }
    }

    /// E evaluated at a point `x` (normal `n`) of triangle `t`: in the vertex modes with shadow
    /// lookups only for the lights whose visibility the triangle's vertices do not agree on
    /// (usually one light of a shadow edge, not every shadowed light); in exact mode with every
    /// lookup.
    #[inline]
    pub fn irradiance_at(&self, t: usize, x: Vec3, n: Vec3) -> Vec3 {
        if self.vertex_e.is_some() {
            self.lighting.irradiance_known(x, n, self.tri_sig[t])
        } else {
            self.lighting.irradiance(x, n)
        }
    }

    /// Position and shading normal at a resolved sample.
    #[inline]
    pub fn point(&self, r: Resolved) -> (Vec3, Vec3) {
        let (t, b) = (r.tri as usize, r.bary());
        (self.mesh.point_at(t, b), self.mesh.shading_normal(t, b))
    }

    /// E at a sample ([`SampleIrradiance`]): evaluated at the sample where the triangle says so
    /// ([`Self::irradiance_at`]); else interpolated, corrected for the terminators that cross
    /// the triangle ([`Terminator`]) and renormalised (the module comment).
    #[inline]
    pub fn irradiance(&self, r: Resolved, x: Vec3, n: Vec3) -> Vec3 {
        let t = r.tri as usize;
        match &self.vertex_e {
            Some(_) if self.sample_e[t] == SampleIrradiance::LookedUp => {
                self.irradiance_at(t, x, n)
            }
            Some(e) => {
                let [i, j, k] = self.mesh.triangles[t];
                let b = r.bary();
                let mut e = e[i as usize] * b.x + e[j as usize] * b.y + e[k as usize] * b.z;
                if self.sample_e[t] == SampleIrradiance::Terminator {
                    let term = &self.terminators[self.terminator_of[t] as usize];
                    e += Vec3::from(term.correction(b.x, b.y, b.z));
                }
                let m = self.mesh.normals[i as usize] * b.x
                    + self.mesh.normals[j as usize] * b.y
                    + self.mesh.normals[k as usize] * b.z;
                // A vanished normal (the sample takes its triangle's geometric normal, as
                // Mesh::shading_normal does: the same test) keeps the plain interpolation.
                let rcp = 1.0 / m.length();
                if rcp.is_finite() && rcp > 0.0 {
                    self.ambient_e + (e - self.ambient_e) * rcp
                } else {
                    e
                }
            }
            None => self.lighting.irradiance(x, n),
        }
    }
}

/// E, light signature and facing mask at every vertex ([`Lighting::irradiance_and_signature`]).
fn vertex_irradiance(mesh: &Mesh, lighting: &Lighting) -> Vec<(Vec3, u32, u32)> {
    mesh.positions
        .par_iter()
        .with_min_len(1024)
        .zip(&mesh.normals)
        .map(|(p, n)| lighting.irradiance_and_signature(*p, *n))
        .collect()
}

/// Triangle `t`'s [`Terminator`] record for the (one or two) lights in `lights`.
fn terminator(mesh: &Mesh, lighting: &Lighting, t: usize, lights: u32) -> Terminator {
    let corners = mesh.triangles[t].map(|v| v as usize);
    let mut rec = Terminator::default();
    let mut left = lights;
    for k in 0..2 {
        if left == 0 {
            break;
        }
        let i = left.trailing_zeros() as usize;
        left &= left - 1;
        for (c, &v) in corners.iter().enumerate() {
            let u = lighting.signed_cosine(i, mesh.positions[v], mesh.normals[v]);
            rec.corner[c][k] = u;
            rec.corner[c][k + 2] = u.max(0.0);
        }
        rec.r[k] = lighting.diffuse_radiance(i).into();
    }
    rec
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

impl PointScatter {
    /// A cached point the frame mesh does not carry: no scatter.
    pub fn unresolved(uv: Vec2) -> PointScatter {
        PointScatter {
            uv,
            p: Vec3::ZERO,
            n: Vec3::Z,
            front: Vec3::ZERO,
            back: Vec3::ZERO,
            resolved: false,
        }
    }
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
    pub back_cone: BackCone,
    pub back_weighting: BackWeighting,
    /// The ratio estimator's per-point normalisation (cache section NORM), where the frame
    /// shades with the attenuation the cache was sampled for; None: the plain estimator. See
    /// [`ScatterParams::normalisation`].
    pub norm: Option<&'a [NormRecord]>,
}

/// The ratio estimator's factor is used within [1/8, 8]. At rest the ratio estimate is a weighted
/// mean of the samples' E times the precise mass, bounded whatever the factor; on a deformed frame
/// it multiplies sums whose weights have changed with the pose, and a factor beyond 8 (the K
/// samples' mass off by that much: at K = 4, or back rays that nearly all missed what N rays
/// found) turns a small change of a far sample's weight into a large error. Measured on the demo
/// bust, frame 4 of its sequence, back normalised with M = 2: back relative RMSE 54 unclamped,
/// 0.56 with this clamp, 0.67 plain; at K = 16 or more the clamp changes nothing measurable.
pub const NORM_CLAMP: f32 = 8.0;

impl ScatterParams<'_> {
    /// The factors point `i`'s front and back sums are multiplied by: `1/K` and `1/M` for the
    /// plain estimator, times the ratio estimator's `m_N / m_K` with NORM (skin-prepass's
    /// `pass` module explains it). Points with no front or no back samples get 0.
    #[inline]
    pub fn normalisation(&self, i: usize, k: u32, m: u32) -> (Vec3, Vec3) {
        let (fk, bm) = (
            if k > 0 { 1.0 / k as f32 } else { 0.0 },
            if m > 0 { 1.0 / m as f32 } else { 0.0 },
        );
        let clamp = |v: [f32; 3]| {
            Vec3::from(v).clamp(Vec3::splat(1.0 / NORM_CLAMP), Vec3::splat(NORM_CLAMP))
        };
        match self.norm {
            Some(n) => (clamp(n[i].front) * fk, clamp(n[i].back) * bm),
            None => (Vec3::splat(fk), Vec3::splat(bm)),
        }
    }
}

/// Whether a cache's NORM section applies to a frame shaded with attenuation `s`: its masses
/// are those of the kernel `R` for the cache's own `s`, so a material changed at frame time
/// (another `s`) must shade with the plain estimator. Agreement to 1e-5 relative per channel
/// (the scene's millimetre-to-unit conversion is recomputed in f32 on both sides).
pub fn norm_applies(cache: &CacheView, s: Vec3) -> bool {
    let c = Vec3::from(cache.header.attenuation);
    cache.norm.is_some() && ((s - c).abs().cmple(c.abs() * 1e-5)).all()
}

/// Front and back of every cached shading point on this frame: the plain scalar implementation,
/// sample by sample through the resolution's arrays and the mesh. [`scatter_points`] computes the
/// same sums from the packed layout and is tested against this one.
pub fn scatter_points_plain(
    cache: &CacheView,
    res: &Resolution,
    surf: &FrameSurface,
    params: &ScatterParams,
) -> Vec<PointScatter> {
    let k = cache.header.front_probes;
    let m = cache.header.back_rays;
    let s = params.s;
    let kernel = KernelProfile::new(s);
    let cone = params.back_cone;
    let (front_set, back_set) = (res.samples(cache, false), res.samples(cache, true));
    cache
        .points
        .par_iter()
        .with_min_len(64)
        .enumerate()
        .map(|(i, rec)| {
            let uv = Vec2::new(rec.u, rec.v);
            let pr = res.points[i];
            if !pr.is_resolved() {
                return PointScatter::unresolved(uv);
            }
            let (p, n) = surf.point(pr);
            let scale = params.normalisation(i, k, m);
            let mut front = Vec3::ZERO;
            if params.front && k > 0 {
                let f = &front_set;
                for j in rec.front_first as usize..(rec.front_first + rec.front_count) as usize {
                    let tri = f.tri[j];
                    if tri == u32::MAX {
                        continue;
                    }
                    let r = Resolved {
                        tri,
                        b1: f.bary[j][0],
                        b2: f.bary[j][1],
                    };
                    let (x, nx) = surf.point(r);
                    if n.dot(nx) <= 0.0 {
                        continue; // outside the domain on this frame: skip the lighting too
                    }
                    let w = surf.area_per_uv[tri as usize] * f.inv_pdf[j];
                    front +=
                        front_scatter_sample(p, n, x, nx, surf.irradiance(r, x, nx), &kernel, w);
                }
                front *= scale.0;
            }
            let mut back = Vec3::ZERO;
            if params.back && m > 0 {
                let b = &back_set;
                for j in rec.back_first as usize..(rec.back_first + rec.back_count) as usize {
                    let tri = b.tri[j];
                    if tri == u32::MAX {
                        continue;
                    }
                    let r = Resolved {
                        tri,
                        b1: b.bary[j][0],
                        b2: b.bary[j][1],
                    };
                    let (x, nx) = surf.point(r);
                    let Some((density, dir)) = cone.hit_density(
                        p,
                        x,
                        surf.face_normal[tri as usize],
                        surf.edge[tri as usize] * b.floor_scale(j),
                    ) else {
                        continue;
                    };
                    if !cone.keeps(dir, -n) {
                        continue; // the deformation took the hit out of P's cone: a miss
                    }
                    let w = match params.back_weighting {
                        BackWeighting::Reweighted => {
                            density * surf.area_per_uv[tri as usize] * b.inv_pdf[j]
                        }
                        BackWeighting::Plain => 1.0,
                    };
                    back += back_scatter_sample(p, x, surf.irradiance(r, x, nx), s) * w;
                }
                let kb = params.blocking * params.blocking_map.map_or(1.0, |t| t.sample(uv).x);
                back *= scale.1 * kb;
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

/// Per triangle, the front weight's triangle factor `dA'/dUV`, with the sign bit set where the
/// sample's irradiance is looked up rather than interpolated ([`SampleIrradiance::LookedUp`];
/// every triangle in exact mode), and its [`Terminator`] record's place: one 8-byte load
/// answers all three.
fn triangle_weights(surf: &FrameSurface) -> Vec<crate::lanes::TriangleWeight> {
    surf.area_per_uv
        .par_iter()
        .with_min_len(4096)
        .zip(&surf.sample_e)
        .zip(&surf.terminator_of)
        .map(|((&a, &how), &terminator)| crate::lanes::TriangleWeight {
            w: if how == SampleIrradiance::LookedUp {
                -a.abs() - 0.0
            } else {
                a
            },
            terminator,
        })
        .collect()
}

/// Front and back of every cached shading point on this frame, from the packed layout (see
/// [`crate::packed`]); the same sums as [`scatter_points_plain`]. With `seen`, only the points
/// it marks are scattered (the image alone reads no others, see [`crate::shade::points_seen`]);
/// the others keep their position and normal and get no scatter: zero front and back.
pub fn scatter_points(
    cache: &CacheView,
    res: &Resolution,
    packed: &PackedSamples,
    surf: &FrameSurface,
    params: &ScatterParams,
    seen: Option<&[bool]>,
) -> Vec<PointScatter> {
    let k = cache.header.front_probes;
    let m = cache.header.back_rays;
    let kernel = KernelProfile::new(params.s);
    let verts = packed.vertices(surf.mesh, surf.vertex_e.as_deref());
    let tri_w = triangle_weights(surf);
    let tri_geo: Vec<Vec4> = surf
        .face_normal
        .par_iter()
        .with_min_len(4096)
        .zip(&surf.edge)
        .map(|(g, e)| g.extend(*e))
        .collect();
    let back_frame = crate::lanes::BackFrame {
        verts: &verts,
        tri_w: &tri_w,
        tri_geo: &tri_geo,
        surf,
        cone: params.back_cone,
        neg_s: -params.s,
        reweighted: params.back_weighting == BackWeighting::Reweighted,
    };
    let front_frame = crate::lanes::FrontFrame {
        kernel: &kernel,
        verts: &verts,
        tri_w: &tri_w,
        surf,
    };
    cache
        .points
        .par_iter()
        .with_min_len(64)
        .enumerate()
        .map_init(Vec::new, |buf, (i, rec)| {
            let uv = Vec2::new(rec.u, rec.v);
            let pr = res.points[i];
            if !pr.is_resolved() {
                return PointScatter::unresolved(uv);
            }
            let (p, n) = surf.point(pr);
            if seen.is_some_and(|seen| !seen.get(i).copied().unwrap_or(true)) {
                return PointScatter {
                    uv,
                    p,
                    n,
                    front: Vec3::ZERO,
                    back: Vec3::ZERO,
                    resolved: true,
                };
            }
            let scale = params.normalisation(i, k, m);
            let mut front = Vec3::ZERO;
            if params.front && k > 0 {
                let f = crate::lanes::front_sum(
                    &crate::lanes::FrontPoint { p, n },
                    packed.point_samples(cache, res, i, false, buf),
                    &front_frame,
                );
                front = f * scale.0;
            }
            let mut back = Vec3::ZERO;
            if params.back && m > 0 {
                let sum = crate::lanes::back_sum(
                    &crate::lanes::FrontPoint { p, n },
                    packed.point_samples(cache, res, i, true, buf),
                    &back_frame,
                );
                let kb = params.blocking * params.blocking_map.map_or(1.0, |t| t.sample(uv).x);
                back = sum * (scale.1 * kb);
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
