//! Pre-pass throughput on the scanned head: `cargo bench -p skin-prepass --bench prepass`.
//!
//! On `../shared/fixtures/LeePerrySmith` with mm_per_unit = 18, several runs in one process,
//! medians:
//! - the probe profile: BVH nodes visited and triangles tested per MIS probe, by axis;
//! - front scatter alone, the area sampler (the default; its time includes the quadrature it
//!   draws from) and MIS: front samples kept per second at K = 64, 512 and 1024;
//! - the whole pass at the defaults, --front 512 --back 64 (BVH build excluded from rays/s, included in wall
//!   time): the area sampler with its masses by quadrature (the default), MIS without the ratio
//!   estimator, with its 8 K mass probes, and with the quadrature, and the paper's sampler;
//!   medians of 3 (the 8 K probes take about 40 s a run at that K).
//!
//! Beside each speed, the accuracy the same sampler reaches on an analytic sphere at the same K
//! (relative error of the mean over 96 points against the 1-D quadrature, averaged over eight
//! seeds, with its standard error), so a speed-up that costs accuracy shows.

use glam::Vec3;
use skin_core::scene::Scene;
use skin_core::uv::UvLayout;
use skin_fixtures::shapes;
use skin_prepass::sampler::{mis_probe, point_seed, FrontSampler, ShadingBasis};
use skin_prepass::trace::Tracer;
use skin_prepass::{
    cache_contents, rest_front, run, run_points, shading_points, FrontNorm, PointsKind,
    PrepassParams,
};
use std::path::Path;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Seeds the sphere's error is averaged over: one seed's error is mostly noise (at K = 64 its
/// spread over seeds is 0.0075 in the fast channel, as large as the error itself), too much
/// to show what a change costs.
const SPHERE_SEEDS: u64 = 8;

/// Relative error of the mean front over 96 points of a sphere (s rho = 3 in the slowest channel,
/// channels 3, 6, 12) against the quadrature, at K probes, averaged over [`SPHERE_SEEDS`] seeds:
/// the accuracy beside the speed. The channel whose mean error is largest, as "mean ± one
/// standard error (channel)".
fn sphere_error(sampler: FrontSampler, k: u32) -> String {
    let mesh = shapes::uv_sphere(1.0, 256, 128);
    let layout = UvLayout::analyse(&mesh, 512);
    let all = shading_points(&mesh, &layout, PointsKind::Vertices);
    let pts: Vec<_> = all
        .iter()
        .copied()
        .filter(|p| p.n.y.abs() < 0.9)
        .step_by(all.len() / 96)
        .take(96)
        .collect();
    let mut p = PrepassParams::from_scene(&Scene::default());
    p.attenuation = Vec3::new(3.0, 6.0, 12.0);
    p.front_probes = k;
    p.back_enabled = false;
    p.sampler = sampler;
    let r_max = p.kernel().r_max as f64;
    let mut errors = [[0.0f64; SPHERE_SEEDS as usize]; 3];
    for seed in 0..SPHERE_SEEDS {
        p.seed = seed;
        let r = run_points(&mesh, &layout, pts.clone(), &p, &|_| {});
        for (c, e) in errors.iter_mut().enumerate() {
            let want = shapes::sphere_front_reference(1.0, p.attenuation[c] as f64, r_max);
            let mean: f64 = (0..r.points.len())
                .map(|i| {
                    rest_front(
                        &mesh,
                        &r.points[i],
                        r.front_of(i),
                        k,
                        p.attenuation,
                        |_, _| Vec3::ONE,
                    )[c] as f64
                })
                .sum::<f64>()
                / r.points.len() as f64;
            e[seed as usize] = (mean - want) / want;
        }
    }
    let n = SPHERE_SEEDS as f64;
    let stats = errors.map(|e| {
        let mean = e.iter().sum::<f64>() / n;
        let var = e.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0);
        (mean, (var / n).sqrt())
    });
    let (c, (mean, se)) = stats
        .iter()
        .copied()
        .enumerate()
        .max_by(|a, b| a.1 .0.abs().total_cmp(&b.1 .0.abs()))
        .expect("three channels");
    format!(
        "{mean:+.4} ± {se:.4} ({}, {SPHERE_SEEDS} seeds)",
        ["red", "green", "blue"][c]
    )
}

/// Mean BVH nodes visited and triangles tested per MIS probe, by projection axis, over the probes
/// of every 16th shading point at K = 64: where the trace time goes.
fn probe_profile(mesh: &skin_core::mesh::Mesh, layout: &UvLayout, scene: &Scene) {
    let p = PrepassParams::from_scene(scene);
    let kernel = p.kernel();
    let tracer = Tracer::new(mesh);
    let pts = shading_points(mesh, layout, PointsKind::Vertices);
    let mut sum = [[0u64; 3]; 3]; // [axis][probes, nodes, triangles]
    for (i, sp) in pts.iter().enumerate().step_by(16) {
        let fr = ShadingBasis::new(sp.p, sp.n, sp.dpdu);
        let seed = point_seed(p.seed, i as u32);
        for j in 0..64 {
            let pr = mis_probe(&fr, &kernel, j, seed);
            let (nodes, tris) = tracer.visit_counts(pr.org, pr.dir, 0.0, pr.len);
            sum[pr.axis][0] += 1;
            sum[pr.axis][1] += nodes as u64;
            sum[pr.axis][2] += tris as u64;
        }
    }
    for (a, name) in ["N", "B1", "B2"].iter().enumerate() {
        let n = sum[a][0].max(1) as f64;
        println!(
            "  probe profile, axis {name}: {:.1} BVH nodes, {:.1} triangles tested per probe ({} probes)",
            sum[a][1] as f64 / n,
            sum[a][2] as f64 / n,
            sum[a][0]
        );
    }
}

fn main() {
    let head = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/fixtures/LeePerrySmith/LeePerrySmith.glb");
    if !head.exists() {
        println!(
            "SKIPPED: {} is absent; the benchmark needs the scanned head",
            head.display()
        );
        return;
    }
    let scene = Scene {
        mm_per_unit: Some(18.0),
        ..Scene::default()
    };
    let (mesh, _) = skin_core::mesh::load_gltf(&head, &scene.skin).expect("loading the head");
    let layout = UvLayout::analyse(&mesh, 1024);
    println!(
        "LeePerrySmith, {} threads, medians:",
        rayon::current_num_threads()
    );
    probe_profile(&mesh, &layout, &scene);
    for k in [64u32, 512, 1024] {
        for sampler in [FrontSampler::Area, FrontSampler::Mis] {
            let mut p = PrepassParams::from_scene(&scene);
            p.front_probes = k;
            p.back_enabled = false;
            p.sampler = sampler;
            // The sampling itself: without the ratio estimator's mass (see the whole pass); the
            // area sampler still runs the quadrature, which it draws from.
            p.norm_front = skin_prepass::FrontNorm::Off;
            let (mut rate, mut secs) = (Vec::new(), Vec::new());
            for _ in 0..if k > 256 { 3 } else { 5 } {
                let r = run(&mesh, &layout, &p, &|_| {});
                rate.push(r.counters.front_kept as f64 / r.trace_seconds);
                secs.push(r.trace_seconds);
            }
            println!(
                "  front only, {sampler:?} K={k}: {:.2} M front samples kept/s (trace {:.3} s); sphere mean error at this K {}",
                median(rate) / 1e6,
                median(secs),
                sphere_error(sampler, k)
            );
        }
    }
    let runs = 3;
    for (sampler, norm) in [
        (FrontSampler::Area, FrontNorm::Quadrature),
        (FrontSampler::Mis, FrontNorm::Off),
        (FrontSampler::Mis, FrontNorm::Probes(8)),
        (FrontSampler::Mis, FrontNorm::Quadrature),
        (FrontSampler::Paper { reprobe: true }, FrontNorm::Off),
    ] {
        let mut p = PrepassParams::from_scene(&scene);
        p.sampler = sampler;
        p.norm_front = norm;
        let (mut rps, mut kps, mut trace, mut wall) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut last = None;
        for _ in 0..runs {
            let t = Instant::now();
            let r = run(&mesh, &layout, &p, &|_| {});
            let c = cache_contents(&mesh, &layout, &r, &p);
            let bytes = c.encode().expect("encode");
            wall.push(t.elapsed().as_secs_f64());
            rps.push((r.counters.rays + r.counters.norm_rays) as f64 / r.trace_seconds);
            kps.push(r.counters.front_kept as f64 / r.trace_seconds);
            trace.push(r.trace_seconds);
            last = Some((r, c, bytes.len()));
        }
        let (r, c, nbytes) = last.expect("at least one run");
        let samples = c.front.len() + c.back.len();
        println!(
            "  whole pass {:?} K={} M={}, ratio-estimator front mass {}, {} threads: {:.2} M front samples kept/s, {:.2} M rays/s ({} rays + {} for the masses, trace {:.3} s, wall {:.3} s incl. BVH and encode); {} front + {} back samples, {:.2} B/sample overall ({} B per front record)",
            sampler,
            p.front_probes,
            p.back_rays,
            norm,
            rayon::current_num_threads(),
            median(kps) / 1e6,
            median(rps) / 1e6,
            r.counters.rays,
            r.counters.norm_rays,
            median(trace),
            median(wall),
            c.front.len(),
            c.back.len(),
            nbytes as f64 / samples as f64,
            skin_core::cache::sample_record_size(p.quantised)
        );
        println!("  accuracy at K=64: sphere (s rho = 3, 6, 12) mean-over-96-points relative error {} (the worst channel)", sphere_error(sampler, 64));
    }
}
