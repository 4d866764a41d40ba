//! Frame throughput on the scanned head: `cargo bench -p skin-tools --bench frame`.
//!
//! LeePerrySmith under a 15% squash, lit by three lights (a shadowed directional key, a shadowed
//! point rim from behind, an unshadowed spot fill), a 512 x 512 image, at K/M = 64/32, 128/64,
//! 256/128 and 512/64 (the defaults), side by side in one run:
//! - a frame job from the rest cache (fresh renderer: uv resolution included; samples decoded as
//!   the scatter reaches them, as `skin-frame` does for one frame), per phase, as `skin-frame`
//!   runs it for an image (the scatter only at the points the camera sees) and with every point;
//! - a frame within a sequence: the next pose on the same renderer (resolution reused, shadow
//!   maps re-rendered because the mesh moved), and the same pose again (shadow maps reused);
//! - the scatter alone, optimised (packed records, eight lanes) against the plain scalar
//!   implementation of the same sums, on the same data;
//! - the frame re-traced: the pre-pass on the squashed mesh, then the frame.
//!
//! Medians of 5, each speed with its error beside it: relative RMSE of front, back (over the
//! shading points) and of the image against a reference traced on the squashed mesh at K = 8192
//! (16 times the most the methods use; M = 2048, 16 times), full precision, exact irradiance,
//! the plain estimator, another pre-pass seed than the caches measured. The cached job's errors are given
//! with the ratio estimator (the default) and with the plain one on the same cache.

use glam::Vec3;
use skin_core::cache::{AlignedBuf, CacheView};
use skin_core::mesh::{GltfExtras, Mesh};
use skin_core::scene::Scene;
use skin_core::uv::UvLayout;
use skin_fixtures::deform::{Deformation, Deformer};
use skin_frame::lighting::Lighting;
use skin_frame::packed::PackedSamples;
use skin_frame::resolve::Resolution;
use skin_frame::scatter::{
    scatter_points, scatter_points_plain, BackWeighting, FrameSurface, IrradianceMode,
    ScatterParams,
};
use skin_frame::shade::Image;
use skin_frame::{Frame, FrameSettings, Renderer, Timings, Wants};
use skin_prepass::{FrontNorm, PrepassParams};
use skin_tools::metrics::rel_rmse;
use std::path::Path;
use std::time::Instant;

/// The allocator `skin-frame` runs on (see its `main.rs`): the bench measures the product.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const SCENE: &str = r#"
mm_per_unit = 18.0
ambient = [0.03, 0.03, 0.03]
[material]
albedo = [0.8, 0.55, 0.45]
[[lights]]
kind = "directional"
direction = [-1.0, -0.3, -0.5]
intensity = 1.0
shadows = true
[[lights]]
kind = "point"
position = [0.0, 3.0, -12.0]
intensity = 0.8
shadows = true
[[lights]]
kind = "spot"
position = [10.0, 2.0, 14.0]
direction = [-0.55, -0.1, -0.8]
cone_deg = 35.0
intensity = 0.4
shadows = false
[camera]
position = [0.0, 1.0, 22.0]
target = [0.0, 0.5, 0.0]
width = 512
height = 512
"#;

/// The pre-pass's cache: quantised and with the ratio estimator's normalisation (the defaults),
/// or full precision and plain (the reference).
fn cache(mesh: &Mesh, scene: &Scene, k: u32, m: u32, f: FrontNorm, quantised: bool) -> AlignedBuf {
    cache_seeded(mesh, scene, k, m, f, quantised, 0)
}

/// [`cache`] with the pre-pass's `--seed`. The reference is traced with another seed than the
/// caches it measures: with the same seed its first K probes per point are the measured cache's
/// own Sobol points (mapped to the squash), and the two share part of their noise, which makes
/// the error look smaller than it is.
fn cache_seeded(
    mesh: &Mesh,
    scene: &Scene,
    k: u32,
    m: u32,
    f: FrontNorm,
    quantised: bool,
    seed: u64,
) -> AlignedBuf {
    let layout = UvLayout::analyse(mesh, 1024);
    let p = PrepassParams {
        front_probes: k,
        back_rays: m,
        quantised,
        norm_front: if quantised { f } else { FrontNorm::Off },
        seed,
        ..PrepassParams::from_scene(scene)
    };
    let r = skin_prepass::run(mesh, &layout, &p, &|_| {});
    AlignedBuf::new(
        &skin_prepass::cache_contents(mesh, &layout, &r, &p)
            .encode()
            .expect("encode"),
    )
}

/// The cases, K/M/F (F the ratio estimator's front normalisation, `--norm-front`: `quadrature`,
/// a mass-probe multiple, or `off`): `SKIN_BENCH_CASES=64/32/8,256/128/quadrature` measures
/// others (the default is the four below, at the pre-pass's default F: the issue's targets at
/// 64/32 and 256/128, the earlier default 128/64, and the default 512/64).
fn cases() -> Vec<(u32, u32, FrontNorm)> {
    let f = FrontNorm::DEFAULT;
    let Ok(list) = std::env::var("SKIN_BENCH_CASES") else {
        return vec![(64, 32, f), (128, 64, f), (256, 128, f), (512, 64, f)];
    };
    let bad = || panic!("SKIN_BENCH_CASES: K/M/F,... with F quadrature, off or a multiple");
    list.split(',')
        .map(|c| {
            let v: Vec<&str> = c.split('/').map(str::trim).collect();
            if v.len() != 3 {
                bad();
            }
            let (Ok(k), Ok(m), Ok(f)) = (v[0].parse(), v[1].parse(), v[2].parse()) else {
                bad()
            };
            (k, m, f)
        })
        .collect()
}

/// The reference's pre-pass seed (the measured caches use the default, 0), and its K. Its own
/// error, measured on 2026-12-17 as the difference of two such references (seeds 1 and 2) over
/// sqrt(2): 0.0052 relative RMSE in the image, 0.0057 in front, 0.009 in back. (The estimate
/// this comment gave before, 0.012, scaled the plain estimator's error at K = 128 by
/// sqrt(128 / 8192), and overstated it.) At K = 1024, the reference this bench used until
/// 2026-12-15, it was 0.025, as much as half the error of the default cache it measured. It adds
/// to every error the bench prints, in quadrature. The reference's pre-pass takes about a minute
/// and 7 GB.
const REFERENCE_SEED: u64 = 1;
const REFERENCE_K: u32 = 8192;

fn view(buf: &AlignedBuf) -> CacheView<'_> {
    buf.view(Path::new("bench.skc")).expect("parse")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn renderer<'a>(buf: &'a AlignedBuf, scene: &Scene, mode: IrradianceMode) -> Renderer<'a> {
    renderer_with(
        buf,
        scene,
        FrameSettings {
            irradiance: mode,
            ..FrameSettings::default()
        },
    )
}

/// A renderer for one frame, as `skin-frame` makes it for a single frame (a farm task): samples
/// decoded as the scatter reaches them, no packed records.
fn job_renderer<'a>(buf: &'a AlignedBuf, scene: &Scene) -> Renderer<'a> {
    renderer_with(
        buf,
        scene,
        FrameSettings {
            pack_samples: false,
            ..FrameSettings::default()
        },
    )
}

fn renderer_with<'a>(buf: &'a AlignedBuf, scene: &Scene, settings: FrameSettings) -> Renderer<'a> {
    Renderer::new(view(buf), Path::new("bench"), scene.clone(), settings).expect("renderer")
}

/// Every point and the image: what the errors need.
fn eval(r: &mut Renderer, mesh: &Mesh) -> Frame {
    eval_for(r, mesh, Wants::PointsAndImage)
}

fn eval_for(r: &mut Renderer, mesh: &Mesh, wants: Wants) -> Frame {
    r.evaluate(
        mesh,
        &GltfExtras::default(),
        "bench",
        wants,
        Timings::default(),
    )
    .expect("the frame evaluates")
}

struct Truth {
    front: Vec<Vec3>,
    back: Vec<Vec3>,
    image: Image,
}

/// Front, back and image errors of a frame against the reference.
fn errors(f: &Frame, t: &Truth) -> String {
    let front: Vec<Vec3> = f.points.iter().map(|p| p.front).collect();
    let back: Vec<Vec3> = f.points.iter().map(|p| p.back).collect();
    let img = f.image.as_ref().expect("an image");
    format!(
        "error front {:.4} back {:.4} image {:.4}",
        rel_rmse(&front, &t.front),
        rel_rmse(&back, &t.back),
        rel_rmse(&img.pixels, &t.image.pixels)
    )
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
    let next = Deformer::new(Deformation::Squash, 0.16, &rest).deform(&rest);
    let reference = cache_seeded(
        &frame,
        &scene,
        REFERENCE_K,
        2048,
        FrontNorm::Off,
        false,
        REFERENCE_SEED,
    );
    let truth = {
        let mut r = renderer(&reference, &scene, IrradianceMode::Exact);
        let f = eval(&mut r, &frame);
        Truth {
            front: f.points.iter().map(|p| p.front).collect(),
            back: f.points.iter().map(|p| p.back).collect(),
            image: f.image.expect("an image"),
        }
    };
    println!(
        "LeePerrySmith, squash 15%, three lights (two shadowed), 512x512, {} threads, medians of 5; errors against K={REFERENCE_K} M=2048 exact:",
        rayon::current_num_threads()
    );
    for (k, m, f) in cases() {
        let t = Instant::now();
        let rest_cache = cache(&rest, &scene, k, m, f, true);
        let prepass_s = t.elapsed().as_secs_f64();
        let (mut job, mut seq, mut same, mut phases) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut job_all, mut seq_all) = (Vec::new(), Vec::new());
        let (mut samples, mut seen_samples, mut seen_points) = (0, 0, 0);
        let mut err = String::new();
        let mut same_image = true;
        for _ in 0..5 {
            // A frame job as skin-frame runs it for an image (the scatter at the points the
            // camera sees), then with every point, alternating.
            let t = Instant::now();
            let f = eval_for(&mut job_renderer(&rest_cache, &scene), &frame, Wants::Image);
            job.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            let f_all = eval(&mut job_renderer(&rest_cache, &scene), &frame);
            job_all.push(t.elapsed().as_secs_f64());
            samples = f_all.report.samples;
            err = errors(&f_all, &truth);
            same_image &=
                f.image.as_ref().map(|i| &i.pixels) == f_all.image.as_ref().map(|i| &i.pixels);
            // A sequence: packed once, on the first frame (not timed).
            let mut r = renderer(&rest_cache, &scene, IrradianceMode::Vertex);
            let _ = eval_for(&mut r, &frame, Wants::Image);
            let t = Instant::now();
            let g = eval_for(&mut r, &next, Wants::Image);
            seq.push(t.elapsed().as_secs_f64());
            (seen_samples, seen_points) = (g.report.samples, g.report.points_shaded);
            phases.push(g.report.timings);
            let t = Instant::now();
            let _ = eval_for(&mut r, &next, Wants::Image);
            same.push(t.elapsed().as_secs_f64());
            let mut r = renderer(&rest_cache, &scene, IrradianceMode::Vertex);
            let _ = eval(&mut r, &frame);
            let t = Instant::now();
            let _ = eval(&mut r, &next);
            seq_all.push(t.elapsed().as_secs_f64());
        }
        let ph = |f: fn(&Timings) -> f64| median(phases.iter().map(f).collect());
        println!("K={k} M={m} F={f}: {samples} samples per frame, pre-pass {prepass_s:.2} s");
        println!(
            "  cached frame job   {:.3} s  (every point {:.3} s; image the same bit for bit: {same_image})  {err}",
            median(job.clone()),
            median(job_all)
        );
        // The same cache through the plain estimator: what the ratio estimator's normalisation
        // (section NORM, its masses integrated in the pre-pass) buys.
        let plain = eval(
            &mut renderer_with(
                &rest_cache,
                &scene,
                FrameSettings {
                    ratio_estimator: false,
                    ..FrameSettings::default()
                },
            ),
            &frame,
        );
        println!("    plain estimator         {}", errors(&plain, &truth));
        println!(
            "  sequence frame     {:.3} s  (every point {:.3} s; resolve {:.1} ms, lighting {:.1} ms, scatter {:.1} ms at {seen_points} points seen = {:.1} M samples/s, raster {:.1} ms)",
            median(seq.clone()),
            median(seq_all),
            ph(|t| t.resolve),
            ph(|t| t.lighting),
            ph(|t| t.scatter),
            seen_samples as f64 / (ph(|t| t.scatter) / 1e3) / 1e6,
            ph(|t| t.raster),
        );
        println!(
            "  same pose again    {:.3} s  (shadow maps reused)",
            median(same)
        );

        // The scatter alone, both implementations on the same resolved data.
        let cv = view(&rest_cache);
        let res =
            Resolution::new(&cv, &next, Path::new("bench"), Path::new("next")).expect("resolve");
        let packed = PackedSamples::new(&cv, &res, &next);
        let lighting = Lighting::new(
            &scene.lights,
            &next,
            Vec3::from(scene.ambient),
            scene.material.ka,
            scene.material.kd,
            2048,
        );
        let params = ScatterParams {
            s: scene.attenuation_per_unit(),
            front: true,
            back: true,
            blocking: scene.material.blocking,
            blocking_map: None,
            back_cone: skin_core::model::BackCone::new(cv.header.back_cone_deg),
            back_weighting: BackWeighting::Reweighted,
            norm: cv.norm,
        };
        for mode in [IrradianceMode::Vertex, IrradianceMode::VertexOnly] {
            let surf = FrameSurface::new(&next, &lighting, mode);
            let (mut fast, mut plain) = (Vec::new(), Vec::new());
            for _ in 0..5 {
                let t = Instant::now();
                std::hint::black_box(scatter_points(&cv, &res, &packed, &surf, &params, None));
                fast.push(t.elapsed().as_secs_f64());
                let t = Instant::now();
                std::hint::black_box(scatter_points_plain(&cv, &res, &surf, &params));
                plain.push(t.elapsed().as_secs_f64());
            }
            let (f, p) = (median(fast), median(plain));
            println!(
                "  scatter ({mode:?} irradiance): optimised {:.1} ms = {:.1} M samples/s, plain {:.1} ms = {:.1} M samples/s, {:.2}x",
                f * 1e3,
                samples as f64 / f / 1e6,
                p * 1e3,
                samples as f64 / p / 1e6,
                p / f
            );
        }

        // SKIN_BENCH_RETRACE=0 leaves the re-traced frame out (three more pre-passes per case).
        if std::env::var("SKIN_BENCH_RETRACE").is_ok_and(|v| v == "0") {
            continue;
        }
        let mut traced = Vec::new();
        let mut traced_err = String::new();
        for _ in 0..3 {
            let t = Instant::now();
            let c = cache(&frame, &scene, k, m, f, true);
            let f = eval(&mut job_renderer(&c, &scene), &frame);
            traced.push(t.elapsed().as_secs_f64());
            traced_err = errors(&f, &truth);
        }
        println!(
            "  re-traced (median of 3) {:.3} s  {traced_err}; {:.1}x the cached job, {:.1}x the sequence frame",
            median(traced.clone()),
            median(traced.clone()) / median(job),
            median(traced) / median(seq)
        );
    }
}
