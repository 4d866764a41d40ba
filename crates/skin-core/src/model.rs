//! The practical skin shader's model as pure functions: reflection (paper 2.1), the front-scatter
//! kernel and concave attenuation (2.2.0, 2.2.2, 3.1), back scatter (2.2.1, 3.2) and the final
//! composition (3.1.1, 3.2.1). Nothing here traces rays or touches a mesh: the pre-pass and the
//! frame pass both call these, so a number computed at rest and one computed on a deformed frame
//! come from the same formula.
//!
//! The kernel `R` itself, with its sampling density, is [`crate::kernel::KernelProfile`].
//!
//! Colours are `Vec3` (linear RGB). Distances are in scene units; attenuation `s` is per scene
//! unit (see [`crate::scene::Material::attenuation_per_unit`]).

use crate::kernel::KernelProfile;
use glam::Vec3;
use std::f32::consts::PI;

/// Unpolarised Fresnel reflectance of a smooth dielectric boundary, from a medium of index 1
/// (air) into one of index `ior` (skin, 1.4 by default), for light arriving at `cos_i` to the
/// normal (paper 2.1.3; the paper's formula image is missing, this is the exact form).
///
/// `cos_i` is clamped to [0, 1]: a grazing or back-facing view gives total reflection (1).
pub fn fresnel_dielectric(cos_i: f32, ior: f32) -> f32 {
    let cos_i = cos_i.clamp(0.0, 1.0) as f64;
    let eta = ior as f64;
    let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    let rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    (0.5 * (rs * rs + rp * rp)) as f32
}

/// Blinn's specular lobe for one light (paper 2.1.2): `(N.H)^n` where `H` is the half vector of
/// the view direction `v` and the light direction `l` (both unit, pointing away from the surface).
/// Zero where the light is below the surface (`N.L <= 0`), as the model states.
pub fn blinn(n: Vec3, v: Vec3, l: Vec3, shininess: f32) -> f32 {
    if n.dot(l) <= 0.0 {
        return 0.0;
    }
    let h = (v + l).normalize_or_zero();
    n.dot(h).max(0.0).powf(shininess)
}

/// Lambert's cosine for one light (paper 2.1.1): `max(0, N.L)`.
pub fn lambert(n: Vec3, l: Vec3) -> f32 {
    n.dot(l).max(0.0)
}

/// Concave attenuation of paper 2.2.2, clamped: `Ca = clamp(1 - (1 - N.Nx)(1 - N.L)/2, 0, 1)` with
/// `L = normalize(P - x)` pointing from the sample towards the shaded point. Unclamped it reaches
/// -1 where two surfaces face each other across air (a fold, the inside of a nostril).
pub fn concave_attenuation(p: Vec3, n: Vec3, x: Vec3, nx: Vec3) -> f32 {
    let l = (p - x).normalize_or_zero();
    let ca = 1.0 - (1.0 - n.dot(nx)) * (1.0 - n.dot(l)) * 0.5;
    ca.clamp(0.0, 1.0)
}

/// One front-scatter sample's contribution (paper 3.1, with the kernel above):
/// `E(x) R(|P - x|) Ca(P, x) * weight`, where `weight` is the sample's inverse density in the
/// measure of the surface the frame is shaded on (`dA/dUV / pdf_uv` for a cached uv sample).
/// Samples with `N.Nx <= 0` are outside the integration domain and give zero.
pub fn front_scatter_sample(
    p: Vec3,
    n: Vec3,
    x: Vec3,
    nx: Vec3,
    e_x: Vec3,
    kernel: &KernelProfile,
    weight: f32,
) -> Vec3 {
    if n.dot(nx) <= 0.0 {
        return Vec3::ZERO;
    }
    let d = p.distance(x);
    e_x * kernel.eval(d) * (concave_attenuation(p, n, x, nx) * weight)
}

/// One back-scatter ray's contribution (paper 3.2): `E(x_w) exp(-s |P - x_w|)`, per channel.
/// The mean over the cone's rays (misses count as zero) times `Kb` is `back(P)`.
pub fn back_scatter_sample(p: Vec3, x: Vec3, e_x: Vec3, s: Vec3) -> Vec3 {
    let d = p.distance(x);
    e_x * crate::fastmath::exp3(s * -d)
}

/// Illumination arriving at a point (the paper's "ambient and diffuse functions"):
/// `E = ka La + kd sum_l Lp_l V_l max(0, N.L_l)`. Callers pass the per-light terms
/// already multiplied by visibility.
pub fn illumination(ka: f32, ambient: Vec3, kd: f32, direct: Vec3) -> Vec3 {
    ambient * ka + direct * kd
}

/// The shader's final colour (paper 3.1.1, 3.2.1):
/// `S = front_tint front + back_tint back`, `C = mix(D, albedo S, front_mix) + Is (1 + Fr)`.
pub struct Composition {
    pub diffuse: Vec3,
    pub albedo: Vec3,
    pub front: Vec3,
    pub back: Vec3,
    pub specular: Vec3,
    pub fresnel: f32,
}

impl Composition {
    pub fn scatter(front: Vec3, back: Vec3, front_tint: Vec3, back_tint: Vec3) -> Vec3 {
        front_tint * front + back_tint * back
    }

    pub fn color(&self, front_tint: Vec3, back_tint: Vec3, front_mix: f32) -> Vec3 {
        let scatter = Self::scatter(self.front, self.back, front_tint, back_tint);
        self.diffuse.lerp(self.albedo * scatter, front_mix) + self.specular * (1.0 + self.fresnel)
    }
}

/// The back-scatter cone of paper 3.2.0: directions within `half_angle` of -N, sampled uniformly
/// in solid angle. One type for both ends of the cache: the pre-pass draws rays with
/// [`BackCone::sample`] and records each hit's density; the frame pass asks whether a deformed
/// hit is still inside the cone ([`BackCone::contains`]) and reweights it by the same density.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackCone {
    pub half_angle: f32,
    cos_max: f32,
}

impl BackCone {
    /// The cone of `half_angle_deg` degrees (in (0, 90]).
    pub fn new(half_angle_deg: f32) -> BackCone {
        let half_angle = half_angle_deg.to_radians();
        BackCone {
            half_angle,
            cos_max: half_angle.cos(),
        }
    }

    /// Its solid angle, `2 pi (1 - cos half_angle)`.
    pub fn solid_angle(&self) -> f32 {
        2.0 * PI * (1.0 - self.cos_max)
    }

    /// The density of [`Self::sample`] in solid angle: `1 / solid_angle` inside, 0 outside.
    pub fn pdf(&self) -> f32 {
        1.0 / self.solid_angle()
    }

    /// Direction uniform in solid angle inside the cone around `axis` (unit), from two uniform
    /// numbers.
    pub fn sample(&self, u1: f32, u2: f32, axis: Vec3) -> Vec3 {
        let cos_t = 1.0 - u1 * (1.0 - self.cos_max);
        let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
        let phi = 2.0 * PI * u2;
        let (t1, t2) = axis.any_orthonormal_pair();
        (t1 * (sin_t * phi.cos()) + t2 * (sin_t * phi.sin()) + axis * cos_t).normalize()
    }

    /// The density, in area measure on the surface a ray hits at distance `d` with
    /// `cos = |Ng . w|`, of rays uniform in the cone: `(1/Omega) max(cos, COS_FLOOR) / d^2`.
    ///
    /// The floor makes the frame pass's reweighting (the ratio of this density at the frame and
    /// at rest) robust at grazing incidence: rounding in a hit's position changes a cosine of 0.01
    /// by 1e-4 relative, and a grazing rest hit that a deformation turns face-on would otherwise
    /// take a weight of 100. Floored at 0.1 (within 6 degrees of grazing), weights stay within
    /// 10x of the rest's and rounding below 1e-5; the change is a bias only on the few grazing
    /// hits, which carry little light (it is the true Jacobian everywhere else).
    #[inline]
    pub fn area_density(&self, cos: f32, d2: f32) -> f32 {
        self.pdf() * cos.max(Self::COS_FLOOR) / d2
    }

    /// See [`Self::area_density`].
    pub const COS_FLOOR: f32 = 0.1;

    /// [`Self::area_density`] of a hit at `x` (on a triangle of geometric normal `ng` and longest
    /// edge `edge`) of a ray from `p`, computed from the two points; hits closer than
    /// [`Self::NEAR_FLOOR`] of the edge are contacts (distance floored there, cosine 1). The pre-pass (at rest) and the frame pass (on the deformed
    /// surface) call this same function with the same interpolation of `x`, so at rest the
    /// frame's reweighting is 1 to rounding; the floor keeps hits where two surfaces nearly touch
    /// (an ear pressed into the head: hits 4e-4 units away, whose f32 distance is good to 1e-3
    /// relative) from turning rounding into weight. None for `x == p`.
    #[inline]
    pub fn hit_density(&self, p: Vec3, x: Vec3, ng: Vec3, edge: f32) -> Option<(f32, Vec3)> {
        let d = x - p;
        let d2 = d.length_squared();
        if d2.is_nan() || d2 <= 0.0 {
            return None;
        }
        let dir = d / d2.sqrt();
        let floor = Self::NEAR_FLOOR * edge;
        if d2 < floor * floor {
            // Contact: the direction of a sub-floor offset is rounding, so neither it nor the
            // cosine enters the density.
            return Some((self.area_density(1.0, floor * floor), dir));
        }
        Some((self.area_density(ng.dot(dir).abs(), d2), dir))
    }

    /// See [`Self::hit_density`]: hits closer than this fraction of the hit triangle's longest
    /// edge are contacts, whose density is that of a face-on hit at that distance.
    pub const NEAR_FLOOR: f32 = 0.05;

    /// Whether unit direction `dir` lies in the cone around `axis`.
    #[inline]
    pub fn contains(&self, dir: Vec3, axis: Vec3) -> bool {
        dir.dot(axis) >= self.cos_max
    }

    /// Whether a cached hit, seen from a deformed frame along `dir`, still counts: inside the
    /// cone around the frame's `axis`, with a slack of 1e-3 in the cosine (0.08 degrees at the
    /// rim of a hemisphere) so that a ray drawn at the cone's edge is not dropped by the rounding
    /// of a rigidly moved frame's normals.
    #[inline]
    pub fn keeps(&self, dir: Vec3, axis: Vec3) -> bool {
        dir.dot(axis) >= self.keep_cos()
    }

    /// The cosine [`Self::keeps`] compares against (the cone's, less the slack).
    #[inline]
    pub fn keep_cos(&self) -> f32 {
        self.cos_max - 1e-3
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference values computed independently from the sin/tan form of the Fresnel equations,
    // Rs = sin^2(ti - tt)/sin^2(ti + tt), Rp = tan^2(ti - tt)/tan^2(ti + tt), n = 1.4 (f64).
    #[test]
    fn fresnel_matches_independent_values() {
        let n = 1.4_f32;
        let normal = ((n - 1.0) / (n + 1.0)).powi(2);
        assert!((fresnel_dielectric(1.0, n) - normal).abs() < 1e-6);
        for (deg, want) in [
            (45.0_f32, 0.036_578_52),
            (60.0, 0.071_976_7),
            (89.0, 0.900_433_6),
        ] {
            let got = fresnel_dielectric(deg.to_radians().cos(), n);
            assert!(
                (got - want).abs() < 2e-6 * want.max(1.0),
                "{deg} deg: {got} vs {want}"
            );
        }
        assert_eq!(fresnel_dielectric(0.0, n), 1.0);
        assert_eq!(fresnel_dielectric(-0.5, n), 1.0);
    }

    #[test]
    fn concave_attenuation_is_clamped_and_one_on_flat() {
        let p = Vec3::ZERO;
        let n = Vec3::Z;
        // Flat neighbourhood: Nx = N, L in the plane: no attenuation.
        assert!((concave_attenuation(p, n, Vec3::X, Vec3::Z) - 1.0).abs() < 1e-7);
        // Facing surfaces across air: sample above P facing down. Unclamped this is
        // 1 - (1 - (-1))(1 - 1)/2 ... L = -Z so N.L = -1: 1 - 2*2/2 = -1, clamped to 0.
        assert_eq!(concave_attenuation(p, n, Vec3::Z, -Vec3::Z), 0.0);
        // A perpendicular wall beside P: (1 - 0)(1 - N.L)/2 with L pointing from x to P.
        let x = Vec3::new(1.0, 0.0, 1.0);
        let got = concave_attenuation(p, n, x, -Vec3::X);
        let nl = n.dot((p - x).normalize());
        assert!((got - (1.0 - (1.0 - nl) * 0.5)).abs() < 1e-6);
        assert!((0.0..=1.0).contains(&got));
        // Coincident points stay finite.
        assert!(concave_attenuation(p, n, p, n).is_finite());
    }

    #[test]
    fn blinn_is_zero_below_horizon_and_one_at_mirror() {
        let n = Vec3::Z;
        assert_eq!(blinn(n, Vec3::Z, -Vec3::Z, 40.0), 0.0);
        assert!((blinn(n, Vec3::Z, Vec3::Z, 40.0) - 1.0).abs() < 1e-6);
        let l = Vec3::new(1.0, 0.0, 1.0).normalize();
        let v = Vec3::new(-1.0, 0.0, 1.0).normalize();
        assert!((blinn(n, v, l, 10.0) - 1.0).abs() < 1e-5);
    }

    /// Sampled directions are unit, inside the cone, and uniform in solid angle: the fraction
    /// within half the cone's angle is that cap's share of the solid angle (stratified u, 4096
    /// directions: within 1/4096 plus rounding).
    #[test]
    fn cone_directions_stay_inside_the_cone_uniformly() {
        let axis = Vec3::new(0.3, -0.8, 0.2).normalize();
        let cone = BackCone::new(50.0);
        let n = 4096;
        let mut inner = 0;
        for i in 0..n {
            let d = cone.sample(
                (i as f32 + 0.5) / n as f32,
                (i * 7 % n) as f32 / n as f32,
                axis,
            );
            assert!(cone.contains(d, axis) || d.dot(axis) >= cone.half_angle.cos() - 1e-5);
            assert!((d.length() - 1.0).abs() < 1e-5);
            if d.dot(axis) >= (cone.half_angle / 2.0).cos() {
                inner += 1;
            }
        }
        let want = (1.0 - (cone.half_angle / 2.0).cos()) / (1.0 - cone.half_angle.cos());
        assert!(
            (inner as f32 / n as f32 - want).abs() < 2.0 / n as f32,
            "{inner} vs {want}"
        );
        assert!((BackCone::new(90.0).solid_angle() - 2.0 * PI).abs() < 1e-5);
    }

    #[test]
    fn composition_follows_the_paper() {
        let c = Composition {
            diffuse: Vec3::splat(0.5),
            albedo: Vec3::new(1.0, 0.5, 0.25),
            front: Vec3::ONE,
            back: Vec3::splat(0.2),
            specular: Vec3::splat(0.1),
            fresnel: 0.5,
        };
        let got = c.color(Vec3::ONE, Vec3::ONE, 0.8);
        let scatter = Vec3::splat(1.2);
        let want = Vec3::splat(0.5) * 0.2 + c.albedo * scatter * 0.8 + Vec3::splat(0.15);
        assert!((got - want).abs().max_element() < 1e-6);
    }
}
