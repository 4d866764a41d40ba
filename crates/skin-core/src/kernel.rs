//! The front-scatter kernel (paper 2.2.0, normalised) and its sampling density, in one type.
//!
//! The paper weights a sample at distance `d` by `exp(-s d)`; as a plain sum that grows with the
//! number of samples. Normalised over a plane it becomes the kernel
//! `R(r) = s^2 / (2 pi) exp(-s r)` per channel, whose estimate converges (a uniformly lit flat
//! surface gives front = E). Its radial density over a plane, `s^2 r exp(-s r)`, is a Gamma(2)
//! law in `y = s r`, channel-free once scaled by `s`.
//!
//! [`KernelProfile`] keeps the evaluation (`eval`), the radius sampler (`sample_r`) and its
//! density (`pdf_r`) side by side, as pbrt-v4 keeps `Sample_Sr` and `Pdf_Sr` together: the
//! pre-pass samplers, the MIS weights and the frame pass all go through it, so the density a
//! sample was drawn with and the one it is weighted by cannot drift apart.
//!
//! Each channel is truncated at its own radius `r_max_c = KERNEL_Y_MAX / s_c` (99.9% of its
//! mass); the domain of the front integral is the slowest channel's, `r_max`.

use crate::fastmath::exp3a;
use glam::{Vec3, Vec3A};
use std::f32::consts::PI;

/// `y = s * r_max` at which the kernel holds 99.9% of its mass: the root of
/// `exp(-y) (1 + y) = 0.001`.
pub const KERNEL_Y_MAX: f32 = 9.233_5;

/// Radius that holds 99.9% of the kernel's mass for the slowest-decaying channel.
pub fn kernel_radius(s: Vec3) -> f32 {
    KERNEL_Y_MAX / s.min_element()
}

/// Fraction of the planar kernel's mass inside radius `r` for one channel:
/// `F(y) = 1 - exp(-y) (1 + y)`, `y = s r`. In f64 so the 1e-7 scale of a tiny disk is not lost.
pub fn kernel_mass_within(r: f32, s: f32) -> f64 {
    mass_y((s as f64) * (r as f64))
}

/// `F(y) = 1 - exp(-y)(1 + y)`, with the series `y^2/2 - y^3/3` near zero (no cancellation).
#[inline]
fn mass_y(y: f64) -> f64 {
    if y <= 1e-4 {
        return y * y * (0.5 - y / 3.0);
    }
    1.0 - (-y).exp() * (1.0 + y)
}

/// The root y in [0, y_max] of `F(y) = target`, by Newton's method bracketed by bisection.
fn inverse_mass_y(target: f64, y_max: f64) -> f64 {
    let (mut lo, mut hi) = (0.0_f64, y_max);
    // Initial guess: F(y) ~ y^2/2 near zero.
    let mut y = (2.0 * target).sqrt().clamp(0.0, y_max);
    for _ in 0..60 {
        let g = mass_y(y) - target;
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
        if (next - y).abs() <= 1e-12 * y.max(1e-30) {
            return next;
        }
        y = next;
    }
    y
}

/// Entries of each of the two inverse-CDF tables.
///
/// The inverse `y(u)` has a square-root cusp at u = 0 (`y ~ sqrt(2 F_max u)`) and a steep tail at
/// u = 1 (where `F'(y_max) = y_max exp(-y_max) ~ 1e-3`, so `y'' ~ 1e6`). The body, u in
/// [0, TAIL_U], is tabulated over `v = sqrt(u / TAIL_U)`, in which it is smooth; the tail, u in
/// [TAIL_U, 1], linearly in u on a grid 40x finer. Linear interpolation then keeps
/// `|F(y) / F_max - u|` below 5e-7 everywhere (test `radius_table_matches_the_exact_inverse`),
/// far below the Monte Carlo noise of any K.
const TABLE_N: usize = 4096;
const TAIL_U: f32 = 0.9;

/// The inverse of the truncated radial CDF in `y = s r`: body and tail tables of `TABLE_N + 1`
/// entries each (32 KiB, built once per process).
pub fn inverse_mass_table() -> &'static [[f32; TABLE_N + 1]; 2] {
    static TABLE: std::sync::OnceLock<Box<[[f32; TABLE_N + 1]; 2]>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let f_max = mass_y(KERNEL_Y_MAX as f64);
        let y_of = |u: f64| inverse_mass_y(u * f_max, KERNEL_Y_MAX as f64) as f32;
        let mut t = Box::new([[0.0f32; TABLE_N + 1]; 2]);
        let tail = TAIL_U as f64;
        for i in 0..=TABLE_N {
            let x = i as f64 / TABLE_N as f64;
            t[0][i] = y_of(x * x * tail);
            t[1][i] = y_of(tail + x * (1.0 - tail));
        }
        t
    })
}

/// `y` for a uniform `u`, from the tables by linear interpolation.
#[inline]
fn sample_y(u: f32) -> f32 {
    let t = inverse_mass_table();
    let u = u.clamp(0.0, 1.0);
    let (table, x) = if u < TAIL_U {
        (&t[0], (u * (1.0 / TAIL_U)).sqrt() * TABLE_N as f32)
    } else {
        (&t[1], (u - TAIL_U) * (TABLE_N as f32 / (1.0 - TAIL_U)))
    };
    let i = (x as usize).min(TABLE_N - 1);
    let f = x - i as f32;
    table[i] + (table[i + 1] - table[i]) * f
}

/// The least share of the front probes a channel gets ([`KernelProfile::channel_share`]): half
/// of a third, so that no channel's relative noise exceeds sqrt(2) times what equal shares give
/// it, however far apart the channels' attenuations are (at s = 1, 1e3, 1e6 the rule alone
/// would leave blue 0.1% of the probes, and one lucky probe a weight of a thousand).
pub const CHANNEL_SHARE_MIN: f32 = 1.0 / 6.0;

/// The kernel of one scene's attenuation, per channel, with its truncation and sampling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KernelProfile {
    /// s per channel, per scene unit.
    pub s: Vec3,
    /// The domain's radius: the slowest channel's `r_max_c`.
    pub r_max: f32,
    /// Per channel truncation radius `KERNEL_Y_MAX / s_c`.
    pub r_max_c: Vec3,
    /// `s^2 / (2 pi)`: R at r = 0.
    norm: Vec3,
    /// Per channel `s^2 / (2 pi F(s r_max_c))`: the truncated disk density is `disk_norm exp(-s r)`.
    disk_norm: Vec3,
    /// Per channel `F(s r_max_c)` (the same for every channel: 0.999, kept for exactness).
    mass_c: [f64; 3],
    /// `1 / s` per channel.
    inv_s: Vec3,
    /// The share of the MIS sampler's probes drawn from each channel's kernel,
    /// [`KernelProfile::channel_share`].
    pub channel_prob: [f32; 3],
}

impl KernelProfile {
    pub fn new(s: Vec3) -> KernelProfile {
        let r_max_c = Vec3::splat(KERNEL_Y_MAX) / s;
        let norm = s * s * (1.0 / (2.0 * PI));
        let mass_c: [f64; 3] = std::array::from_fn(|c| kernel_mass_within(r_max_c[c], s[c]));
        let disk_norm = Vec3::from_array(std::array::from_fn(|c| norm[c] / mass_c[c] as f32));
        KernelProfile {
            s,
            r_max: kernel_radius(s),
            r_max_c,
            norm,
            disk_norm,
            mass_c,
            inv_s: Vec3::ONE / s,
            channel_prob: Self::channel_share(s),
        }
    }

    /// How the front probes are split between the channels' kernels: in proportion to
    /// `1 / sqrt(s_c)` (equal shares where the channels' attenuations are equal), none below
    /// [`CHANNEL_SHARE_MIN`].
    ///
    /// Why not a third each: with the ratio estimator the weights' noise is gone and what remains
    /// is the variation of E over each channel's footprint. On LeePerrySmith at rest (the frame
    /// bench's three lights, K = 128, against K = 8192) that variation, the coefficient of
    /// variation of E under the kernel (each channel's relative error times the square root of its
    /// effective sample size, both measured), is 0.52 / 0.37 / 0.26 for red / green / blue, about
    /// `s^-0.45`: a wider footprint sees more of the shadows and terminators. Neyman
    /// allocation spends samples in proportion to that spread, so `s^-1/2`: on skin about 0.49 /
    /// 0.30 / 0.21. On the frame bench's squashed head (K = 128, M = 64, against K = 8192 traced
    /// on the squash) the image's relative RMSE falls from 0.052 to 0.047, front's from 0.057 to
    /// 0.055, at no cost to the frame. Pushing further to red (0.6 / 0.25 / 0.15) gave the image
    /// 0.046 and front 0.056: blue pays for it.
    pub fn channel_share(s: Vec3) -> [f32; 3] {
        Self::shares(s, 0.5, CHANNEL_SHARE_MIN)
    }

    /// Shares in proportion to `s_c^-power`, none below `floor` (at most a third), summing to
    /// one: the rule behind [`Self::channel_share`] and the area sampler's split.
    pub fn shares(s: Vec3, power: f32, floor: f32) -> [f32; 3] {
        let w = Vec3::ONE / s.max(Vec3::splat(f32::MIN_POSITIVE)).powf(power);
        if !(w.is_finite() && w.element_sum() > 0.0) {
            return [1.0 / 3.0; 3];
        }
        let floor = floor.clamp(0.0, 1.0 / 3.0);
        // Water-filling to the floor: a channel below it is raised to it and the others share
        // what is left in their proportions (two passes settle three channels).
        let mut q = w / w.element_sum();
        let mut low = glam::BVec3::FALSE;
        for _ in 0..2 {
            low |= q.cmplt(Vec3::splat(floor * (1.0 - 1e-6)));
            let fixed = Vec3::select(low, Vec3::splat(floor), Vec3::ZERO);
            let free = Vec3::select(low, Vec3::ZERO, w);
            if free.element_sum() <= 0.0 {
                break;
            }
            q = fixed + free * ((1.0 - fixed.element_sum()) / free.element_sum());
        }
        q.to_array()
    }

    /// `R(r)` per channel (paper 2.2.0, normalised over the plane).
    #[inline]
    pub fn eval(&self, r: f32) -> Vec3 {
        Vec3::from(self.eval_a(r))
    }

    /// [`Self::eval`] in a SIMD register: the three channels' `exp` at once
    /// ([`crate::fastmath::exp3a`]).
    #[inline(always)]
    pub fn eval_a(&self, r: f32) -> Vec3A {
        Vec3A::from(self.norm) * exp3a(Vec3A::from(self.s) * -r)
    }

    /// A radius for channel `c` from the kernel's radial density truncated at `r_max_c`.
    ///
    /// Truncation is done by inverting the truncated CDF `F(y) / F(y_max)` (y = s r), which keeps
    /// the stratification of a low-discrepancy `u` (rejecting `r > r_max_c` would break it). Every
    /// channel is truncated at the same `y_max`, so in `y` the inverse is channel-free: one table
    /// ([`inverse_mass_table`]) serves all channels and all scenes, and a channel only scales by
    /// `1 / s_c`.
    #[inline]
    pub fn sample_r(&self, c: usize, u: f32) -> f32 {
        (sample_y(u) * self.inv_s[c]).min(self.r_max_c[c])
    }

    /// The same radius by a bracketed Newton iteration in double precision: the reference the
    /// table is built from and tested against.
    pub fn sample_r_exact(&self, c: usize, u: f32) -> f32 {
        let y = inverse_mass_y(
            (u.clamp(0.0, 1.0) as f64) * self.mass_c[c],
            KERNEL_Y_MAX as f64,
        );
        ((y / self.s[c] as f64) as f32).min(self.r_max_c[c])
    }

    /// Density, in area measure on the sampling disk, of [`Self::sample_r`] combined with a
    /// uniform angle: `R_c(r) / F(s_c r_max_c)` inside channel `c`'s disk, 0 outside.
    #[inline]
    pub fn pdf_r(&self, c: usize, r: f32) -> f32 {
        if r > self.r_max_c[c] {
            return 0.0;
        }
        self.disk_norm[c] * (-self.s[c] * r).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The split is 1/sqrt(s) normalised, a third each for equal channels, never below the floor.
    #[test]
    fn channel_shares_follow_one_over_root_s_and_sum_to_one() {
        let eq = KernelProfile::channel_share(Vec3::splat(7.0));
        assert!(eq.iter().all(|q| (q - 1.0 / 3.0).abs() < 1e-6), "{eq:?}");
        // Skin-like: red's mean free path four times blue's, so red gets twice blue's share.
        let q = KernelProfile::channel_share(Vec3::new(5.0, 13.0, 20.0));
        assert!((q.iter().sum::<f32>() - 1.0).abs() < 1e-6, "{q:?}");
        assert!((q[0] / q[2] - 2.0).abs() < 1e-5, "{q:?}");
        assert!(q[0] > q[1] && q[1] > q[2], "{q:?}");
        // Channels far apart: the floor holds and the shares still sum to one.
        for s in [
            Vec3::new(1.0, 1e3, 1e6),
            Vec3::new(0.0, 1.0, 1.0),
            Vec3::new(1e6, 1e6, 1.0),
        ] {
            let q = KernelProfile::channel_share(s);
            assert!((q.iter().sum::<f32>() - 1.0).abs() < 1e-5, "{s}: {q:?}");
            assert!(
                q.iter().all(|q| *q >= CHANNEL_SHARE_MIN - 1e-6),
                "{s}: {q:?}"
            );
        }
    }

    /// Integrate R over the plane numerically (2 pi r R(r) dr, Simpson on a fine grid out to where
    /// exp(-s r) underflows f64 use): must be one per channel within 1e-4.
    #[test]
    fn kernel_integrates_to_one_over_a_plane() {
        let s = Vec3::new(0.27, 0.73, 1.46) * 18.0;
        let k = KernelProfile::new(s);
        for c in 0..3 {
            let sc = s[c] as f64;
            let r_end = 60.0 / sc;
            let n = 200_000;
            let h = r_end / n as f64;
            let mut sum = 0.0;
            for i in 0..=n {
                let r = i as f64 * h;
                let f = sc * sc / (2.0 * std::f64::consts::PI)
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
                sum += w * f;
            }
            let integral = sum * h / 3.0;
            assert!((integral - 1.0).abs() < 1e-4, "channel {c}: {integral}");
            // And the f32 evaluation agrees with the f64 expression it is checked against.
            let r = 0.3 / s[c];
            let want = sc * sc / (2.0 * std::f64::consts::PI) * (-sc * r as f64).exp();
            assert!(((k.eval(r)[c] as f64 - want) / want).abs() < 1e-5);
        }
        // r_max holds 99.9% of the mass of the slowest channel.
        assert!((kernel_mass_within(k.r_max, s.x) - 0.999).abs() < 1e-5);
    }

    /// Histogram of 200k radii (stratified u) against the truncated radial density
    /// s^2 r e^{-s r} / F(y_max): each of 40 bins within 1% of its expected mass plus 3 sigma of a
    /// binomial count (the u are stratified, so the real error is far smaller).
    #[test]
    fn radius_sampler_matches_radial_density() {
        for s in [0.5_f32, 4.0, 50.0] {
            let k = KernelProfile::new(Vec3::new(s, 2.0 * s, 3.0 * s));
            let r_max = k.r_max_c[0];
            let n = 200_000;
            let bins = 40;
            let mut hist = vec![0u32; bins];
            let r_hi = r_max.min(12.0 / s);
            for i in 0..n {
                let u = (i as f32 + 0.5) / n as f32;
                let r = k.sample_r(0, u);
                assert!(r.is_finite() && (0.0..=r_max).contains(&r));
                let b = ((r / r_hi) * bins as f32) as usize;
                if b < bins {
                    hist[b] += 1;
                }
            }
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

    /// The tabulated inverse CDF agrees with the double-precision Newton inverse: at 1e6 stratified
    /// u, the CDF of the tabulated radius is within 5e-7 of u (the table's documented accuracy),
    /// for a slow and a fast channel.
    #[test]
    fn radius_table_matches_the_exact_inverse() {
        let k = KernelProfile::new(Vec3::new(0.7, 5.0, 40.0));
        for c in [0, 2] {
            let mut worst = 0.0f64;
            let n = 1_000_000;
            for i in 0..n {
                let u = (i as f32 + 0.5) / n as f32;
                let r = k.sample_r(c, u);
                let cdf = kernel_mass_within(r, k.s[c]) / k.mass_c[c];
                worst = worst.max((cdf - u as f64).abs());
            }
            assert!(worst <= 5e-7, "channel {c}: CDF error {worst:e}");
            let (a, b) = (k.sample_r(c, 0.3), k.sample_r_exact(c, 0.3));
            assert!((a - b).abs() <= 1e-5 * b, "{a} vs {b}");
        }
    }

    /// The density `pdf_r` is the one `sample_r` draws from: it integrates to one over the
    /// channel's disk (midpoint rule, 1e5 rings) and is zero beyond it.
    #[test]
    fn disk_pdf_integrates_to_one_and_matches_the_kernel() {
        let k = KernelProfile::new(Vec3::new(3.0, 6.0, 9.0));
        for c in 0..3 {
            let r_max = k.r_max_c[c];
            let n = 100_000;
            let h = r_max / n as f32;
            let mut sum = 0.0_f64;
            for i in 0..n {
                let r = (i as f32 + 0.5) * h;
                sum += (k.pdf_r(c, r) * 2.0 * PI * r * h) as f64;
            }
            assert!((sum - 1.0).abs() < 1e-4, "channel {c}: {sum}");
            assert_eq!(k.pdf_r(c, r_max * 1.01), 0.0);
            // Inside the disk the density is R / 0.999.
            let r = 0.5 / k.s[c];
            assert!((k.pdf_r(c, r) * 0.999 / k.eval(r)[c] - 1.0).abs() < 1e-4);
        }
    }
}
