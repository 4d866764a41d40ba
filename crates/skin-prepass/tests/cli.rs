//! The `skin-prepass` binary end to end: determinism, atomic replacement, bad input, terms the
//! scene switches off, and the real scanned head from `../shared` where it is present.

use glam::Vec3;
use skin_core::cache::Cache;
use skin_fixtures::shapes;
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_skin-prepass"))
}

fn write_mesh(dir: &Path, name: &str, mesh: &skin_core::mesh::Mesh) -> PathBuf {
    let p = dir.join(name);
    skin_fixtures::glb::write_glb(mesh, &p).unwrap();
    p
}

fn run_ok(args: &[&str]) -> String {
    let out = bin().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "skin-prepass {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn same_seed_gives_byte_identical_cache_whatever_the_threads() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_mesh(dir.path(), "s.glb", &shapes::uv_sphere(1.0, 48, 24));
    let m = mesh.to_str().unwrap();
    let mut caches = Vec::new();
    for (threads, seed) in [("1", "5"), ("2", "5"), ("2", "5"), ("1", "6")] {
        let out = dir
            .path()
            .join(format!("c{threads}_{seed}_{}.skc", caches.len()));
        run_ok(&[
            m,
            "-o",
            out.to_str().unwrap(),
            "--threads",
            threads,
            "--seed",
            seed,
            "--front",
            "16",
            "--back",
            "8",
        ]);
        caches.push(std::fs::read(&out).unwrap());
    }
    assert_eq!(caches[0], caches[1], "1 and 2 threads differ");
    assert_eq!(caches[1], caches[2], "two runs differ");
    assert_ne!(caches[0], caches[3], "the seed changes nothing");
}

/// A reader that opens the cache while the pre-pass replaces it over and over must always see a
/// whole, valid file: the old one or the new one.
#[test]
fn concurrent_reader_never_sees_a_partial_cache() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_mesh(dir.path(), "s.glb", &shapes::uv_sphere(1.0, 64, 32));
    let cache = dir.path().join("c.skc");
    run_ok(&[
        mesh.to_str().unwrap(),
        "-o",
        cache.to_str().unwrap(),
        "--front",
        "32",
    ]);
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let reader = {
        let (cache, stop) = (cache.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut reads = 0u32;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let c = Cache::open(&cache).unwrap_or_else(|e| panic!("read {reads}: {e}"));
                let v = c.view().unwrap();
                assert!(v.front_len() > 0);
                reads += 1;
            }
            reads
        })
    };
    for seed in 0..8 {
        let k = if seed % 2 == 0 { "32" } else { "48" };
        run_ok(&[
            mesh.to_str().unwrap(),
            "-o",
            cache.to_str().unwrap(),
            "--front",
            k,
            "--seed",
            &seed.to_string(),
        ]);
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let reads = reader.join().expect("the reader saw a broken cache");
    assert!(reads > 8, "the reader only got {reads} reads in");
    // No temporary files are left behind.
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
}

/// Run expecting failure with exit status `code` (1 bad input, 2 usage, 3 I/O).
fn run_err_with(code: i32, args: &[&str]) -> String {
    let out = bin().args(args).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(code),
        "expected exit {code} from {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!err.contains("panicked"), "{err}");
    err
}

/// Bad input: exit status 1.
fn run_err(args: &[&str]) -> String {
    run_err_with(1, args)
}

#[test]
fn bad_input_is_a_clear_error_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.skc");
    let o = out.to_str().unwrap();

    let e = run_err(&["/nonexistent/head.glb", "-o", o]);
    assert!(e.contains("/nonexistent/head.glb"), "{e}");
    assert_eq!(
        e.matches("os error").count(),
        1,
        "the reason said once: {e}"
    );

    let good = write_mesh(dir.path(), "good.glb", &shapes::plane(1.0, 4));
    let bytes = std::fs::read(&good).unwrap();
    let no_uv = dir.path().join("nouv.glb");
    std::fs::write(
        &no_uv,
        skin_fixtures::glb::edit_glb_json(&bytes, |d| {
            d["meshes"][0]["primitives"][0]["attributes"]
                .as_object_mut()
                .unwrap()
                .remove("TEXCOORD_0");
        })
        .unwrap(),
    )
    .unwrap();
    let e = run_err(&[no_uv.to_str().unwrap(), "-o", o]);
    assert!(
        e.contains("nouv.glb") && e.contains("TEXCOORD_0") && e.contains("primitive 0"),
        "{e}"
    );

    let mut nan = shapes::plane(1.0, 4);
    nan.positions[7] = Vec3::new(f32::NAN, 0.0, 0.0);
    let nan_path = write_mesh(dir.path(), "nan.glb", &nan);
    let e = run_err(&[nan_path.to_str().unwrap(), "-o", o]);
    assert!(e.contains("nan.glb") && e.contains("vertex 7"), "{e}");

    let scene = dir.path().join("bad.toml");
    std::fs::write(&scene, "[material]\nattenuaton = [1.0, 1.0, 1.0]\n").unwrap();
    let e = run_err(&[
        good.to_str().unwrap(),
        "-o",
        o,
        "--scene",
        scene.to_str().unwrap(),
    ]);
    assert!(
        e.contains("bad.toml") && e.contains("attenuaton") && e.contains("line 2"),
        "{e}"
    );

    let e = run_err_with(
        2,
        &[good.to_str().unwrap(), "-o", o, "--points", "texels:abc"],
    );
    assert!(e.contains("texels:"), "{e}");

    assert!(!out.exists(), "an output was written for bad input");
    let stray: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".skc"))
        .collect();
    assert!(stray.is_empty(), "left {stray:?}");
}

/// `back = false`: no back rays traced, none stored; front likewise; and the front draws fire
/// no rays.
#[test]
fn switched_off_terms_cost_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_mesh(dir.path(), "s.glb", &shapes::uv_sphere(1.0, 32, 16));
    for (toml, front_on, back_on) in [
        ("[material]\nback = false\n", true, false),
        ("[material]\nfront = false\n", false, true),
    ] {
        let scene = dir.path().join("s.toml");
        std::fs::write(&scene, toml).unwrap();
        let cache = dir.path().join("c.skc");
        let stats = dir.path().join("st.json");
        run_ok(&[
            mesh.to_str().unwrap(),
            "-o",
            cache.to_str().unwrap(),
            "--scene",
            scene.to_str().unwrap(),
            "--stats-json",
            stats.to_str().unwrap(),
        ]);
        let st: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
        let c = Cache::open(&cache).unwrap();
        let v = c.view().unwrap();
        assert_eq!(st["counters"]["back_rays"].as_u64().unwrap() > 0, back_on);
        assert_eq!(
            st["counters"]["front_probes"].as_u64().unwrap() > 0,
            front_on
        );
        assert_eq!(v.back_len() > 0, back_on);
        assert_eq!(v.front_len() > 0, front_on);
        // The default front sampler (area) draws its points on the surface: only the back
        // cone fires rays.
        assert_eq!(st["sampler"].as_str(), Some("area"));
        assert_eq!(
            st["rays"].as_u64(),
            Some(st["counters"]["back_rays"].as_u64().unwrap())
        );
    }
}

/// LeePerrySmith (a real scan with zero-area, flipped and overlapping UVs): the pre-pass runs and
/// more than 90% of the front hits that lie in the front-scatter domain (skin, N.Nx > 0) are kept,
/// i.e. addressable by uv. Misses off the open edge of the scan and hits on the far side of thin
/// features (N.Nx <= 0) are outside the domain by definition and are reported, not counted.
#[test]
fn lee_perry_smith_runs_and_keeps_its_front_samples() {
    let Some(head) = skin_fixtures::shared::fixture("LeePerrySmith/LeePerrySmith.glb") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("head.toml");
    std::fs::write(&scene, "mm_per_unit = 18.0\n").unwrap();
    let cache = dir.path().join("head.skc");
    let stats = dir.path().join("head.json");
    let line = run_ok(&[
        head.to_str().unwrap(),
        "-o",
        cache.to_str().unwrap(),
        "--scene",
        scene.to_str().unwrap(),
        "--stats-json",
        stats.to_str().unwrap(),
    ]);
    println!("{line}");
    let st: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    let c = &st["counters"];
    let kept = c["front_kept"].as_f64().unwrap();
    let in_domain = kept
        + c["degenerate_uv"].as_f64().unwrap()
        + c["other_surface"].as_f64().unwrap()
        + c["out_of_range"].as_f64().unwrap();
    println!(
        "kept {kept} of {in_domain} in-domain front hits ({:.3}%)",
        100.0 * kept / in_domain
    );
    assert!(kept / in_domain > 0.9);
    assert_eq!(st["points"].as_u64(), Some(9279));
    assert!(
        st["zero_area_uv_triangles"].as_u64().unwrap() > 0,
        "the scan's zero-area UV triangles went unseen"
    );
    assert!(
        st["overlapping_charts"].as_u64().unwrap() > 0,
        "the scan's overlapping UVs went unseen"
    );
    let cache = Cache::open(&cache).unwrap();
    let v = cache.view().unwrap();
    assert_eq!(v.front_len() as f64, kept);
    // 10 B per sample (rest triangle, barycentrics, density) plus the tables (points, charts,
    // rest uvs and corner points): at most 12 B per sample overall at K = 64 (issue 8's budget).
    assert!(
        st["bytes_per_sample"].as_f64().unwrap() <= 12.0,
        "{}",
        st["bytes_per_sample"]
    );
    // The peak memory the pre-pass warns by (`peak_memory_estimate`, every probe kept) bounds
    // the run's, and not loosely: measured 187 MB against 217 MB at the defaults.
    let (estimate, peak) = (
        st["peak_memory_estimate"].as_f64().unwrap(),
        st["peak_resident_bytes"].as_f64(),
    );
    if let Some(peak) = peak {
        println!(
            "peak resident {:.0} MB, estimate {:.0} MB",
            peak / 1e6,
            estimate / 1e6
        );
        assert!(
            peak <= estimate,
            "peak {peak} above the estimate {estimate}"
        );
        assert!(peak >= 0.6 * estimate, "peak {peak}, estimate {estimate}");
    }
}

/// The Fox: non-indexed, no normals. The loader welds by position, so split vertices that share a
/// position get one smooth normal, and the pre-pass runs on it.
#[test]
fn fox_without_normals_gets_welded_smooth_normals() {
    let Some(fox) = skin_fixtures::shared::fixture("Fox/Fox.glb") else {
        return;
    };
    let (mesh, _) = skin_core::mesh::load_gltf(&fox, &Default::default()).unwrap();
    assert_eq!(mesh.positions.len(), 1728);
    let mut by_pos: std::collections::HashMap<[u32; 3], Vec3> = Default::default();
    for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
        assert!((n.length() - 1.0).abs() < 1e-4, "normal {n} is not unit");
        let key = [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
        let first = *by_pos.entry(key).or_insert(*n);
        assert!(
            (first - *n).length() < 1e-6,
            "vertices at {p} disagree: {first} vs {n}"
        );
    }
    assert!(
        by_pos.len() < mesh.positions.len() / 2,
        "nothing was welded"
    );
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("fox.skc");
    run_ok(&[
        fox.to_str().unwrap(),
        "-o",
        cache.to_str().unwrap(),
        "--front",
        "16",
        "--back",
        "8",
    ]);
    assert!(Cache::open(&cache).unwrap().view().unwrap().front_len() > 0);
}

/// The rest pose can be a frame of an animation (`--animation Walk --time 0.3`); an animation
/// that does not exist is refused listing those that do; `--time` without `--animation` is a
/// usage error.
#[test]
fn rest_pose_from_an_animation_frame() {
    let Some(fox) = skin_fixtures::shared::fixture("Fox/Fox.glb") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("rest.skc"), dir.path().join("walk.skc"));
    let f = fox.to_str().unwrap();
    let common = ["--front", "8", "--back", "4"];
    run_ok(&[&[f, "-o", a.to_str().unwrap()][..], &common].concat());
    run_ok(
        &[
            &[
                f,
                "-o",
                b.to_str().unwrap(),
                "--animation",
                "Walk",
                "--time",
                "0.3",
            ][..],
            &common,
        ]
        .concat(),
    );
    // Same layout (posing moves positions only), other positions: other samples.
    let (ca, cb) = (Cache::open(&a).unwrap(), Cache::open(&b).unwrap());
    let (va, vb) = (ca.view().unwrap(), cb.view().unwrap());
    assert_eq!(va.header.topology_hash, vb.header.topology_hash);
    assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let err = run_err(&[f, "-o", a.to_str().unwrap(), "--animation", "Trot"]);
    assert!(
        err.contains("no animation named `Trot`")
            && err.contains("'Survey'")
            && err.contains("'Run'"),
        "{err}"
    );
    let err = run_err_with(2, &[f, "-o", a.to_str().unwrap(), "--time", "0.5"]);
    assert!(err.contains("--time needs --animation"), "{err}");
}

/// The morph sphere has no TEXCOORD_0: the pre-pass refuses it, naming the attribute and the
/// primitive, and writes nothing.
#[test]
fn a_mesh_without_uvs_is_refused() {
    let Some(sphere) =
        skin_fixtures::shared::fixture("AnimatedMorphSphere/AnimatedMorphSphere.gltf")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s.skc");
    let err = run_err(&[sphere.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert!(
        err.contains("TEXCOORD_0")
            && err.contains("primitive 0")
            && err.contains("AnimatedMorphSphere.gltf"),
        "{err}"
    );
    assert!(!out.exists());
}

/// A metre-scale character (glTF's default unit) needs no scene file; a mesh far too small for
/// its units gets the warning naming the kernel's reach and the diagonal.
#[test]
fn units_default_to_metres_and_a_kernel_as_big_as_the_mesh_warns() {
    let dir = tempfile::tempdir().unwrap();
    // A 2-unit sphere read as 2 m: the kernel (r_max 0.034 m at skin1) is small: no warning.
    let big = write_mesh(dir.path(), "m.glb", &shapes::uv_sphere(1.0, 24, 12));
    let out = dir.path().join("m.skc");
    let o = bin()
        .args([
            big.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--front",
            "4",
            "--back",
            "2",
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("units are probably wrong"));
    let v = Cache::open(&out).unwrap();
    assert_eq!(v.view().unwrap().header.mm_per_unit, 1000.0);
    // The same sphere at 0.01 mm per unit: r_max = 9.23 / (0.27 * 0.01) = 3419 units.
    let scene = dir.path().join("tiny.toml");
    std::fs::write(&scene, "mm_per_unit = 0.01\n").unwrap();
    let o = bin()
        .args([
            big.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--front",
            "4",
            "--back",
            "2",
            "--scene",
            scene.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("units are probably wrong")
            && err.contains("0.01 mm per unit")
            && err.contains("diagonal"),
        "{err}"
    );
}

/// `--norm-front` takes `quadrature` (the default), a probe multiple or `off`, and the header
/// records which (N = F K, the quadrature's mark, or no NORM); anything else is a usage error
/// naming the choices.
#[test]
fn the_front_normalisation_is_chosen_and_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_mesh(dir.path(), "plane.glb", &shapes::plane(1.0, 6));
    let m = mesh.to_str().unwrap();
    let out = dir.path().join("c.skc");
    let o = out.to_str().unwrap();
    for (flag, want) in [
        (None, skin_core::cache::NORM_FRONT_QUADRATURE),
        (Some("quadrature"), skin_core::cache::NORM_FRONT_QUADRATURE),
        (Some("4"), 4 * 16),
        (Some("off"), 0),
    ] {
        let mut args = vec![m, "-o", o, "--front", "16", "--back", "4"];
        if let Some(f) = flag {
            args.extend(["--norm-front", f]);
        }
        run_ok(&args);
        let c = Cache::open(&out).unwrap();
        let v = c.view().unwrap();
        assert_eq!(v.header.norm_front_probes, want, "{flag:?}");
        assert_eq!(v.norm.is_some(), want != 0, "{flag:?}");
    }
    let e = run_err_with(2, &[m, "-o", o, "--norm-front", "banana"]);
    assert!(e.contains("banana") && e.contains("quadrature"), "{e}");
}
