//! `skin-report`: speed against error, against converged references.
//!
//! For each mesh and deformation, and each K in the list (back rays M = K/2 alongside), it times
//! and measures:
//! - `cached`: the rest-pose cache (the default sampler, area; quantised) shaded on the deformed
//!   mesh (vertex irradiance);
//! - `traced`: the paper's uncached path, the pre-pass run on the deformed mesh, then the frame;
//! - `cached-paper` / `traced-paper`: the same with the paper's method, its sampler (3.1.0) and
//!   the plain sum (no ratio estimator), plus K = 200;
//! - `cached-exact`: E at every sample instead of interpolated from vertices;
//! - `cached-full`: full-precision cache records instead of quantised ones;
//! - `cached-retess` / `traced-retess` (demo bust only): the frame mesh subdivided once
//!   (linear, so the surface is the same and only the tessellation changes), shaded from the rest
//!   cache through its (u,v), and traced on the subdivided mesh; both against a reference traced
//!   on the subdivided mesh, at the subdivided vertices that are the original ones.
//!
//! For `cached`, the frame phases (resolve, lighting, scatter, raster), the scatter's samples/s
//! and the time of a frame within a sequence (a second frame on a renderer that packed the
//! samples on its first, so the uv resolution and the packing are done) are recorded beside the
//! whole job's time (a single frame's: samples decoded point by point, as `skin-frame` does).
//!
//! The reference for a frame is the default sampler's pre-pass on that frame's own mesh at
//! `--reference-k`
//! (default 4096), full precision, shaded with exact irradiance: exact irradiance is the
//! estimator's definition of E at a sample, so every mode is measured against the truth, and the
//! `cached` (default, vertex-interpolated away from shadow edges, terminators corrected) against
//! `cached-exact` rows show what the interpolation costs. Its back rays are 16 times the most any
//! method uses (K/2 at the largest K), and at least K/4, so its own back noise is a quarter of
//! the best method's or less. Errors: relative
//! RMSE of front and back over the shading points, p99 of the per-point relative error of front,
//! relative RMSE of the image; temporal: mean absolute difference of front between two
//! consecutive frames (deformation magnitudes 0.9 m and m) minus the reference's.
//!
//! Writes `report.md`, `report.csv` and `report.png` (front and image error against time,
//! log-log; for LeePerrySmith, Cycles' published figures on the same head beside them) to
//! `--out`.
//!
//! Full run (the committed docs/report): `cargo run --release --bin skin-report -- --out docs/report`
//! CI-sized run: `skin-report --demo-only --ks 4,16 --reference-k 256 --image 96 --out DIR`.

use anyhow::{bail, Context, Result};
use clap::Parser;
use glam::Vec3;
use skin_core::cache::{AlignedBuf, CacheView};
use skin_core::mesh::{GltfExtras, Mesh};
use skin_core::scene::Scene;
use skin_core::uv::UvLayout;
use skin_fixtures::deform::{Deformation, Deformer};
use skin_fixtures::subdivide;
use skin_frame::scatter::IrradianceMode;
use skin_frame::shade::Image;
use skin_frame::{FrameSettings, Renderer};
use skin_prepass::sampler::FrontSampler;
use skin_prepass::PrepassParams;
use skin_tools::metrics::{mean_abs_diff, p99_rel, rel_rmse};
use std::path::{Path, PathBuf};
use std::time::Instant;

mod markdown;
mod plot;

const DEMO_SCENE: &str = include_str!("../../../../../fixtures/demo-scene.toml");
const HEAD_SCENE: &str = r#"
mm_per_unit = 18.0
ambient = [0.03, 0.03, 0.03]
[material]
albedo = [0.8, 0.55, 0.45]
[[lights]]
kind = "directional"
direction = [-1.0, -0.3, -0.5]
intensity = 1.0
[[lights]]
kind = "point"
position = [0.0, 3.0, -12.0]
intensity = 0.8
[camera]
position = [0.0, 1.0, 22.0]
target = [0.0, 0.5, 0.0]
"#;

#[derive(Parser, Debug)]
#[command(
    name = "skin-report",
    about = "Speed against error: cached and traced frames against converged references"
)]
struct Args {
    /// Where to write report.md, report.csv and report.png.
    #[arg(long, default_value = "docs/report")]
    out: PathBuf,
    /// Front-probe counts (back rays are K/2).
    #[arg(long, default_value = "4,8,16,32,64,128,256", value_delimiter = ',')]
    ks: Vec<u32>,
    /// K of the converged reference (back rays: 16 times the methods' most, at least K/4).
    #[arg(long, default_value_t = 4096)]
    reference_k: u32,
    /// Image size (square) for the image error.
    #[arg(long, default_value_t = 512)]
    image: u32,
    /// Deformations as kind:magnitude.
    #[arg(long, default_value = "squash:0.15,twist:0.2", value_delimiter = ',')]
    deform: Vec<String>,
    /// Only the procedural demo bust (no ../shared needed).
    #[arg(long)]
    demo_only: bool,
}

#[derive(Clone)]
struct Row {
    method: &'static str,
    k: u32,
    mesh: String,
    deformation: String,
    time_s: f64,
    front: f64,
    back: f64,
    image: f64,
    p99: f64,
    temporal: Option<f64>,
    /// Phases of a frame within a sequence (cached rows only).
    phases: Option<Phases>,
}

/// Where a cached frame's time goes.
#[derive(Clone, Copy)]
struct Phases {
    /// A second frame on the same renderer: uv resolution done, shadow maps not reusable (the
    /// report's frames do not repeat a pose, so this is a moving-mesh frame's cost).
    seq_s: f64,
    /// Of the first (whole) job, in ms.
    resolve_ms: f64,
    /// Of the frame within the sequence, in ms.
    lighting_ms: f64,
    scatter_ms: f64,
    raster_ms: f64,
    samples_per_s: f64,
    /// Points the sequence frame scattered (the camera's), of all.
    points_seen: (usize, usize),
}

/// A cache held in memory, aligned as a memory map would be.
struct CacheBuf(AlignedBuf);

impl CacheBuf {
    fn view(&self) -> Result<CacheView<'_>> {
        Ok(self.0.view(Path::new("report.skc"))?)
    }
}

/// A pre-pass on `mesh` and the wall time it took, from layout analysis to encoded bytes (what
/// tracing a frame costs on top of shading it).
#[allow(clippy::too_many_arguments)]
fn prepass_with(
    mesh: &Mesh,
    scene: &Scene,
    k: u32,
    m: u32,
    sampler: FrontSampler,
    quantised: bool,
    seed: u64,
    normalised: bool,
) -> Result<(CacheBuf, f64)> {
    let t = Instant::now();
    let layout = UvLayout::analyse(mesh, 1024);
    let mut params = PrepassParams {
        front_probes: k,
        back_rays: m,
        sampler,
        quantised,
        seed,
        ..PrepassParams::from_scene(scene)
    };
    if !normalised {
        (params.norm_front, params.norm_back) = (skin_prepass::FrontNorm::Off, 0);
    }
    let res = skin_prepass::run(mesh, &layout, &params, &|_| {});
    let bytes = skin_prepass::cache_contents(mesh, &layout, &res, &params).encode()?;
    Ok((CacheBuf(AlignedBuf::new(&bytes)), t.elapsed().as_secs_f64()))
}

/// The methods' pre-pass: K front probes, K/2 back rays.
fn prepass(
    mesh: &Mesh,
    scene: &Scene,
    k: u32,
    sampler: FrontSampler,
    quantised: bool,
) -> Result<(CacheBuf, f64)> {
    prepass_with(mesh, scene, k, (k / 2).max(1), sampler, quantised, 11, true)
}

/// The paper's method (3.1.0): its sampler, K/2 back rays, and the plain sum of its samples (no
/// ratio-estimator masses: the paper has none).
fn prepass_paper(mesh: &Mesh, scene: &Scene, k: u32) -> Result<(CacheBuf, f64)> {
    let paper = FrontSampler::Paper { reprobe: true };
    prepass_with(mesh, scene, k, (k / 2).max(1), paper, true, 11, false)
}

/// The sampler of the methods and the reference: the product's default, so that the report
/// measures what `skin-prepass` writes (MIS and the paper's sampler have their own rows in the
/// pre-pass bench and in `cached-paper`).
fn method_sampler(scene: &Scene) -> FrontSampler {
    PrepassParams::from_scene(scene).sampler
}

/// The converged reference's pre-pass: the default sampler, `m` back rays, full precision, its
/// own seed, the plain estimator (its K is converged; the ratio estimator's masses would cost 16
/// times that).
fn reference(mesh: &Mesh, scene: &Scene, k: u32, m: u32) -> Result<CacheBuf> {
    Ok(prepass_with(mesh, scene, k, m, method_sampler(scene), false, 99, false)?.0)
}

struct Shaded {
    front: Vec<Vec3>,
    back: Vec<Vec3>,
    image: Image,
    secs: f64,
    /// Only where asked for ([`shade_sequence`]): it costs a second frame.
    phases: Option<Phases>,
}

/// One frame job as a farm would run it: a fresh renderer (uv resolution included), the image.
fn shade(cache: &CacheBuf, scene: &Scene, mesh: &Mesh, mode: IrradianceMode) -> Result<Shaded> {
    shade_frames(cache, scene, mesh, settings(mode), false)
}

/// [`shade`] with the plain estimator: the cache's ratio-estimator normalisation unused.
fn shade_plain(cache: &CacheBuf, scene: &Scene, mesh: &Mesh) -> Result<Shaded> {
    let plain = FrameSettings {
        ratio_estimator: false,
        ..settings(IrradianceMode::Vertex)
    };
    shade_frames(cache, scene, mesh, plain, false)
}

fn settings(irradiance: IrradianceMode) -> FrameSettings {
    FrameSettings {
        irradiance,
        ..FrameSettings::default()
    }
}

/// [`shade`], then the next frame of a sequence on the same renderer, for the phases.
fn shade_sequence(
    cache: &CacheBuf,
    scene: &Scene,
    mesh: &Mesh,
    mode: IrradianceMode,
) -> Result<Shaded> {
    shade_frames(cache, scene, mesh, settings(mode), true)
}

/// A renderer of the cache with these settings, and one frame of it for `wants`.
fn renderer<'a>(
    cache: &'a CacheBuf,
    scene: &Scene,
    settings: FrameSettings,
) -> Result<Renderer<'a>> {
    Ok(Renderer::new(
        cache.view()?,
        Path::new("report.skc"),
        scene.clone(),
        settings,
    )?)
}

fn frame(r: &mut Renderer, mesh: &Mesh, wants: skin_frame::Wants) -> Result<skin_frame::Frame> {
    Ok(r.evaluate(
        mesh,
        &GltfExtras::default(),
        "report",
        wants,
        Default::default(),
    )?)
}

fn shade_frames(
    cache: &CacheBuf,
    scene: &Scene,
    mesh: &Mesh,
    settings: FrameSettings,
    sequence: bool,
) -> Result<Shaded> {
    use skin_frame::Wants;
    // Timed: the job as skin-frame runs one frame for an image: a fresh renderer that decodes
    // each point's samples as it shades it (no packed records), the scatter at the points the
    // camera sees. Then every point on the same renderer, untimed, for the errors over the
    // points; its image must be the same bit for bit.
    let t = Instant::now();
    let single = FrameSettings {
        pack_samples: false,
        ..settings.clone()
    };
    let mut r = renderer(cache, scene, single)?;
    let job = frame(&mut r, mesh, Wants::Image)?;
    let secs = t.elapsed().as_secs_f64();
    let f = frame(&mut r, mesh, Wants::PointsAndImage)?;
    let (Some(image), Some(job_image)) = (f.image, job.image) else {
        bail!("the frame produced no image")
    };
    if image.pixels != job_image.pixels {
        bail!("the image alone differs from the image shaded from every point");
    }
    let phases = if sequence {
        // A sequence as skin-frame runs several frames: a renderer that packs the samples once,
        // on its first frame (untimed); then the next frame, the same pose moved a hair, so that
        // the shadow maps are re-rendered as for any moving frame while the resolution and the
        // packing are not redone.
        let mut r = renderer(cache, scene, settings)?;
        frame(&mut r, mesh, Wants::Image)?;
        let mut next = mesh.clone();
        for p in &mut next.positions {
            *p += Vec3::splat(1e-4);
        }
        let t = Instant::now();
        let g = frame(&mut r, &next, Wants::Image)?;
        let seq_s = t.elapsed().as_secs_f64();
        let (first, again) = (&job.report.timings, &g.report.timings);
        Some(Phases {
            seq_s,
            resolve_ms: first.resolve,
            lighting_ms: again.lighting,
            scatter_ms: again.scatter,
            raster_ms: again.raster,
            samples_per_s: g.report.samples_per_s,
            points_seen: (g.report.points_shaded, g.report.points),
        })
    } else {
        None
    };
    Ok(Shaded {
        front: f.points.iter().map(|p| p.front).collect(),
        back: f.points.iter().map(|p| p.back).collect(),
        image,
        secs,
        phases,
    })
}

/// For each point of `coarse` (a mesh whose points are its vertices), the vertex of
/// `subdivide::linear(coarse)` at the same position and uv: the subdivision keeps every original
/// vertex as it was.
fn original_vertices(coarse: &Mesh, fine: &Mesh) -> Result<Vec<usize>> {
    let key = |p: Vec3, uv: glam::Vec2| {
        [
            p.x.to_bits(),
            p.y.to_bits(),
            p.z.to_bits(),
            uv.x.to_bits(),
            uv.y.to_bits(),
        ]
    };
    let index: std::collections::HashMap<[u32; 5], usize> = fine
        .positions
        .iter()
        .zip(&fine.uvs)
        .enumerate()
        .map(|(i, (p, uv))| (key(*p, *uv), i))
        .collect();
    coarse
        .positions
        .iter()
        .zip(&coarse.uvs)
        .map(|(p, uv)| {
            index
                .get(&key(*p, *uv))
                .copied()
                .ok_or_else(|| anyhow::anyhow!("a rest vertex is missing from the subdivided mesh"))
        })
        .collect()
}

fn image_rmse(x: &Image, r: &Image) -> f64 {
    rel_rmse(&x.pixels, &r.pixels)
}

struct Case {
    name: String,
    rest: Mesh,
    scene: Scene,
}

fn main() {
    if let Err(e) = run() {
        eprintln!("skin-report: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args = Args::try_parse().unwrap_or_else(|e| {
        let _ = e.print();
        std::process::exit(if e.use_stderr() { 1 } else { 0 });
    });
    if args.ks.is_empty() || args.ks.contains(&0) {
        bail!("--ks: give positive probe counts, e.g. 4,8,16");
    }
    let deforms: Vec<(Deformation, f32)> = args
        .deform
        .iter()
        .map(|d| {
            let (k, m) = d.split_once(':').ok_or_else(|| {
                anyhow::anyhow!("--deform `{d}`: expected kind:magnitude, e.g. squash:0.15")
            })?;
            let kind: Deformation = k.parse().map_err(anyhow::Error::msg)?;
            let m: f32 = m
                .parse()
                .with_context(|| format!("--deform `{d}`: magnitude"))?;
            Ok((kind, m))
        })
        .collect::<Result<_>>()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;

    let set_camera = |mut s: Scene| {
        if let Some(c) = s.camera.as_mut() {
            c.width = args.image;
            c.height = args.image;
        }
        s
    };
    let mut cases = vec![Case {
        name: "demo-bust".into(),
        rest: skin_fixtures::shapes::bust(),
        scene: set_camera(Scene::from_toml(
            DEMO_SCENE,
            Path::new("fixtures/demo-scene.toml"),
        )?),
    }];
    let head = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/fixtures/LeePerrySmith/LeePerrySmith.glb");
    if !args.demo_only {
        if head.exists() {
            let scene = set_camera(Scene::from_toml(HEAD_SCENE, Path::new("head-scene"))?);
            let (rest, _) = skin_core::mesh::load_gltf(&head, &scene.skin)?;
            cases.push(Case {
                name: "LeePerrySmith".into(),
                rest,
                scene,
            });
        } else {
            println!(
                "skin-report: {} is absent; reporting on the demo bust only",
                head.display()
            );
        }
    }

    // The reference's back rays: 16 times the most any method casts (K/2 at the largest K).
    let max_m = (args.ks.iter().copied().max().unwrap_or(1) / 2).max(1);
    let ref_m = (16 * max_m).max(args.reference_k / 4);
    let mut rows: Vec<Row> = Vec::new();
    let paper_ks: Vec<u32> = args
        .ks
        .iter()
        .copied()
        .chain(std::iter::once(200))
        .collect();
    for case in &cases {
        let scene = &case.scene;
        println!("skin-report: {}: rest caches", case.name);
        let mut rest_cached = Vec::new();
        let mut rest_full = Vec::new();
        let mut rest_paper = Vec::new();
        for &k in &args.ks {
            rest_cached.push((
                k,
                prepass(&case.rest, scene, k, method_sampler(scene), true)?.0,
            ));
            rest_full.push((
                k,
                prepass(&case.rest, scene, k, method_sampler(scene), false)?.0,
            ));
        }
        for &k in &paper_ks {
            rest_paper.push((k, prepass_paper(&case.rest, scene, k)?.0));
        }
        for &(kind, mag) in &deforms {
            let dname = format!("{}:{mag}", kind.name());
            let frame_b = Deformer::new(kind, mag, &case.rest).deform(&case.rest);
            let frame_a = Deformer::new(kind, 0.9 * mag, &case.rest).deform(&case.rest);
            let t = Instant::now();
            println!(
                "skin-report: {} {dname}: references at K = {}",
                case.name, args.reference_k
            );
            let ref_b = shade(
                &reference(&frame_b, scene, args.reference_k, ref_m)?,
                scene,
                &frame_b,
                IrradianceMode::Exact,
            )?;
            let ref_a = shade(
                &reference(&frame_a, scene, args.reference_k, ref_m)?,
                scene,
                &frame_a,
                IrradianceMode::Exact,
            )?;
            println!(
                "skin-report: references took {:.1} s",
                t.elapsed().as_secs_f64()
            );
            let ref_temporal = mean_abs_diff(&ref_b.front, &ref_a.front);
            let mut push =
                |method: &'static str, k: u32, s: &Shaded, time: f64, temporal: Option<f64>| {
                    rows.push(Row {
                        method,
                        k,
                        mesh: case.name.clone(),
                        deformation: dname.clone(),
                        time_s: time,
                        front: rel_rmse(&s.front, &ref_b.front),
                        back: rel_rmse(&s.back, &ref_b.back),
                        image: image_rmse(&s.image, &ref_b.image),
                        p99: p99_rel(&s.front, &ref_b.front),
                        temporal,
                        phases: if method == "cached" { s.phases } else { None },
                    });
                };
            for (k, c) in &rest_cached {
                // Median of three: frame times are short and the machine is shared.
                let mut runs = Vec::new();
                for _ in 0..3 {
                    runs.push(shade_sequence(c, scene, &frame_b, IrradianceMode::Vertex)?);
                }
                runs.sort_by(|a, b| a.secs.total_cmp(&b.secs));
                let s = runs.swap_remove(1);
                let a = shade(c, scene, &frame_a, IrradianceMode::Vertex)?;
                let temporal = mean_abs_diff(&s.front, &a.front) - ref_temporal;
                push("cached", *k, &s, s.secs, Some(temporal));
                let e = shade(c, scene, &frame_b, IrradianceMode::Exact)?;
                push("cached-exact", *k, &e, e.secs, None);
                let p = shade_plain(c, scene, &frame_b)?;
                push("cached-plain", *k, &p, p.secs, None);
            }
            for (k, c) in &rest_full {
                let s = shade(c, scene, &frame_b, IrradianceMode::Vertex)?;
                push("cached-full", *k, &s, s.secs, None);
            }
            for (k, c) in &rest_paper {
                let s = shade(c, scene, &frame_b, IrradianceMode::Vertex)?;
                push("cached-paper", *k, &s, s.secs, None);
            }
            for &k in &args.ks {
                let (cb, tp) = prepass(&frame_b, scene, k, method_sampler(scene), true)?;
                let s = shade(&cb, scene, &frame_b, IrradianceMode::Vertex)?;
                let (ca, _) = prepass(&frame_a, scene, k, method_sampler(scene), true)?;
                let a = shade(&ca, scene, &frame_a, IrradianceMode::Vertex)?;
                let temporal = mean_abs_diff(&s.front, &a.front) - ref_temporal;
                push("traced", k, &s, tp + s.secs, Some(temporal));
            }
            for &k in &paper_ks {
                let (cb, tp) = prepass_paper(&frame_b, scene, k)?;
                let s = shade(&cb, scene, &frame_b, IrradianceMode::Vertex)?;
                push("traced-paper", k, &s, tp + s.secs, None);
            }
            if case.name == "demo-bust" {
                retessellated(
                    &mut rows,
                    case,
                    &dname,
                    &frame_b,
                    &rest_cached,
                    &args,
                    ref_m,
                )?;
            }
            println!("skin-report: {} {dname} done", case.name);
        }
    }
    markdown::write_csv(&args.out.join("report.csv"), &rows)?;
    let md = markdown::markdown(&rows, &args, ref_m);
    skin_core::atomic::write_atomic(&args.out.join("report.md"), md.as_bytes())?;
    plot::plot(&args.out.join("report.png"), &rows)?;
    println!("{md}");
    for f in ["report.md", "report.csv", "report.png"] {
        println!("wrote {}", args.out.join(f).display());
    }
    Ok(())
}

/// The re-tessellated block: `frame` subdivided once (linear: the same surface, four times the
/// triangles, every original vertex kept), shaded from the rest caches through their (u,v) and
/// traced on the subdivided mesh, both measured at the original vertices against a reference
/// traced on the subdivided mesh (at a quarter of the reference K, at least four times the
/// methods' largest K). Demo bust only: on LeePerrySmith the subdivided reference would trace
/// four times the head's points and dominate the report's time.
fn retessellated(
    rows: &mut Vec<Row>,
    case: &Case,
    dname: &str,
    frame: &Mesh,
    rest_caches: &[(u32, CacheBuf)],
    args: &Args,
    ref_m: u32,
) -> Result<()> {
    let scene = &case.scene;
    let fine = subdivide::linear(frame);
    let orig = original_vertices(frame, &fine)?;
    let pick = |v: &[Vec3]| orig.iter().map(|&i| v[i]).collect::<Vec<Vec3>>();
    println!(
        "skin-report: {} {dname}: subdivided reference ({} points)",
        case.name,
        fine.positions.len()
    );
    // A quarter of the reference K (at least four times the methods' largest): the subdivided
    // mesh has four times the points, and this block compares cached with traced on it, whose
    // errors the reference's own noise inflates alike.
    let max_k = args.ks.iter().copied().max().unwrap_or(1);
    let ref_k = (args.reference_k / 4).max(4 * max_k).min(args.reference_k);
    let reference = shade(
        &reference(&fine, scene, ref_k, ref_m)?,
        scene,
        &fine,
        IrradianceMode::Exact,
    )?;
    let (ref_front, ref_back) = (pick(&reference.front), pick(&reference.back));
    let mut push =
        |method: &'static str, k: u32, front: &[Vec3], back: &[Vec3], s: &Shaded, time: f64| {
            rows.push(Row {
                method,
                k,
                mesh: case.name.clone(),
                deformation: dname.to_string(),
                time_s: time,
                front: rel_rmse(front, &ref_front),
                back: rel_rmse(back, &ref_back),
                image: image_rmse(&s.image, &reference.image),
                p99: p99_rel(front, &ref_front),
                temporal: None,
                phases: None,
            });
        };
    for (k, c) in rest_caches {
        // The rest cache's points are the rest vertices, mapped onto the subdivided mesh by uv.
        let s = shade(c, scene, &fine, IrradianceMode::Vertex)?;
        push("cached-retess", *k, &s.front, &s.back, &s, s.secs);
    }
    for &k in &args.ks {
        let (c, tp) = prepass(&fine, scene, k, method_sampler(scene), true)?;
        let s = shade(&c, scene, &fine, IrradianceMode::Vertex)?;
        push(
            "traced-retess",
            k,
            &pick(&s.front),
            &pick(&s.back),
            &s,
            tp + s.secs,
        );
    }
    Ok(())
}
