//! The cache keyed by (u,v): frame meshes with other triangles than the rest pose's (subdivided,
//! renumbered), charts that moved, back scatter that follows a bend, front scatter whose domain a
//! pose grows, mirrored halves that never mix.

use glam::{Quat, Vec2, Vec3};
use skin_core::cache::{AlignedBuf, CacheView};
use skin_core::mesh::{GltfExtras, Mesh};
use skin_core::scene::{Light, LightKind, Scene};
use skin_core::uv::UvLayout;
use skin_fixtures::deform::{Deformation, Deformer};
use skin_fixtures::shapes;
use skin_fixtures::subdivide;
use skin_frame::resolve::Addressing;
use skin_frame::scatter::{IrradianceMode, PointScatter};
use skin_frame::shade::Image;
use skin_frame::{FrameSettings, Renderer};
use skin_prepass::PrepassParams;
use std::path::Path;

fn cache(mesh: &Mesh, scene: &Scene, k: u32, m: u32, seed: u64) -> AlignedBuf {
    cache_with(mesh, scene, k, m, seed, true)
}

/// `normalised`: with the ratio estimator's NORM (the default), or plain.
fn cache_with(
    mesh: &Mesh,
    scene: &Scene,
    k: u32,
    m: u32,
    seed: u64,
    normalised: bool,
) -> AlignedBuf {
    let layout = UvLayout::analyse(mesh, 256);
    let mut p = PrepassParams {
        front_probes: k,
        back_rays: m,
        seed,
        ..PrepassParams::from_scene(scene)
    };
    if !normalised {
        p.norm_front = skin_prepass::FrontNorm::Off;
    }
    let r = skin_prepass::run(mesh, &layout, &p, &|_| {});
    AlignedBuf::new(
        &skin_prepass::cache_contents(mesh, &layout, &r, &p)
            .encode()
            .unwrap(),
    )
}

fn view(b: &AlignedBuf) -> CacheView<'_> {
    b.view(Path::new("t.skc")).unwrap()
}

/// The demo's scene file (fixtures/demo-scene.toml).
fn demo_scene() -> Scene {
    Scene::from_toml(
        include_str!("../../../fixtures/demo-scene.toml"),
        Path::new("demo"),
    )
    .unwrap()
}

/// A renderer of the cache in `buf`.
fn renderer<'a>(buf: &'a AlignedBuf, scene: &Scene, settings: FrameSettings) -> Renderer<'a> {
    Renderer::new(view(buf), Path::new("t.skc"), scene.clone(), settings).unwrap()
}

struct Shaded {
    points: Vec<PointScatter>,
    image: Image,
    addressing: Addressing,
}

fn shade(buf: &AlignedBuf, scene: &Scene, mesh: &Mesh, mode: IrradianceMode) -> Shaded {
    let mut r = renderer(
        buf,
        scene,
        FrameSettings {
            irradiance: mode,
            ..FrameSettings::default()
        },
    );
    let f = r
        .evaluate(
            mesh,
            &GltfExtras::default(),
            "t",
            skin_frame::Wants::PointsAndImage,
            Default::default(),
        )
        .unwrap();
    assert_eq!(f.report.unresolved_samples, 0, "unresolved samples");
    Shaded {
        points: f.points,
        image: f.image.unwrap(),
        addressing: r.resolution().unwrap().addressing,
    }
}

fn rel_rmse(a: &[Vec3], b: &[Vec3]) -> f64 {
    let (mut se, mut sum) = (0.0f64, 0.0f64);
    for (x, y) in a.iter().zip(b) {
        se += (*x - *y).as_dvec3().length_squared();
        sum += y.as_dvec3().element_sum();
    }
    let n = (a.len() * 3) as f64;
    (se / n).sqrt() / (sum / n)
}

fn head_scene(size: u32) -> Scene {
    let mut s = Scene::from_toml(
        "mm_per_unit = 18.0\n[[lights]]\nkind = \"directional\"\ndirection = [-1.0, -0.3, -0.5]\n[[lights]]\nkind = \"point\"\nposition = [0.0, 3.0, -12.0]\nintensity = 0.8\n[camera]\nposition = [0.0, 1.0, 22.0]\ntarget = [0.0, 0.5, 0.0]\n",
        Path::new("head"),
    )
    .unwrap();
    if let Some(c) = s.camera.as_mut() {
        c.width = size;
        c.height = size;
    }
    s
}

/// LeePerrySmith subdivided once (linearly: the same surface) with its vertices and triangles
/// shuffled is accepted for the rest cache (K = 64), addressed by uv; front at the cached points
/// (the rest vertices, which the subdivided mesh still has) equals the rest mesh's within 1%
/// relative RMSE over the points, and the 256 x 256 image is within 2% relative RMSE of the rest
/// mesh's. (They are not identical: the finer mesh's shading normals at its new vertices are
/// normalised means, so N, Ca and E at a sample differ slightly, and E is interpolated from more
/// vertices. Measured with exact irradiance the front difference is 0.26%.)
#[test]
fn lee_perry_smith_subdivided_and_renumbered_shades_like_the_rest_mesh() {
    let Some(head) = skin_fixtures::shared::fixture("LeePerrySmith/LeePerrySmith.glb") else {
        return;
    };
    let scene = head_scene(256);
    let (rest, _) = skin_core::mesh::load_gltf(&head, &scene.skin).unwrap();
    let buf = cache(&rest, &scene, 64, 32, 1);
    let sub = subdivide::shuffle_vertices(&subdivide::linear(&rest), 9);
    let a = shade(&buf, &scene, &rest, IrradianceMode::Vertex);
    let b = shade(&buf, &scene, &sub, IrradianceMode::Vertex);
    assert_eq!(a.addressing, Addressing::SameTopology);
    assert_eq!(b.addressing, Addressing::ByUv);
    let front = rel_rmse(
        &b.points.iter().map(|p| p.front).collect::<Vec<_>>(),
        &a.points.iter().map(|p| p.front).collect::<Vec<_>>(),
    );
    let mean = a.points.iter().map(|p| p.front).sum::<Vec3>() / a.points.len() as f32;
    let mut rel: Vec<f32> = a
        .points
        .iter()
        .zip(&b.points)
        .map(|(x, y)| ((x.front - y.front).abs() / (x.front.abs() + mean * 0.01)).max_element())
        .collect();
    rel.sort_by(|x, y| x.total_cmp(y));
    let p99 = rel[rel.len() * 99 / 100];
    let p999 = rel[rel.len() * 999 / 1000];
    let img = rel_rmse(&b.image.pixels, &a.image.pixels);
    println!(
        "subdivided + renumbered: front rel RMSE {front:.4} (per point: p99 {p99:.2e}, p99.9 {p999:.2e}, max {:.2e}); image rel RMSE {img:.4}",
        rel[rel.len() - 1]
    );
    assert!(front <= 0.01, "front {front}");
    assert!(img <= 0.02, "image {img}");
}

/// The demo bust Loop-subdivided (positions smoothed, uvs interpolated: the same layout on a
/// surface that moved a little): with the plain estimator, the rest cache shaded on it has the
/// same error ratio against a pre-pass traced on it as on the rest mesh, within 25% (images at
/// 128 x 128 against a plain reference traced on each mesh at K = 128; methods at K = 32, so the
/// reference's own noise inflates both errors alike by sqrt(1 + 1/4)). With the ratio estimator
/// the rest cache's factors describe the rest surface, not the smoothed one, so part of its gain
/// is lost there: it must still beat the plain estimator on the Loop mesh.
#[test]
fn loop_subdivided_bust_keeps_the_error_ratio() {
    let mut scene = demo_scene();
    if let Some(c) = scene.camera.as_mut() {
        c.width = 128;
        c.height = 128;
    }
    let rest = shapes::bust();
    let sub = subdivide::loop_subdivide(&rest);
    let rest_cache = cache_with(&rest, &scene, 32, 16, 1, false);
    let rest_ratio_cache = cache(&rest, &scene, 32, 16, 1);
    let mut ratios = Vec::new();
    let mut loop_errors = Vec::new();
    for (name, mesh) in [("rest", &rest), ("loop", &sub)] {
        let reference = shade(
            &cache_with(mesh, &scene, 128, 64, 3, false),
            &scene,
            mesh,
            IrradianceMode::Vertex,
        );
        let err = |buf: &AlignedBuf| {
            let s = shade(buf, &scene, mesh, IrradianceMode::Vertex);
            rel_rmse(&s.image.pixels, &reference.image.pixels)
        };
        let (ec, et) = (
            err(&rest_cache),
            err(&cache_with(mesh, &scene, 32, 16, 2, false)),
        );
        let er = err(&rest_ratio_cache);
        println!(
            "{name}: cached-from-rest image error {ec:.4}, traced {et:.4}, ratio {:.3}; with the ratio estimator cached {er:.4}",
            ec / et
        );
        ratios.push(ec / et);
        loop_errors = vec![ec, er];
    }
    assert!(
        ratios[1] <= 1.25 * ratios[0],
        "ratio on the Loop mesh {} vs {} on the rest mesh",
        ratios[1],
        ratios[0]
    );
    assert!(
        loop_errors[1] < loop_errors[0],
        "on the Loop mesh the ratio estimator's error {} is not below the plain one's {}",
        loop_errors[1],
        loop_errors[0]
    );
}

/// One chart's uvs moved by 1% of the layout: the frame mesh is refused, naming the chart.
#[test]
fn a_moved_chart_is_refused_by_name() {
    let scene = Scene {
        mm_per_unit: Some(90.0),
        ..Scene::default()
    };
    let rest = shapes::bust();
    let buf = cache(&rest, &scene, 4, 2, 1);
    let mut moved = subdivide::shuffle_vertices(&rest, 2);
    // Primitive 1 is the right ear: shift its uvs.
    let p = moved.primitives[1].clone();
    for v in p.first_vertex..p.first_vertex + p.vertex_count {
        moved.uvs[v as usize] += Vec2::new(0.01, 0.0);
    }
    let mut r = Renderer::new(
        view(&buf),
        Path::new("bust.skc"),
        scene,
        FrameSettings::default(),
    )
    .unwrap();
    let e = r
        .evaluate(
            &moved,
            &GltfExtras::default(),
            "moved.glb",
            skin_frame::Wants::Points,
            Default::default(),
        )
        .err()
        .unwrap()
        .to_string();
    println!("{e}");
    assert!(
        e.contains("bust.skc")
            && e.contains("moved.glb")
            && e.contains("matches no chart of the cache")
            && e.contains("first triangle"),
        "{e}"
    );
}

/// A plane folded into a valley along x = 0: the right half turned up by `theta` about the y
/// axis, so its normal makes `theta` with the left half's.
fn valley(theta_deg: f32) -> Mesh {
    let mut m = shapes::plane(2.0, 32);
    let t = theta_deg.to_radians();
    let right = Vec3::new(-t.sin(), 0.0, t.cos());
    for (p, n) in m.positions.iter_mut().zip(m.normals.iter_mut()) {
        if p.x > 1e-6 {
            *p = Vec3::new(p.x * t.cos(), p.y, p.x * t.sin());
            *n = right;
        } else if p.x.abs() <= 1e-6 {
            *n = (Vec3::Z + right).normalize();
        }
    }
    m.compute_tangents();
    m
}

/// A pose that turns surface to face P: a valley folded past vertical at rest (the two halves'
/// normals 100 degrees apart, N.Nx = -0.17: the far wall faces away from the near half's points)
/// opened to 70 degrees (N.Nx = 0.34: the wall now scatters light into them). Under uniform light
/// (E = 1, front is the kernel's mass over the domain) the rest cache's front on the opened
/// valley matches a pre-pass traced on it within 3% (means over the near half's points by the
/// crease, K = 256: each mean's Monte Carlo error is under 0.5%), which needs the wall's hits
/// that faced away at rest to be in the cache (`FACING_MARGIN`): with the margin set to 0 the
/// cached front falls 20% short of the traced one. The test also checks that the wall adds more
/// than 10% to front, so that it measures something.
#[test]
fn front_scatter_follows_a_fold_that_opens() {
    let (rest, open) = (valley(100.0), valley(70.0));
    let scene = crate::hard_cases::uniform_scene([2.0, 2.5, 3.0]);
    let near_crease = |pts: &[PointScatter]| -> Vec3 {
        let chosen: Vec<Vec3> = pts
            .iter()
            .filter(|p| p.p.x < -0.05 && p.p.x > -0.4 && p.p.y.abs() < 1.0)
            .map(|p| p.front)
            .collect();
        assert!(chosen.len() >= 45, "{}", chosen.len());
        chosen.iter().sum::<Vec3>() / chosen.len() as f32
    };
    let rest_cache = cache(&rest, &scene, 256, 1, 1);
    let traced_cache = cache(&open, &scene, 256, 1, 2);
    let at_rest = near_crease(&shade(&rest_cache, &scene, &rest, IrradianceMode::Exact).points);
    let cached = near_crease(&shade(&rest_cache, &scene, &open, IrradianceMode::Exact).points);
    let traced = near_crease(&shade(&traced_cache, &scene, &open, IrradianceMode::Exact).points);
    println!("front by the crease: at rest {at_rest}, opened: cached {cached}, traced {traced}");
    for c in 0..3 {
        assert!(
            traced[c] > 1.1 * at_rest[c],
            "channel {c}: the opened wall adds too little to test anything"
        );
        assert!(
            (cached[c] - traced[c]).abs() <= 0.03 * traced[c],
            "channel {c}: cached {} traced {}",
            cached[c],
            traced[c]
        );
    }
}

/// A slab 0.3 units thick, bent by 30 degrees and lit from behind: back scatter on the lit side's
/// far face from the rest cache matches a pre-pass traced on the bent slab within 3% (means
/// over the face's inner points, M = 256 rays: the two means' Monte Carlo error is under 0.5%).
/// The paper's plain mean (no reweighting) is printed beside it.
#[test]
fn back_scatter_follows_a_bend() {
    // The slab spans y and z, thickness along x (the bend curls it in the x-y plane).
    let flat = shapes::slab(2.0, 0.3, 40);
    let rot = Quat::from_rotation_y(std::f32::consts::FRAC_PI_2);
    let mut rest = flat.clone();
    for (p, n) in rest.positions.iter_mut().zip(rest.normals.iter_mut()) {
        *p = rot * *p;
        *n = rot * *n;
    }
    rest.compute_tangents();
    let bent = Deformer::new(Deformation::Bend, 1.0 / 3.0, &rest).deform(&rest);
    let mut scene = Scene {
        mm_per_unit: Some(1.0),
        ambient: [0.0; 3],
        ..Scene::default()
    };
    scene.material.attenuation = Some([2.0, 4.0, 8.0]);
    scene.material.front = false;
    // The top face (+Z before the rotation) now faces +x; light comes from -x, behind it.
    scene.lights = vec![Light {
        kind: LightKind::Directional,
        direction: [1.0, 0.0, 0.0],
        shadows: false,
        ..Light::default()
    }];
    let rest_cache = cache(&rest, &scene, 1, 256, 1);
    let traced_cache = cache(&bent, &scene, 1, 256, 2);
    let inner = |m: &Mesh, pts: &[PointScatter]| -> Vec3 {
        // Points of the face that faced +x at rest, away from the slab's edges.
        let _ = m;
        let chosen: Vec<Vec3> = pts
            .iter()
            .filter(|p| {
                p.n.dot(Vec3::X) > 0.5
                    && p.uv.x < 0.45
                    && p.uv.x > 0.1
                    && p.uv.y > 0.15
                    && p.uv.y < 0.75
            })
            .map(|p| p.back)
            .collect();
        assert!(chosen.len() > 100, "{}", chosen.len());
        chosen.iter().sum::<Vec3>() / chosen.len() as f32
    };
    let traced = shade(&traced_cache, &scene, &bent, IrradianceMode::Exact);
    let cached = shade(&rest_cache, &scene, &bent, IrradianceMode::Exact);
    let mut plain_settings = FrameSettings {
        irradiance: IrradianceMode::Exact,
        ..FrameSettings::default()
    };
    plain_settings.back_weighting = skin_frame::scatter::BackWeighting::Plain;
    let mut rp = Renderer::new(
        view(&rest_cache),
        Path::new("t"),
        scene.clone(),
        plain_settings,
    )
    .unwrap();
    let plain = rp
        .evaluate(
            &bent,
            &GltfExtras::default(),
            "p",
            skin_frame::Wants::Points,
            Default::default(),
        )
        .unwrap()
        .points;
    let (t, c, p) = (
        inner(&bent, &traced.points),
        inner(&bent, &cached.points),
        inner(&bent, &plain),
    );
    let rel = ((c - t) / t).abs().max_element();
    println!(
        "bent slab back: traced {t}, cached (reweighted) {c} ({rel:.4}), cached plain {p} ({:.4})",
        ((p - t) / t).abs().max_element()
    );
    assert!(rel <= 0.03, "cached back {c} vs traced {t}");
}

/// A mirrored face (two halves whose uvs are mirror images, meeting on a mirror line) lit from
/// one side only: an occluder shadows the right half. At every subdivision level (0, 1 and 2,
/// linear, renumbered), pixels of the right half beyond the kernel's reach stay dark: under 1%
/// of the lit half's mean (interpolating S across the mirror would give them the lit half's S).
#[test]
fn a_mirrored_face_lit_on_one_side_keeps_its_dark_half_dark() {
    let n = 24;
    let mut face = Mesh::default();
    for (x0, mirrored) in [(-1.0f32, false), (0.0, true)] {
        let mut half = shapes::plane(0.5, n);
        for (p, uv) in half.positions.iter_mut().zip(half.uvs.iter_mut()) {
            p.x += x0 + 0.5;
            // u runs away from the mirror line on both halves.
            *uv = Vec2::new(if mirrored { 1.0 - uv.x } else { uv.x }, uv.y);
        }
        half.compute_tangents();
        shapes::append_part(&mut face, &half, if mirrored { "right" } else { "left" });
    }
    // The occluder: a non-skin quad above the right half.
    let mut occ = shapes::plane(0.75, 1);
    for p in &mut occ.positions {
        p.x += 0.85;
        p.z += 0.5;
    }
    shapes::append_part(&mut face, &occ, "occluder");
    let last = face.primitives.len() - 1;
    face.primitives[last].is_skin = false;
    let mut scene = Scene {
        mm_per_unit: Some(1.0),
        ambient: [0.0; 3],
        ..Scene::default()
    };
    scene.material.attenuation = Some([30.0, 40.0, 50.0]);
    scene.material.back = false;
    scene.material.ks = 0.0;
    scene.lights = vec![Light {
        kind: LightKind::Directional,
        direction: [0.0, 0.0, -1.0],
        shadows: true,
        ..Light::default()
    }];
    scene.camera = Some(skin_core::scene::Camera {
        position: [0.0, 0.0, -6.0],
        target: [0.0, 0.0, 0.0],
        width: 256,
        height: 128,
        ..Default::default()
    });
    let layout = UvLayout::analyse(&face, 256);
    assert!(
        layout.stats.flipped_charts >= 1,
        "the halves are not mirrored in uv: {:?}",
        layout.stats
    );
    let buf = cache(&face, &scene, 64, 1, 1);
    let r_max = skin_core::kernel::kernel_radius(scene.attenuation_per_unit());
    let mut mesh = face.clone();
    for level in 0..3 {
        let shaded = shade(&buf, &scene, &mesh, IrradianceMode::Vertex);
        // The camera looks up at the face from below (-z): +x is on the image's left.
        let img = &shaded.image;
        // World x and y of a pixel's centre on the face (z = 0), seen from (0, 0, -6) with up +y:
        // the image's right is world -x.
        let half_h = 6.0 * (35f32.to_radians() / 2.0).tan();
        let world = |c: u32, r: u32| {
            let nx = (c as f32 + 0.5) / img.width as f32 * 2.0 - 1.0;
            let ny = 1.0 - (r as f32 + 0.5) / img.height as f32 * 2.0;
            Vec2::new(
                -nx * half_h * img.width as f32 / img.height as f32,
                ny * half_h,
            )
        };
        let (mut dark, mut nd, mut lit, mut nl) = (0.0f32, 0, 0.0f32, 0);
        for y in 0..img.height {
            for x in 0..img.width {
                let w = world(x, y);
                if w.y.abs() > 0.4 {
                    continue;
                }
                let v = img.pixels[(y * img.width + x) as usize].element_sum();
                if w.x > r_max + 0.05 && w.x < 0.9 {
                    dark += v;
                    nd += 1;
                } else if w.x < -0.1 && w.x > -0.9 {
                    lit += v;
                    nl += 1;
                }
            }
        }
        let (dark, lit) = (dark / nd.max(1) as f32, lit / nl.max(1) as f32);
        println!(
            "level {level}: {:?}, dark half {dark:.2e} ({nd} px), lit half {lit:.3} ({nl} px)",
            shaded.addressing
        );
        assert!(nl > 50 && nd > 50, "too few pixels at level {level}");
        assert!(
            dark <= 0.01 * lit,
            "level {level}: dark half {dark} vs lit {lit}"
        );
        mesh = subdivide::shuffle_vertices(&subdivide::linear(&mesh), level as u64 + 1);
    }
}

/// Back scatter does not depend on the tessellation: the demo bust subdivided once (linear, the
/// same surface) and shaded from the rest cache through its (u,v) gives the rest mesh's back at
/// the cached points, in both irradiance modes. Same cache, same hits on the same surface, so
/// without shadows only interpolation differs (normals at the new vertices are normalised means;
/// E is interpolated from more vertices): measured 0.33% (exact) and 0.41% (vertex) relative
/// RMSE, held to 1%. With the scene's shadows the maps are rasterised from other triangles, which
/// moves shadow edges inside the ears' gaps by a texel: measured 3.8%, held to 6% (the back's own
/// Monte Carlo error at this M = 8 is about 120%, so this is noise-free agreement). Before the
/// contact floor was scaled back to the rest tessellation (`SampleSet::floor_scale`) contacts in
/// the ears weighed four times as much here: 330%.
#[test]
fn back_scatter_is_the_same_on_a_subdivided_mesh() {
    let scene = demo_scene();
    let rest = shapes::bust();
    let fine = subdivide::linear(&rest);
    for shadows in [false, true] {
        let mut scene = scene.clone();
        for l in &mut scene.lights {
            l.shadows = shadows;
        }
        let buf = cache(&rest, &scene, 16, 8, 3);
        for mode in [IrradianceMode::Exact, IrradianceMode::Vertex] {
            let a = shade(&buf, &scene, &rest, mode);
            let b = shade(&buf, &scene, &fine, mode);
            assert_eq!(b.addressing, Addressing::ByUv);
            let back = |s: &Shaded| s.points.iter().map(|p| p.back).collect::<Vec<_>>();
            let e = rel_rmse(&back(&b), &back(&a));
            println!(
                "{mode:?}, shadows {shadows}: back on the subdivided mesh vs the rest mesh: rel RMSE {e:.4}"
            );
            let bound = if shadows { 0.06 } else { 0.01 };
            assert!(e < bound, "{mode:?}, shadows {shadows}: back rel RMSE {e}");
        }
    }
}

/// One renderer over a sequence whose tessellation changes mid-way (rest, a deformed rest, the
/// subdivided mesh, a deformed subdivided one, then the rest again): the resolution is
/// recomputed exactly where the triangles change, reused where only positions move, and each
/// frame shades as a fresh renderer shades it, bit for bit (a reused resolution that belonged to
/// the other tessellation would address the wrong triangles).
#[test]
fn a_sequence_resolves_again_only_where_the_tessellation_changes() {
    let scene = demo_scene();
    let rest = shapes::bust();
    let fine = subdivide::linear(&rest);
    let bent = Deformer::new(Deformation::Squash, 0.1, &rest).deform(&rest);
    let fine_bent = Deformer::new(Deformation::Squash, 0.1, &fine).deform(&fine);
    let buf = cache(&rest, &scene, 8, 4, 5);
    let mut r = renderer(&buf, &scene, FrameSettings::default());
    let frames = [
        (&rest, true),
        (&bent, false),
        (&fine, true),
        (&fine_bent, false),
        (&rest, true),
    ];
    for (i, (mesh, resolves)) in frames.into_iter().enumerate() {
        let f = r
            .evaluate(
                mesh,
                &GltfExtras::default(),
                "t",
                skin_frame::Wants::Points,
                Default::default(),
            )
            .unwrap();
        assert_eq!(f.report.resolved_now, resolves, "frame {i}");
        let g = renderer(&buf, &scene, FrameSettings::default())
            .evaluate(
                mesh,
                &GltfExtras::default(),
                "t",
                skin_frame::Wants::Points,
                Default::default(),
            )
            .unwrap();
        assert!(
            f.points == g.points,
            "frame {i}: the sequence's shading differs"
        );
    }
}
