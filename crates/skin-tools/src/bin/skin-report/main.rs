//! `skin-report`: speed against error, against converged references.
//!
//! For each mesh and deformation, and each K in the list (back rays M = K/2 alongside), it times
//! and measures:
//! - `cached`: the rest-pose cache (mis, quantised) shaded on the deformed mesh (vertex irradiance);
//! - `traced`: the paper's uncached path, the pre-pass run on the deformed mesh, then the frame;
//! - `cached-paper` / `traced-paper`: the same with the paper's sampler (3.1.0), plus K = 200;
//! - `cached-exact`: E at every sample instead of interpolated from vertices;
//! - `cached-full`: full-precision cache records instead of quantised ones.
//!
//! The reference for a frame is the mis pre-pass on that frame's own mesh at `--reference-k`
//! (default 4096; back rays K/4), full precision, shaded with exact irradiance. Errors: relative
//! RMSE of front and back over the shading points, p99 of the per-point relative error of front,
//! relative RMSE of the image; temporal: mean absolute difference of front between two
//! consecutive frames (deformation magnitudes 0.9 m and m) minus the reference's.
//!
//! Writes `report.md`, `report.csv` and `report.png` (error against time, log-log) to `--out`.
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
use skin_frame::scatter::IrradianceMode;
use skin_frame::shade::Image;
use skin_frame::{FrameSettings, Renderer};
use skin_prepass::sampler::FrontSampler;
use skin_prepass::PrepassParams;
use skin_tools::metrics::{mean_abs_diff, p99_rel, rel_rmse};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

const DEMO_SCENE: &str = include_str!("../../../../fixtures/demo-scene.toml");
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
    /// K of the converged reference (back rays K/4).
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
) -> Result<(CacheBuf, f64)> {
    let t = Instant::now();
    let layout = UvLayout::analyse(mesh, 1024);
    let params = PrepassParams {
        front_probes: k,
        back_rays: m,
        sampler,
        quantised,
        seed,
        ..PrepassParams::from_scene(scene)
    };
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
    prepass_with(mesh, scene, k, (k / 2).max(1), sampler, quantised, 11)
}

/// The converged reference's pre-pass: mis, K/4 back rays, full precision, its own seed.
fn reference(mesh: &Mesh, scene: &Scene, k: u32) -> Result<CacheBuf> {
    Ok(prepass_with(mesh, scene, k, (k / 4).max(1), FrontSampler::Mis, false, 99)?.0)
}

struct Shaded {
    front: Vec<Vec3>,
    back: Vec<Vec3>,
    image: Image,
    secs: f64,
}

/// One frame job as a farm would run it: a fresh renderer (uv resolution included), the image.
fn shade(cache: &CacheBuf, scene: &Scene, mesh: &Mesh, mode: IrradianceMode) -> Result<Shaded> {
    let t = Instant::now();
    let mut r = Renderer::new(
        cache.view()?,
        Path::new("report.skc"),
        scene.clone(),
        FrameSettings {
            irradiance: mode,
            ..FrameSettings::default()
        },
    )?;
    let f = r.evaluate(
        mesh,
        &GltfExtras::default(),
        "report",
        true,
        Default::default(),
    )?;
    let secs = t.elapsed().as_secs_f64();
    let Some(image) = f.image else {
        bail!("the frame produced no image")
    };
    Ok(Shaded {
        front: f.points.iter().map(|p| p.front).collect(),
        back: f.points.iter().map(|p| p.back).collect(),
        image,
        secs,
    })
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
        let mut rest_mis = Vec::new();
        let mut rest_full = Vec::new();
        let mut rest_paper = Vec::new();
        for &k in &args.ks {
            rest_mis.push((k, prepass(&case.rest, scene, k, FrontSampler::Mis, true)?.0));
            rest_full.push((
                k,
                prepass(&case.rest, scene, k, FrontSampler::Mis, false)?.0,
            ));
        }
        for &k in &paper_ks {
            rest_paper.push((
                k,
                prepass(
                    &case.rest,
                    scene,
                    k,
                    FrontSampler::Paper { reprobe: true },
                    true,
                )?
                .0,
            ));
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
                &reference(&frame_b, scene, args.reference_k)?,
                scene,
                &frame_b,
                IrradianceMode::Exact,
            )?;
            let ref_a = shade(
                &reference(&frame_a, scene, args.reference_k)?,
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
                    });
                };
            for (k, c) in &rest_mis {
                // Median of three: frame times are short and the machine is shared.
                let mut runs = Vec::new();
                for _ in 0..3 {
                    runs.push(shade(c, scene, &frame_b, IrradianceMode::Vertex)?);
                }
                runs.sort_by(|a, b| a.secs.total_cmp(&b.secs));
                let s = runs.swap_remove(1);
                let a = shade(c, scene, &frame_a, IrradianceMode::Vertex)?;
                let temporal = mean_abs_diff(&s.front, &a.front) - ref_temporal;
                push("cached", *k, &s, s.secs, Some(temporal));
                let e = shade(c, scene, &frame_b, IrradianceMode::Exact)?;
                push("cached-exact", *k, &e, e.secs, None);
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
                let (cb, tp) = prepass(&frame_b, scene, k, FrontSampler::Mis, true)?;
                let s = shade(&cb, scene, &frame_b, IrradianceMode::Vertex)?;
                let (ca, _) = prepass(&frame_a, scene, k, FrontSampler::Mis, true)?;
                let a = shade(&ca, scene, &frame_a, IrradianceMode::Vertex)?;
                let temporal = mean_abs_diff(&s.front, &a.front) - ref_temporal;
                push("traced", k, &s, tp + s.secs, Some(temporal));
            }
            for &k in &paper_ks {
                let (cb, tp) = prepass(
                    &frame_b,
                    scene,
                    k,
                    FrontSampler::Paper { reprobe: true },
                    true,
                )?;
                let s = shade(&cb, scene, &frame_b, IrradianceMode::Vertex)?;
                push("traced-paper", k, &s, tp + s.secs, None);
            }
            println!("skin-report: {} {dname} done", case.name);
        }
    }
    write_csv(&args.out.join("report.csv"), &rows)?;
    let md = markdown(&rows, &args);
    skin_core::atomic::write_atomic(&args.out.join("report.md"), md.as_bytes())?;
    plot(&args.out.join("report.png"), &rows)?;
    println!("{md}");
    for f in ["report.md", "report.csv", "report.png"] {
        println!("wrote {}", args.out.join(f).display());
    }
    Ok(())
}

fn write_csv(path: &Path, rows: &[Row]) -> Result<()> {
    let mut s = String::from("method,K,mesh,deformation,time_s,front_rel_rmse,back_rel_rmse,image_rel_rmse,p99_rel_err,temporal_excess\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{}",
            r.method,
            r.k,
            r.mesh,
            r.deformation,
            r.time_s,
            r.front,
            r.back,
            r.image,
            r.p99,
            r.temporal.map(|t| format!("{t:.6}")).unwrap_or_default()
        );
    }
    skin_core::atomic::write_atomic(path, s.as_bytes())?;
    Ok(())
}

fn find<'a>(rows: &'a [Row], method: &str, k: u32, mesh: &str, d: &str) -> Option<&'a Row> {
    rows.iter()
        .find(|r| r.method == method && r.k == k && r.mesh == mesh && r.deformation == d)
}

fn markdown(rows: &[Row], args: &Args) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Speed against error\n");
    let _ = writeln!(
        s,
        "Generated by `skin-report` ({} threads). Reference: mis pre-pass at K = {} (back K/4) on each frame's own mesh, full-precision records, exact irradiance. \
         Errors are relative RMSE over shading points (front, back) or pixels (image), p99 of the per-point relative front error; \
         temporal = mean |front(frame) - front(previous frame)| minus the reference's (deformation magnitude 0.9 m to m). \
         Times: cached = one frame job (uv resolution, lighting, scatter, a {}x{} image; median of 3); traced = pre-pass on the frame's mesh + the same frame job.\n",
        rayon::current_num_threads(),
        args.reference_k,
        args.image,
        args.image
    );
    let mut groups: Vec<(String, String)> = Vec::new();
    for r in rows {
        if !groups.contains(&(r.mesh.clone(), r.deformation.clone())) {
            groups.push((r.mesh.clone(), r.deformation.clone()));
        }
    }
    for (mesh, d) in &groups {
        let _ = writeln!(s, "## {mesh}, {d}\n");
        let _ = writeln!(s, "| K | cached s | cached front | traced s | traced front | speed-up | cached back | traced back | cached image | traced image | cached p99 | traced p99 | cached temporal | traced temporal |");
        let _ = writeln!(
            s,
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
        );
        let mut ks: Vec<u32> = rows
            .iter()
            .filter(|r| &r.mesh == mesh && &r.deformation == d && r.method == "cached")
            .map(|r| r.k)
            .collect();
        ks.sort();
        for &k in &ks {
            if let (Some(c), Some(t)) = (
                find(rows, "cached", k, mesh, d),
                find(rows, "traced", k, mesh, d),
            ) {
                let _ = writeln!(
                    s,
                    "| {k} | {:.3} | {:.4} | {:.3} | {:.4} | {:.1}x | {:.4} | {:.4} | {:.4} | {:.4} | {:.3} | {:.3} | {:.2e} | {:.2e} |",
                    c.time_s,
                    c.front,
                    t.time_s,
                    t.front,
                    t.time_s / c.time_s,
                    c.back,
                    t.back,
                    c.image,
                    t.image,
                    c.p99,
                    t.p99,
                    c.temporal.unwrap_or(0.0),
                    t.temporal.unwrap_or(0.0)
                );
            }
        }
        let _ = writeln!(
            s,
            "\nSamplers, irradiance, record precision (front relative RMSE):\n"
        );
        let _ = writeln!(
            s,
            "| K | cached (mis) | cached-paper | traced-paper | cached-exact | cached-full |"
        );
        let _ = writeln!(s, "|---:|---:|---:|---:|---:|---:|");
        let mut pks: Vec<u32> = rows
            .iter()
            .filter(|r| &r.mesh == mesh && &r.deformation == d && r.method == "cached-paper")
            .map(|r| r.k)
            .collect();
        pks.sort();
        for &k in &pks {
            let f = |m: &str| {
                find(rows, m, k, mesh, d)
                    .map(|r| format!("{:.4}", r.front))
                    .unwrap_or_else(|| "-".into())
            };
            let _ = writeln!(
                s,
                "| {k} | {} | {} | {} | {} | {} |",
                f("cached"),
                f("cached-paper"),
                f("traced-paper"),
                f("cached-exact"),
                f("cached-full")
            );
        }
        // The issue's two targets, stated as measured.
        if let (Some(c), Some(t)) = (
            find(rows, "cached", 64, mesh, d),
            find(rows, "traced", 64, mesh, d),
        ) {
            let _ = writeln!(
                s,
                "\nTarget 1 (K = 64): cached front error {:.4} vs traced {:.4} = {:.2}x (target <= 1.5x: {}); cached {:.1}x faster (target >= 50x: {}).",
                c.front,
                t.front,
                c.front / t.front,
                if c.front <= 1.5 * t.front { "met" } else { "not met" },
                t.time_s / c.time_s,
                if t.time_s >= 50.0 * c.time_s { "met" } else { "not met" }
            );
        }
        if let (Some(m), Some(p)) = (
            find(rows, "traced", 32, mesh, d),
            find(rows, "traced-paper", 200, mesh, d),
        ) {
            let _ = writeln!(
                s,
                "Target 2: mis at K = 32 front error {:.4}, paper at K = 200 {:.4} (target: mis <= paper: {}).\n",
                m.front,
                p.front,
                if m.front <= p.front { "met" } else { "not met" }
            );
        }
    }
    s
}

fn plot(path: &Path, rows: &[Row]) -> Result<()> {
    use plotters::prelude::*;
    let font = [
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
    ]
    .iter()
    .find_map(|p| std::fs::read(p).ok());
    let have_font = match font {
        Some(bytes) => {
            let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok()
        }
        None => false,
    };
    let mut groups: Vec<(String, String)> = Vec::new();
    for r in rows {
        if !groups.contains(&(r.mesh.clone(), r.deformation.clone())) {
            groups.push((r.mesh.clone(), r.deformation.clone()));
        }
    }
    let (w, h) = (900u32, 420 * groups.len().max(1) as u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        let areas = root.split_evenly((groups.len().max(1), 1));
        let methods = [
            "cached",
            "traced",
            "cached-paper",
            "traced-paper",
            "cached-exact",
            "cached-full",
        ];
        let colours = [
            RGBColor(200, 30, 30),
            RGBColor(30, 30, 200),
            RGBColor(230, 130, 20),
            RGBColor(20, 150, 150),
            RGBColor(120, 60, 160),
            RGBColor(60, 160, 60),
        ];
        for ((mesh, d), area) in groups.iter().zip(areas) {
            let sel: Vec<&Row> = rows
                .iter()
                .filter(|r| {
                    &r.mesh == mesh && &r.deformation == d && r.front > 0.0 && r.time_s > 0.0
                })
                .collect();
            if sel.is_empty() {
                continue;
            }
            let (tmin, tmax) = sel.iter().fold((f64::INFINITY, 0.0f64), |(a, b), r| {
                (a.min(r.time_s), b.max(r.time_s))
            });
            let (emin, emax) = sel.iter().fold((f64::INFINITY, 0.0f64), |(a, b), r| {
                (a.min(r.front), b.max(r.front))
            });
            let mut chart = ChartBuilder::on(&area);
            chart.margin(12);
            if have_font {
                chart
                    .caption(
                        format!("{mesh}, {d}: front error vs time"),
                        ("sans-serif", 18),
                    )
                    .x_label_area_size(36)
                    .y_label_area_size(56);
            }
            let mut chart = chart
                .build_cartesian_2d(
                    (tmin * 0.8..tmax * 1.25).log_scale(),
                    (emin * 0.8..emax * 1.25).log_scale(),
                )
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            if have_font {
                chart
                    .configure_mesh()
                    .x_desc("time per frame (s)")
                    .y_desc("front relative RMSE")
                    .x_label_formatter(&|v| format!("{v:.3}"))
                    .y_label_formatter(&|v| format!("{v:.3}"))
                    .draw()
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            for (m, c) in methods.iter().zip(colours) {
                let mut pts: Vec<(f64, f64)> = sel
                    .iter()
                    .filter(|r| r.method == *m)
                    .map(|r| (r.time_s, r.front))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                if pts.is_empty() {
                    continue;
                }
                let series = chart
                    .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
                if have_font {
                    series.label(*m).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                    });
                }
                chart
                    .draw_series(pts.iter().map(|p| Circle::new(*p, 3, c.filled())))
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            if have_font {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .draw()
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
        }
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    if !have_font {
        println!("skin-report: no DejaVuSans.ttf found; report.png has curves but no text");
    }
    let img =
        image::RgbImage::from_raw(w, h, buf).ok_or_else(|| anyhow::anyhow!("plot buffer size"))?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)?;
    skin_core::atomic::write_atomic(path, &out.into_inner())?;
    Ok(())
}
