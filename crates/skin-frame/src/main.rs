//! `skin-frame --cache CACHE.skc --mesh FRAME.glb [-o OUT.exr|OUT.png]`: shade one deformed frame
//! (or a sequence with `--frames A-B` and `####` in the paths) from the cache, without tracing.

use anyhow::{bail, Context, Result};
use clap::Parser;
use skin_core::cache::Cache;
use skin_core::scene::Scene;
use skin_frame::scatter::IrradianceMode;
use skin_frame::{frame_path, parse_frames, FrameSettings, Outputs, Renderer};
use std::path::PathBuf;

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
    /// The frame's mesh (glTF 2.0). With --frames, `####` stands for the zero-padded frame number.
    #[arg(long)]
    mesh: PathBuf,
    /// Scene file (TOML): material, lights, camera.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// The image: .exr (linear float) or .png (sRGB). `####` as in --mesh.
    #[arg(short = 'o', long = "output")]
    output: Option<PathBuf>,
    /// S over the UV layout (needs a cache of texel points), .exr or .png.
    #[arg(long)]
    scatter_map: Option<PathBuf>,
    /// CSV of every shading point: u,v,x,y,z,front_r,front_g,front_b,back_r,back_g,back_b.
    #[arg(long)]
    dump_points: Option<PathBuf>,
    /// E at sample points: `vertex` (at mesh vertices, interpolated) or `exact` (at every sample).
    #[arg(long, default_value = "vertex")]
    irradiance: String,
    /// Frame range A-B; `####` in --mesh and the outputs becomes the zero-padded frame number.
    #[arg(long)]
    frames: Option<String>,
    /// Supersampling: N x N camera samples per pixel.
    #[arg(long, default_value_t = 1)]
    spp: u32,
    /// Shadow-map resolution (directional and spot lights; point lights use six faces of half).
    #[arg(long, default_value_t = skin_frame::lighting::DEFAULT_SHADOW_RES)]
    shadow_res: u32,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Write each frame's report as JSON (one object per line).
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
        other => bail!("--irradiance `{other}`: expected `vertex` or `exact`"),
    };
    if !(1..=8).contains(&args.spp) {
        bail!("--spp {}: expected 1 to 8", args.spp);
    }
    if !(16..=16384).contains(&args.shadow_res) {
        bail!("--shadow-res {}: expected 16 to 16384", args.shadow_res);
    }
    let frames = match &args.frames {
        Some(f) => {
            let r = parse_frames(f).map_err(anyhow::Error::msg)?;
            if !args.mesh.to_string_lossy().contains('#') {
                bail!("--frames needs `####` in --mesh to stand for the frame number");
            }
            for (flag, p) in [
                ("-o", &args.output),
                ("--scatter-map", &args.scatter_map),
                ("--dump-points", &args.dump_points),
            ] {
                if let Some(p) = p.as_ref().filter(|p| !p.to_string_lossy().contains('#')) {
                    bail!("{flag} {}: with --frames every output needs `####` for the frame number, or each frame would overwrite the last", p.display());
                }
            }
            Some(r)
        }
        None => None,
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
    };
    let mut renderer = Renderer::new(view, &args.cache, scene, settings)?;
    for w in &renderer.warnings {
        eprintln!("skin-frame: warning: {w}");
    }
    let list: Vec<Option<u32>> = match frames {
        Some((a, b)) => (a..=b).map(Some).collect(),
        None => vec![None],
    };
    let mut json_lines = String::new();
    pool.install(|| -> Result<()> {
        for f in list {
            let sub = |p: &Option<PathBuf>| {
                p.as_ref()
                    .map(|p| f.map_or_else(|| p.clone(), |f| frame_path(p, f)))
            };
            let mesh = f.map_or_else(|| args.mesh.clone(), |f| frame_path(&args.mesh, f));
            let outputs = Outputs {
                image: sub(&args.output),
                scatter_map: sub(&args.scatter_map),
                dump_points: sub(&args.dump_points),
            };
            let report = renderer.render_frame(&mesh, &outputs)?;
            println!("{}", report.summary());
            for p in [&outputs.image, &outputs.scatter_map, &outputs.dump_points]
                .into_iter()
                .flatten()
            {
                println!("wrote {}", p.display());
            }
            if args.stats_json.is_some() {
                json_lines.push_str(&serde_json::to_string(&report)?);
                json_lines.push('\n');
            }
        }
        Ok(())
    })?;
    if let Some(p) = &args.stats_json {
        skin_core::atomic::write_atomic(p, json_lines.as_bytes())?;
    }
    Ok(())
}
