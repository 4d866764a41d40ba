//! `skin-prepass`: trace a character's rest pose once and cache, for every shading point, the
//! (u,v) of its front- and back-scatter sample points (paper 4.3, 4.4: cacheFrontScatter).
//!
//! - [`trace`]: the BVH and the watertight ray test.
//! - [`sampler`]: the front samplers (the area sampler, no rays; MIS probes; paper 3.1.0) and the
//!   back-scatter cone (3.2.0).
//! - [`points`]: where the shading points are (vertices or texel centres).
//! - [`mass`]: the ratio estimator's front mass, by quadrature over the rest surface; its
//!   partition is the area sampler's proposal.
//! - [`pass`]: the parallel, deterministic pass over the points, and the rest-pose estimates.
//! - [`records`]: rest-pose hits to cache records (uv, chart, pdf in UV-area measure).
//! - this module: the parameters that decide the output.
//!
//! The pass is deterministic: each point draws its numbers from a Sobol sequence scrambled by a
//! hash of the run's seed and the point's index, and results are gathered in point order, so the
//! same inputs and seed give the same bytes whatever the thread count.

pub mod bvh;
pub mod mass;
pub mod pass;
pub mod points;
pub mod records;
pub mod sampler;
pub mod trace;

pub use pass::{face_normals, rest_back, rest_front, run, run_points, PrepassResult};
pub use points::{shading_points, ShadingPoint};
pub use records::{area_per_uv, cache_contents, quantisation_error, quantisation_safe};
pub use skin_core::cache::PointsKind;

use glam::Vec3;
use sampler::FrontSampler;
use skin_core::cache::SamplerKind;
use skin_core::kernel::KernelProfile;
use skin_core::scene::Scene;

/// The default K (front probes per shading point) and M (back rays), chosen from the measured
/// curve on LeePerrySmith (the frame bench: squash 15%, three lights, 512 x 512; image relative
/// RMSE against K = 8192 / M = 2048 traced with another seed, exact irradiance; that
/// reference's own error is about 0.005). Frames are shaded hundreds of times and the pre-pass
/// once, so the choice weighs the frame: the cheapest case whose image error reaches 0.02, the
/// threshold below which the per-vertex noise stops showing as blotches on the head's chest and
/// neck. Measured on 2026-12-17, after the vertex irradiance lost its bias (renormalised, and
/// evaluated across terminators), in one run (image error, sequence frame on a busy machine):
/// 64/32 0.061, 0.038 s; 128/64 0.0375, 0.067 s; 256/64 0.029, 0.097 s; 256/128 0.0285,
/// 0.101 s; 384/64 0.022, 0.150 s; 512/32 0.025, 0.130 s; 512/64 0.0198, 0.136 s. 512/64 is the
/// only case at 0.02, and also has the least error squared times frame time (5.3e-5, against
/// 9.4e-5 at 128/64 and 8.1e-5 at 256/64): with the bias gone the error falls as 1/sqrt(K) far
/// enough for more samples to pay. M = 32 is not enough there (back error 0.31 against 0.18,
/// image 0.025), and M = 128 buys little (0.0289 -> 0.0285 at K = 256). Until that day the
/// default was 128/64, when interpolated irradiance put a floor of 0.02 under every K.
///
/// Those figures are the MIS sampler's. With the area sampler (the default since the evening of
/// 2026-12-17), the same bench's image error, two seeds (0 and 10): 128/64 0.0358 / 0.0366,
/// 256/64 0.0244 / 0.0247, 384/64 0.0208 / 0.0211, 512/64 0.0178 / 0.0184, each with about 14%
/// fewer samples than MIS at the same K (a draw keeps at most one). 384 misses 0.02, so K stays
/// 512, now with a margin (MIS: 0.0198 / 0.0201).
pub const DEFAULT_FRONT_PROBES: u32 = 512;
/// See [`DEFAULT_FRONT_PROBES`]: back error 0.31 at M = 32, 0.18 at 64, 0.15 at 128.
pub const DEFAULT_BACK_RAYS: u32 = 64;

/// What the pre-pass holds at its peak, per sample it may keep (every probe and ray kept): the
/// pass's hits in its chunks (20 bytes), which become cache records chunk by chunk (16), then
/// the records and the encoded file (10 or 16) at once, read from the chunks in point order
/// ([`pass::Traced::into_samples`], [`skin_core::cache::SampleParts`]). Measured on
/// LeePerrySmith beyond the program's 40 MB: 25 to 30 bytes a sample (peak resident memory 188,
/// 317 and 1 174 MB at K = 512, 1024 and 4096 on vertex points, 556 MB on texels:256 at
/// K = 256); with a margin. Gathering every sample into point order first, as until
/// 2026-12-24, held 48 to 54 bytes a sample (299, 557, 2 149 and 1 001 MB).
pub const PEAK_BYTES_PER_SAMPLE: u64 = 34;

/// What the pre-pass holds besides its samples, per mesh triangle (the mesh, the BVH, the
/// quadrature's tables, the uv layout), and once (the program): about 40 MB on LeePerrySmith.
pub const PEAK_BYTES_PER_TRIANGLE: u64 = 1024;
pub const PEAK_BYTES_BASE: u64 = 16 << 20;

/// An upper bound of the pre-pass's peak memory over `points` shading points of `per_point`
/// samples each on a mesh of `triangles` triangles: every probe and ray kept. The pre-pass
/// warns where it exceeds the memory available, before the tracing rather than after it, where
/// the peak comes (test `lee_perry_smith_runs_and_keeps_its_front_samples` holds the measured
/// peak under it).
pub fn peak_memory_estimate(points: u64, per_point: u64, triangles: u64) -> u64 {
    points
        .saturating_mul(per_point)
        .saturating_mul(PEAK_BYTES_PER_SAMPLE)
        .saturating_add(triangles.saturating_mul(PEAK_BYTES_PER_TRIANGLE))
        .saturating_add(PEAK_BYTES_BASE)
}

/// How the ratio estimator gets each point's front mass `m` ([`pass`]): not at all, from F times
/// K probes continuing the point's sequence, or by quadrature over the triangles in its ball
/// ([`mass`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrontNorm {
    Off,
    /// N = F K probes (F >= 2), the K kept ones included.
    Probes(u32),
    Quadrature,
}

impl FrontNorm {
    /// The default: quadrature. It is within about 1e-4 of the exact mass where N = 8 K probes
    /// leave it a relative noise of 1.8% (LeePerrySmith at K = 128), and it fires no ray.
    /// Measured on the frame bench (LeePerrySmith squashed 15%, against K = 8192), one run with
    /// both: image relative RMSE 0.0458 -> 0.0420 at 128/64 and 0.0369 -> 0.0350 at 256/128,
    /// for nothing per frame; the pre-pass of the head at 128/64 took 4.2 s against 5.2 s (CLI,
    /// three alternating runs each), and at 256/128 the probes' cost doubles while the
    /// quadrature's does not move. Before it, 8 K probes were the default (on the demo bust,
    /// frame 4 of its sequence, K = 64, against K = 2048: front relative RMSE 0.087 plain, 0.050
    /// with F = 4, 0.043 with 8, 0.039 with 16).
    pub const DEFAULT: FrontNorm = FrontNorm::Quadrature;
}

/// Where the quadrature cannot resolve a point's mass (a kernel far narrower than the triangles
/// around it, [`mass::front_mass_quadrature`]), the pass estimates it with this many times K
/// probes, as `--norm-front 8` would.
pub const QUADRATURE_FALLBACK_F: u32 = 8;

impl std::str::FromStr for FrontNorm {
    type Err = String;
    fn from_str(s: &str) -> Result<FrontNorm, String> {
        match s {
            "quadrature" => Ok(FrontNorm::Quadrature),
            "off" | "0" | "1" => Ok(FrontNorm::Off),
            _ => match s.parse::<u32>() {
                Ok(f) => Ok(FrontNorm::Probes(f)),
                Err(_) => Err(format!(
                    "`{s}` is not a front normalisation: give `quadrature`, `off`, or a probe multiple F >= 2"
                )),
            },
        }
    }
}

impl std::fmt::Display for FrontNorm {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            FrontNorm::Off => write!(f, "off"),
            FrontNorm::Probes(n) => write!(f, "{n}"),
            FrontNorm::Quadrature => write!(f, "quadrature"),
        }
    }
}

/// The default `norm_back`: off. Back transmittance is heavy-tailed (a ray grazing the surface
/// near P outweighs every ray through the head), so its ratio gains little: on the same frame,
/// M = 32, back error 0.117 plain against 0.100 with F = 8, for 8 times the back rays (which cost
/// about twice a front probe each). More back rays buy the same for less.
pub const DEFAULT_NORM_BACK: u32 = 0;

/// Everything that decides the pass's output.
#[derive(Debug, Clone)]
pub struct PrepassParams {
    pub points: PointsKind,
    pub front_probes: u32,
    pub back_rays: u32,
    pub sampler: FrontSampler,
    pub seed: u64,
    /// 8-byte quantised records (default) or 24-byte full-precision ones.
    pub quantised: bool,
    pub mm_per_unit: f32,
    /// s per channel per scene unit.
    pub attenuation: Vec3,
    pub back_cone_deg: f32,
    pub front_enabled: bool,
    pub back_enabled: bool,
    /// The ratio estimator's normalisation of front scatter: where the mass comes from. See
    /// [`pass`].
    pub norm_front: FrontNorm,
    /// The same for the back cone's transmittance, in multiples of M.
    pub norm_back: u32,
}

impl PrepassParams {
    pub fn from_scene(scene: &Scene) -> PrepassParams {
        PrepassParams {
            points: PointsKind::Vertices,
            front_probes: DEFAULT_FRONT_PROBES,
            back_rays: DEFAULT_BACK_RAYS,
            // The area sampler: see `FrontSampler::Area` and `sampler::area_channel_share`.
            sampler: FrontSampler::Area,
            seed: 0,
            quantised: true,
            mm_per_unit: scene.mm_per_unit(),
            attenuation: scene.attenuation_per_unit(),
            back_cone_deg: scene.material.back_cone_deg,
            front_enabled: scene.material.front,
            back_enabled: scene.material.back,
            norm_front: FrontNorm::DEFAULT,
            norm_back: DEFAULT_NORM_BACK,
        }
    }

    pub fn kernel(&self) -> KernelProfile {
        KernelProfile::new(self.attenuation)
    }

    /// Probes actually fired: none for a term the scene switches off.
    pub fn effective_front(&self) -> u32 {
        if self.front_enabled {
            self.front_probes
        } else {
            0
        }
    }

    pub fn effective_back(&self) -> u32 {
        if self.back_enabled {
            self.back_rays
        } else {
            0
        }
    }

    /// N, the front probes of the ratio estimator's mass (the K kept ones included); 0 for none;
    /// [`skin_core::cache::NORM_FRONT_QUADRATURE`] for the quadrature. What the header records.
    pub fn norm_front_probes(&self) -> u32 {
        let k = self.effective_front();
        match self.norm_front {
            _ if k == 0 => 0,
            FrontNorm::Probes(f) if f > 1 => k.saturating_mul(f),
            FrontNorm::Quadrature => skin_core::cache::NORM_FRONT_QUADRATURE,
            _ => 0,
        }
    }

    /// The mass probes beyond K that the pass fires: `N` for probes, 0 otherwise.
    pub fn norm_front_rays(&self) -> u32 {
        match self.norm_front {
            FrontNorm::Probes(_) => self.norm_front_probes(),
            _ => 0,
        }
    }

    /// The back rays of the ratio estimator's cone transmittance (the M kept ones included).
    pub fn norm_back_rays(&self) -> u32 {
        let m = self.effective_back();
        if self.norm_back > 1 {
            m.saturating_mul(self.norm_back)
        } else {
            0
        }
    }

    pub fn sampler_kind(&self) -> SamplerKind {
        match self.sampler {
            FrontSampler::Mis => SamplerKind::Mis,
            FrontSampler::Paper { reprobe: true } => SamplerKind::Paper,
            FrontSampler::Paper { reprobe: false } => SamplerKind::PaperNoReprobe,
            FrontSampler::Area => SamplerKind::Area,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The estimate grows with every term and saturates rather than wrapping.
    #[test]
    fn peak_memory_estimate_counts_every_sample() {
        let base = peak_memory_estimate(0, 0, 0);
        assert_eq!(base, PEAK_BYTES_BASE);
        assert_eq!(
            peak_memory_estimate(10, 100, 0) - base,
            1000 * PEAK_BYTES_PER_SAMPLE
        );
        assert_eq!(
            peak_memory_estimate(0, 0, 10) - base,
            10 * PEAK_BYTES_PER_TRIANGLE
        );
        assert_eq!(peak_memory_estimate(u64::MAX, 2, 1), u64::MAX);
    }
}
