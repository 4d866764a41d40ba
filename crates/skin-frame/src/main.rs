//! `skin-frame --cache CACHE.skc --mesh FRAME.glb [-o OUT.exr|OUT.png]`: shade one deformed frame,
//! a sequence of per-frame meshes (`--frames LIST` with `####` in `--mesh`), or a rigged glTF's
//! own animation (`--animation NAME --frames LIST`), from the cache, without tracing.
//!
//! Exit status: 0 done, 1 bad input, 2 usage, 3 an output could not be written, 130/143
//! interrupted (see `skin_core::cli`).

use anyhow::{Context, Result};
use clap::Parser;
use skin_core::asset::PoseAt;
use skin_core::cache::Cache;
use skin_core::cli::{exit_status, LimitFlags, UsageError, EXIT_USAGE};
use skin_core::frames::{chunk, frame_path, has_frame_pattern, parse_chunk, parse_frame_list};
use skin_core::scene::Scene;
use skin_frame::renderer::EncodedFrame;
use skin_frame::report::FrameReport;
use skin_frame::scatter::IrradianceMode;
use skin_frame::{FrameError, FrameSettings, Outputs, Renderer, Timings};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// mimalloc, not the system allocator: every frame allocates and frees the same megabytes (the
/// camera's G-buffer and image, the triangle setups, the scatter's outputs), and glibc hands
/// them back to the OS on free, so each frame faulted them in again. On LeePerrySmith at K = 64
/// (12-frame sequence, medians, side by side) the raster phase took 21-23 ms with glibc and
/// 11-13 ms with mimalloc; glibc tuned never to trim or mmap did as well, which says the faults
/// were the whole difference. The pre-pass, measured the same way, gained nothing and keeps the
/// system allocator.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// A command-line error: exit status 2.
macro_rules! usage {
    ($($t:tt)*) => {
        return Err(anyhow::Error::new(UsageError(format!($($t)*))))
    };
}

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
    /// E at sample points: `vertex` (at mesh vertices, interpolated; a terminator's light
    /// clamped at the sample, and the shadow maps looked up for samples on triangles a shadow
    /// edge crosses), `exact` (at every sample, with every shadow lookup; within 0.003 of
    /// `vertex` in the image), or `vertex-only` (interpolated everywhere, for comparison).
    #[arg(long, default_value = "vertex")]
    irradiance: String,
    /// Shade with the plain estimator even where the cache has the ratio estimator's
    /// normalisation (noisier; for comparison).
    #[arg(long)]
    no_ratio: bool,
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
    /// Skip frames whose outputs all exist already (every output is written whole, by rename,
    /// so one that exists is complete): a killed farm task resumes where it stopped.
    #[arg(long)]
    skip_existing: bool,
    /// Progress for farm dashboards: one JSON line per frame appended as it finishes (frame,
    /// outputs, status `rendered` or `skipped`, timings in ms, samples, warnings).
    #[arg(long)]
    log_json: Option<PathBuf>,
    #[command(flatten)]
    limits: LimitFlags,
}

fn main() {
    if let Err(e) = skin_core::cli::exit_on_signals("skin-frame") {
        eprintln!("skin-frame: warning: cannot catch SIGINT/SIGTERM ({e}); an interrupted run may leave a temporary file");
    }
    if let Err(e) = run() {
        eprintln!("skin-frame: error: {e:#}");
        std::process::exit(exit_status(e.chain(), |c| match c.downcast_ref() {
            Some(skin_frame::FrameError::Skin(s)) => Some(s),
            _ => None,
        }));
    }
}

/// Every output of one frame that exists and is not empty (what `--skip-existing` asks).
fn all_exist(paths: &[&Path]) -> bool {
    !paths.is_empty()
        && paths
            .iter()
            .all(|p| std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.len() > 0))
}

fn run() -> Result<()> {
    let args = Args::try_parse().unwrap_or_else(|e| {
        let _ = e.print();
        std::process::exit(if e.use_stderr() { EXIT_USAGE } else { 0 });
    });
    if args.output.is_none() && args.scatter_map.is_none() && args.dump_points.is_none() {
        usage!("nothing to write: give -o OUT.exr|OUT.png, --scatter-map MAP.exr or --dump-points FILE.csv");
    }
    let irradiance = match args.irradiance.as_str() {
        "vertex" => IrradianceMode::Vertex,
        "exact" => IrradianceMode::Exact,
        "vertex-only" => IrradianceMode::VertexOnly,
        other => usage!("--irradiance `{other}`: expected `vertex`, `exact` or `vertex-only`"),
    };
    if !(1..=8).contains(&args.spp) {
        usage!("--spp {}: expected 1 to 8", args.spp);
    }
    if !(16..=16384).contains(&args.shadow_res) {
        usage!("--shadow-res {}: expected 16 to 16384", args.shadow_res);
    }
    if !(args.fps.is_finite() && args.fps > 0.0) {
        usage!(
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
    // The first frame of the whole list (before any --chunk): the camera is framed on it.
    let mut first_frame: Option<u32> = None;
    let frames: Option<Vec<u32>> = match &args.frames {
        Some(f) => {
            let mut list = parse_frame_list(f).map_err(UsageError)?;
            first_frame = list.first().copied();
            if let Some(c) = &args.chunk {
                let (i, n) = parse_chunk(c).map_err(UsageError)?;
                list = chunk(&list, i, n).to_vec();
            }
            if args.animation.is_none() && !has_frame_pattern(&args.mesh) {
                usage!("--frames without --animation needs `####` in --mesh for the frame number (or --animation NAME to play the mesh's own animation)");
            }
            for (flag, p) in &outputs[..3] {
                if let Some(p) = p.as_ref().filter(|p| !has_frame_pattern(p)) {
                    if list.len() > 1 {
                        usage!("{flag} {}: with several frames every output needs `####` for the frame number, or each frame would overwrite the last", p.display());
                    }
                }
            }
            Some(list)
        }
        None => {
            if args.animation.is_some() {
                usage!("--animation needs --frames (e.g. --frames 1-24): frame f is posed at f / --fps seconds");
            }
            if args.chunk.is_some() {
                usage!("--chunk splits a frame list: give --frames too");
            }
            for (flag, p) in outputs {
                if let Some(p) = p.as_ref().filter(|p| has_frame_pattern(p)) {
                    usage!(
                        "{flag} {} has `#` for a frame number but there is no --frames",
                        p.display()
                    );
                }
            }
            None
        }
    };
    for p in [&args.output, &args.scatter_map].into_iter().flatten() {
        if let Err(e) = skin_frame::output::format_of(p) {
            usage!("{e}");
        }
    }
    let scene = match &args.scene {
        Some(p) => Scene::load(p)?,
        None => Scene::default(),
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()
        .context("starting the worker threads")?;
    // Map and validate the cache once for the whole sequence; its size bounds what the
    // resolution allocates (a few times the file).
    let limits = args.limits.limits();
    if let Ok(m) = std::fs::metadata(&args.cache) {
        skin_core::limits::Limits::check(
            m.len(),
            limits.max_cache_bytes,
            &format!("cache {}: bytes", args.cache.display()),
            "--max-cache-mb",
        )
        .map_err(anyhow::Error::msg)?;
    }
    let cache = Cache::open(&args.cache)?;
    // Validated on the frame's workers (its checksums and index checks run in parallel).
    let view = pool.install(|| cache.view())?;
    let list: Vec<Option<u32>> = match &frames {
        Some(l) => l.iter().map(|&f| Some(f)).collect(),
        None => vec![None],
    };
    let samples = (view.front_len() + view.back_len()) as u64;
    let available = skin_core::limits::memory_available();
    let pack_samples = skin_frame::packed::pack_for_sequence(list.len(), samples, available);
    if list.len() > 1 && !pack_samples {
        eprintln!(
            "skin-frame: note: packing the cache's {samples} samples for the sequence would take {:.1} GB, more than half the {:.1} GB of memory available: decoding each point's samples as the scatter reaches them instead, every frame (the same images, a slower scatter)",
            samples as f64 * std::mem::size_of::<skin_frame::packed::HotSample>() as f64 / 1e9,
            available.unwrap_or(0) as f64 / 1e9
        );
    }
    let settings = FrameSettings {
        irradiance,
        spp: args.spp,
        shadow_res: args.shadow_res,
        ratio_estimator: !args.no_ratio,
        limits,
        // A single frame (a farm task's one frame) decodes its samples as it goes; so does a
        // sequence whose packed records would not fit (`packed::pack_for_sequence`).
        pack_samples,
        ..FrameSettings::default()
    };
    let mut renderer = Renderer::new(view, &args.cache, scene, settings)?;
    let json_per_frame = args
        .stats_json
        .as_ref()
        .is_some_and(|p| has_frame_pattern(p));
    let mut json_lines = String::new();
    let mut warned = 0;
    let mut log = match &args.log_json {
        Some(p) => Some(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .map_err(|e| skin_core::SkinError::Write {
                    path: p.clone(),
                    error: e,
                })?,
        ),
        None => None,
    };
    // One line per frame in a single write, so that a dashboard tailing the file never reads
    // half a line.
    let mut log_line = |value: serde_json::Value| -> Result<()> {
        if let (Some(f), Some(p)) = (log.as_mut(), &args.log_json) {
            let mut line = serde_json::to_string(&value)?;
            line.push('\n');
            f.write_all(line.as_bytes())
                .map_err(|e| skin_core::SkinError::Write {
                    path: p.clone(),
                    error: e,
                })?;
        }
        Ok(())
    };
    // A frame done: rendered (its files written: its summary, `wrote` lines, stats and log
    // line) or skipped. Every frame's lines come through here, in frame order.
    let mut announce = |done: Done| -> Result<()> {
        let (report, meta) = match done {
            Done::Skipped { frame, written } => {
                let name = frame.map_or_else(|| "the frame".to_string(), |f| format!("frame {f}"));
                println!("skipped {name}: its outputs exist");
                return log_line(serde_json::json!({
                    "frame": frame,
                    "status": "skipped",
                    "outputs": written,
                }));
            }
            Done::Rendered(done) => *done,
        };
        println!("{}", report.summary());
        for p in [
            &meta.outputs.image,
            &meta.outputs.scatter_map,
            &meta.outputs.dump_points,
        ]
        .into_iter()
        .flatten()
        {
            println!("wrote {}", p.display());
        }
        if args.stats_json.is_some() {
            let line = serde_json::to_string(&report)?;
            match &meta.per_frame_json {
                Some(p) => {
                    skin_core::atomic::write_atomic(p, format!("{line}\n").as_bytes())?;
                    println!("wrote {}", p.display());
                }
                None => {
                    json_lines.push_str(&line);
                    json_lines.push('\n');
                }
            }
        }
        log_line(serde_json::json!({
            "frame": report.frame,
            "status": "rendered",
            "outputs": meta.written,
            "timings_ms": report.timings,
            "total_ms": report.timings.total(),
            "points": report.points,
            "points_shaded": report.points_shaded,
            "samples": report.samples,
            "samples_per_s": report.samples_per_s,
            "warnings": report.warnings,
        }))
    };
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
        // Frame the camera on the list's first frame whichever frame this task renders first
        // (see Renderer::frame_camera_on).
        if let Some(first) = first_frame.filter(|_| renderer.scene.camera.is_none()) {
            match character.as_mut() {
                Some((ch, mesh, index, _)) => {
                    ch.pose_into(
                        PoseAt::Animation {
                            index: *index,
                            time: first as f32 / args.fps,
                        },
                        mesh,
                    );
                    renderer.frame_camera_on(mesh);
                }
                None => {
                    // Not fatal: a task whose own frames are all there still renders, framed on
                    // its own first frame (and says that chunks may then differ).
                    let path = frame_path(&args.mesh, first);
                    match renderer.load_mesh(&path) {
                        Ok((mesh, _)) => renderer.frame_camera_on(&mesh),
                        Err(e) => eprintln!(
                            "skin-frame: warning: cannot read the list's first frame to frame the camera on ({e}); framing on this task's first frame instead, so its images may differ from other chunks'"
                        ),
                    }
                }
            }
        }
        // The frame whose files are being written while the next one computes (a sequence's
        // write is mostly fsync waits: LeePerrySmith at 64/32, about 3 of its 4 ms). Its
        // summary, `wrote` lines and log line come once the files are on disk, in frame order.
        let mut in_flight = InFlight(None);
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
            let per_frame_json = json_per_frame
                .then(|| {
                    args.stats_json
                        .as_ref()
                        .map(|p| frame_path(p, f.unwrap_or(0)))
                })
                .flatten();
            let written: Vec<PathBuf> = [
                &outputs.image,
                &outputs.scatter_map,
                &outputs.dump_points,
                &per_frame_json,
            ]
            .into_iter()
            .flatten()
            .cloned()
            .collect();
            if args.skip_existing
                && all_exist(&written.iter().map(|p| p.as_path()).collect::<Vec<_>>())
            {
                if let Some(done) = in_flight.finish()? {
                    announce(done)?;
                }
                announce(Done::Skipped { frame: f, written })?;
                continue;
            }
            let encoded = match character.as_mut() {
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
                    let mut e = renderer.encode(mesh, &extras, &label, &outputs, timings)?;
                    e.report.frame = f;
                    e.report.time_s = Some(time);
                    e
                }
                None => {
                    let mesh = f.map_or_else(|| args.mesh.clone(), |f| frame_path(&args.mesh, f));
                    let mut e = renderer.encode_frame(&mesh, &outputs)?;
                    e.report.frame = f;
                    e
                }
            };
            for w in &renderer.warnings[warned..] {
                eprintln!("skin-frame: warning: {w}");
            }
            warned = renderer.warnings.len();
            if let Some(done) = in_flight.finish()? {
                announce(done)?;
            }
            in_flight.start(
                encoded,
                Written {
                    outputs,
                    written,
                    per_frame_json,
                },
            );
        }
        if let Some(done) = in_flight.finish()? {
            announce(done)?;
        }
        Ok(())
    })?;
    if let (Some(p), false) = (&args.stats_json, json_per_frame) {
        skin_core::atomic::write_atomic(p, json_lines.as_bytes())?;
    }
    Ok(())
}

/// What is said about a rendered frame once its files are on disk.
struct Written {
    outputs: Outputs,
    /// Every file of the frame, the per-frame stats included (the log line's `outputs`).
    written: Vec<PathBuf>,
    per_frame_json: Option<PathBuf>,
}

/// A frame finished, in the order the list gives them.
enum Done {
    Rendered(Box<(FrameReport, Written)>),
    Skipped {
        frame: Option<u32>,
        written: Vec<PathBuf>,
    },
}

/// The frame whose files a writer thread is writing while the next frame computes: at most one,
/// so a sequence holds at most two frames' encoded files. Dropped early (an error elsewhere ends
/// the run) it still waits for the thread: the process must not exit in the middle of a write,
/// which would leave the temporary file behind.
struct InFlight(
    Option<(
        std::thread::JoinHandle<Result<FrameReport, FrameError>>,
        Written,
    )>,
);

impl InFlight {
    /// Hand `frame`'s files to a writer thread (the previous frame must be finished).
    fn start(&mut self, frame: EncodedFrame, meta: Written) {
        debug_assert!(self.0.is_none(), "a frame is still being written");
        self.0 = Some((std::thread::spawn(move || frame.write()), meta));
    }

    /// Wait for the frame being written, if any: its report, write time included, or the
    /// write's error (exit status 3, as a frame written in place would give).
    fn finish(&mut self) -> Result<Option<Done>> {
        let Some((thread, meta)) = self.0.take() else {
            return Ok(None);
        };
        let report = thread
            .join()
            .map_err(|_| anyhow::anyhow!("internal: the frame writer thread panicked"))??;
        Ok(Some(Done::Rendered(Box::new((report, meta)))))
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        if let Some((thread, _)) = self.0.take() {
            let _ = thread.join();
        }
    }
}
