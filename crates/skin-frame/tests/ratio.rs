//! The ratio estimator (cache section NORM; skin-prepass's `pass` module says what it is): exact
//! where it must be, off where it does not apply, and what it does to the noise of a frame.

use glam::Vec3;
use skin_core::cache::{AlignedBuf, CacheView};
use skin_core::mesh::{GltfExtras, Mesh};
use skin_core::scene::{Light, Scene};
use skin_core::uv::UvLayout;
use skin_fixtures::shapes;
use skin_frame::scatter::{PointScatter, NORM_CLAMP};
use skin_frame::{FrameSettings, Renderer};
use skin_prepass::PrepassParams;
use std::path::Path;

fn cache(mesh: &Mesh, params: &PrepassParams) -> AlignedBuf {
    let layout = UvLayout::analyse(mesh, 512);
    let res = skin_prepass::run(mesh, &layout, params, &|_| {});
    AlignedBuf::new(
        &skin_prepass::cache_contents(mesh, &layout, &res, params)
            .encode()
            .unwrap(),
    )
}

fn view(buf: &AlignedBuf) -> CacheView<'_> {
    buf.view(Path::new("test.skc")).unwrap()
}

/// The frame's points and the renderer's warnings.
fn shade(
    cache: CacheView,
    scene: &Scene,
    mesh: &Mesh,
    ratio: bool,
) -> (Vec<PointScatter>, Vec<String>) {
    let settings = FrameSettings {
        ratio_estimator: ratio,
        ..FrameSettings::default()
    };
    let mut r = Renderer::new(cache, Path::new("test.skc"), scene.clone(), settings).unwrap();
    let warnings = r.warnings.clone();
    let f = r
        .evaluate(
            mesh,
            &GltfExtras::default(),
            "test",
            skin_frame::Wants::Points,
            Default::default(),
        )
        .unwrap();
    (f.points, warnings)
}

/// Only ambient light (one dark light, or the frame would put its default light at the camera):
/// E is the same at every sample, so what is left of the noise is the weights'.
fn uniform_scene() -> Scene {
    let mut s = Scene {
        mm_per_unit: Some(90.0),
        ambient: [1.0, 1.0, 1.0],
        lights: vec![Light {
            intensity: 0.0,
            shadows: false,
            ..Light::default()
        }],
        ..Scene::default()
    };
    s.material.ka = 1.0;
    s.material.blocking = 1.0;
    s
}

fn params(scene: &Scene, k: u32, m: u32, norm: u32) -> PrepassParams {
    PrepassParams {
        front_probes: k,
        back_rays: m,
        quantised: false,
        seed: 5,
        norm_front: skin_prepass::FrontNorm::Probes(norm),
        norm_back: norm,
        ..PrepassParams::from_scene(scene)
    }
}

/// Under uniform light at rest, the ratio estimate with K samples is E times the N-sample mass:
/// exactly the plain estimate with N = 8 K samples, because the mass probes continue the
/// point's own Sobol sequence (the N-sample cache's first K samples are the K-sample cache's).
/// Held to 1e-4 relative: the two sum the same terms in other groupings in f32, and the frame's
/// SIMD exp is within 1e-6. Points whose factor the frame clamps (the K samples' mass off by 8x)
/// are excluded: rare for front, common for back at small M (see below).
#[test]
fn at_rest_under_uniform_light_it_is_the_plain_estimate_with_all_the_mass_probes() {
    let mesh = shapes::bust();
    let scene = uniform_scene();
    let (k, m) = (8, 8);
    let small = cache(&mesh, &params(&scene, k, m, 8));
    let large = cache(&mesh, &params(&scene, 8 * k, 8 * m, 0));
    let small_view = view(&small);
    let norm = small_view.norm.expect("the pre-pass wrote NORM");
    assert_eq!(
        (
            small_view.header.norm_front_probes,
            small_view.header.norm_back_rays
        ),
        (8 * k, 8 * m)
    );
    let (ratio, _) = shade(small_view, &scene, &mesh, true);
    let (plain, _) = shade(view(&large), &scene, &mesh, true);
    let inside = |v: [f32; 3]| {
        v.iter()
            .all(|&c| (1.0 / NORM_CLAMP..=NORM_CLAMP).contains(&c))
    };
    let scale = |f: fn(&PointScatter) -> Vec3| {
        plain
            .iter()
            .map(|p| f(p).max_element())
            .fold(0.0f32, f32::max)
    };
    let (front_scale, back_scale) = (scale(|p| p.front), scale(|p| p.back));
    let (mut front_clamped, mut back_checked) = (0, 0);
    for (i, (a, b)) in ratio.iter().zip(&plain).enumerate() {
        let close = |x: Vec3, y: Vec3, scale: f32| {
            (x - y)
                .abs()
                .cmple(y.abs() * 1e-4 + Vec3::splat(1e-6 * scale))
                .all()
        };
        if inside(norm[i].front) {
            assert!(
                close(a.front, b.front, front_scale),
                "point {i} front: ratio {} against plain at N {}",
                a.front,
                b.front
            );
        } else {
            front_clamped += 1;
        }
        if inside(norm[i].back) {
            back_checked += 1;
            assert!(
                close(a.back, b.back, back_scale),
                "point {i} back: ratio {} against plain at N {}",
                a.back,
                b.back
            );
        }
    }
    println!(
        "{} points: front clamped at {front_clamped}, back checked at {back_checked}",
        ratio.len()
    );
    assert!(
        front_clamped * 100 <= ratio.len(),
        "front clamped at {front_clamped} points"
    );
    // Back transmittance is heavy-tailed (a ray grazing the surface near P outweighs every ray
    // through the head), so at M = 8 many factors are clamped; enough are not to test the sums.
    assert!(
        back_checked * 10 >= ratio.len(),
        "back checked at only {back_checked} points"
    );
    // And the plain estimate at K does differ (else the test proves nothing): its weight noise.
    let (plain_k, _) = shade(view(&small), &scene, &mesh, false);
    let differ = plain_k
        .iter()
        .zip(&plain)
        .filter(|(a, b)| (a.front - b.front).abs().max_element() > 0.05 * b.front.max_element())
        .count();
    assert!(
        differ * 4 > plain_k.len(),
        "only {differ} points differ by 5%"
    );
}

/// Its masses are those of the cache's kernel: a scene shaded with another attenuation gets the
/// plain estimator, and a warning that says so and what to do.
#[test]
fn another_attenuation_at_frame_time_falls_back_to_the_plain_estimator() {
    let mesh = shapes::bust();
    let scene = uniform_scene();
    let buf = cache(&mesh, &params(&scene, 8, 4, 8));
    let mut other = scene.clone();
    other.mm_per_unit = Some(80.0);
    let (a, warnings) = shade(view(&buf), &other, &mesh, true);
    let (b, _) = shade(view(&buf), &other, &mesh, false);
    assert!(
        warnings.iter().any(
            |w| w.contains("normalisation does not apply") && w.contains("re-run skin-prepass")
        ),
        "{warnings:?}"
    );
    assert_eq!(a, b);
    // With the cache's own attenuation, no such warning, and the frame differs from the plain one.
    let (c, warnings) = shade(view(&buf), &scene, &mesh, true);
    let (d, _) = shade(view(&buf), &scene, &mesh, false);
    assert!(
        !warnings.iter().any(|w| w.contains("normalisation")),
        "{warnings:?}"
    );
    assert_ne!(c, d);
}
