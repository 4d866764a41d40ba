//! Property tests (proptest) over random inputs:
//! - on random meshes with random UV layouts, every uv strictly inside a triangle resolves to
//!   that triangle, with its barycentrics;
//! - caches round-trip: what the encoder was handed is what the validating view hands back
//!   (exactly at full precision, within one quantisation step when quantised);
//! - a rigid motion of the mesh and its lights leaves S unchanged to rounding (front 1e-5, back
//!   4e-5 relative).

use glam::{DVec2, Quat, Vec2, Vec3};
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use skin_core::cache::AlignedBuf;
use skin_core::mesh::{GltfExtras, Mesh};
use skin_core::scene::{Light, LightKind, Scene};
use skin_core::uv::UvLayout;
use skin_frame::resolve::{Lookup, UvIndex};
use skin_frame::scatter::IrradianceMode;
use skin_frame::{FrameSettings, Renderer};
use std::path::Path;

/// A grid of `nu` x `nv` cells over the unit UV square, interior vertices jittered by up to
/// 0.15 of a cell along each axis, each cell split along a random diagonal, and heights random:
/// a random mesh with a random (single-chart) UV layout. The jitter keeps every uv triangle the
/// right way round, so that no two overlap: a corner lies 0.71 of a cell from its opposite
/// side, and a corner and that side's two ends move by at most 0.21 each. Until 2026-12-24 it
/// was 0.3 of a cell, which can fold a triangle over its neighbours (a fresh clone's run found
/// one, area -8e-5, whose uv also lay in two others: the index's answer was one of them).
fn grid_mesh(nu: usize, nv: usize, jitter: &[(f32, f32, f32)], diag: &[bool]) -> Mesh {
    let mut pos = Vec::new();
    let mut uvs = Vec::new();
    for j in 0..=nv {
        for i in 0..=nu {
            let k = j * (nu + 1) + i;
            let (ju, jv, h) = jitter[k % jitter.len()];
            let interior = i > 0 && i < nu && j > 0 && j < nv;
            let (du, dv) = if interior {
                (ju * 0.15 / nu as f32, jv * 0.15 / nv as f32)
            } else {
                (0.0, 0.0)
            };
            let uv = Vec2::new(i as f32 / nu as f32 + du, j as f32 / nv as f32 + dv);
            uvs.push(uv);
            pos.push(Vec3::new(uv.x * 3.0, uv.y * 2.0, h * 0.3));
        }
    }
    let idx = |i: usize, j: usize| (j * (nu + 1) + i) as u32;
    let mut tris = Vec::new();
    for j in 0..nv {
        for i in 0..nu {
            let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
            if diag[(j * nu + i) % diag.len()] {
                tris.push([a, b, c]);
                tris.push([a, c, d]);
            } else {
                tris.push([a, b, d]);
                tris.push([b, c, d]);
            }
        }
    }
    skin_fixtures::shapes::mesh_from_parts(pos, uvs, None, tris)
}

/// `cases` random cases, after the failures saved in `tests/properties.proptest-regressions`
/// (beside this file, where proptest looked for them when they were saved; its default has
/// since moved to a top-level `proptest-regressions/`, which left them unread).
fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource(
            "proptest-regressions",
        ))),
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config(64))]

    /// Every uv strictly inside a triangle (barycentrics at least 0.02) resolves to it.
    #[test]
    fn a_uv_inside_a_triangle_resolves_to_it(
        nu in 1usize..9,
        nv in 1usize..9,
        jitter in prop::collection::vec((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), 1..100),
        diag in prop::collection::vec(any::<bool>(), 1..64),
        picks in prop::collection::vec((any::<prop::sample::Index>(), 0.02f32..0.96, 0.0f32..1.0), 1..32),
    ) {
        let mesh = grid_mesh(nu, nv, &jitter, &diag);
        let tri_chart = vec![0u32; mesh.triangles.len()];
        let index = UvIndex::new(&mesh, &tri_chart, 1, &[1.0]);
        for (t, b1, f) in picks {
            let t = t.index(mesh.triangles.len());
            // b1 in [0.02, 0.96], b2 in [0.02, 0.98 - b1]: all three at least 0.02.
            let b2 = 0.02 + f * (0.96 - b1);
            let b0 = 1.0 - b1 - b2;
            let [u0, u1, u2] = mesh.triangle_uvs(t);
            let uv = (u0.as_dvec2() * b0 as f64) + (u1.as_dvec2() * b1 as f64) + (u2.as_dvec2() * b2 as f64);
            let (r, how) = index.lookup(DVec2::new(uv.x, uv.y), 0);
            prop_assert_eq!(how, Lookup::Inside);
            prop_assert_eq!(r.tri as usize, t, "uv {:?} of triangle {} resolved to {}", uv, t, r.tri);
            prop_assert!((r.b1 - b1).abs() < 1e-4 && (r.b2 - b2).abs() < 1e-4,
                "barycentrics ({}, {}) came back as ({}, {})", b1, b2, r.b1, r.b2);
        }
    }

    /// Encode, validate, read back: the same points and samples.
    #[test]
    fn caches_round_trip(
        nu in 2usize..6,
        nv in 2usize..6,
        jitter in prop::collection::vec((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), 1..40),
        k in 1u32..12,
        m in 1u32..6,
        seed in any::<u64>(),
        quantised in any::<bool>(),
    ) {
        let mesh = grid_mesh(nu, nv, &jitter, &[true, false]);
        let layout = UvLayout::analyse(&mesh, 64);
        let scene = Scene { mm_per_unit: Some(20.0), ..Scene::default() };
        let p = skin_prepass::PrepassParams {
            front_probes: k,
            back_rays: m,
            seed,
            quantised,
            ..skin_prepass::PrepassParams::from_scene(&scene)
        };
        let r = skin_prepass::run(&mesh, &layout, &p, &|_| {});
        let contents = skin_prepass::cache_contents(&mesh, &layout, &r, &p);
        let bytes = contents.encode().unwrap();
        let buf = AlignedBuf::new(&bytes);
        let v = buf.view(Path::new("p.skc")).unwrap();
        prop_assert_eq!(v.points.len(), contents.point_records.len());
        for (a, b) in v.points.iter().zip(&contents.point_records) {
            prop_assert_eq!(a, b);
        }
        for (set, want) in [(&v.front, &contents.front), (&v.back, &contents.back)] {
            prop_assert_eq!(set.len(), want.len());
            // One quantisation step of the density: the log2 range over 65535 steps.
            let (lo, hi) = want.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), s| {
                (a.min(s.pdf_uv.log2()), b.max(s.pdf_uv.log2()))
            });
            let pdf_tol = if quantised { ((hi - lo) / 65535.0 * std::f32::consts::LN_2).max(1e-6) } else { 0.0 };
            let bary_tol = if quantised { 1.0 / 65535.0 } else { 0.0 };
            for (i, w) in want.iter().enumerate() {
                let g = set.get(i);
                prop_assert_eq!(g.tri, w.tri);
                prop_assert!((g.b1 - w.b1).abs() <= bary_tol && (g.b2 - w.b2).abs() <= bary_tol,
                    "sample {}: barycentrics {:?} vs {:?}", i, (g.b1, g.b2), (w.b1, w.b2));
                prop_assert!(((g.pdf_uv - w.pdf_uv) / w.pdf_uv).abs() <= pdf_tol * 1.01 + 1e-7,
                    "sample {}: density {} vs {}", i, g.pdf_uv, w.pdf_uv);
            }
        }
    }
}

/// S of every point with the mesh and its light moved by `q`, `t` (exact irradiance, no shadows:
/// shadow maps are rasterised on a grid that does not move with the mesh).
fn scatter_moved(buf: &AlignedBuf, mesh: &Mesh, q: Quat, t: Vec3) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut moved = mesh.clone();
    for p in &mut moved.positions {
        *p = q * *p + t;
    }
    for n in &mut moved.normals {
        *n = q * *n;
    }
    moved.compute_tangents();
    let light = Light {
        kind: LightKind::Point,
        position: (q * Vec3::new(0.5, 2.0, 3.0) + t).into(),
        intensity: 4.0,
        shadows: false,
        ..Light::default()
    };
    let scene = Scene {
        mm_per_unit: Some(20.0),
        lights: vec![light],
        ..Scene::default()
    };
    let mut r = Renderer::new(
        buf.view(Path::new("r.skc")).unwrap(),
        Path::new("r.skc"),
        scene,
        FrameSettings {
            irradiance: IrradianceMode::Exact,
            ..FrameSettings::default()
        },
    )
    .unwrap();
    let f = r
        .evaluate(
            &moved,
            &GltfExtras::default(),
            "r",
            skin_frame::Wants::Points,
            Default::default(),
        )
        .unwrap();
    (
        f.points.iter().map(|p| p.front).collect(),
        f.points.iter().map(|p| p.back).collect(),
    )
}

fn rel_rmse(a: &[Vec3], b: &[Vec3]) -> f64 {
    let (mut se, mut sum) = (0.0f64, 0.0f64);
    for (x, y) in a.iter().zip(b) {
        se += (*x - *y).as_dvec3().length_squared();
        sum += y.as_dvec3().element_sum();
    }
    let n = (a.len() * 3) as f64;
    (se / n).sqrt() / (sum / n).max(1e-30)
}

proptest! {
    #![proptest_config(config(12))]

    /// Rigid motions (any rotation, translations up to one radius of the unit sphere) leave S
    /// unchanged: every factor of the estimator (distances, cosines, the dA'/dUV weights, the
    /// back cone and its Jacobian) is invariant, so only the f32 rounding of the moved positions
    /// (about 1e-7 relative) remains. Front: 1e-5 relative RMSE (measured at most 9.3e-7 over
    /// 300 random cases). Back carries exp(-s d) across the whole sphere (s d up to about 40
    /// here), which multiplies the rounding of d by s d, and a hit at the cone's edge can fall
    /// either side of it: measured at most 1.7e-5 over 300 random cases, 2.1e-5 in the case a CI
    /// run found (2026-12-21, kept in `properties.proptest-regressions`, which the 2e-5 bound of
    /// before failed); held to 4e-5. A wrong factor of the estimator is 1e-2 or more.
    #[test]
    fn rigid_motions_leave_s_unchanged(
        axis in (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0),
        angle in 0.0f32..std::f32::consts::TAU,
        t in (-0.577f32..0.577, -0.577f32..0.577, -0.577f32..0.577),
    ) {
        let mesh = skin_fixtures::shapes::uv_sphere(1.0, 32, 16);
        let buf = rest_cache(&mesh);
        let axis = Vec3::new(axis.0, axis.1, axis.2).try_normalize().unwrap_or(Vec3::Z);
        let q = Quat::from_axis_angle(axis, angle);
        let (f0, b0) = scatter_moved(&buf, &mesh, Quat::IDENTITY, Vec3::ZERO);
        let (f1, b1) = scatter_moved(&buf, &mesh, q, Vec3::new(t.0, t.1, t.2));
        let (ef, eb) = (rel_rmse(&f1, &f0), rel_rmse(&b1, &b0));
        println!("front {ef:.2e}, back {eb:.2e}");
        prop_assert!(ef < 1e-5 && eb < 4e-5, "front {:e}, back {:e}", ef, eb);
    }
}

fn rest_cache(mesh: &Mesh) -> AlignedBuf {
    let layout = UvLayout::analyse(mesh, 64);
    let scene = Scene {
        mm_per_unit: Some(20.0),
        ..Scene::default()
    };
    let p = skin_prepass::PrepassParams {
        front_probes: 16,
        back_rays: 8,
        seed: 3,
        ..skin_prepass::PrepassParams::from_scene(&scene)
    };
    let r = skin_prepass::run(mesh, &layout, &p, &|_| {});
    AlignedBuf::new(
        &skin_prepass::cache_contents(mesh, &layout, &r, &p)
            .encode()
            .unwrap(),
    )
}
