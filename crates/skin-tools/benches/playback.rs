//! Playback cost against shading cost: `cargo bench -p skin-tools --bench playback`.
//!
//! For the Fox (1,728 vertices, 24 joints) and the generated crowd character (30k+ vertices,
//! 4 joints, 2 morph targets, both on every vertex), the median time to pose one frame of their
//! animation (`Character::pose_into`: nodes, morphs, skin, normals) beside the median time to
//! shade that frame from a K = 64 / M = 32 cache (lighting, scatter, a 512 x 512 image) in a
//! sequence. Playback should stay under 10% of the frame.
//!
//! Accuracy beside the speed: each posed frame is compared with the independent evaluation of
//! the specification in `tests/spec_reference.rs` in the test suite (Fox: 2e-7 of the diagonal);
//! here the bench prints the pose's distance from the same pose computed by `Character::pose`
//! (a fresh mesh), which must be exactly zero: reuse of the posed mesh changes nothing.

use skin_core::asset::{Character, PoseAt};
use skin_core::cache::AlignedBuf;
use skin_core::scene::Scene;
use skin_core::uv::UvLayout;
use skin_frame::{FrameSettings, Renderer};
use skin_prepass::PrepassParams;
use std::path::Path;
use std::time::Instant;

/// The allocator `skin-frame` runs on (see its `main.rs`): the bench measures the product.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn bench(name: &str, path: &Path, scene: &Scene, anim: &str, fps: f32) {
    let ch = Character::load(path, &scene.skin).expect("load");
    let index = ch.find_animation(anim).expect("animation");
    let (mut mesh, _) = ch.pose(PoseAt::Rest);
    let layout = UvLayout::analyse(&mesh, 1024);
    let params = PrepassParams {
        front_probes: 64,
        back_rays: 32,
        ..PrepassParams::from_scene(scene)
    };
    let res = skin_prepass::run(&mesh, &layout, &params, &|_| {});
    let buf = AlignedBuf::new(
        &skin_prepass::cache_contents(&mesh, &layout, &res, &params)
            .encode()
            .expect("encode"),
    );
    let mut r = Renderer::new(
        buf.view(Path::new("bench.skc")).expect("view"),
        Path::new("bench.skc"),
        scene.clone(),
        FrameSettings::default(),
    )
    .expect("renderer");
    r.use_materials(&ch);
    let (mut pose_ms, mut shade_ms) = (Vec::new(), Vec::new());
    let mut drift = 0.0f32;
    for f in 0..24 {
        let at = PoseAt::Animation {
            index,
            time: f as f32 / fps,
        };
        let t = Instant::now();
        let extras = ch.pose_into(at, &mut mesh);
        pose_ms.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let _ = r
            .evaluate(
                &mesh,
                &extras,
                name,
                skin_frame::Wants::PointsAndImage,
                Default::default(),
            )
            .expect("the frame evaluates");
        shade_ms.push(t.elapsed().as_secs_f64() * 1e3);
        let fresh = ch.pose(at).0;
        drift = drift.max(
            fresh
                .positions
                .iter()
                .zip(&mesh.positions)
                .map(|(a, b)| a.distance(*b))
                .fold(0.0, f32::max),
        );
    }
    let (p, s) = (median(pose_ms), median(shade_ms[1..].to_vec()));
    println!(
        "{name}: {} vertices, {} triangles: playback {p:.2} ms, shading {s:.1} ms per frame (playback {:.1}% of the frame); reused-mesh drift {drift:.1e}",
        mesh.positions.len(),
        mesh.triangles.len(),
        100.0 * p / (p + s)
    );
}

fn main() {
    println!(
        "medians over 24 frames, {} threads",
        rayon::current_num_threads()
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let crowd = dir.path().join("crowd.glb");
    std::fs::write(
        &crowd,
        skin_fixtures::rig::encode_rig(&skin_fixtures::rig::crowd_character(), Default::default()),
    )
    .expect("write");
    let scene = Scene::from_toml(
        "mm_per_unit = 90.0\n[[lights]]\nkind = \"directional\"\ndirection = [-1.0, -0.3, -0.5]\n",
        Path::new("bench"),
    )
    .expect("scene");
    bench("crowd character", &crowd, &scene, "talk", 24.0);
    match skin_fixtures::shared::fixture("Fox/Fox.glb") {
        Some(fox) => {
            let scene = Scene::from_toml("mm_per_unit = 5.0\n[[lights]]\nkind = \"directional\"\ndirection = [-1.0, -0.3, -0.5]\n", Path::new("bench")).expect("scene");
            bench("Fox (Walk)", &fox, &scene, "Walk", 24.0);
        }
        None => println!("Fox: skipped"),
    }
}
