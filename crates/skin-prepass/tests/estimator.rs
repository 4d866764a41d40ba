//! The front-scatter estimator against analytic answers, for every sampler.
//!
//! - A large flat plane under uniform E: front = E (times the kernel mass inside r_max), at every
//!   point within 3/sqrt(K) relative.
//! - Spheres with s*radius = 1, 3, 10: the mean over many points equals the one-dimensional
//!   quadrature of the definition (front(P) = integral of E R Ca over the cap N.Nx > 0,
//!   |P - x| <= r_max) within 1% at K = 1024.

use glam::Vec3;
use skin_core::kernel::{kernel_mass_within, kernel_radius, KernelProfile};
use skin_core::uv::UvLayout;
use skin_fixtures::shapes;
use skin_prepass::sampler::FrontSampler;
use skin_prepass::{
    rest_front, run_points, shading_points, PointsKind, PrepassParams, ShadingPoint,
};

fn params(s: Vec3, k: u32, sampler: FrontSampler) -> PrepassParams {
    PrepassParams {
        points: PointsKind::Vertices,
        front_probes: k,
        back_rays: 0,
        sampler,
        seed: 1,
        quantised: false,
        mm_per_unit: 1.0,
        attenuation: s,
        back_cone_deg: 90.0,
        front_enabled: true,
        back_enabled: false,
        norm_front: skin_prepass::FrontNorm::Off,
        norm_back: 0,
    }
}

const SAMPLERS: [FrontSampler; 4] = [
    FrontSampler::Mis,
    FrontSampler::Area,
    FrontSampler::Paper { reprobe: true },
    FrontSampler::Paper { reprobe: false },
];

fn uniform(_: Vec3, _: Vec3) -> Vec3 {
    Vec3::ONE
}

#[test]
fn flat_plane_under_uniform_light_gives_front_equal_to_e() {
    let s = Vec3::new(1.0, 2.0, 3.0);
    let r_max = kernel_radius(s);
    let mesh = shapes::plane(30.0, 24);
    let layout = UvLayout::analyse(&mesh, 256);
    let points: Vec<ShadingPoint> = shading_points(&mesh, &layout, PointsKind::Vertices)
        .into_iter()
        .filter(|p| p.p.x.abs() <= 8.0 && p.p.y.abs() <= 8.0)
        .collect();
    assert!(points.len() >= 25);
    // The exact answer: the kernel's mass inside r_max (0.999 for the slowest channel).
    let want = Vec3::from_array(std::array::from_fn(|c| {
        kernel_mass_within(r_max, s[c]) as f32
    }));
    for sampler in SAMPLERS {
        for k in [16u32, 64, 256] {
            let res = run_points(
                &mesh,
                &layout,
                points.clone(),
                &params(s, k, sampler),
                &|_| {},
            );
            // Relative standard deviation of one probe. MIS samples the kernel itself: at most 1
            // (the 3/sqrt(K) bound); so does the area sampler, whose leaves follow the
            // kernel over the plane (its per-draw deviation is only the channel mixture's). The paper's uniform disk weights a sample by
            // pi r_max^2 R(r), whose second moment is pi r_max^2 * s^2/(8 pi) = (s r_max)^2/8, so
            // its relative variance is (s r_max)^2/8 - 1: large for the fast channels, which is why
            // the MIS sampler exists.
            let sigma = Vec3::from_array(std::array::from_fn(|c| match sampler {
                FrontSampler::Mis | FrontSampler::Area => 1.0,
                FrontSampler::Paper { .. } => ((s[c] * r_max).powi(2) / 8.0 - 1.0).sqrt(),
            }));
            let bound = sigma * (3.0 / (k as f32).sqrt());
            let mut worst = Vec3::ZERO;
            let mut mean = Vec3::ZERO;
            for (i, sp) in res.points.iter().enumerate() {
                let f = rest_front(&mesh, sp, res.front_of(i), k, s, uniform);
                worst = worst.max(((f - want) / want).abs());
                mean += f / res.points.len() as f32;
            }
            let mean_err = ((mean - want) / want).abs();
            println!("{sampler:?} K={k}: worst relative error over {} points {worst:.4} (bound {bound:.4}); error of the mean {mean_err:.4}", res.points.len());
            assert!(
                worst.cmple(bound).all(),
                "{sampler:?} K={k}: worst {worst} above {bound}"
            );
            // The mean over independent points: bound shrinks with sqrt(points).
            assert!(
                mean_err
                    .cmple(bound / (res.points.len() as f32).sqrt())
                    .all(),
                "{sampler:?} K={k}: mean error {mean_err}"
            );
        }
    }
}

/// The area sampler's draws on a plane follow the kernel: their distances from P have the
/// channel mixture's radial law, `sum_c q_c F(s_c r) / F(y_max)` (q its channel split, each
/// channel truncated at its
/// own reach), within a Kolmogorov-Smirnov distance of 0.02 over K = 4096 draws of one point (the
/// 95% critical value of independent draws is 1.36 / sqrt(K) = 0.021; the Sobol draws do better,
/// and what the leaves' constant density costs is far below it). That checks the leaf choice,
/// the uniform point in a leaf and the channel split together; the plane test checks the weights.
#[test]
fn area_draws_follow_the_kernel_on_a_plane() {
    let s = Vec3::new(1.0, 2.0, 3.0);
    let mesh = shapes::plane(30.0, 24);
    let layout = UvLayout::analyse(&mesh, 256);
    let centre: Vec<ShadingPoint> = shading_points(&mesh, &layout, PointsKind::Vertices)
        .into_iter()
        .filter(|p| p.p.x.abs() < 0.3 && p.p.y.abs() < 0.3)
        .take(1)
        .collect();
    assert_eq!(centre.len(), 1);
    let k = 4096;
    let res = run_points(
        &mesh,
        &layout,
        centre,
        &params(s, k, FrontSampler::Area),
        &|_| {},
    );
    let p = res.points[0].p;
    let mut r: Vec<f32> = res
        .front_of(0)
        .iter()
        .map(|h| {
            let t = mesh.triangles[h.tri as usize];
            let x = mesh.positions[t[0] as usize] * h.bary.x
                + mesh.positions[t[1] as usize] * h.bary.y
                + mesh.positions[t[2] as usize] * h.bary.z;
            x.distance(p)
        })
        .collect();
    // A draw in a leaf that straddles r_max can land beyond it and is dropped (counted at
    // infinity below): a few in a thousand.
    assert!(
        r.len() >= (k - k / 200) as usize,
        "{} of {k} draws kept",
        r.len()
    );
    r.sort_by(f32::total_cmp);
    let kernel = KernelProfile::new(s);
    let law = |r: f32| -> f64 {
        (0..3)
            .map(|c| {
                let f = kernel_mass_within(r.min(kernel.r_max_c[c]), s[c])
                    / kernel_mass_within(kernel.r_max_c[c], s[c]);
                skin_prepass::sampler::area_channel_share(s)[c] as f64 * f
            })
            .sum()
    };
    let n = k as f64;
    let ks = r
        .iter()
        .enumerate()
        .map(|(i, &ri)| {
            let f = law(ri);
            (f - i as f64 / n).abs().max((f - (i + 1) as f64 / n).abs())
        })
        .fold(0.0, f64::max);
    println!("area draws on a plane: KS distance {ks:.4} over {n} draws");
    assert!(ks < 0.02, "KS distance {ks}");
}

#[test]
fn sphere_mean_matches_quadrature_at_k_1024() {
    let rho = 1.0_f32;
    // A fine sphere: the facets' sagitta (~1e-4 rho) is far below the 1% tolerance.
    let mesh = shapes::uv_sphere(rho, 256, 128);
    let layout = UvLayout::analyse(&mesh, 512);
    let all = shading_points(&mesh, &layout, PointsKind::Vertices);
    // 96 points spread over the sphere, away from the poles (tested separately as a hard case).
    let points: Vec<ShadingPoint> = all
        .iter()
        .copied()
        .filter(|p| p.n.y.abs() < 0.9)
        .step_by(all.len() / 96)
        .take(96)
        .collect();
    let k = 1024;
    for sr in [1.0_f32, 3.0, 10.0] {
        for sampler in SAMPLERS {
            // MIS: three channels, the slowest with s * rho = sr, so channel selection is tested.
            // The paper's sampler has no notion of channel (its uniform disk has a relative
            // variance of (s r_max)^2/8 for a channel of s, see the plane test), so it is checked
            // on one s for all three.
            let s = match sampler {
                FrontSampler::Mis | FrontSampler::Area => Vec3::new(sr, 2.0 * sr, 4.0 * sr) / rho,
                FrontSampler::Paper { .. } => Vec3::splat(sr / rho),
            };
            let r_max = kernel_radius(s);
            let want: Vec<f64> = (0..3)
                .map(|c| shapes::sphere_front_reference(rho as f64, s[c] as f64, r_max as f64))
                .collect();
            // The paper's disk cannot hold a sphere smaller than r_max efficiently but still
            // reaches every point of the cap; with s rho = 1, 99% of its probes miss, so its mean
            // over 96 points is too noisy for 1%: it applies from s rho = 3.
            if matches!(sampler, FrontSampler::Paper { .. }) && sr < 3.0 {
                continue;
            }
            let res = run_points(
                &mesh,
                &layout,
                points.clone(),
                &params(s, k, sampler),
                &|_| {},
            );
            let mut mean = Vec3::ZERO;
            for (i, sp) in res.points.iter().enumerate() {
                mean += rest_front(&mesh, sp, res.front_of(i), k, s, uniform);
            }
            mean /= res.points.len() as f32;
            for c in 0..3 {
                let rel = (mean[c] as f64 - want[c]) / want[c];
                println!("s*rho={sr} {sampler:?} channel {c}: estimate {:.5} quadrature {:.5} rel {rel:+.4}", mean[c], want[c]);
                assert!(
                    rel.abs() < 0.01,
                    "s*rho={sr} {sampler:?} channel {c}: {} vs {}",
                    mean[c],
                    want[c]
                );
            }
        }
    }
    // The kernel the test integrates is the model's.
    assert!(
        (KernelProfile::new(Vec3::ONE).eval(0.5).x
            - (0.5f32.mul_add(-1.0, 0.0)).exp() / (2.0 * std::f32::consts::PI))
            .abs()
            < 1e-6
    );
}

/// front(P) on the outside of a cylinder of radius `rho` (axis y) under E = 1, for one channel:
/// midpoint rule over the angle t from P (|t| < pi/2, where N.Nx = cos t > 0) and the offset dy
/// along the axis. x - P has length d^2 = 2 rho^2 (1 - cos t) + dy^2, N.L = rho (1 - cos t) / d,
/// dA = rho dt dy; the domain is also |P - x| <= r_max.
fn cylinder_front_reference(rho: f64, s: f64, r_max: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (nt, ny) = (2000, 2000);
    let (ht, hy) = (2.0 * FRAC_PI_2 / nt as f64, 2.0 * r_max / ny as f64);
    let mut sum = 0.0;
    for i in 0..nt {
        let t = -FRAC_PI_2 + (i as f64 + 0.5) * ht;
        for j in 0..ny {
            let dy = -r_max + (j as f64 + 0.5) * hy;
            let d = (2.0 * rho * rho * (1.0 - t.cos()) + dy * dy).sqrt();
            if d > r_max {
                continue;
            }
            let nl = if d > 0.0 {
                rho * (1.0 - t.cos()) / d
            } else {
                0.0
            };
            let ca = (1.0 - (1.0 - t.cos()) * (1.0 - nl) / 2.0).clamp(0.0, 1.0);
            sum += s * s / (2.0 * PI) * (-s * d).exp() * ca * rho * ht * hy;
        }
    }
    sum
}

/// The plane gives the MIS sampler's tangent axes nothing to hit (their chords lie in it), so the
/// B1/B2 strategies are tested here, on a cylinder of radius 1 whose curvature is comparable to
/// the kernel (s = 3, 6, 12 per unit: r_max 3.1, 1.5, 0.77). The B1 axis (around) must keep at
/// least 5% of the samples and B2 (along the axis) none, and the mean over 32 points at K = 1024 (32768 probes) must match the 2-D
/// quadrature within 2%: three standard errors of the mean for a per-probe relative deviation up
/// to 1.2 (the plane's is at most 1).
#[test]
fn cylinder_exercises_the_tangent_axes_and_matches_quadrature() {
    let rho = 1.0_f32;
    let s = Vec3::new(3.0, 6.0, 12.0);
    let r_max = kernel_radius(s);
    let mesh = shapes::cylinder(rho, 10.0, 384, 640);
    let layout = UvLayout::analyse(&mesh, 512);
    let points: Vec<ShadingPoint> = shading_points(&mesh, &layout, PointsKind::Vertices)
        .into_iter()
        .filter(|p| (p.p.y - 5.0).abs() < 1.0 && p.uv.x > 0.05 && p.uv.x < 0.95)
        .step_by(997)
        .take(32)
        .collect();
    assert_eq!(points.len(), 32);
    let k = 1024;
    let res = run_points(
        &mesh,
        &layout,
        points,
        &params(s, k, FrontSampler::Mis),
        &|_| {},
    );
    let c = &res.counters;
    let kept: u64 = c.kept_by_axis.iter().sum();
    println!(
        "kept by axis N/B1/B2: {:?} of {kept}; probes by axis {:?}",
        c.kept_by_axis, c.probes_by_axis
    );
    // B1 = dPdu runs around the cylinder, so its chords cut the curved section and must keep
    // hits; B2 = N x B1 runs along a ruling, so its chords are parallel to the surface and can
    // keep none (a hit there would be a tracer bug).
    assert!(
        c.kept_by_axis[1] as f64 >= 0.05 * kept as f64,
        "B1 kept {} of {kept}: the tangent strategy is not being exercised",
        c.kept_by_axis[1]
    );
    assert_eq!(
        c.kept_by_axis[2], 0,
        "B2 chords along a ruling hit the surface"
    );
    let mut mean = Vec3::ZERO;
    for (i, sp) in res.points.iter().enumerate() {
        mean += rest_front(&mesh, sp, res.front_of(i), k, s, uniform);
    }
    mean /= res.points.len() as f32;
    for ch in 0..3 {
        let want = cylinder_front_reference(rho as f64, s[ch] as f64, r_max as f64);
        let rel = (mean[ch] as f64 - want) / want;
        println!(
            "cylinder channel {ch}: estimate {:.5} quadrature {want:.5} rel {rel:+.4}",
            mean[ch]
        );
        assert!(rel.abs() < 0.02, "channel {ch}: {} vs {want}", mean[ch]);
    }
}

/// The area sampler's far-field leaves (whole subtrees, each triangle drawn by its share of the
/// proposal) keep the front estimator unbiased: on a plane fine enough for the far-field rule
/// (triangles a third of the slowest mean free path), under uniform light, with the plain
/// estimator (no ratio, which would hide a wrong density), the mean relative error over 49
/// points at K = 256 is within 4 standard errors (measured from the points' own spread, each
/// point seeded apart) plus 5e-4 (the f32 kernel against the f64 planar mass). Subtrees take a
/// real share of the draws (more than a fifth: 41% of the kernel's mass lies beyond two mean
/// free paths; measured 27%). Measured: red 0.0001 against a bound of 0.005. Two mutations
/// fail it: halving a subtree leaf's density (red +36%), and drawing triangles by their shares
/// while claiming the subtree's uniform density, as before the shares (red +1.3%).
#[test]
fn area_sampler_far_field_leaves_are_unbiased_on_a_fine_plane() {
    let s = Vec3::new(1.0, 2.0, 3.0);
    let r_max = kernel_radius(s);
    let mesh = shapes::plane(15.0, 120);
    let layout = UvLayout::analyse(&mesh, 1024);
    let points: Vec<ShadingPoint> = shading_points(&mesh, &layout, PointsKind::Vertices)
        .into_iter()
        .filter(|p| p.p.x.abs() <= 3.0 && p.p.y.abs() <= 3.0)
        .step_by(13)
        .take(49)
        .collect();
    assert!(points.len() >= 40, "{}", points.len());
    let want = Vec3::from_array(std::array::from_fn(|c| {
        kernel_mass_within(r_max, s[c]) as f32
    }));
    let k = 256;
    let res = run_points(
        &mesh,
        &layout,
        points.clone(),
        &params(s, k, FrontSampler::Area),
        &|_| {},
    );
    let n = res.points.len() as f32;
    let rel: Vec<Vec3> = (0..res.points.len())
        .map(|i| rest_front(&mesh, &res.points[i], res.front_of(i), k, s, uniform) / want - 1.0)
        .collect();
    let mean = rel.iter().sum::<Vec3>() / n;
    let sd = (rel.iter().map(|e| (*e - mean) * (*e - mean)).sum::<Vec3>() / (n - 1.0)).powf(0.5);
    let err = mean.abs();
    let bound = sd / n.sqrt() * 4.0 + Vec3::splat(5e-4);
    let share = res.counters.far_draws as f64 / res.counters.front_probes as f64;
    println!(
        "fine plane, area sampler: mean error {err:.4} (bound {bound:.4}), far draws {share:.3}"
    );
    assert!(err.cmple(bound).all(), "mean error {err}, bound {bound}");
    assert!(share > 0.2, "far draws {share}");
}
