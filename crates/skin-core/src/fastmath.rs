//! `exp` of three (or four) values at once in one SSE register, for the kernel and the back
//! attenuation, which the frame pass evaluates for every cached sample: libm's scalar `expf`
//! three times per sample was a fifth of the scatter's time.
//!
//! Range reduction `x = n ln 2 + r`, |r| <= ln 2 / 2, with ln 2 split in two parts (Cody-Waite),
//! then Cephes' degree-5 minimax polynomial for `(e^r - 1 - r) / r^2`, and `2^n` built in the
//! exponent bits. Relative error <= 2e-7 over [-87, 88] (test `matches_libm`, measured 8e-8);
//! inputs below -87 return ~1e-38 rather than a subnormal or 0, which no caller can tell apart
//! from 0. [`exp4`] gives NaN for NaN. x86-64 always has SSE2, so the SIMD path needs no runtime detection; other targets use
//! the same arithmetic lane by lane.

use glam::{Vec3, Vec3A, Vec4};
use std::sync::atomic::{AtomicU8, Ordering};

const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
const P0: f32 = 1.987_569_1e-4;
const P1: f32 = 1.398_199_9e-3;
const P2: f32 = 8.333_452e-3;
const P3: f32 = 4.166_579_6e-2;
const P4: f32 = 0.166_666_65;
const P5: f32 = 0.5;
const LO: f32 = -87.0;
const HI: f32 = 88.0;

/// `exp` of each lane.
#[inline(always)]
pub fn exp4(x: Vec4) -> Vec4 {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        // SAFETY: SSE2 is part of the x86-64 baseline; these intrinsics only read their arguments.
        unsafe {
            let input = x;
            let x = x.clamp(Vec4::splat(LO), Vec4::splat(HI));
            let n = _mm_cvtps_epi32((x * LOG2E).into());
            let nf = Vec4::from(_mm_cvtepi32_ps(n));
            let r = x - nf * LN2_HI - nf * LN2_LO;
            let p = (((((Vec4::splat(P0) * r + P1) * r + P2) * r + P3) * r + P4) * r + P5) * r * r
                + r
                + Vec4::ONE;
            let scale = _mm_castsi128_ps(_mm_slli_epi32(_mm_add_epi32(n, _mm_set1_epi32(127)), 23));
            // The clamp turned NaN into a number: give it back.
            Vec4::select(input.cmpeq(input), p * Vec4::from(scale), input)
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Vec4::from_array(x.to_array().map(|v| if v.is_nan() { v } else { exp1(v) }))
    }
}

/// The same arithmetic on one value, written so that a loop of it vectorises (the frame's
/// sixteen-lane front sum relies on that): rounding by adding and subtracting 1.5 * 2^23 (exact for
/// |x log2 e| < 2^22, no `round` call, which SSE2 lacks), `2^n` from the exponent bits. x is
/// clamped to [-87, 88]; a NaN becomes -87 here (callers pass finite distances).
#[inline(always)]
pub fn exp1(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    // max/min rather than clamp: clamp keeps a NaN, which would poison the exponent bits.
    #[allow(clippy::manual_clamp)]
    let x = x.max(LO).min(HI);
    let t = x * LOG2E + MAGIC;
    let n = t - MAGIC;
    let ni = (t.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32);
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = (((((P0 * r + P1) * r + P2) * r + P3) * r + P4) * r + P5) * r * r + r + 1.0;
    p * f32::from_bits(((ni + 127) as u32) << 23)
}

/// The SIMD copies of the hot lane loops (the frame's scatter and raster scans, the pre-pass's
/// quadrature), widest last: each runs where the CPU has its instructions and
/// [`set_simd_limit`] allows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    /// The target's baseline (SSE2 on x86-64).
    Baseline,
    /// AVX2 and FMA.
    Avx2,
    /// AVX-512 F, VL, DQ and BW (with AVX2 and FMA).
    Avx512,
}

/// The widest copy the lane loops may take, process-wide ([`SimdLevel::Avx512`] unless lowered).
static SIMD_LIMIT: AtomicU8 = AtomicU8::new(SimdLevel::Avx512 as u8);

/// Keep the lane loops to copies no wider than `level` from now on, in every thread (the CPU
/// still decides what it has). Every copy computes the same values bit for bit; this is for
/// the tests that check so, and for timing one copy against another on one machine.
pub fn set_simd_limit(level: SimdLevel) {
    SIMD_LIMIT.store(level as u8, Ordering::Relaxed);
}

/// The widest copy the lane loops take here: what the CPU has, within [`set_simd_limit`].
pub fn simd_level() -> SimdLevel {
    #[cfg(target_arch = "x86_64")]
    {
        if has_avx512() {
            return SimdLevel::Avx512;
        }
        if has_avx2_fma() {
            return SimdLevel::Avx2;
        }
    }
    SimdLevel::Baseline
}

#[cfg(target_arch = "x86_64")]
fn allowed(level: SimdLevel) -> bool {
    SIMD_LIMIT.load(Ordering::Relaxed) >= level as u8
}

/// Whether the CPU has AVX2 and FMA, asked once.
#[cfg(target_arch = "x86_64")]
fn cpu_has_avx2_fma() -> bool {
    use std::sync::OnceLock;
    static HAS: OnceLock<bool> = OnceLock::new();
    *HAS.get_or_init(|| is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"))
}

/// Whether the lane loops take their AVX2 copy (`#[target_feature]`): the CPU has AVX2 and FMA
/// and [`set_simd_limit`] allows it.
#[cfg(target_arch = "x86_64")]
pub fn has_avx2_fma() -> bool {
    cpu_has_avx2_fma() && allowed(SimdLevel::Avx2)
}

/// Whether the lane loops take their AVX-512 copy: the CPU has AVX-512 (F, VL, DQ, BW) besides
/// AVX2 and FMA (asked once) and [`set_simd_limit`] allows it. Their lanes are sixteen wide in
/// every copy (one 512-bit register, two of AVX2's, four of SSE2's), so every copy computes the
/// same values bit for bit (tests `every_simd_copy_computes_the_same_scatter`,
/// `every_simd_copy_computes_the_same_quadrature`), and the AVX-512 one does each lane
/// operation in one instruction, with 32 vector registers.
#[cfg(target_arch = "x86_64")]
pub fn has_avx512() -> bool {
    use std::sync::OnceLock;
    static HAS: OnceLock<bool> = OnceLock::new();
    *HAS.get_or_init(|| {
        cpu_has_avx2_fma()
            && is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512vl")
            && is_x86_feature_detected!("avx512dq")
            && is_x86_feature_detected!("avx512bw")
    }) && allowed(SimdLevel::Avx512)
}

/// A function whose body is compiled three times, for AVX-512 (F, VL, DQ, BW), for AVX2 and
/// FMA, and for the target's baseline, each copy run where [`has_avx512`] and [`has_avx2_fma`]
/// say (the CPU has it, within [`set_simd_limit`]). The body calls `#[inline(always)]` loops
/// over plain lane arrays, which are inlined into each copy and vectorised for it: the hot
/// loops' one dispatch, for the scatter's sums, the quadrature's lanes and the raster's scans.
/// Its arguments' types may not name the caller's generic parameters (the copies are nested
/// functions).
#[macro_export]
macro_rules! widest_simd_fn {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma,avx512f,avx512vl,avx512dq,avx512bw")]
                unsafe fn avx512($($arg: $ty),*) $(-> $ret)? $body
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? $body
                if $crate::fastmath::has_avx512() {
                    // SAFETY: the CPU has AVX-512 F/VL/DQ/BW, AVX2 and FMA (checked just above).
                    return unsafe { avx512($($arg),*) };
                }
                if $crate::fastmath::has_avx2_fma() {
                    // SAFETY: the CPU has AVX2 and FMA (checked just above).
                    return unsafe { avx2($($arg),*) };
                }
            }
            $body
        }
    };
}

/// `exp` of each of the three lanes.
#[inline(always)]
pub fn exp3a(x: Vec3A) -> Vec3A {
    Vec3A::from(exp4(Vec4::from((x, 0.0))).truncate())
}

/// `exp` of each component.
#[inline(always)]
pub fn exp3(x: Vec3) -> Vec3 {
    exp4(x.extend(0.0)).truncate()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against libm's `exp` in f64 over the range the kernel uses (and beyond): relative error
    /// at most 2e-7, the SIMD lanes and the scalar path alike.
    #[test]
    fn matches_libm() {
        let mut worst = 0.0f64;
        let n = 400_000;
        for i in 0..n {
            let x = -87.0 + 175.0 * (i as f32 / n as f32);
            let want = (x as f64).exp();
            let simd = exp4(Vec4::new(x, -0.25 * x.abs(), 0.5 * x, 0.0));
            for (got, xx) in [
                (simd.x, x),
                (simd.y, -0.25 * x.abs()),
                (simd.z, 0.5 * x),
                (exp1(x), x),
            ] {
                let want = if xx == x { want } else { (xx as f64).exp() };
                worst = worst.max(((got as f64 - want) / want).abs());
            }
        }
        assert!(worst <= 2e-7, "worst relative error {worst:e}");
        assert_eq!(exp4(Vec4::ZERO), Vec4::ONE);
        assert!(exp4(Vec4::splat(-1e4)).x <= 1e-37);
        assert!(exp4(Vec4::splat(f32::NAN)).x.is_nan());
    }
}
