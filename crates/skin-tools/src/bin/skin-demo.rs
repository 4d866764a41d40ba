//! `skin-demo [OUT_DIR]`: the whole pipeline on the embedded default scene, from a fresh clone.
//!
//! Generates the procedural bust and an 8-frame deforming sequence (a head turn with a squash),
//! runs the pre-pass once on the rest pose, then shades every frame from the cache, and prints the
//! paths of the images it wrote. Default OUT_DIR: `out/demo`.

use anyhow::{Context, Result};
use skin_core::scene::Scene;
use skin_core::uv::UvLayout;
use skin_fixtures::deform::{Deformation, Deformer};
use skin_frame::{FrameSettings, Outputs, Renderer};
use skin_prepass::PrepassParams;
use std::path::{Path, PathBuf};

const SCENE: &str = include_str!("../../../../fixtures/demo-scene.toml");
const FRAMES: u32 = 8;

fn main() {
    if let Err(e) = run() {
        eprintln!("skin-demo: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let dir = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "out/demo".into()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let scene = Scene::from_toml(SCENE, Path::new("fixtures/demo-scene.toml"))?;

    // The rest pose and its sequence, as glTF files a pipeline would hand over.
    let rest = skin_fixtures::shapes::bust();
    let rest_path = dir.join("bust_rest.glb");
    skin_fixtures::glb::write_glb(&rest, &rest_path)?;
    let mut frames = Vec::new();
    for f in 1..=FRAMES {
        let t = f as f32 / FRAMES as f32;
        let turned = Deformer::new(Deformation::Twist, 0.35 * t, &rest).deform(&rest);
        let squashed = Deformer::new(
            Deformation::Squash,
            0.12 * (std::f32::consts::PI * t).sin(),
            &turned,
        )
        .deform(&turned);
        let p = dir.join(format!("bust.{f:04}.glb"));
        skin_fixtures::glb::write_glb(&squashed, &p)?;
        frames.push(p);
    }

    // Pre-pass, once.
    let (mesh, _) = skin_core::mesh::load_gltf(&rest_path, &scene.skin)?;
    let layout = UvLayout::analyse(&mesh, 1024);
    // The defaults (skin_prepass::DEFAULT_FRONT_PROBES: K = 512, M = 64, with the ratio
    // estimator's masses integrated by quadrature, chosen from the measured curve on the scanned
    // head). On this bust at K = 64 the ratio estimator alone (then with 8 K mass probes) took
    // the front error from 0.087 to 0.043.
    let params = PrepassParams::from_scene(&scene);
    let result = skin_prepass::run(&mesh, &layout, &params, &|_| {});
    let cache_path = dir.join("bust.skc");
    skin_core::atomic::write_atomic(
        &cache_path,
        &skin_prepass::cache_contents(&mesh, &layout, &result, &params).encode()?,
    )?;
    println!(
        "skin-demo: pre-pass: {} points, {} rays in {:.2} s, cache {}",
        result.points.len(),
        result.counters.rays,
        result.trace_seconds,
        cache_path.display()
    );

    // Frames, from the cache, without tracing.
    let cache = skin_core::cache::Cache::open(&cache_path)?;
    let mut renderer = Renderer::new(
        cache.view()?,
        &cache_path,
        scene,
        FrameSettings {
            spp: 2,
            ..FrameSettings::default()
        },
    )?;
    for w in &renderer.warnings {
        eprintln!("skin-demo: warning: {w}");
    }
    let mut images = Vec::new();
    for mesh_path in std::iter::once(&rest_path).chain(&frames) {
        let out = mesh_path.with_extension("png");
        let report = renderer.render_frame(
            mesh_path,
            &Outputs {
                image: Some(out.clone()),
                ..Outputs::default()
            },
        )?;
        println!("{}", report.summary());
        images.push(out);
    }
    for p in &images {
        println!("wrote {}", p.display());
    }
    Ok(())
}
