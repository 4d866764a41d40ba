//! Frame throughput on the scanned head: `cargo bench -p skin-frame --bench frame`.
//!
//! LeePerrySmith under a 15% squash, K = 64 front and 32 back samples, a 512 x 512 image:
//! - a frame job from the rest cache (fresh process state: uv resolution included), per phase;
//! - a frame of a sequence (resolution reused from the previous frame);
//! - the same frame re-traced: pre-pass on the squashed mesh, then the frame.
//!
//! Medians of 5, side by side in one run, each with its front error (relative RMSE over the
//! shading points) against a reference traced on the squashed mesh at K = 1024 (back 256).

use skin_core::cache::{AlignedBuf, CacheView};
use skin_core::mesh::{GltfExtras, Mesh};
use skin_core::scene::Scene;
use skin_core::uv::UvLayout;
use skin_fixtures::deform::{Deformation, Deformer};
use skin_frame::scatter::IrradianceMode;
use skin_frame::{FrameSettings, Renderer, Timings};
use skin_prepass::PrepassParams;
use skin_tools::metrics::rel_rmse;
use std::path::Path;
use std::time::Instant;

const SCENE: &str = "mm_per_unit = 18.0\n[[lights]]\nkind = \"directional\"\ndirection = [-1.0, -0.3, -0.5]\n[[lights]]\nkind = \"point\"\nposition = [0.0, 3.0, -12.0]\nintensity = 0.8\n[camera]\nposition = [0.0, 1.0, 22.0]\ntarget = [0.0, 0.5, 0.0]\n";

fn cache(mesh: &Mesh, scene: &Scene, k: u32, m: u32, quantised: bool) -> AlignedBuf {
    let layout = UvLayout::analyse(mesh, 1024);
    let p = PrepassParams {
        front_probes: k,
        back_rays: m,
        quantised,
        ..PrepassParams::from_scene(scene)
    };
    let r = skin_prepass::run(mesh, &layout, &p, &|_| {});
    AlignedBuf::new(
        &skin_prepass::cache_contents(mesh, &layout, &r, &p)
            .encode()
            .expect("encode"),
    )
}

fn view(buf: &AlignedBuf) -> CacheView<'_> {
    buf.view(Path::new("bench.skc")).expect("parse")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() {
    let head = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/fixtures/LeePerrySmith/LeePerrySmith.glb");
    if !head.exists() {
        println!("SKIPPED: {} is absent", head.display());
        return;
    }
    let scene = Scene::from_toml(SCENE, Path::new("bench")).expect("scene");
    let (rest, _) = skin_core::mesh::load_gltf(&head, &scene.skin).expect("head");
    let frame = Deformer::new(Deformation::Squash, 0.15, &rest).deform(&rest);
    let settings = FrameSettings::default();
    let reference = cache(&frame, &scene, 1024, 256, false);
    let mut rr = Renderer::new(
        view(&reference),
        Path::new("ref"),
        scene.clone(),
        FrameSettings {
            irradiance: IrradianceMode::Exact,
            ..settings.clone()
        },
    )
    .expect("renderer");
    let ref_front: Vec<_> = rr
        .evaluate(
            &frame,
            &GltfExtras::default(),
            "ref",
            false,
            Timings::default(),
        )
        .expect("the frame evaluates")
        .points
        .iter()
        .map(|p| p.front)
        .collect();

    let rest_cache = cache(&rest, &scene, 64, 32, true);
    let (mut job, mut seq, mut phases) = (Vec::new(), Vec::new(), Vec::new());
    let mut err = 0.0;
    let mut samples = 0;
    for _ in 0..5 {
        let t = Instant::now();
        let mut r = Renderer::new(
            view(&rest_cache),
            Path::new("bench"),
            scene.clone(),
            settings.clone(),
        )
        .expect("renderer");
        let f = r
            .evaluate(
                &frame,
                &GltfExtras::default(),
                "job",
                true,
                Timings::default(),
            )
            .expect("the frame evaluates");
        job.push(t.elapsed().as_secs_f64());
        phases.push(f.report.timings);
        samples = f.report.samples;
        err = rel_rmse(
            &f.points.iter().map(|p| p.front).collect::<Vec<_>>(),
            &ref_front,
        );
        let t = Instant::now();
        let _ = r
            .evaluate(
                &frame,
                &GltfExtras::default(),
                "seq",
                true,
                Timings::default(),
            )
            .expect("the frame evaluates");
        seq.push(t.elapsed().as_secs_f64());
    }
    let (mut traced, mut traced_err) = (Vec::new(), 0.0);
    for _ in 0..5 {
        let t = Instant::now();
        let c = cache(&frame, &scene, 64, 32, true);
        let mut r = Renderer::new(
            view(&c),
            Path::new("bench"),
            scene.clone(),
            settings.clone(),
        )
        .expect("renderer");
        let f = r
            .evaluate(
                &frame,
                &GltfExtras::default(),
                "traced",
                true,
                Timings::default(),
            )
            .expect("the frame evaluates");
        traced.push(t.elapsed().as_secs_f64());
        traced_err = rel_rmse(
            &f.points.iter().map(|p| p.front).collect::<Vec<_>>(),
            &ref_front,
        );
    }
    let ph = |f: fn(&Timings) -> f64| median(phases.iter().map(f).collect());
    println!(
        "LeePerrySmith, squash 15%, K=64 M=32, 512x512, {} threads (medians of 5):",
        rayon::current_num_threads()
    );
    println!(
        "  cached frame job  {:.3} s  (resolve {:.1} ms, lighting {:.1} ms, scatter {:.1} ms = {:.1} M samples/s, raster {:.1} ms)  front rel RMSE {:.4}",
        median(job.clone()),
        ph(|t| t.resolve),
        ph(|t| t.lighting),
        ph(|t| t.scatter),
        samples as f64 / (ph(|t| t.scatter) / 1e3) / 1e6,
        ph(|t| t.raster),
        err
    );
    println!(
        "  cached, sequence  {:.3} s  (uv resolution reused)",
        median(seq.clone())
    );
    println!(
        "  re-traced         {:.3} s  (pre-pass on the frame's mesh + frame)  front rel RMSE {:.4}",
        median(traced.clone()),
        traced_err
    );
    println!(
        "  ratio re-traced / cached job {:.1}x, / sequence frame {:.1}x",
        median(traced.clone()) / median(job),
        median(traced) / median(seq)
    );
}
