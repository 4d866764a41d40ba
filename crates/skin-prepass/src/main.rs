//! `skin-prepass REST.glb -o CACHE.skc`: trace the rest pose once, write the UV sample cache.
//!
//! Exit status: 0 done, 1 bad input, 2 usage, 3 the cache could not be written, 130/143
//! interrupted (see `skin_core::cli`).

use anyhow::{Context, Result};
use clap::Parser;
use skin_core::cli::{exit_status, LimitFlags, UsageError, EXIT_USAGE};
use skin_core::limits::Limits;
use skin_core::scene::Scene;
use skin_core::uv::UvLayout;
use skin_prepass::sampler::FrontSampler;
use skin_prepass::{PointsKind, PrepassParams};
use std::path::PathBuf;
use std::time::Instant;

/// A command-line error: exit status 2.
macro_rules! usage {
    ($($t:tt)*) => {
        return Err(anyhow::Error::new(UsageError(format!($($t)*))))
    };
}

#[derive(Parser, Debug)]
#[command(
    name = "skin-prepass",
    version,
    about = "Trace a character's rest pose once and cache the (u,v) of every shading point's scatter samples"
)]
struct Args {
    /// The rest-pose mesh (glTF 2.0, .glb or .gltf).
    rest: PathBuf,
    /// Where to write the cache (.skc). Written atomically: an existing file is replaced whole.
    #[arg(short = 'o', long = "output")]
    output: PathBuf,
    /// Scene file (TOML): material, lights, camera, units. Defaults apply where absent.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Take the rest pose from this animation of the glTF (its name or index), at --time.
    /// Default: the default scene with the nodes' own transforms and no animation.
    #[arg(long)]
    animation: Option<String>,
    /// Seconds into --animation for the rest pose.
    #[arg(long, default_value_t = 0.0)]
    time: f32,
    /// Shading points: `vertices` (one per mesh vertex) or `texels:N` (covered texels of an N x N grid).
    #[arg(long, default_value = "vertices")]
    points: PointsKind,
    /// Front-scatter probes per shading point (K).
    #[arg(long, default_value_t = skin_prepass::DEFAULT_FRONT_PROBES)]
    front: u32,
    /// Back-scatter rays per shading point (M).
    #[arg(long, default_value_t = skin_prepass::DEFAULT_BACK_RAYS)]
    back: u32,
    /// The ratio estimator's normalisation: frames multiply their front sums by each point's
    /// exact front kernel mass over the K-sample one (24 bytes per point are stored). Halves the
    /// front noise at K = 64. `quadrature` (the default) integrates the mass over the rest
    /// surface, with no rays; an integer F >= 2 estimates it with F times the K probes instead
    /// (the earlier method, about F times the front tracing); `off` (or 0): no normalisation.
    #[arg(long, default_value_t = skin_prepass::FrontNorm::DEFAULT)]
    norm_front: skin_prepass::FrontNorm,
    /// The same for back scatter: the cone's transmittance from F times M rays; 0 or 1: off (the
    /// default: it gains about 15% of back error at M = 32 for F times the back tracing).
    #[arg(long, default_value_t = skin_prepass::DEFAULT_NORM_BACK)]
    norm_back: u32,
    /// Front sampler: `mis` (kernel importance sampling, MIS over axes and channels), `area`
    /// (points drawn on the surface from the kernel's quadrature partition, no rays) or `paper`
    /// (3.1.0).
    #[arg(long, default_value = "area")]
    sampler: String,
    /// With `--sampler paper`: drop hits facing away instead of re-probing along +N (paper 4.1).
    #[arg(long)]
    no_reprobe: bool,
    /// Seed of the sample sequences: same inputs and seed give a byte-identical cache.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores). Does not change the output.
    #[arg(long)]
    threads: Option<usize>,
    #[command(flatten)]
    limits: LimitFlags,
    /// Record precision: `quantised` (10 bytes a sample: its triangle, two 16-bit barycentrics and
    /// a 16-bit log density), `full` (16 bytes: f32 barycentrics and density), or `auto`:
    /// quantised unless rounding the barycentrics would move samples by more than a tenth of the
    /// fastest channel's 1/s.
    #[arg(long, default_value = "auto")]
    precision: String,
    /// Write machine-readable statistics (JSON) here.
    #[arg(long)]
    stats_json: Option<PathBuf>,
}

#[derive(serde::Serialize)]
struct Stats {
    rest: String,
    cache: String,
    points: usize,
    triangles: usize,
    sampler: &'static str,
    front_probes: u32,
    back_rays: u32,
    rays: u64,
    rays_per_s: f64,
    trace_seconds: f64,
    /// Of `trace_seconds`, the front mass's quadrature (not in `rays_per_s`).
    mass_seconds: f64,
    bvh_seconds: f64,
    wall_seconds: f64,
    counters: skin_prepass::sampler::Counters,
    front_samples: usize,
    back_samples: usize,
    cache_bytes: usize,
    front_record_bytes: usize,
    bytes_per_sample: f64,
    /// The bound of the run's peak memory that the warning compares with the memory available
    /// ([`skin_prepass::peak_memory_estimate`]), and the peak resident memory it had (`VmHWM`;
    /// none where /proc does not tell), in bytes.
    peak_memory_estimate: u64,
    peak_resident_bytes: Option<u64>,
    charts: u32,
    overlapping_charts: u32,
    flipped_charts: u32,
    zero_area_uv_triangles: u32,
    flipped_uv_triangles: u32,
    overlap_texels: u32,
    /// 99th-percentile sample displacement by 16-bit uvs (units), and that times s_max.
    quantisation_error: f32,
    quantisation_kernel_change: f32,
}

fn main() {
    if let Err(e) = skin_core::cli::exit_on_signals("skin-prepass") {
        eprintln!("skin-prepass: warning: cannot catch SIGINT/SIGTERM ({e}); an interrupted run may leave a temporary file");
    }
    if let Err(e) = run() {
        eprintln!("skin-prepass: error: {e:#}");
        std::process::exit(exit_status(e.chain(), |_| None));
    }
}

fn run() -> Result<()> {
    let args = Args::try_parse().unwrap_or_else(|e| {
        let _ = e.print();
        std::process::exit(if e.use_stderr() { EXIT_USAGE } else { 0 });
    });
    let wall = Instant::now();
    let scene = match &args.scene {
        Some(p) => Scene::load(p)?,
        None => Scene::default(),
    };
    let sampler = match args.sampler.as_str() {
        "mis" => FrontSampler::Mis,
        "area" => FrontSampler::Area,
        "paper" => FrontSampler::Paper {
            reprobe: !args.no_reprobe,
        },
        other => usage!("--sampler `{other}`: expected `mis`, `area` or `paper`"),
    };
    let precision = match args.precision.as_str() {
        "quantised" => Some(true),
        "full" => Some(false),
        "auto" => None,
        other => usage!("--precision `{other}`: expected `auto`, `quantised` or `full`"),
    };
    if args.front == 0 && scene.material.front {
        usage!("--front 0 with front scatter on: give at least one probe, or set `front = false` in [material]");
    }
    if args.back == 0 && scene.material.back {
        usage!("--back 0 with back scatter on: give at least one ray, or set `back = false` in [material]");
    }
    if let Some(dir) = args.output.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            usage!(
                "output directory {} does not exist; create it first",
                dir.display()
            );
        }
    }
    let threads = args.threads.unwrap_or(0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("starting the worker threads")?;

    if !args.time.is_finite() {
        usage!("--time {}: expected a number of seconds", args.time);
    }
    if args.animation.is_none() && args.time != 0.0 {
        usage!("--time needs --animation: the time of which animation?");
    }
    let limits = args.limits.limits();
    for (what, n, flag) in [
        ("--front", args.front, "--max-samples"),
        ("--back", args.back, "--max-samples"),
    ] {
        Limits::check(n as u64, limits.max_samples_per_point, what, flag).map_err(UsageError)?;
    }
    if let PointsKind::Texels(n) = args.points {
        Limits::check(
            n as u64,
            limits.max_texels_per_side,
            "--points texels:N",
            "--max-texels",
        )
        .map_err(UsageError)?;
    }
    let character = skin_core::asset::Character::load_with(&args.rest, &scene.skin, &limits)?;
    for note in &character.notes {
        eprintln!("skin-prepass: note: {note}");
    }
    let at = match &args.animation {
        Some(a) => skin_core::asset::PoseAt::Animation {
            index: character.find_animation(a)?,
            time: args.time,
        },
        None => skin_core::asset::PoseAt::Rest,
    };
    let (mesh, _extras) = character.pose(at);
    mesh.validate().map_err(|e| e.in_file(&args.rest))?;
    let (lo, hi) = mesh.bounds();
    if let Some(w) = scene.units_warning((hi - lo).length()) {
        eprintln!("skin-prepass: warning: {w}");
    }
    let mut params = PrepassParams::from_scene(&scene);
    params.points = args.points;
    params.front_probes = args.front;
    params.back_rays = args.back;
    params.sampler = sampler;
    params.seed = args.seed;
    params.norm_front = args.norm_front;
    params.norm_back = args.norm_back;

    // The cache cannot be larger than this (a point per vertex or per texel, full-precision
    // records, every probe kept): checked before any sample is allocated.
    let points_at_most = match params.points {
        PointsKind::Vertices => mesh.positions.len() as u64,
        PointsKind::Texels(n) => n as u64 * n as u64,
    };
    let per_point = params.front_probes as u64 + params.back_rays as u64;
    Limits::check(
        points_at_most.saturating_mul(per_point).saturating_mul(16),
        limits.max_cache_bytes,
        &format!(
            "{}: up to {points_at_most} points x {per_point} samples, bytes of cache",
            args.rest.display()
        ),
        "--max-cache-mb",
    )
    .map_err(anyhow::Error::msg)?;
    let (layout, result, contents, samples, need) = pool.install(|| {
        let layout = UvLayout::analyse(&mesh, 1024);
        params.quantised = precision.unwrap_or_else(|| {
            let safe = skin_prepass::quantisation_safe(&mesh, &layout, params.attenuation);
            if !safe {
                eprintln!(
                    "skin-prepass: note: 16-bit barycentrics could move samples by {:.3e} units, too much for a kernel of 1/s = {:.3e}; writing full-precision records (16 B a sample instead of 10)",
                    skin_prepass::quantisation_error(&mesh, &layout),
                    1.0 / params.attenuation.max_element()
                );
            }
            safe
        });
        let points = skin_prepass::shading_points(&mesh, &layout, params.points).len() as u64;
        // Warned before the tracing: the peak comes after it, when the samples are encoded.
        let need = skin_prepass::peak_memory_estimate(
            points,
            per_point,
            mesh.triangles.len() as u64,
        );
        let available = skin_core::limits::memory_available();
        if let Some(available) = available.filter(|&a| need > a) {
            eprintln!(
                "skin-prepass: warning: this run may need up to {:.1} GB of memory ({points} points x {per_point} samples, at most {} bytes a sample while the cache is assembled), more than the {:.1} GB available now; if it is killed, lower --front/--back or the N of --points texels:N, or run it where more memory is free",
                need as f64 / 1e9,
                skin_prepass::PEAK_BYTES_PER_SAMPLE,
                available as f64 / 1e9
            );
        }

        let bar = indicatif::ProgressBar::new(points);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} tracing {pos}/{len} points [{bar:40}] {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        }
        let traced = skin_prepass::pass::trace(&mesh, &layout, &params, &|n| bar.inc(n));
        bar.finish_and_clear();
        // The samples stay in the chunks the pass made them in, as records (each chunk's hits
        // freed as its records are made), and are encoded from there in point order: no
        // vector of them all in point order (on LeePerrySmith at K = 1024 the process's peak
        // went from 557 to 317 MB with the same bytes; it was 640 MB before the hits were
        // freed early).
        let (result, samples) = traced.into_samples(&mesh);
        let contents = skin_prepass::records::cache_tables(&mesh, &layout, &result, &params);
        (layout, result, contents, samples, need)
    });
    let (front, back) = samples.parts();
    let bytes = contents
        .encode_samples(&front, &back)
        .map_err(|e| e.in_file(&args.output))?;
    // The records, once encoded, are freed before the write.
    let (front_samples, back_samples) = (front.len(), back.len());
    drop((front, back));
    drop((samples, contents));
    skin_core::atomic::write_atomic(&args.output, &bytes)?;

    let c = &result.counters;
    let quantised = params.quantised;
    let front_record = skin_core::cache::sample_record_size(quantised);
    let nsamples = front_samples + back_samples;
    let bytes_per_sample = if nsamples > 0 {
        bytes.len() as f64 / nsamples as f64
    } else {
        0.0
    };
    // Over the time the rays took: the mass's quadrature is timed apart.
    let ray_seconds = result.trace_seconds - result.mass_seconds;
    let rays_per_s = (c.rays + c.norm_rays) as f64 / ray_seconds.max(1e-9);
    // The points the quadrature ran for (the others shared one: `Counters::mass_shared`).
    let integrated = (result.points.len() as u64)
        .saturating_sub(c.mass_shared)
        .max(1);
    let wall_s = wall.elapsed().as_secs_f64();
    let what = match (params.front_enabled, params.back_enabled) {
        (true, true) => "front+back",
        (true, false) => "front only",
        (false, true) => "back only",
        (false, false) => "no scatter",
    };
    println!(
        "skin-prepass: {} points ({what}, {} K={} M={}), {} rays traced ({} more for the ratio estimator's masses), {:.2} M rays/s, {:.2} M front samples kept per second of the pass;{} front kept {} ({} of them facing away at rest, kept for poses that turn them; rejected: miss {}, other surface {}, facing away {}, degenerate uv {}, out of range {}), back kept {} of {}; cache {} bytes, {} B per front record, {:.2} B/sample overall; wall {:.2} s",
        result.points.len(),
        params.sampler_kind().name(),
        params.effective_front(),
        params.effective_back(),
        c.rays,
        c.norm_rays,
        rays_per_s / 1e6,
        c.front_kept as f64 / result.trace_seconds.max(1e-9) / 1e6,
        if c.mass_triangles > 0 {
            format!(
                " front masses by quadrature over {:.0} triangles and {:.0} far subtrees a point ({:.0} evaluations{}{}), {:.2} s;",
                c.mass_triangles as f64 / integrated as f64,
                c.mass_subtrees as f64 / integrated as f64,
                c.mass_evaluations as f64 / integrated as f64,
                if c.mass_shared > 0 {
                    format!(
                        "; {} points at the place of another took its quadrature",
                        c.mass_shared
                    )
                } else {
                    String::new()
                },
                if c.mass_unresolved > 0 {
                    format!(
                        "; {} points' kernels too narrow for it, estimated with {}x K probes",
                        c.mass_unresolved,
                        skin_prepass::QUADRATURE_FALLBACK_F
                    )
                } else {
                    String::new()
                },
                result.mass_seconds
            )
        } else {
            String::new()
        },
        c.front_kept,
        c.kept_facing_away,
        c.miss,
        c.other_surface,
        c.facing_away,
        c.degenerate_uv,
        c.out_of_range,
        c.back_kept,
        c.back_rays,
        bytes.len(),
        front_record,
        bytes_per_sample,
        wall_s
    );
    if c.overflow > 0 {
        eprintln!(
            "skin-prepass: warning: {} hits beyond {} per probe segment were dropped",
            c.overflow,
            skin_prepass::trace::MAX_SEGMENT_HITS
        );
    }
    let st = &layout.stats;
    if st.overlapping_charts > 0 || st.zero_area_triangles > 0 {
        eprintln!(
            "skin-prepass: UV layout: {} charts, {} overlap another (mirrored or stacked UVs; samples carry their chart), {} zero-area and {} flipped UV triangles",
            st.charts, st.overlapping_charts, st.zero_area_triangles, st.flipped_triangles
        );
    }
    if let Some(path) = &args.stats_json {
        let qerr = skin_prepass::quantisation_error(&mesh, &layout);
        let stats = Stats {
            rest: args.rest.display().to_string(),
            cache: args.output.display().to_string(),
            points: result.points.len(),
            triangles: mesh.triangles.len(),
            sampler: params.sampler_kind().name(),
            front_probes: params.effective_front(),
            back_rays: params.effective_back(),
            rays: c.rays,
            rays_per_s,
            trace_seconds: result.trace_seconds,
            mass_seconds: result.mass_seconds,
            bvh_seconds: result.bvh_seconds,
            wall_seconds: wall_s,
            counters: *c,
            front_samples,
            back_samples,
            cache_bytes: bytes.len(),
            front_record_bytes: front_record,
            bytes_per_sample,
            peak_memory_estimate: need,
            peak_resident_bytes: skin_core::limits::peak_resident(),
            charts: st.charts,
            overlapping_charts: st.overlapping_charts,
            flipped_charts: st.flipped_charts,
            zero_area_uv_triangles: st.zero_area_triangles,
            flipped_uv_triangles: st.flipped_triangles,
            overlap_texels: st.overlap_texels,
            quantisation_error: qerr,
            quantisation_kernel_change: qerr * params.attenuation.max_element(),
        };
        let json = serde_json::to_vec_pretty(&stats)?;
        skin_core::atomic::write_atomic(path, &json)?;
    }
    Ok(())
}
