//! The frame pass's optimised scatter (packed samples, sixteen-lane SIMD sums, see
//! `skin_frame::lanes`) against the plain scalar implementation of the same formulas
//! (`scatter_points_plain`), on a randomly deformed mesh with shadowed lights and a spot, in every
//! irradiance mode and both back weightings; and the lazily decoded samples of a single frame
//! against the packed records, on the rest topology and on another tessellation; and the default
//! vertex irradiance against evaluating it at every sample.
//!
//! Both sum non-negative terms, so relative agreement is meaningful point by point. They differ
//! only in rounding: the lanes sum in sixteen partial sums (a few ulps over ~60 terms), renormalise
//! the shading normal by multiplying its dot product by 1/|m| rather than m itself, and divide
//! rather than multiply by a reciprocal; 1e-5 relative leaves a margin of ~10x over the worst
//! case of those roundings, and any formula difference (a missed Jacobian, the wrong irradiance
//! path) would be 1e-2 or more.

use glam::Vec3;
use skin_core::cache::{AlignedBuf, CacheView};
use skin_core::scene::{Light, LightKind, Scene};
use skin_core::uv::UvLayout;
use skin_fixtures::deform::{Deformation, Deformer};
use skin_fixtures::shapes;
use skin_frame::lighting::Lighting;
use skin_frame::packed::PackedSamples;
use skin_frame::resolve::Resolution;
use skin_frame::scatter::{
    scatter_points, scatter_points_plain, BackWeighting, FrameSurface, IrradianceMode,
    SampleIrradiance, ScatterParams,
};
use skin_prepass::PrepassParams;
use std::path::Path;

/// A hash in [0, 1) (the test's own, so it depends on no generator's stream).
fn unit(i: u32) -> f32 {
    let mut x = i.wrapping_mul(0x9e37_79b9) ^ 0x7f4a_7c15;
    x ^= x >> 15;
    x = x.wrapping_mul(0x2c1b_3c6d);
    x ^= x >> 12;
    x = x.wrapping_mul(0x297a_2d39);
    x ^= x >> 15;
    (x >> 8) as f32 / (1u32 << 24) as f32
}

/// The pre-pass's cache of `rest` with `p`.
fn bust_cache(rest: &skin_core::mesh::Mesh, p: &PrepassParams) -> AlignedBuf {
    let layout = UvLayout::analyse(rest, 512);
    let r = skin_prepass::run(rest, &layout, p, &|_| {});
    AlignedBuf::new(
        &skin_prepass::cache_contents(rest, &layout, &r, p)
            .encode()
            .unwrap(),
    )
}

/// Front and back on, the scene's attenuation, the cache's cone and normalisation.
fn scatter_params<'a>(
    scene: &Scene,
    cache: &'a CacheView,
    blocking: f32,
    back_weighting: BackWeighting,
) -> ScatterParams<'a> {
    ScatterParams {
        s: scene.attenuation_per_unit(),
        front: true,
        back: true,
        blocking,
        blocking_map: None,
        back_cone: skin_core::model::BackCone::new(cache.header.back_cone_deg),
        back_weighting,
        norm: cache.norm,
    }
}

/// The bust's scene for the scatter comparisons: a shadowed key and a shadowed point (shadow
/// edges: the looked-up path), and an unshadowed spot whose cone edge crosses the bust (with the
/// lights' terminators, the evaluated path, in the lane form of every light kind).
fn three_lights() -> Scene {
    let mut scene = Scene {
        mm_per_unit: Some(90.0),
        lights: vec![
            Light {
                kind: LightKind::Directional,
                direction: [0.6, -0.5, -0.6],
                shadows: true,
                ..Light::default()
            },
            Light {
                kind: LightKind::Point,
                position: [-2.0, 1.5, -3.0],
                intensity: 0.7,
                shadows: true,
                ..Light::default()
            },
            Light {
                kind: LightKind::Spot,
                position: [2.5, 0.5, 3.0],
                direction: [-0.6, -0.1, -0.8],
                cone_deg: 20.0,
                intensity: 0.5,
                shadows: false,
                ..Light::default()
            },
        ],
        ..Scene::default()
    };
    scene.material.blocking = 0.8;
    scene
}

/// In full precision, and quantised (the default), whose records the single frame decodes its
/// own way (eight barycentric pairs at a time, `1 / pdf` by code: `packed::pack_quantised`)
/// where the plain implementation decodes each sample through `Samples::bary` and `pdf`.
///
/// And with the point light moved in front of the face, inside the bust's bounding sphere, where
/// its shadow map is a cube of six faces: the lane lookups choose each lane's face apart.
#[test]
fn optimised_scatter_matches_the_plain_implementation() {
    optimised_against_plain(false, three_lights(), 2);
    optimised_against_plain(true, three_lights(), 2);
    let mut cube = three_lights();
    cube.lights[1].position = [0.4, 0.3, 1.6];
    optimised_against_plain(true, cube, 7);
}

/// The bust's cache at K = 48, M = 24 (records `quantised` or not, pre-pass `seed`) and its
/// jittered bulge ([`jittered_bulge`]), the frame the optimised and plain sums are compared on.
fn bulged_bust(scene: &Scene, quantised: bool, seed: u64) -> (AlignedBuf, skin_core::mesh::Mesh) {
    let rest = shapes::bust();
    let buf = bust_cache(
        &rest,
        &PrepassParams {
            front_probes: 48,
            back_rays: 24,
            quantised,
            seed,
            ..PrepassParams::from_scene(scene)
        },
    );
    (buf, jittered_bulge(&rest))
}

/// A smooth bulge of `rest` plus a random jitter of every vertex (1% of the size): no symmetry
/// or regularity left for two implementations to agree on by accident.
fn jittered_bulge(rest: &skin_core::mesh::Mesh) -> skin_core::mesh::Mesh {
    let mut frame = Deformer::new(Deformation::Bulge, 0.6, rest).deform(rest);
    let (lo, hi) = rest.bounds();
    let size = (hi - lo).length();
    for (v, pos) in frame.positions.iter_mut().enumerate() {
        let v = v as u32 * 3;
        *pos += (Vec3::new(unit(v), unit(v + 1), unit(v + 2)) - 0.5) * (0.01 * size);
    }
    frame
}

/// Every SIMD copy of the scatter's lanes the CPU has (`skin_core::fastmath::SimdLevel`: the
/// baseline, AVX2, AVX-512) gives the same front and back at every point, bit for bit, packed
/// and lazily decoded, in the vertex and exact irradiance modes (the latter looks every sample
/// up, shadow lookups in lanes included): the lanes are as wide in every copy, so only the
/// instructions differ. On a CPU with one copy it compares that copy with itself. A copy that
/// rounded differently (an FMA where the others multiply and add, a sum in another order)
/// fails it: so does the AVX2 copy's front sum scaled by 1 + f32::EPSILON (a mutation).
#[test]
fn every_simd_copy_computes_the_same_scatter() {
    use skin_core::fastmath::{set_simd_limit, simd_level, SimdLevel};
    let scene = three_lights();
    let (buf, frame) = bulged_bust(&scene, true, 5);
    let cache = buf.view(Path::new("test.skc")).unwrap();
    let res = Resolution::new(&cache, &frame, Path::new("test.skc"), Path::new("frame")).unwrap();
    let packed = PackedSamples::new(&cache, &res, &frame);
    let lazy = PackedSamples::lazy(&cache, &res, &frame);
    let lighting = Lighting::new(&scene.lights, &frame, Vec3::splat(0.1), 0.3, 1.0, 512);
    let params = scatter_params(&scene, &cache, 0.8, BackWeighting::Reweighted);
    let widest = simd_level();
    let levels: Vec<SimdLevel> = [SimdLevel::Baseline, SimdLevel::Avx2, SimdLevel::Avx512]
        .into_iter()
        .filter(|&l| l <= widest)
        .collect();
    for mode in [IrradianceMode::Vertex, IrradianceMode::Exact] {
        let surf = FrameSurface::new(&frame, &lighting, mode);
        let want = scatter_points(&cache, &res, &packed, &surf, &params, None);
        assert!(want.iter().any(|p| p.front.max_element() > 0.0));
        for &level in &levels {
            set_simd_limit(level);
            assert_eq!(simd_level(), level);
            for (what, samples) in [("packed", &packed), ("lazy", &lazy)] {
                let got = scatter_points(&cache, &res, samples, &surf, &params, None);
                assert!(
                    got == want,
                    "{mode:?} {what}: the {level:?} copy differs from {widest:?}"
                );
            }
        }
        set_simd_limit(SimdLevel::Avx512);
    }
    println!("compared the copies {levels:?}");
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        assert!(levels.len() >= 2, "{levels:?}");
    }
}

/// `faces`: the shadow map faces the scene's lights must have.
fn optimised_against_plain(quantised: bool, scene: Scene, faces: usize) {
    let (buf, frame) = bulged_bust(&scene, quantised, 11);
    let cache = buf.view(Path::new("test.skc")).unwrap();
    let res = Resolution::new(&cache, &frame, Path::new("test.skc"), Path::new("frame")).unwrap();
    let packed = PackedSamples::new(&cache, &res, &frame);
    let lazy = PackedSamples::lazy(&cache, &res, &frame);
    let lighting = Lighting::new(&scene.lights, &frame, Vec3::splat(0.1), 0.3, 1.0, 512);
    assert_eq!(lighting.shadow_maps(), faces, "shadow map faces");

    let mut compared = 0;
    for mode in [
        IrradianceMode::Vertex,
        IrradianceMode::Exact,
        IrradianceMode::VertexOnly,
    ] {
        let surf = FrameSurface::new(&frame, &lighting, mode);
        let count = |how| surf.sample_e.iter().filter(|&&e| e == how).count();
        if mode == IrradianceMode::Vertex {
            let (edges, terminators) = (
                count(SampleIrradiance::LookedUp),
                count(SampleIrradiance::Terminator),
            );
            assert!(edges > 50, "the lights must make shadow edges for the looked-up path to be tested ({edges} triangles)");
            assert!(terminators > 50, "the lights must make terminators for the evaluated path to be tested ({terminators} triangles)");
        }
        for back_weighting in [BackWeighting::Reweighted, BackWeighting::Plain] {
            let params = scatter_params(&scene, &cache, 0.8, back_weighting);
            let fast = scatter_points(&cache, &res, &packed, &surf, &params, None);
            // A single frame's samples decoded point by point: the same sums, bit for bit.
            assert!(
                scatter_points(&cache, &res, &lazy, &surf, &params, None) == fast,
                "{mode:?} {back_weighting:?}: lazily decoded samples differ from packed ones"
            );
            let plain = scatter_points_plain(&cache, &res, &surf, &params);
            assert_eq!(fast.len(), plain.len());
            let scale = plain
                .iter()
                .map(|p| p.front.max_element().max(p.back.max_element()))
                .fold(0.0f32, f32::max);
            assert!(scale > 0.0);
            for (i, (f, q)) in fast.iter().zip(&plain).enumerate() {
                assert_eq!(f.resolved, q.resolved);
                for (what, a, b) in [("front", f.front, q.front), ("back", f.back, q.back)] {
                    let tol = b.abs() * 1e-5 + Vec3::splat(1e-7 * scale);
                    assert!(
                        (a - b).abs().cmple(tol).all(),
                        "{mode:?} {back_weighting:?} point {i} {what}: optimised {a} plain {b}"
                    );
                }
                compared += 1;
            }
        }
    }
    assert!(compared > 5000, "compared only {compared} points");
}

/// A single frame decodes each point's samples as the scatter reaches them
/// (`PackedSamples::lazy`, no records written): bit for bit the packed records' sums, here on
/// another tessellation (samples resolved by uv, unresolved ones dropped) with shadows.
#[test]
fn lazily_decoded_samples_match_the_packed_records() {
    let rest = shapes::bust();
    let scene = Scene {
        mm_per_unit: Some(90.0),
        lights: vec![Light {
            kind: LightKind::Directional,
            direction: [0.6, -0.5, -0.6],
            shadows: true,
            ..Light::default()
        }],
        ..Scene::default()
    };
    let buf = bust_cache(
        &rest,
        &PrepassParams {
            front_probes: 24,
            back_rays: 12,
            ..PrepassParams::from_scene(&scene)
        },
    );
    let cache = buf.view(Path::new("test.skc")).unwrap();
    let frame = skin_fixtures::subdivide::linear(&rest);
    let res = Resolution::new(&cache, &frame, Path::new("test.skc"), Path::new("fine")).unwrap();
    assert_eq!(res.addressing, skin_frame::resolve::Addressing::ByUv);
    let lighting = Lighting::new(&scene.lights, &frame, Vec3::splat(0.1), 0.3, 1.0, 512);
    let surf = FrameSurface::new(&frame, &lighting, IrradianceMode::Vertex);
    let params = scatter_params(&scene, &cache, 1.0, BackWeighting::Reweighted);
    let packed = scatter_points(
        &cache,
        &res,
        &PackedSamples::new(&cache, &res, &frame),
        &surf,
        &params,
        None,
    );
    let lazy = scatter_points(
        &cache,
        &res,
        &PackedSamples::lazy(&cache, &res, &frame),
        &surf,
        &params,
        None,
    );
    assert!(packed.iter().filter(|p| p.resolved).count() > 1000);
    assert!(packed
        .iter()
        .any(|p| p.front.max_element() > 0.0 && p.back.max_element() > 0.0));
    assert!(
        lazy == packed,
        "lazily decoded samples differ from packed ones"
    );
}

/// A sequence's vertex renumbering is built block by block in parallel and joined in order: it
/// is the first-use order of one sequential walk over every point's front then back samples, on
/// one thread as on several (so a frame's memory layout, and its timings, do not depend on
/// them).
#[test]
fn the_vertex_renumbering_is_the_sequential_first_use_order() {
    let rest = shapes::bust();
    let scene = Scene {
        mm_per_unit: Some(90.0),
        ..Scene::default()
    };
    let buf = bust_cache(
        &rest,
        &PrepassParams {
            front_probes: 16,
            back_rays: 8,
            ..PrepassParams::from_scene(&scene)
        },
    );
    let cache = buf.view(Path::new("test.skc")).unwrap();
    let res = Resolution::new(&cache, &rest, Path::new("test.skc"), Path::new("rest")).unwrap();
    // The walk, written out: corners of resolved samples in point order, then the unused.
    let mut want = Vec::new();
    let mut seen = vec![false; rest.positions.len()];
    let mut use_vertex = |v: u32| {
        if !std::mem::replace(&mut seen[v as usize], true) {
            want.push(v);
        }
    };
    for rec in cache.points.iter() {
        for (set, first, count) in [
            (&cache.front, rec.front_first, rec.front_count),
            (&cache.back, rec.back_first, rec.back_count),
        ] {
            for &tri in &set.tri[first as usize..(first + count) as usize] {
                if tri != u32::MAX {
                    rest.triangles[tri as usize]
                        .into_iter()
                        .for_each(&mut use_vertex);
                }
            }
        }
    }
    (0..rest.positions.len() as u32).for_each(&mut use_vertex);
    assert!(
        cache.points.len() > 2 * 1024,
        "one block only: {}",
        cache.points.len()
    );
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let packed = pool.install(|| PackedSamples::new(&cache, &res, &rest));
        assert!(packed.order == want, "{threads} threads: another order");
    }
    // A single frame's renumbering (a Morton order, no walk over the samples) numbers every
    // vertex once.
    let mut lazy = PackedSamples::lazy(&cache, &res, &rest).order;
    lazy.sort_unstable();
    assert!(lazy == (0..rest.positions.len() as u32).collect::<Vec<_>>());
}

/// Vertex irradiance (the default) against irradiance evaluated at every sample, on the same
/// samples of a bulged bust under a shadowed key, a shadowed point and a spot whose cone edge
/// crosses it, front and back: the interpolation is renormalised with the shading normal and a
/// terminator's light is interpolated signed and clamped at the samples (`skin_frame::scatter`'s
/// module comment), so the two differ only where the point light's and the spot's second-order
/// variation over a triangle goes uninterpolated. The same samples on both sides: no Monte Carlo noise in the difference.
#[test]
fn vertex_irradiance_agrees_with_evaluating_every_sample() {
    let rest = shapes::bust();
    let scene = three_lights();
    let buf = bust_cache(
        &rest,
        &PrepassParams {
            front_probes: 32,
            back_rays: 16,
            seed: 3,
            ..PrepassParams::from_scene(&scene)
        },
    );
    let cache = buf.view(Path::new("test.skc")).unwrap();
    let frame = Deformer::new(Deformation::Bulge, 0.6, &rest).deform(&rest);
    let res = Resolution::new(&cache, &frame, Path::new("test.skc"), Path::new("frame")).unwrap();
    let packed = PackedSamples::new(&cache, &res, &frame);
    let lighting = Lighting::new(&scene.lights, &frame, Vec3::splat(0.1), 0.3, 1.0, 1024);
    let params = scatter_params(&scene, &cache, 0.8, BackWeighting::Reweighted);
    let scatter = |mode| -> (Vec<Vec3>, Vec<Vec3>) {
        let surf = FrameSurface::new(&frame, &lighting, mode);
        scatter_points(&cache, &res, &packed, &surf, &params, None)
            .iter()
            .map(|p| (p.front, p.back))
            .unzip()
    };
    let exact = scatter(IrradianceMode::Exact);
    let rel = |x: &[Vec3], exact: &[Vec3]| {
        let se: f64 = x
            .iter()
            .zip(exact)
            .map(|(a, b)| (*a - *b).length_squared() as f64)
            .sum();
        let ss: f64 = exact.iter().map(|b| b.length_squared() as f64).sum();
        (se / ss).sqrt()
    };
    let (vf, vb) = scatter(IrradianceMode::Vertex);
    let (of, ob) = scatter(IrradianceMode::VertexOnly);
    let (vertex, only) = (rel(&vf, &exact.0), rel(&of, &exact.0));
    let (vertex_back, only_back) = (rel(&vb, &exact.1), rel(&ob, &exact.1));
    println!("against every sample evaluated: front vertex {vertex:.2e}, vertex-only {only:.2e}; back vertex {vertex_back:.2e}, vertex-only {only_back:.2e}");
    // Measured: front 1.28e-3, back 1.90e-3 (vertex-only 2.4e-2 and 9.8e-2: it interpolates
    // across the shadow edges too). Until 2026-12-22 a terminator's samples evaluated every
    // light, and back hits nearer than three edges were evaluated too: front 1.32e-3, back
    // 3.3e-4. What the back lost is the point light's and the spot's variation over the
    // triangles of the nearest hits, large here (lights 4 units from a bust 2 units across),
    // not on LeePerrySmith, whose back moved from 1.04e-3 to 1.06e-3 and front from 7.77e-4 to
    // 7.84e-4 (K = 64, M = 32), each a hundredth of the Monte Carlo error at that K. The plain
    // interpolation before renormalisation gave 3.9e-3 front: biased low by 1/|m| wherever the
    // corners' normals disagree, and high across terminators. Deterministic (the same samples
    // both sides), so the bounds only need room for rounding.
    assert!(
        vertex < 2e-3,
        "vertex irradiance is {vertex:.3e} from evaluating every sample (vertex-only {only:.3e})"
    );
    assert!(
        vertex_back < 3e-3,
        "back: vertex irradiance is {vertex_back:.3e} from evaluating every sample (vertex-only {only_back:.3e})"
    );
    assert!(
        only > 10.0 * vertex,
        "the lights make no shadow edge to tell the modes apart"
    );
}
