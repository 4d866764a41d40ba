//! The practical skin shader's model as pure functions: reflection (paper 2.1), the front-scatter
//! kernel and concave attenuation (2.2.0, 2.2.2, 3.1), back scatter (2.2.1, 3.2) and the final
//! composition (3.1.1, 3.2.1). Nothing here traces rays or touches a mesh: the pre-pass and the
//! frame pass both call these, so a number computed at rest and one computed on a deformed frame
//! come from the same formula.
//!
//! Colours are `Vec3` (linear RGB). Distances are in scene units; attenuation `s` is per scene
//! unit (see [`crate::scene::Material::attenuation_per_unit`]).

use glam::Vec3;
use std::f32::consts::PI;

/// `y = s * r_max` at which the front-scatter kernel `R` holds 99.9% of its mass:
/// the root of `exp(-y) (1 + y) = 0.001`.
pub const KERNEL_Y_MAX: f32 = 9.233_5;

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

/// The front-scatter kernel of paper 2.2.0, normalised so that it integrates to one over a plane:
/// `R(r) = s^2 / (2 pi) exp(-s r)`, per channel. The paper's plain sum `sum I exp(-s d)` grows with
/// the number of samples; this kernel makes the estimate converge instead (a uniformly lit flat
/// surface gives front = E).
pub fn kernel(r: f32, s: Vec3) -> Vec3 {
    let k = s * s * (1.0 / (2.0 * PI));
    k * Vec3::new((-s.x * r).exp(), (-s.y * r).exp(), (-s.z * r).exp())
}

/// Radius that holds 99.9% of the kernel's mass for the slowest-decaying channel.
pub fn kernel_radius(s: Vec3) -> f32 {
    KERNEL_Y_MAX / s.min_element()
}

/// Fraction of the planar kernel's mass inside radius `r` for one channel:
/// `1 - exp(-s r) (1 + s r)`. Computed in f64 so the 1e-7 scale of a tiny disk is not lost.
pub fn kernel_mass_within(r: f32, s: f32) -> f64 {
    let y = (s as f64) * (r as f64);
    if y <= 1e-4 {
        // Series: y^2/2 - y^3/3 + ..., avoids the cancellation in 1 - e^-y (1+y).
        return y * y * (0.5 - y / 3.0);
    }
    1.0 - (-y).exp() * (1.0 + y)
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
    s: Vec3,
    weight: f32,
) -> Vec3 {
    if n.dot(nx) <= 0.0 {
        return Vec3::ZERO;
    }
    let d = p.distance(x);
    e_x * kernel(d, s) * (concave_attenuation(p, n, x, nx) * weight)
}

/// One back-scatter ray's contribution (paper 3.2): `E(x_w) exp(-s |P - x_w|)`, per channel.
/// The mean over the cone's rays (misses count as zero) times `Kb` is `back(P)`.
pub fn back_scatter_sample(p: Vec3, x: Vec3, e_x: Vec3, s: Vec3) -> Vec3 {
    let d = p.distance(x);
    e_x * Vec3::new((-s.x * d).exp(), (-s.y * d).exp(), (-s.z * d).exp())
}

/// Sample a radius from the kernel's radial density truncated at `r_max`, for one channel's `s`.
///
/// The radial density of `R` over a plane is `s^2 r exp(-s r)`, a Gamma(2, 1/s) law: the same law as
/// `r = -(ln u1 + ln u2)/s`. Truncation at `r_max` is done by inverting the truncated CDF
/// `F(y) = 1 - e^-y (1 + y)` (y = s r) with a bracketed Newton iteration, which keeps the
/// stratification of a low-discrepancy `u` (rejecting `r > r_max` would break it).
pub fn sample_kernel_radius(u: f32, s: f32, r_max: f32) -> f32 {
    let y_max = (s as f64) * (r_max as f64);
    let target = (u.clamp(0.0, 1.0) as f64) * kernel_mass_within(r_max, s);
    let f = |y: f64| -> f64 {
        if y <= 1e-4 {
            y * y * (0.5 - y / 3.0)
        } else {
            1.0 - (-y).exp() * (1.0 + y)
        }
    };
    let (mut lo, mut hi) = (0.0_f64, y_max);
    // Initial guess: y^2/2 ~ F near zero.
    let mut y = (2.0 * target).sqrt().clamp(0.0, y_max);
    for _ in 0..40 {
        let g = f(y) - target;
        if g > 0.0 {
            hi = y;
        } else {
            lo = y;
        }
        let dg = y * (-y).exp();
        let mut next = if dg > 1e-300 {
            y - g / dg
        } else {
            0.5 * (lo + hi)
        };
        if !(next > lo && next < hi) {
            next = 0.5 * (lo + hi);
        }
        if (next - y).abs() <= 1e-9 * y.max(1e-30) {
            y = next;
            break;
        }
        y = next;
    }
    ((y / s as f64) as f32).min(r_max)
}

/// Density, in area measure on the sampling disk, of [`sample_kernel_radius`] combined with a
/// uniform angle: `R(r) / F(s r_max)` inside the disk, 0 outside.
pub fn kernel_disk_pdf(r: f32, s: f32, r_max: f32) -> f32 {
    if r > r_max {
        return 0.0;
    }
    let mass = kernel_mass_within(r_max, s) as f32;
    s * s / (2.0 * PI) * (-s * r).exp() / mass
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
        let s = Self::scatter(self.front, self.back, front_tint, back_tint);
        self.diffuse.lerp(self.albedo * s, front_mix) + self.specular * (1.0 + self.fresnel)
    }
}

/// Direction uniform in solid angle inside the cone of half-angle `cone` (radians) around `axis`,
/// and the cone's solid angle. Used for back-scatter rays (paper 3.2.0: the cone around -N).
pub fn sample_cone(u1: f32, u2: f32, axis: Vec3, cone: f32) -> Vec3 {
    let cos_max = cone.cos();
    let cos_t = 1.0 - u1 * (1.0 - cos_max);
    let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
    let phi = 2.0 * PI * u2;
    let (t1, t2) = axis.any_orthonormal_pair();
    (t1 * (sin_t * phi.cos()) + t2 * (sin_t * phi.sin()) + axis * cos_t).normalize()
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

    /// Integrate R over the plane numerically (2 pi r R(r) dr, Simpson on a fine grid out to where
    /// exp(-s r) underflows f64 use): must be one per channel within 1e-4.
    #[test]
    fn kernel_integrates_to_one_over_a_plane() {
        let s = Vec3::new(0.27, 0.73, 1.46) * 18.0;
        for c in 0..3 {
            let sc = s[c] as f64;
            let r_end = 60.0 / sc;
            let n = 200_000;
            let h = r_end / n as f64;
            let mut sum = 0.0;
            for i in 0..=n {
                let r = i as f64 * h;
                let k = sc * sc / (2.0 * std::f64::consts::PI)
                    * (-sc * r).exp()
                    * 2.0
                    * std::f64::consts::PI
                    * r;
                let w = if i == 0 || i == n {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                sum += w * k;
            }
            let integral = sum * h / 3.0;
            assert!((integral - 1.0).abs() < 1e-4, "channel {c}: {integral}");
            // And the f32 kernel function agrees with the f64 expression it is checked against.
            let r = 0.3 / s[c];
            let want = sc * sc / (2.0 * std::f64::consts::PI) * (-sc * r as f64).exp();
            assert!(((kernel(r, s)[c] as f64 - want) / want).abs() < 1e-5);
        }
        // r_max holds 99.9% of the mass of the slowest channel.
        let r_max = kernel_radius(s);
        assert!((kernel_mass_within(r_max, s.x) - 0.999).abs() < 1e-5);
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

    /// Histogram of 200k radii (stratified u) against the truncated radial density
    /// s^2 r e^{-s r} / F(y_max): each of 40 bins within 1% of its expected mass plus 3 sigma of a
    /// binomial count (the u are stratified, so the real error is far smaller).
    #[test]
    fn radius_sampler_matches_radial_density() {
        for s in [0.5_f32, 4.0, 50.0] {
            let r_max = KERNEL_Y_MAX / 0.5;
            let n = 200_000;
            let bins = 40;
            let mut hist = vec![0u32; bins];
            for i in 0..n {
                let u = (i as f32 + 0.5) / n as f32;
                let r = sample_kernel_radius(u, s, r_max);
                assert!(r.is_finite() && (0.0..=r_max).contains(&r));
                // Bins over where the mass is: [0, min(r_max, 12/s)].
                let r_hi = r_max.min(12.0 / s);
                let b = ((r / r_hi) * bins as f32) as usize;
                if b < bins {
                    hist[b] += 1;
                }
            }
            let r_hi = r_max.min(12.0 / s);
            let total = kernel_mass_within(r_max, s);
            for (b, &count) in hist.iter().enumerate() {
                let a = r_hi * b as f32 / bins as f32;
                let c = r_hi * (b + 1) as f32 / bins as f32;
                let p = (kernel_mass_within(c, s) - kernel_mass_within(a, s)) / total;
                let expect = p * n as f64;
                let sigma = (expect * (1.0 - p)).sqrt();
                let err = (count as f64 - expect).abs();
                assert!(
                    err <= 0.01 * expect + 3.0 * sigma + 1.0,
                    "s {s} bin {b}: {count} vs {expect}"
                );
            }
        }
    }

    #[test]
    fn disk_pdf_integrates_to_one() {
        let s = 3.0;
        let r_max = 2.0;
        let n = 100_000;
        let h = r_max / n as f32;
        let mut sum = 0.0_f64;
        for i in 0..n {
            let r = (i as f32 + 0.5) * h;
            sum += (kernel_disk_pdf(r, s, r_max) * 2.0 * PI * r * h) as f64;
        }
        assert!((sum - 1.0).abs() < 1e-4, "{sum}");
        assert_eq!(kernel_disk_pdf(2.1, s, r_max), 0.0);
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

    #[test]
    fn cone_directions_stay_inside_the_cone() {
        let axis = Vec3::new(0.3, -0.8, 0.2).normalize();
        let cone = 0.5_f32;
        for i in 0..1000 {
            let d = sample_cone(
                (i as f32 + 0.5) / 1000.0,
                (i * 7 % 1000) as f32 / 1000.0,
                axis,
                cone,
            );
            assert!(d.dot(axis) >= cone.cos() - 1e-5);
            assert!((d.length() - 1.0).abs() < 1e-5);
        }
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
        let s = Vec3::splat(1.2);
        let want = Vec3::splat(0.5) * 0.2 + c.albedo * s * 0.8 + Vec3::splat(0.15);
        assert!((got - want).abs().max_element() < 1e-6);
    }
}
