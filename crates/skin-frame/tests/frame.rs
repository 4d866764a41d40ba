//! The frame pass against what it must reproduce: the pre-pass's own estimate at rest, invariance
//! under rigid motion and uniform scale, and analytic answers on a plane, across a shadow edge and
//! through a slab.

use glam::{Quat, Vec3};
use skin_core::cache::{AlignedBuf, CacheView};
use skin_core::mesh::{GltfExtras, Mesh};
use skin_core::scene::{Light, LightKind, Scene};
use skin_core::uv::UvLayout;
use skin_fixtures::deform::{Deformation, Deformer};
use skin_fixtures::shapes;
use skin_frame::lighting::Lighting;
use skin_frame::scatter::{IrradianceMode, PointScatter};
use skin_frame::{FrameSettings, Renderer};
use skin_prepass::{PrepassParams, PrepassResult};
use std::path::Path;

/// Pre-pass on `mesh`, returning the rest result and the cache, aligned as a memory map would be.
fn prepass(mesh: &Mesh, params: &PrepassParams) -> (PrepassResult, AlignedBuf) {
    let layout = UvLayout::analyse(mesh, 512);
    let res = skin_prepass::run(mesh, &layout, params, &|_| {});
    let bytes = skin_prepass::cache_contents(mesh, &layout, &res, params)
        .encode()
        .unwrap();
    (res, AlignedBuf::new(&bytes))
}

fn view(buf: &AlignedBuf) -> CacheView<'_> {
    buf.view(Path::new("test.skc")).unwrap()
}

/// The plain estimator's caches (no NORM): these tests hold the frame's sums to what they must
/// reproduce; the ratio estimator, a per-point factor on top, has its own tests (`ratio.rs`).
fn params(scene: &Scene, k: u32, m: u32, quantised: bool) -> PrepassParams {
    PrepassParams {
        front_probes: k,
        back_rays: m,
        quantised,
        seed: 3,
        norm_front: skin_prepass::FrontNorm::Off,
        norm_back: 0,
        ..PrepassParams::from_scene(scene)
    }
}

fn evaluate(
    cache: CacheView,
    scene: &Scene,
    mesh: &Mesh,
    mode: IrradianceMode,
) -> Vec<PointScatter> {
    let settings = FrameSettings {
        irradiance: mode,
        ..FrameSettings::default()
    };
    let mut r = Renderer::new(cache, Path::new("test.skc"), scene.clone(), settings).unwrap();
    let f = r
        .evaluate(
            mesh,
            &GltfExtras::default(),
            "test",
            skin_frame::Wants::Points,
            Default::default(),
        )
        .expect("the frame evaluates");
    assert_eq!(f.report.unresolved_samples, 0);
    f.points
}

fn lights_unshadowed() -> Vec<Light> {
    vec![
        Light {
            kind: LightKind::Directional,
            direction: [0.6, -0.5, -0.6],
            intensity: 1.0,
            shadows: false,
            ..Light::default()
        },
        Light {
            kind: LightKind::Point,
            position: [-2.0, 1.5, -3.0],
            color: [1.0, 0.8, 0.6],
            intensity: 0.7,
            shadows: false,
            ..Light::default()
        },
    ]
}

fn bust_scene() -> Scene {
    let mut s = Scene {
        mm_per_unit: Some(90.0),
        lights: lights_unshadowed(),
        ..Scene::default()
    };
    s.material.blocking = 0.8;
    s
}

fn rel_close(a: Vec3, b: Vec3, rel: f32, floor: f32) -> bool {
    ((a - b).abs())
        .cmple(b.abs() * rel + Vec3::splat(floor))
        .all()
}

/// The rest pose through the uv round trip equals the same samples evaluated directly at the hit
/// points the pre-pass traced, front within 3e-5 relative and back within 1e-5 (full-precision
/// records, exact irradiance,
/// unshadowed lights so both sides see the same E). The tolerance is f32's: the bust's blue
/// attenuation is 132 per unit (skin1 at 90 mm a unit), so the round trip's rounding of a
/// sample's position (rest uv to triangle and barycentrics, in f32: an ulp is 6e-8 at the
/// bust's half-unit size) changes its blue kernel by 8e-6 an ulp; two or three ulps is 2e-5,
/// which the area sampler's samples reach at one point of 10 000 (1e-5 passed the MIS ones).
#[test]
fn rest_pose_round_trip_matches_direct_evaluation() {
    let mesh = shapes::bust();
    let scene = bust_scene();
    let p = params(&scene, 16, 8, false);
    let (res, buf) = prepass(&mesh, &p);
    let pts = evaluate(view(&buf), &scene, &mesh, IrradianceMode::Exact);
    let m = &scene.material;
    let lighting = Lighting::new(
        &scene.lights,
        &mesh,
        Vec3::from(scene.ambient),
        m.ka,
        m.kd,
        64,
    );
    let e = |x: Vec3, n: Vec3| lighting.irradiance(x, n);
    let s = scene.attenuation_per_unit();
    let mean_front = pts.iter().map(|p| p.front).sum::<Vec3>() / pts.len() as f32;
    let mut worst = 0.0f32;
    for (i, sp) in res.points.iter().enumerate() {
        let f = skin_prepass::rest_front(&mesh, sp, res.front_of(i), p.front_probes, s, e);
        let b = skin_prepass::rest_back(&mesh, sp, res.back_of(i), p.back_rays, s, e) * m.blocking;
        // Absolute floor: 1e-6 of the mean, for channels that are zero up to rounding.
        let floor = 1e-6 * mean_front.max_element();
        assert!(
            rel_close(pts[i].front, f, 3e-5, floor),
            "point {i}: front {} vs {f}",
            pts[i].front
        );
        assert!(
            rel_close(pts[i].back, b, 1e-5, floor),
            "point {i}: back {} vs {b}",
            pts[i].back
        );
        assert!(pts[i].p.distance(sp.p) < 1e-6);
        worst =
            worst.max(((pts[i].front - f).abs() / f.abs().max(Vec3::splat(floor))).max_element());
    }
    println!(
        "rest pose: worst relative front difference {worst:.2e} over {} points",
        pts.len()
    );
}

/// The cache is glued to the surface: a rigid motion with the lights moved along, and a uniform
/// scale by k with the attenuation scaled by 1/k, leave front unchanged to 4e-4 relative and back
/// to 1e-3. Front: the f32 rounding of moved positions (2e-7 units) shifts the fastest channel's
/// exp(-s r) (s = 131 per unit here) by 3e-5 per sample, and a sample on the domain's rim
/// (N.Nx = 0 to rounding) can flip in or out (measured worst: 1.2e-4); and a vertex at a
/// terminator (N.L = 0 to rounding) can flip its triangles between interpolated and evaluated
/// irradiance, which differ by the point light's direction's second-order change over a triangle
/// (measured worst with it: 2.6e-4, the scale 5.9e-5). Back: its reweighting carries the Jacobian |cos|/d^2 of hits a few thousandths of a
/// unit away (an ear's rim, where it meets the head), which turns the f32 rounding of rigidly
/// moved positions (2e-7 units) into a few 1e-4 (measured worst: 4.5e-4).
#[test]
fn front_and_back_are_glued_to_the_surface() {
    let mesh = shapes::bust();
    let scene = bust_scene();
    let (_, buf) = prepass(&mesh, &params(&scene, 16, 8, true));
    let base = evaluate(view(&buf), &scene, &mesh, IrradianceMode::Vertex);
    let mean = base.iter().map(|p| p.front + p.back).sum::<Vec3>() / base.len() as f32;
    let floor = 1e-5 * mean.max_element();

    // Rigid: rotate 30 degrees about y through the bounds' centre and translate.
    let d = Deformer::new(Deformation::Rigid, 1.0 / 3.0, &mesh);
    let moved = d.deform(&mesh);
    let rot = Quat::from_rotation_y(std::f32::consts::FRAC_PI_2 / 3.0);
    let mut moved_scene = scene.clone();
    for l in &mut moved_scene.lights {
        l.position = d.apply(Vec3::from(l.position)).into();
        l.direction = (rot * Vec3::from(l.direction)).into();
    }
    let rigid = evaluate(view(&buf), &moved_scene, &moved, IrradianceMode::Vertex);

    // Uniform scale by k = 3 about the origin, attenuation / 3 (mm_per_unit / 3).
    let k = 3.0;
    let mut scaled = mesh.clone();
    scaled.positions.iter_mut().for_each(|p| *p *= k);
    let mut scaled_scene = scene.clone();
    scaled_scene.mm_per_unit = Some(scene.mm_per_unit() / k);
    for l in &mut scaled_scene.lights {
        l.position = (Vec3::from(l.position) * k).into();
    }
    let big = evaluate(view(&buf), &scaled_scene, &scaled, IrradianceMode::Vertex);

    for (name, other) in [("rigid", &rigid), ("scale", &big)] {
        let mut worst = 0.0f32;
        for (a, b) in base.iter().zip(other.iter()) {
            assert!(
                rel_close(b.front, a.front, 4e-4, floor),
                "{name}: front {} vs {}",
                b.front,
                a.front
            );
            assert!(
                rel_close(b.back, a.back, 1e-3, floor),
                "{name}: back {} vs {}",
                b.back,
                a.back
            );
            worst = worst.max(
                ((b.front - a.front).abs() / a.front.abs().max(Vec3::splat(floor))).max_element(),
            );
        }
        println!("{name}: worst relative front change {worst:.2e}");
    }
}

/// A flat plane under uniform light: front = E times the kernel's mass within r_max.
#[test]
fn flat_plane_front_equals_e() {
    let mesh = shapes::plane(8.0, 32);
    let mut scene = Scene {
        mm_per_unit: Some(1.0),
        ambient: [0.1, 0.1, 0.1],
        ..Scene::default()
    };
    scene.material.attenuation = Some([2.0, 3.0, 5.0]);
    scene.material.back = false;
    scene.lights = vec![Light {
        kind: LightKind::Directional,
        direction: [0.0, 0.0, -1.0],
        intensity: 1.0,
        shadows: true,
        ..Light::default()
    }];
    let k = 256;
    let (_, buf) = prepass(&mesh, &params(&scene, k, 0, true));
    let pts = evaluate(view(&buf), &scene, &mesh, IrradianceMode::Vertex);
    let s = scene.attenuation_per_unit();
    let r_max = skin_core::kernel::kernel_radius(s);
    let e = 0.1 + 1.0;
    let want = Vec3::from_array(std::array::from_fn(|c| {
        e * skin_core::kernel::kernel_mass_within(r_max, s[c]) as f32
    }));
    let inner: Vec<&PointScatter> = pts
        .iter()
        .filter(|p| p.p.x.abs() < 8.0 - r_max && p.p.y.abs() < 8.0 - r_max)
        .collect();
    assert!(inner.len() > 50);
    let bound = 3.0 / (k as f32).sqrt();
    let mut mean = Vec3::ZERO;
    for p in &inner {
        assert!(
            rel_close(p.front, want, bound, 0.0),
            "front {} vs {want}",
            p.front
        );
        mean += p.front / inner.len() as f32;
    }
    println!(
        "plane: mean front {mean} vs {want} over {} points",
        inner.len()
    );
    assert!(rel_close(
        mean,
        want,
        bound / (inner.len() as f32).sqrt(),
        0.0
    ));
}

/// front across a straight shadow edge: a non-skin blocker over x < 0 shadows a plane lit from
/// straight above. The quadrature of R over the lit half-plane, for a point at signed distance d
/// from the edge, is F(d) = integral_0^r_max R(r) 2 acos(clamp(-d/r)) r dr. The profile (the mean of
/// the points at each d, K = 1024) matches F within 2% of the fully lit value, at |d| beyond the
/// shadow filter's width.
#[test]
fn shadow_edge_profile_matches_half_plane_quadrature() {
    let mut mesh = shapes::plane(6.0, 96);
    let mut blocker = shapes::plane(1.0, 1);
    for p in &mut blocker.positions {
        *p = Vec3::new((p.x - 1.0) * 4.0, p.y * 8.0, 1.0);
    }
    shapes::append_part(&mut mesh, &blocker, "blocker");
    mesh.primitives[1].is_skin = false;
    let mut scene = Scene {
        mm_per_unit: Some(1.0),
        ambient: [0.0, 0.0, 0.0],
        ..Scene::default()
    };
    scene.material.attenuation = Some([2.0, 3.0, 5.0]);
    scene.material.back = false;
    scene.lights = vec![Light {
        kind: LightKind::Directional,
        direction: [0.0, 0.0, -1.0],
        intensity: 1.0,
        shadows: true,
        ..Light::default()
    }];
    let k = 1024;
    let s = scene.attenuation_per_unit();
    let r_max = skin_core::kernel::kernel_radius(s);
    // Shading points: the plane's vertices in a strip across the edge, away from the plane's border.
    let layout = UvLayout::analyse(&mesh, 256);
    let pts: Vec<_> =
        skin_prepass::shading_points(&mesh, &layout, skin_core::cache::PointsKind::Vertices)
            .into_iter()
            .filter(|p| p.p.z == 0.0 && p.p.y.abs() <= 1.0 && p.p.x.abs() <= 1.5)
            .collect();
    let p = params(&scene, k, 0, true);
    let res = skin_prepass::run_points(&mesh, &layout, pts, &p, &|_| {});
    // A cache of just these points, shaded by the frame pass with E at every sample (the plane's
    // triangles are coarser than the shadow edge, so vertex irradiance would blur it).
    let buf = AlignedBuf::new(
        &skin_prepass::cache_contents(&mesh, &layout, &res, &p)
            .encode()
            .unwrap(),
    );
    let frame = evaluate(view(&buf), &scene, &mesh, IrradianceMode::Exact);
    let quad = |d: f32, sc: f32| -> f32 {
        let n = 4000;
        let h = r_max / n as f32;
        (0..n)
            .map(|i| {
                let r = (i as f32 + 0.5) * h;
                let ang = 2.0 * (-d / r).clamp(-1.0, 1.0).acos();
                sc * sc / (2.0 * std::f32::consts::PI) * (-sc * r).exp() * ang * r * h
            })
            .sum()
    };
    // The filter is 3 texels of a map spanning the mesh's bounding sphere.
    let (lo, hi) = mesh.bounds();
    let filter = 3.0 * (hi - lo).length() / skin_frame::lighting::DEFAULT_SHADOW_RES as f32;
    let mut columns: std::collections::BTreeMap<i32, (Vec3, u32)> = Default::default();
    for fp in &frame {
        if fp.p.x.abs() < 2.0 * filter {
            continue;
        }
        let e = columns
            .entry((fp.p.x * 1000.0).round() as i32)
            .or_insert((Vec3::ZERO, 0));
        e.0 += fp.front;
        e.1 += 1;
    }
    assert!(columns.len() > 20);
    let mut worst = 0.0f32;
    for (&x, &(sum, n)) in &columns {
        let d = x as f32 / 1000.0;
        let got = sum / n as f32;
        for c in 0..3 {
            let want = quad(d, s[c]);
            let err = (got[c] - want).abs();
            worst = worst.max(err);
            assert!(err <= 0.02, "d = {d} channel {c}: {} vs {want}", got[c]);
        }
    }
    println!(
        "shadow edge: worst |front - F| = {worst:.4} (of a lit value of 1) over {} columns",
        columns.len()
    );
}

/// A slab of thickness t lit from behind by a directional light: back at the top face is
/// E * E2(s t), with E the irradiance of the bottom face and E2(x) = integral_0^1 exp(-x/mu) dmu
/// (the exponential integral, i.e. the hemisphere's uniform-solid-angle mean of exp(-s t/cos)).
#[test]
fn slab_back_scatter_is_e_times_e2() {
    let t = 0.2_f32;
    let mesh = shapes::slab(20.0 * t, t, 24);
    let mut scene = Scene {
        mm_per_unit: Some(1.0),
        ambient: [0.0, 0.0, 0.0],
        ..Scene::default()
    };
    scene.material.attenuation = Some([0.5 / t, 1.0 / t, 2.0 / t]);
    scene.material.front = false;
    scene.lights = vec![Light {
        kind: LightKind::Directional,
        direction: [0.0, 0.0, 1.0],
        intensity: 1.0,
        shadows: false,
        ..Light::default()
    }];
    let m = 1024;
    let (_, buf) = prepass(&mesh, &params(&scene, 1, m, true));
    let pts = evaluate(view(&buf), &scene, &mesh, IrradianceMode::Vertex);
    let e2 = |x: f32| -> f32 {
        let n = 20000;
        let h = 1.0 / n as f32;
        (0..n)
            .map(|i| (-x / ((i as f32 + 0.5) * h)).exp() * h)
            .sum()
    };
    let top: Vec<&PointScatter> = pts
        .iter()
        .filter(|p| (p.p.z - t).abs() < 1e-6 && p.p.x.abs() <= 5.0 * t && p.p.y.abs() <= 5.0 * t)
        .collect();
    assert!(top.len() >= 9, "{}", top.len());
    let mean = top.iter().map(|p| p.back).sum::<Vec3>() / top.len() as f32;
    let s = scene.attenuation_per_unit();
    for c in 0..3 {
        let want = e2(s[c] * t);
        println!("slab s t = {}: back {} vs E2 {want}", s[c] * t, mean[c]);
        assert!(
            ((mean[c] - want) / want).abs() < 0.02,
            "channel {c}: {} vs {want}",
            mean[c]
        );
    }
}

/// The cache's weights follow the frame's own area: a plane stretched non-uniformly
/// (x' = 1.5 x + 0.1 x^2, y' = 1.3 y: dA'/dA from 1.3 to 2.2 across the kernel) still gives
/// front = E times the kernel's mass, from the rest cache as from a pre-pass traced on the
/// stretched plane. Without the dA'/dUV factor it would be about half. Every direction is
/// stretched (factor >= 1), so the rest samples cover the frame's whole domain. Tolerance: three
/// standard errors of the mean over the points at K = 256, for a per-probe relative deviation up
/// to 1.5 (the stretched density no longer matches the kernel exactly).
#[test]
fn non_uniform_stretch_is_weighted_by_the_frames_area() {
    let rest = shapes::plane(4.0, 64);
    let mut scene = Scene {
        mm_per_unit: Some(1.0),
        ambient: [1.0, 1.0, 1.0],
        ..Scene::default()
    };
    scene.material.attenuation = Some([4.0, 6.0, 8.0]);
    scene.material.kd = 0.0;
    scene.material.back = false;
    scene.lights = vec![Light {
        intensity: 0.0,
        shadows: false,
        ..Light::default()
    }];
    let mut stretched = rest.clone();
    for p in &mut stretched.positions {
        *p = Vec3::new(1.5 * p.x + 0.1 * p.x * p.x, 1.3 * p.y, 0.0);
    }
    stretched.compute_tangents();
    let k = 256;
    let (_, rest_buf) = prepass(&rest, &params(&scene, k, 0, true));
    let (_, traced_buf) = prepass(&stretched, &params(&scene, k, 0, true));
    let cached = evaluate(view(&rest_buf), &scene, &stretched, IrradianceMode::Vertex);
    let traced = evaluate(
        view(&traced_buf),
        &scene,
        &stretched,
        IrradianceMode::Vertex,
    );
    let s = scene.attenuation_per_unit();
    let r_max = skin_core::kernel::kernel_radius(s);
    let want = Vec3::from_array(std::array::from_fn(|c| {
        skin_core::kernel::kernel_mass_within(r_max, s[c]) as f32
    }));
    let mean_inner = |pts: &[PointScatter]| {
        let inner: Vec<&PointScatter> = pts
            .iter()
            .filter(|p| p.p.x.abs() < 0.5 && p.p.y.abs() < 0.5)
            .collect();
        let n = inner.len();
        (inner.iter().map(|p| p.front).sum::<Vec3>() / n as f32, n)
    };
    let (mc, nc) = mean_inner(&cached);
    let (mt, nt) = mean_inner(&traced);
    println!("stretch: cached {mc} over {nc} points, traced {mt} over {nt}, want {want}");
    assert!(nc >= 16 && nt >= 16);
    let tol = |n: usize| 3.0 * 1.5 / ((k as usize * n) as f32).sqrt();
    assert!(rel_close(mc, want, tol(nc), 0.0), "cached {mc} vs {want}");
    assert!(rel_close(mt, want, tol(nt), 0.0), "traced {mt} vs {want}");
}
