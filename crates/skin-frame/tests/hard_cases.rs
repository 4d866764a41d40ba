//! Numerical hard cases, pre-pass through frame: every output finite (never NaN or Inf), and
//! correct within the tolerance each test states.

use glam::{Vec2, Vec3};
use skin_core::cache::{AlignedBuf, CacheView};
use skin_core::mesh::{GltfExtras, Mesh};
use skin_core::scene::{Light, LightKind, Scene};
use skin_core::uv::UvLayout;
use skin_fixtures::shapes;
use skin_frame::resolve::Resolution;
use skin_frame::scatter::{IrradianceMode, PointScatter};
use skin_frame::{FrameSettings, Renderer};
use skin_prepass::sampler::{Counters, FrontSampler};
use skin_prepass::{PointsKind, PrepassParams, ShadingPoint};
use std::path::Path;

struct Cache {
    buf: AlignedBuf,
    counters: Counters,
}

impl Cache {
    fn view(&self) -> CacheView<'_> {
        self.buf.view(Path::new("hard.skc")).unwrap()
    }
}

/// A scene lit only by ambient light of 1: E = 1 everywhere, so front is the kernel's integral.
pub(crate) fn uniform_scene(s: [f32; 3]) -> Scene {
    let mut sc = Scene {
        mm_per_unit: Some(1.0),
        ambient: [1.0, 1.0, 1.0],
        ..Scene::default()
    };
    sc.material.attenuation = Some(s);
    sc.material.kd = 0.0;
    sc.material.back = false;
    sc.lights = vec![Light {
        intensity: 0.0,
        shadows: false,
        ..Light::default()
    }];
    sc
}

fn cache_for(
    mesh: &Mesh,
    scene: &Scene,
    k: u32,
    m: u32,
    points: Option<Vec<ShadingPoint>>,
    quantised: bool,
) -> Cache {
    let sampler = PrepassParams::from_scene(scene).sampler;
    cache_with(mesh, scene, k, m, points, quantised, sampler)
}

/// [`cache_for`] with a given front sampler.
fn cache_with(
    mesh: &Mesh,
    scene: &Scene,
    k: u32,
    m: u32,
    points: Option<Vec<ShadingPoint>>,
    quantised: bool,
    sampler: FrontSampler,
) -> Cache {
    let layout = UvLayout::analyse(mesh, 512);
    let p = PrepassParams {
        front_probes: k.max(1),
        back_rays: m.max(1),
        quantised,
        seed: 5,
        sampler,
        ..PrepassParams::from_scene(scene)
    };
    let pts =
        points.unwrap_or_else(|| skin_prepass::shading_points(mesh, &layout, PointsKind::Vertices));
    let res = skin_prepass::run_points(mesh, &layout, pts, &p, &|_| {});
    let bytes = skin_prepass::cache_contents(mesh, &layout, &res, &p)
        .encode()
        .unwrap();
    Cache {
        buf: AlignedBuf::new(&bytes),
        counters: res.counters,
    }
}

fn shade(cache: &Cache, scene: &Scene, mesh: &Mesh, mode: IrradianceMode) -> Vec<PointScatter> {
    let mut r = Renderer::new(
        cache.view(),
        Path::new("hard.skc"),
        scene.clone(),
        FrameSettings {
            irradiance: mode,
            ..FrameSettings::default()
        },
    )
    .unwrap();
    let f = r
        .evaluate(
            mesh,
            &GltfExtras::default(),
            "hard",
            skin_frame::Wants::PointsAndImage,
            Default::default(),
        )
        .expect("the frame evaluates");
    let img = f.image.unwrap();
    assert!(img.pixels.iter().all(|p| p.is_finite()), "non-finite pixel");
    for p in &f.points {
        assert!(
            p.front.is_finite() && p.back.is_finite() && p.p.is_finite(),
            "non-finite point {p:?}"
        );
        assert!(
            p.front.min_element() >= 0.0 && p.back.min_element() >= 0.0,
            "negative light {p:?}"
        );
    }
    f.points
}

fn points_where(mesh: &Mesh, f: impl Fn(&ShadingPoint) -> bool) -> Vec<ShadingPoint> {
    let layout = UvLayout::analyse(mesh, 256);
    skin_prepass::shading_points(mesh, &layout, PointsKind::Vertices)
        .into_iter()
        .filter(|p| f(p))
        .collect()
}

fn mass(s: f32, r_max: f32) -> f32 {
    skin_core::kernel::kernel_mass_within(r_max, s) as f32
}

fn e2(x: f64) -> f64 {
    let n = 40000;
    let h = 1.0 / n as f64;
    (0..n)
        .map(|i| (-x / ((i as f64 + 0.5) * h)).exp() * h)
        .sum()
}

/// Slabs with s t from 0.01 (far thinner than 1/s) to 30 (far thicker), lit from behind:
/// back = E * E2(s t) within 2% (1024 stratified cone rays; the slab is 400 t wide so rays that
/// miss the bottom face lose under 0.5% at s t = 0.01).
#[test]
fn slabs_thin_and_thick_match_e2() {
    let t = 0.05_f32;
    let mesh = shapes::slab(200.0 * t, t, 8);
    for st in [0.01_f32, 0.1, 10.0, 30.0] {
        let mut scene = Scene {
            mm_per_unit: Some(1.0),
            ambient: [0.0; 3],
            ..Scene::default()
        };
        scene.material.attenuation = Some([st / t; 3]);
        scene.material.front = false;
        scene.lights = vec![Light {
            kind: LightKind::Directional,
            direction: [0.0, 0.0, 1.0],
            intensity: 1.0,
            shadows: false,
            ..Light::default()
        }];
        let pts = points_where(&mesh, |p| {
            (p.p.z - t).abs() < 1e-6 && p.p.x.abs() < 3.0 && p.p.y.abs() < 3.0
        });
        let c = cache_for(&mesh, &scene, 1, 1024, Some(pts), true);
        let out = shade(&c, &scene, &mesh, IrradianceMode::Vertex);
        let mean = out.iter().map(|p| p.back.x as f64).sum::<f64>() / out.len() as f64;
        let want = e2((st) as f64);
        println!("slab s t = {st}: back {mean:.6e} vs E2 {want:.6e}");
        assert!(
            ((mean - want) / want).abs() < 0.02,
            "s t = {st}: {mean} vs {want}"
        );
    }
}

/// Spheres with s rho from 0.5 (kernel far wider than the sphere) to 200 (kernel a few facets
/// wide): the mean front over 64 points within 2% of the quadrature at K = 256.
#[test]
fn spheres_from_wide_to_narrow_kernels() {
    let mesh = shapes::uv_sphere(1.0, 256, 128);
    let all = points_where(&mesh, |p| p.n.y.abs() < 0.9);
    let pts: Vec<ShadingPoint> = all
        .iter()
        .copied()
        .step_by(all.len() / 64)
        .take(64)
        .collect();
    for sr in [0.5_f32, 2.0, 20.0, 200.0] {
        let scene = uniform_scene([sr; 3]);
        let c = cache_for(&mesh, &scene, 256, 1, Some(pts.clone()), true);
        let out = shade(&c, &scene, &mesh, IrradianceMode::Vertex);
        let mean = out.iter().map(|p| p.front.x as f64).sum::<f64>() / out.len() as f64;
        let want = shapes::sphere_front_reference(
            1.0,
            sr as f64,
            skin_core::kernel::kernel_radius(Vec3::splat(sr)) as f64,
        );
        println!("sphere s rho = {sr}: {mean:.5} vs {want:.5}");
        assert!(
            ((mean - want) / want).abs() < 0.02,
            "s rho = {sr}: {mean} vs {want}"
        );
    }
}

/// front(P) inside a unit sphere (the bowl) under E = 1, one channel: by symmetry the same at
/// every P. x at angle t from P (seen from the centre) has |P - x| = 2 sin(t/2), N.Nx = cos t
/// (both normals inward), N.L = -sin(t/2) (L from x to P points out of the bowl at P), and
/// dA = 2 pi sin t dt; the domain is t < pi/2. Simpson's rule on 20k intervals.
fn bowl_front_reference(s: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let n = 20_000;
    let h = FRAC_PI_2 / n as f64;
    let f = |t: f64| {
        let d = 2.0 * (t / 2.0).sin();
        let ca = (1.0 - (1.0 - t.cos()) * (1.0 + (t / 2.0).sin()) / 2.0).clamp(0.0, 1.0);
        s * s / (2.0 * PI) * (-s * d).exp() * ca * 2.0 * PI * t.sin()
    };
    let mut sum = f(0.0) + f(FRAC_PI_2);
    for i in 1..n {
        sum += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    sum * h / 3.0
}

/// front(P) at a point `p` of the floor [-2, 2]^2 of the inner corner, one channel, E = 1: the
/// wall (x = -2) faces along +x, so N.Nx = 0 there and it is outside the domain; what remains is
/// the floor's share of the kernel, (1/2 pi) * integral over the angle of F(s min(r_max, r_b)),
/// with r_b the distance from p to the floor's edge along that angle (F the radial mass).
fn corner_front_reference(p: Vec2, s: f32, r_max: f32) -> f64 {
    let n = 20_000;
    let mut sum = 0.0;
    for i in 0..n {
        let phi = (i as f64 + 0.5) / n as f64 * std::f64::consts::TAU;
        let d = glam::DVec2::new(phi.cos(), phi.sin());
        let p = p.as_dvec2();
        let mut rb = f64::INFINITY;
        for (pc, dc) in [(p.x, d.x), (p.y, d.y)] {
            if dc > 0.0 {
                rb = rb.min((2.0 - pc) / dc);
            } else if dc < 0.0 {
                rb = rb.min((-2.0 - pc) / dc);
            }
        }
        sum += skin_core::kernel::kernel_mass_within(rb.min(r_max as f64) as f32, s);
    }
    sum / n as f64
}

/// A bowl (the inside of a sphere) and an inner corner (a floor meeting a wall) under uniform
/// light: front equals the quadrature of its definition over that surface, from below as well as
/// above, and both stay under the flat plane's value (concave attenuation and the lost domain
/// only ever remove light). Tolerance: 3 standard errors of the mean over n independent points
/// at K = 256 (relative deviation at most 1 per probe), 3/sqrt(256 n), plus 0.5% for the
/// facets of the tessellation.
#[test]
fn concave_bowl_and_inner_corner_match_their_quadrature() {
    let s = 3.0_f32;
    let scene = uniform_scene([s; 3]);
    let r_max = skin_core::kernel::kernel_radius(Vec3::splat(s));
    let flat = mass(s, r_max);
    let tol = |n: usize| 3.0 / (256.0 * n as f32).sqrt() + 0.005;
    // Bowl: a sphere of radius 1 seen from inside (normals and winding flipped), points near
    // its bottom.
    let mut bowl = shapes::uv_sphere(1.0, 128, 64);
    bowl.normals.iter_mut().for_each(|n| *n = -*n);
    bowl.triangles.iter_mut().for_each(|t| t.swap(1, 2));
    bowl.compute_tangents();
    let pts = points_where(&bowl, |p| p.p.y < -0.8 && p.p.y > -0.99);
    let c = cache_for(&bowl, &scene, 256, 1, Some(pts), true);
    let out = shade(&c, &scene, &bowl, IrradianceMode::Vertex);
    let mean = out.iter().map(|p| p.front.x).sum::<f32>() / out.len() as f32;
    let want = bowl_front_reference(s as f64) as f32;
    println!(
        "bowl: mean front {mean:.4}, quadrature {want:.4}, flat {flat:.4}, over {} points",
        out.len()
    );
    assert!(out.len() >= 16);
    assert!(
        want < flat,
        "the bowl's quadrature {want} is not below the plane's {flat}"
    );
    assert!(
        (mean - want).abs() <= tol(out.len()) * want,
        "bowl: {mean} vs quadrature {want}"
    );
    // Inner corner: a floor and a wall meeting at x = -2.
    let mut corner = shapes::plane(2.0, 32);
    let mut wall = shapes::plane(2.0, 32);
    for (p, n) in wall.positions.iter_mut().zip(wall.normals.iter_mut()) {
        *p = Vec3::new(-2.0, p.y, p.x + 2.0);
        *n = Vec3::X;
    }
    wall.triangles.iter_mut().for_each(|t| t.swap(1, 2));
    for uv in &mut wall.uvs {
        *uv = *uv * 0.5 + Vec2::new(0.5, 0.0);
    }
    for uv in &mut corner.uvs {
        *uv *= 0.5;
    }
    wall.compute_tangents();
    shapes::append_part(&mut corner, &wall, "wall");
    let pts = points_where(&corner, |p| {
        p.p.z == 0.0 && p.p.x < -1.6 && p.p.y.abs() < 0.5
    });
    let want: f64 = pts
        .iter()
        .map(|p| corner_front_reference(p.p.truncate(), s, r_max))
        .sum::<f64>()
        / pts.len() as f64;
    let want = want as f32;
    let c = cache_for(&corner, &scene, 256, 1, Some(pts), true);
    let out = shade(&c, &scene, &corner, IrradianceMode::Vertex);
    let mean = out.iter().map(|p| p.front.x).sum::<f32>() / out.len() as f32;
    println!(
        "corner: mean front {mean:.4}, quadrature {want:.4}, flat {flat:.4} over {} points",
        out.len()
    );
    assert!(out.len() >= 16);
    assert!(want < flat);
    assert!(
        (mean - want).abs() <= tol(out.len()) * want,
        "corner: {mean} vs quadrature {want}"
    );
}

/// Grazing light (N.L from 0.2 down to 0 and below) on a plane, with shadows: E never exceeds the
/// unshadowed Lambert value, stays finite, and down to N.L = 0.01 the shadow map adds no acne
/// (within 5% of unshadowed; the slope-scaled bias's job).
#[test]
fn grazing_lights_are_finite_and_acne_free() {
    let mesh = shapes::plane(4.0, 16);
    for cos in [0.2_f32, 0.01, 1e-4, 0.0, -0.01] {
        let sin = (1.0 - cos * cos).sqrt();
        let dir = [-sin, 0.0, -cos];
        let mut scene = uniform_scene([2.0; 3]);
        scene.ambient = [0.0; 3];
        scene.material.kd = 1.0;
        scene.lights = vec![Light {
            kind: LightKind::Directional,
            direction: dir,
            intensity: 1.0,
            shadows: true,
            ..Light::default()
        }];
        let pts = points_where(&mesh, |p| p.p.x.abs() < 0.5 && p.p.y.abs() < 0.5);
        let c = cache_for(&mesh, &scene, 64, 1, Some(pts), true);
        let out = shade(&c, &scene, &mesh, IrradianceMode::Exact);
        let unshadowed =
            cos.max(0.0) * mass(2.0, skin_core::kernel::kernel_radius(Vec3::splat(2.0)));
        let mean = out.iter().map(|p| p.front.x).sum::<f32>() / out.len() as f32;
        println!("grazing N.L = {cos}: front {mean:.6} (unshadowed {unshadowed:.6})");
        assert!(mean <= unshadowed * 1.05 + 1e-7);
        if cos >= 0.01 {
            assert!(mean >= 0.95 * unshadowed, "acne at N.L = {cos}");
        }
    }
}

/// Zero-area and flipped UV triangles inside the kernel: the MIS sampler's hits on them are
/// counted, the area sampler never draws there (they are outside the domain, as for the mass),
/// none is unresolved, everything stays finite and front stays within [0, E].
#[test]
fn zero_area_and_flipped_uv_triangles() {
    let mut mesh = shapes::plane(4.0, 16);
    // Collapse the UVs of two vertices near the middle onto a neighbour (zero-area triangles) and
    // swap the UVs of another pair (flipped triangles).
    let id = |i: usize, j: usize| j * 17 + i;
    let a = mesh.uvs[id(8, 8)];
    mesh.uvs[id(9, 8)] = a;
    let (b, c) = (mesh.uvs[id(6, 6)], mesh.uvs[id(7, 6)]);
    mesh.uvs[id(6, 6)] = c;
    mesh.uvs[id(7, 6)] = b;
    mesh.compute_tangents();
    let layout = UvLayout::analyse(&mesh, 256);
    assert!(
        layout.stats.zero_area_triangles > 0 && layout.stats.flipped_triangles > 0,
        "{:?}",
        layout.stats
    );
    let scene = uniform_scene([2.0; 3]);
    for sampler in [FrontSampler::Mis, FrontSampler::Area] {
        let c = cache_with(&mesh, &scene, 64, 1, None, true, sampler);
        match sampler {
            FrontSampler::Area => {
                assert_eq!(c.counters.degenerate_uv, 0);
                assert!(c.counters.front_kept > 0);
            }
            _ => assert!(c.counters.degenerate_uv > 0),
        }
        // On a renumbered copy every sample is looked up by uv: none may be lost.
        let renumbered = skin_fixtures::subdivide::shuffle_vertices(&mesh, 11);
        let r = Resolution::new(&c.view(), &renumbered, Path::new("c"), Path::new("m")).unwrap();
        assert_eq!(r.stats.unresolved, 0, "{sampler:?}");
        let out = shade(&c, &scene, &mesh, IrradianceMode::Vertex);
        assert!(
            out.iter()
                .all(|p| p.front.x.is_finite() && p.front.x <= 1.5),
            "{sampler:?}"
        );
    }
}

/// The UV sphere's seam (u = 0 = 1) and poles inside the kernel: points on the seam and at the
/// poles agree with the sphere's quadrature within 3% (mean over the points, K = 256).
#[test]
fn seams_and_poles_of_a_uv_sphere() {
    let mesh = shapes::uv_sphere(1.0, 128, 64);
    let sr = 4.0;
    let scene = uniform_scene([sr; 3]);
    let want = shapes::sphere_front_reference(
        1.0,
        sr as f64,
        skin_core::kernel::kernel_radius(Vec3::splat(sr)) as f64,
    );
    let seam = points_where(&mesh, |p| {
        (p.uv.x == 0.0 || p.uv.x == 1.0) && p.n.y.abs() < 0.9
    });
    let poles = points_where(&mesh, |p| p.n.y.abs() > 0.999);
    for (name, pts) in [("seam", seam), ("poles", poles)] {
        assert!(pts.len() >= 16, "{name}: {}", pts.len());
        let c = cache_for(&mesh, &scene, 256, 1, Some(pts), true);
        let out = shade(&c, &scene, &mesh, IrradianceMode::Vertex);
        let mean = out.iter().map(|p| p.front.x as f64).sum::<f64>() / out.len() as f64;
        println!("{name}: {mean:.5} vs {want:.5} over {} points", out.len());
        assert!(
            ((mean - want) / want).abs() < 0.03,
            "{name}: {mean} vs {want}"
        );
    }
}

/// Mirrored UVs (the bust's ears share one UV region): every cached sample resolves to the very
/// triangle its probe hit, never to the other ear (full-precision records, rest mesh).
#[test]
fn mirrored_uvs_resolve_to_the_right_half() {
    let mesh = shapes::bust();
    let scene = Scene {
        mm_per_unit: Some(90.0),
        ..Scene::default()
    };
    let layout = UvLayout::analyse(&mesh, 512);
    let ear_tris = |t: u32| {
        mesh.primitives[mesh.tri_primitive[t as usize] as usize]
            .material_name
            .starts_with("ear")
    };
    let pts: Vec<ShadingPoint> = skin_prepass::shading_points(&mesh, &layout, PointsKind::Vertices)
        .into_iter()
        .filter(|p| ear_tris(p.tri))
        .collect();
    let p = PrepassParams {
        front_probes: 16,
        back_rays: 8,
        quantised: false,
        ..PrepassParams::from_scene(&scene)
    };
    let res = skin_prepass::run_points(&mesh, &layout, pts, &p, &|_| {});
    let bytes = skin_prepass::cache_contents(&mesh, &layout, &res, &p)
        .encode()
        .unwrap();
    let buf = AlignedBuf::new(&bytes);
    let view = buf.view(Path::new("x")).unwrap();
    // A renumbered copy forces every sample through its (u,v): the two ears share their uvs,
    // so only the chart keeps a sample on its own ear.
    let frame = skin_fixtures::subdivide::shuffle_vertices(&mesh, 5);
    let r = Resolution::new(&view, &frame, Path::new("x"), Path::new("m")).unwrap();
    assert_eq!(r.addressing, skin_frame::resolve::Addressing::ByUv);
    let mut ear_samples = 0;
    for (i, h) in res.front.iter().enumerate() {
        let rr = skin_frame::resolve::Resolved {
            tri: r.front.tri[i],
            b1: r.front.bary[i][0],
            b2: r.front.bary[i][1],
        };
        assert!(rr.is_resolved(), "sample {i} unresolved");
        let got = frame.point_at(rr.tri as usize, rr.bary());
        let want = mesh.point_at(h.tri as usize, h.bary);
        assert_eq!(
            got.x.signum(),
            want.x.signum(),
            "sample {i} resolved to the other side"
        );
        if ear_tris(h.tri) {
            assert!(got.distance(want) < 1e-5, "ear sample {i}: {got} vs {want}");
            ear_samples += 1;
        }
    }
    assert!(ear_samples > 1000, "{ear_samples}");
}

/// Far from the origin (1e4 units) and tiny (1e-3 units, s scaled up 1e3): a plane still gives
/// front = E within 3/sqrt(K) per point.
#[test]
fn far_and_tiny_meshes() {
    for (offset, scale) in [(Vec3::new(1e4, -1e4, 1e4), 1.0_f32), (Vec3::ZERO, 1e-3)] {
        let mut mesh = shapes::plane(30.0, 24);
        mesh.positions
            .iter_mut()
            .for_each(|p| *p = *p * scale + offset);
        let s = 1.0 / scale;
        let scene = uniform_scene([s, 2.0 * s, 3.0 * s]);
        let pts = points_where(&mesh, |p| {
            ((p.p - offset) / scale).abs().max_element() < 10.0
        });
        let k = 64;
        let c = cache_for(&mesh, &scene, k, 1, Some(pts), true);
        let out = shade(&c, &scene, &mesh, IrradianceMode::Vertex);
        let r_max = skin_core::kernel::kernel_radius(Vec3::new(s, 2.0 * s, 3.0 * s));
        let want = mass(s, r_max);
        for p in &out {
            assert!(
                ((p.front.x - want) / want).abs() <= 3.0 / (k as f32).sqrt(),
                "offset {offset} scale {scale}: {}",
                p.front.x
            );
        }
    }
}

/// s so large that exp(-s r) underflows for all but the nearest samples, and so small that the
/// kernel is far wider than the mesh: finite, non-negative, and within the physical bound E = 1
/// plus 4 sigma at K = 64 (MIS relative sigma <= 1 with a third of the probes per channel; a
/// channel's share is at least 1/6, `CHANNEL_SHARE_MIN`, so sqrt(2): 1 + 4 sqrt(2) / 8 = 1.71).
/// A kernel of 1/s = 1e-6 units is narrower than a 16-bit uv step on this 2-unit plane (1.5e-5
/// units), so the pre-pass's precision check must refuse quantised records for it; with them
/// front reaches 19 here.
#[test]
fn extreme_attenuation() {
    let mesh = shapes::plane(1.0, 16);
    let layout = UvLayout::analyse(&mesh, 256);
    for s in [[1.0_f32, 1e3, 1e6], [1e-3, 1e-3, 1e-3]] {
        let scene = uniform_scene(s);
        let safe = skin_prepass::quantisation_safe(&mesh, &layout, Vec3::from(s));
        assert_eq!(safe, s[2] < 1.0, "{s:?}");
        let c = cache_for(&mesh, &scene, 64, 1, None, safe);
        let out = shade(&c, &scene, &mesh, IrradianceMode::Vertex);
        let max = out
            .iter()
            .map(|p| p.front.max_element())
            .fold(0.0f32, f32::max);
        println!("s = {s:?}: max front {max}");
        assert!(max <= 1.0 + 4.0 * 2f32.sqrt() / 8.0, "{s:?}: {max}");
    }
}

/// A deformation that stretches one triangle 20 times and collapses another to a point: the
/// frame stays finite and every sample resolves (resolution depends on uvs only).
#[test]
fn stretched_and_collapsed_triangles() {
    let mesh = shapes::plane(2.0, 8);
    let scene = uniform_scene([3.0; 3]);
    let c = cache_for(&mesh, &scene, 32, 1, None, true);
    let mut frame = mesh.clone();
    // Stretch: pull one interior vertex far out of the plane (its triangles grow ~20x).
    let v = 4 * 9 + 4;
    frame.positions[v] += Vec3::new(0.0, 0.0, 5.0);
    // Collapse: move the three corners of triangle 0 onto one point.
    let [a, b, cc] = frame.triangles[0];
    let p = frame.positions[a as usize];
    frame.positions[b as usize] = p;
    frame.positions[cc as usize] = p;
    frame.repair_normals(false);
    frame.compute_tangents();
    let r = Resolution::new(&c.view(), &frame, Path::new("c"), Path::new("m")).unwrap();
    assert_eq!(r.stats.unresolved, 0);
    let out = shade(&c, &scene, &frame, IrradianceMode::Vertex);
    assert!(!out.is_empty());
}

/// A single triangle, and a non-manifold fin (three triangles on one edge): both run end to end.
#[test]
fn single_triangle_and_non_manifold() {
    let tri = shapes::mesh_from_parts(
        vec![Vec3::ZERO, Vec3::X, Vec3::Y],
        vec![Vec2::ZERO, Vec2::X, Vec2::Y],
        None,
        vec![[0, 1, 2]],
    );
    let fin = shapes::mesh_from_parts(
        vec![Vec3::ZERO, Vec3::Y, Vec3::X, Vec3::Z, Vec3::NEG_X],
        vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(0.0, 0.3),
            Vec2::new(0.3, 0.0),
            Vec2::new(0.5, 0.0),
            Vec2::new(0.9, 0.0),
        ],
        None,
        vec![[0, 2, 1], [0, 1, 3], [0, 1, 4]],
    );
    let scene = uniform_scene([5.0; 3]);
    for m in [tri, fin] {
        let mut sc = scene.clone();
        sc.material.back = true;
        let c = cache_for(&m, &sc, 32, 16, None, true);
        let out = shade(&c, &sc, &m, IrradianceMode::Exact);
        assert_eq!(out.len(), m.positions.len());
    }
}
