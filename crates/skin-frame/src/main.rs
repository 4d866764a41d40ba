//! `skin-frame --cache CACHE.skc --mesh FRAME.glb [-o OUT.exr|OUT.png]`: shade one deformed frame,
//! a sequence of per-frame meshes (`--frames LIST` with `####` in `--mesh`), or a rigged glTF's
//! own animation (`--animation NAME --frames LIST`), from the cache, without tracing.

use anyhow::{bail, Context, Result};
use clap::Parser;
use skin_core::asset::PoseAt;
use skin_core::cache::Cache;
use skin_core::frames::{chunk, frame_path, has_frame_pattern, parse_chunk, parse_frame_list};
use skin_core::scene::Scene;
use skin_frame::scatter::IrradianceMode;
use skin_frame::{FrameSettings, Outputs, Renderer, Timings};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(
    name = "skin-frame",
    version,
    about = "Shade deformed frames from a skin-prepass UV cache, with no ray tracing"
)]
struct Args {
    /// The cache skin-prepass wrote for this character's rest pose.
    #[arg(long)]
    cache: PathBuf,
    /// The frame's mesh (glTF 2.0). With --frames and no --animation, `####` stands for the
    /// zero-padded frame number; with --animation, the one rigged glTF every frame is posed from.
    #[arg(long)]
    mesh: PathBuf,
    /// Scene file (TOML): material, lights, camera, units.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Play this animation of --mesh (its name, or its index): frame f is posed at time f / fps.
    #[arg(long)]
    animation: Option<String>,
    /// Frames per second of --animation.
    #[arg(long, default_value_t = 24.0)]
    fps: f32,
    /// Frames: `12`, `1-240`, `1-240x4` (every 4th), `1,5,9-12`. `####` in every output path
    /// becomes the zero-padded frame number.
    #[arg(long)]
    frames: Option<String>,
    /// Render only part I of N of the frame list (`3/8`), for a farm task.
    #[arg(long)]
    chunk: Option<String>,
    /// The image: .exr (linear float) or .png (sRGB).
    #[arg(short = 'o', long = "output")]
    output: Option<PathBuf>,
    /// S over the UV layout (needs a cache of texel points), .exr or .png.
    #[arg(long)]
    scatter_map: Option<PathBuf>,
    /// CSV of every shading point: u,v,x,y,z,front_r,front_g,front_b,back_r,back_g,back_b.
    #[arg(long)]
    dump_points: Option<PathBuf>,
    /// E at sample points: `vertex` (at mesh vertices, interpolated; exact where that is poor:
    /// across shadow edges, and for back hits close to P), `exact` (at every sample), or
    /// `vertex-only` (interpolated everywhere, for comparison).
    #[arg(long, default_value = "vertex")]
    irradiance: String,
    /// Supersampling: N x N camera samples per pixel.
    #[arg(long, default_value_t = 1)]
    spp: u32,
    /// Shadow-map resolution (directional and spot lights; point lights use six faces of half).
    #[arg(long, default_value_t = skin_frame::lighting::DEFAULT_SHADOW_RES)]
    shadow_res: u32,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Each frame's report as JSON: one file per frame with `####`, else one object per line.
    #[arg(long)]
    stats_json: Option<PathBuf>,
}

fn main() {
    if let Err(e) = run() {
        eprintln!("skin-frame: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args = Args::try_parse().unwrap_or_else(|e| {
        let _ = e.print();
        std::process::exit(if e.use_stderr() { 1 } else { 0 });
    });
    if args.output.is_none() && args.scatter_map.is_none() && args.dump_points.is_none() {
        bail!("nothing to write: give -o OUT.exr|OUT.png, --scatter-map MAP.exr or --dump-points FILE.csv");
    }
    let irradiance = match args.irradiance.as_str() {
        "vertex" => IrradianceMode::Vertex,
        "exact" => IrradianceMode::Exact,
        "vertex-only" => IrradianceMode::VertexOnly,
        other => bail!("--irradiance `{other}`: expected `vertex`, `exact` or `vertex-only`"),
    };
    if !(1..=8).contains(&args.spp) {
        bail!("--spp {}: expected 1 to 8", args.spp);
    }
    if !(16..=16384).contains(&args.shadow_res) {
        bail!("--shadow-res {}: expected 16 to 16384", args.shadow_res);
    }
    if !(args.fps.is_finite() && args.fps > 0.0) {
        bail!(
            "--fps {}: expected a positive number of frames per second",
            args.fps
        );
    }
    let outputs = [
        ("-o", &args.output),
        ("--scatter-map", &args.scatter_map),
        ("--dump-points", &args.dump_points),
        ("--stats-json", &args.stats_json),
    ];
    let frames: Option<Vec<u32>> = match &args.frames {
        Some(f) => {
            let mut list = parse_frame_list(f).map_err(anyhow::Error::msg)?;
            if let Some(c) = &args.chunk {
                let (i, n) = parse_chunk(c).map_err(anyhow::Error::msg)?;
                list = chunk(&list, i, n).to_vec();
            }
            if args.animation.is_none() && !has_frame_pattern(&args.mesh) {
                bail!("--frames without --animation needs `####` in --mesh for the frame number (or --animation NAME to play the mesh's own animation)");
            }
            for (flag, p) in &outputs[..3] {
                if let Some(p) = p.as_ref().filter(|p| !has_frame_pattern(p)) {
                    if list.len() > 1 {
                        bail!("{flag} {}: with several frames every output needs `####` for the frame number, or each frame would overwrite the last", p.display());
                    }
                }
            }
            Some(list)
        }
        None => {
            if args.animation.is_some() {
                bail!("--animation needs --frames (e.g. --frames 1-24): frame f is posed at f / --fps seconds");
            }
            if args.chunk.is_some() {
                bail!("--chunk splits a frame list: give --frames too");
            }
            for (flag, p) in outputs {
                if let Some(p) = p.as_ref().filter(|p| has_frame_pattern(p)) {
                    bail!(
                        "{flag} {} has `#` for a frame number but there is no --frames",
                        p.display()
                    );
                }
            }
            None
        }
    };
    let scene = match &args.scene {
        Some(p) => Scene::load(p)?,
        None => Scene::default(),
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()
        .context("starting the worker threads")?;
    // Map and validate the cache once for the whole sequence.
    let cache = Cache::open(&args.cache)?;
    let view = cache.view()?;
    let settings = FrameSettings {
        irradiance,
        spp: args.spp,
        shadow_res: args.shadow_res,
        ..FrameSettings::default()
    };
    let mut renderer = Renderer::new(view, &args.cache, scene, settings)?;
    let list: Vec<Option<u32>> = match &frames {
        Some(l) => l.iter().map(|&f| Some(f)).collect(),
        None => vec![None],
    };
    let json_per_frame = args
        .stats_json
        .as_ref()
        .is_some_and(|p| has_frame_pattern(p));
    let mut json_lines = String::new();
    let mut warned = 0;
    pool.install(|| -> Result<()> {
        // With --animation: the character once, posed per frame into one reused mesh.
        let mut character = match &args.animation {
            Some(name) => {
                let t0 = Instant::now();
                let (ch, mesh) = renderer.load_character(&args.mesh)?;
                let index = ch.find_animation(name)?;
                Some((ch, mesh, index, t0.elapsed().as_secs_f64() * 1e3))
            }
            None => None,
        };
        for f in list {
            let sub = |p: &Option<PathBuf>| {
                p.as_ref()
                    .map(|p| f.map_or_else(|| p.clone(), |f| frame_path(p, f)))
            };
            let outputs = Outputs {
                image: sub(&args.output),
                scatter_map: sub(&args.scatter_map),
                dump_points: sub(&args.dump_points),
            };
            let report = match character.as_mut() {
                Some((ch, mesh, index, load_ms)) => {
                    let frame = f.unwrap_or(0);
                    let time = frame as f32 / args.fps;
                    let t0 = Instant::now();
                    let extras = ch.pose_into(
                        PoseAt::Animation {
                            index: *index,
                            time,
                        },
                        mesh,
                    );
                    let timings = Timings {
                        load: std::mem::take(load_ms),
                        playback: t0.elapsed().as_secs_f64() * 1e3,
                        ..Timings::default()
                    };
                    let label = format!("{} '{}'", args.mesh.display(), ch.animations[*index].name);
                    let mut r = renderer.render(mesh, &extras, &label, &outputs, timings)?;
                    r.frame = f;
                    r.time_s = Some(time);
                    r
                }
                None => {
                    let mesh = f.map_or_else(|| args.mesh.clone(), |f| frame_path(&args.mesh, f));
                    let mut r = renderer.render_frame(&mesh, &outputs)?;
                    r.frame = f;
                    r
                }
            };
            for w in &renderer.warnings[warned..] {
                eprintln!("skin-frame: warning: {w}");
            }
            warned = renderer.warnings.len();
            println!("{}", report.summary());
            for p in [&outputs.image, &outputs.scatter_map, &outputs.dump_points]
                .into_iter()
                .flatten()
            {
                println!("wrote {}", p.display());
            }
            if let Some(pattern) = &args.stats_json {
                let line = serde_json::to_string(&report)?;
                if json_per_frame {
                    let p = frame_path(pattern, f.unwrap_or(0));
                    skin_core::atomic::write_atomic(&p, format!("{line}\n").as_bytes())?;
                    println!("wrote {}", p.display());
                } else {
                    json_lines.push_str(&line);
                    json_lines.push('\n');
                }
            }
        }
        Ok(())
    })?;
    if let (Some(p), false) = (&args.stats_json, json_per_frame) {
        skin_core::atomic::write_atomic(p, json_lines.as_bytes())?;
    }
    Ok(())
}
