//! The `skin-frame` binary end to end: sequences, outputs for other tools, bad input, and the
//! scanned head from `../shared` where it is present.

use skin_fixtures::shapes;
use std::path::{Path, PathBuf};
use std::process::Command;

fn frame() -> Command {
    Command::new(env!("CARGO_BIN_EXE_skin-frame"))
}

/// A rest mesh, a deformed frame of it, and a cache made with the library pre-pass.
fn setup(dir: &Path, points: skin_core::cache::PointsKind) -> (PathBuf, PathBuf) {
    let mesh = shapes::uv_sphere(1.0, 48, 24);
    let rest = dir.join("rest.glb");
    skin_fixtures::glb::write_glb(&mesh, &rest).unwrap();
    for f in 1..=3 {
        let d = skin_fixtures::deform::Deformer::new(
            skin_fixtures::deform::Deformation::Twist,
            0.1 * f as f32,
            &mesh,
        )
        .deform(&mesh);
        skin_fixtures::glb::write_glb(&d, &dir.join(format!("f.{f:04}.glb"))).unwrap();
    }
    let scene = skin_core::scene::Scene {
        mm_per_unit: Some(20.0),
        ..Default::default()
    };
    let layout = skin_core::uv::UvLayout::analyse(&mesh, 256);
    let params = skin_prepass::PrepassParams {
        points,
        front_probes: 16,
        back_rays: 8,
        ..skin_prepass::PrepassParams::from_scene(&scene)
    };
    let res = skin_prepass::run(&mesh, &layout, &params, &|_| {});
    let cache = dir.join("c.skc");
    skin_core::atomic::write_atomic(
        &cache,
        &skin_prepass::cache_contents(&mesh, &layout, &res, &params)
            .encode()
            .unwrap(),
    )
    .unwrap();
    std::fs::write(dir.join("scene.toml"), "mm_per_unit = 20.0\n").unwrap();
    (rest, cache)
}

fn run_ok(args: &[&str]) -> String {
    let out = frame().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "skin-frame {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Run expecting failure with exit status `code` (1 bad input, 2 usage, 3 I/O).
fn run_err_with(code: i32, args: &[&str]) -> String {
    let out = frame().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(code),
        "expected exit {code} from {args:?}: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    err
}

/// Bad input: exit status 1.
fn run_err(args: &[&str]) -> String {
    run_err_with(1, args)
}

#[test]
fn a_sequence_maps_the_cache_once_and_resolves_once() {
    let dir = tempfile::tempdir().unwrap();
    let (_, cache) = setup(dir.path(), skin_core::cache::PointsKind::Vertices);
    let d = dir.path().to_str().unwrap();
    let out = run_ok(&[
        "--cache",
        cache.to_str().unwrap(),
        "--mesh",
        &format!("{d}/f.####.glb"),
        "--scene",
        &format!("{d}/scene.toml"),
        "--frames",
        "1-3",
        "-o",
        &format!("{d}/img.####.png"),
        "--dump-points",
        &format!("{d}/pts.####.csv"),
    ]);
    let lines: Vec<&str> = out
        .lines()
        .filter(|l| l.starts_with("skin-frame:"))
        .collect();
    assert_eq!(lines.len(), 3, "{out}");
    assert!(
        !lines[0].contains("(reused)")
            && lines[1].contains("(reused)")
            && lines[2].contains("(reused)"),
        "{out}"
    );
    for f in 1..=3 {
        assert!(dir.path().join(format!("img.{f:04}.png")).exists());
        let csv = std::fs::read_to_string(dir.path().join(format!("pts.{f:04}.csv"))).unwrap();
        let mut rows = csv.lines();
        assert_eq!(
            rows.next(),
            Some("u,v,x,y,z,front_r,front_g,front_b,back_r,back_g,back_b")
        );
        let row: Vec<f64> = rows
            .next()
            .unwrap()
            .split(',')
            .map(|x| x.parse().unwrap())
            .collect();
        assert_eq!(row.len(), 11);
        assert!(row.iter().all(|v| v.is_finite()));
    }
}

/// The outputs decide what a frame computes: an image alone scatters only the points the
/// camera sees (the log says how many), an image with a point dump scatters every point, and
/// the two images are the same bytes.
#[test]
fn an_image_alone_scatters_only_what_it_shows() {
    let dir = tempfile::tempdir().unwrap();
    let (_, cache) = setup(dir.path(), skin_core::cache::PointsKind::Vertices);
    let d = dir.path().to_str().unwrap();
    let shaded = |log: &str| -> (u64, u64) {
        let text = std::fs::read_to_string(dir.path().join(log)).unwrap();
        let v: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
        (
            v["points_shaded"].as_u64().unwrap(),
            v["points"].as_u64().unwrap(),
        )
    };
    let common = |out: &str, log: &str| {
        vec![
            "--cache".to_string(),
            cache.to_str().unwrap().to_string(),
            "--mesh".into(),
            format!("{d}/f.0002.glb"),
            "--scene".into(),
            format!("{d}/scene.toml"),
            "-o".into(),
            format!("{d}/{out}"),
            "--log-json".into(),
            format!("{d}/{log}"),
        ]
    };
    let alone = common("alone.png", "alone.jsonl");
    run_ok(&alone.iter().map(String::as_str).collect::<Vec<_>>());
    let mut with_dump = common("dumped.png", "dumped.jsonl");
    with_dump.extend(["--dump-points".to_string(), format!("{d}/pts.csv")]);
    run_ok(&with_dump.iter().map(String::as_str).collect::<Vec<_>>());
    let (seen, all) = shaded("alone.jsonl");
    // The framing camera sees one side of the sphere: about half its points, never all.
    assert!(seen > all / 5 && seen < all * 4 / 5, "{seen} of {all}");
    assert_eq!(shaded("dumped.jsonl"), (all, all));
    let bytes = |f: &str| std::fs::read(dir.path().join(f)).unwrap();
    assert!(
        bytes("alone.png") == bytes("dumped.png"),
        "the images differ"
    );
}

#[test]
fn texel_points_give_a_scatter_map() {
    let dir = tempfile::tempdir().unwrap();
    let (rest, cache) = setup(dir.path(), skin_core::cache::PointsKind::Texels(64));
    let map = dir.path().join("map.exr");
    let img = dir.path().join("img.exr");
    run_ok(&[
        "--cache",
        cache.to_str().unwrap(),
        "--mesh",
        rest.to_str().unwrap(),
        "--scatter-map",
        map.to_str().unwrap(),
        "-o",
        img.to_str().unwrap(),
    ]);
    let (w, h, m) = read_exr(&map);
    assert_eq!((w, h), (64, 64));
    let lit = m.iter().filter(|p| p.x > 0.0).count();
    // The sphere's layout covers the whole unit square.
    assert!(lit > 64 * 64 * 9 / 10, "{lit}");
    assert!(m.iter().all(|p| p.is_finite()));
    let (_, _, i) = read_exr(&img);
    assert!(i.iter().all(|p| p.is_finite()));
}

#[test]
fn bad_input_is_a_clear_error_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (rest, cache) = setup(dir.path(), skin_core::cache::PointsKind::Vertices);
    let out = dir.path().join("out.png");
    let o = out.to_str().unwrap();
    let c = cache.to_str().unwrap();

    // A mesh that is not there: its path and the system's reason, each said once (the reason
    // was printed twice, as the message and again as its cause).
    let missing = dir.path().join("missing.glb");
    let e = run_err(&["--cache", c, "--mesh", missing.to_str().unwrap(), "-o", o]);
    assert!(
        e.matches("missing.glb").count() == 1 && e.matches("os error").count() == 1,
        "{e}"
    );

    // A mesh with another UV layout.
    let other = dir.path().join("other.glb");
    skin_fixtures::glb::write_glb(&shapes::uv_sphere(1.0, 40, 20), &other).unwrap();
    let e = run_err(&["--cache", c, "--mesh", other.to_str().unwrap(), "-o", o]);
    assert!(
        e.contains("other.glb")
            && e.contains("c.skc")
            && e.contains("UV layout is not the cache's")
            && e.contains("uv area")
            && e.contains("re-run skin-prepass"),
        "{e}"
    );

    // A mesh without UVs.
    let mut m = shapes::uv_sphere(1.0, 48, 24);
    m.positions[3].y = f32::NAN;
    let nan = dir.path().join("nan.glb");
    skin_fixtures::glb::write_glb(&m, &nan).unwrap();
    let e = run_err(&["--cache", c, "--mesh", nan.to_str().unwrap(), "-o", o]);
    assert!(e.contains("nan.glb") && e.contains("vertex 3"), "{e}");

    let bytes = std::fs::read(&rest).unwrap();
    let glb = skin_fixtures::glb::edit_glb_json(&bytes, |d| {
        d["meshes"][0]["primitives"][0]["attributes"]
            .as_object_mut()
            .unwrap()
            .remove("TEXCOORD_0");
    })
    .unwrap();
    let nouv = dir.path().join("nouv.glb");
    std::fs::write(&nouv, glb).unwrap();
    let e = run_err(&["--cache", c, "--mesh", nouv.to_str().unwrap(), "-o", o]);
    assert!(e.contains("nouv.glb") && e.contains("TEXCOORD_0"), "{e}");

    // A truncated cache, and one with a flipped byte in the middle of the sample records.
    let cb = std::fs::read(&cache).unwrap();
    let trunc = dir.path().join("trunc.skc");
    std::fs::write(&trunc, &cb[..cb.len() / 2]).unwrap();
    let e = run_err(&[
        "--cache",
        trunc.to_str().unwrap(),
        "--mesh",
        rest.to_str().unwrap(),
        "-o",
        o,
    ]);
    assert!(e.contains("trunc.skc") && e.contains("truncated"), "{e}");
    let mut flipped = cb.clone();
    let at = flipped.len() * 2 / 3;
    flipped[at] ^= 0x04;
    let fl = dir.path().join("flip.skc");
    std::fs::write(&fl, &flipped).unwrap();
    let e = run_err(&[
        "--cache",
        fl.to_str().unwrap(),
        "--mesh",
        rest.to_str().unwrap(),
        "-o",
        o,
    ]);
    assert!(e.contains("flip.skc") && e.contains("corrupt"), "{e}");

    // Unknown output format, unknown flag value: usage errors (status 2).
    let e = run_err_with(
        2,
        &[
            "--cache",
            c,
            "--mesh",
            rest.to_str().unwrap(),
            "-o",
            &format!("{}/x.tif", dir.path().display()),
        ],
    );
    assert!(e.contains("x.tif") && e.contains(".exr"), "{e}");
    let e = run_err_with(
        2,
        &[
            "--cache",
            c,
            "--mesh",
            rest.to_str().unwrap(),
            "-o",
            o,
            "--irradiance",
            "fast",
        ],
    );
    assert!(e.contains("--irradiance"), "{e}");

    // A sequence whose output has no `####` would overwrite one file frame after frame.
    let seq = format!("{}/f.####.glb", dir.path().display());
    let e = run_err_with(
        2,
        &["--cache", c, "--mesh", &seq, "--frames", "1-3", "-o", o],
    );
    assert!(e.contains("####") && e.contains("out.png"), "{e}");

    assert!(!out.exists(), "an image was written for bad input");
    let stray: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(stray.is_empty(), "{stray:?}");
}

/// LeePerrySmith at 512 x 512 from its own rest mesh: every sample resolves, no pixel is NaN.
#[test]
fn lee_perry_smith_renders_clean_from_its_own_cache() {
    let Some(head) = skin_fixtures::shared::fixture("LeePerrySmith/LeePerrySmith.glb") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("head.toml");
    std::fs::write(
        &scene,
        "mm_per_unit = 18.0\n[[lights]]\nkind = \"directional\"\ndirection = [-1.0, -0.3, -0.5]\n[[lights]]\nkind = \"point\"\nposition = [0.0, 3.0, -12.0]\n[camera]\nposition = [0.0, 1.0, 22.0]\ntarget = [0.0, 0.5, 0.0]\nwidth = 512\nheight = 512\n",
    )
    .unwrap();
    let (mesh, _) = skin_core::mesh::load_gltf(&head, &Default::default()).unwrap();
    let sc = skin_core::scene::Scene::load(&scene).unwrap();
    let layout = skin_core::uv::UvLayout::analyse(&mesh, 1024);
    let params = skin_prepass::PrepassParams::from_scene(&sc);
    let res = skin_prepass::run(&mesh, &layout, &params, &|_| {});
    let cache = dir.path().join("head.skc");
    skin_core::atomic::write_atomic(
        &cache,
        &skin_prepass::cache_contents(&mesh, &layout, &res, &params)
            .encode()
            .unwrap(),
    )
    .unwrap();
    let img = dir.path().join("head.exr");
    let stats = dir.path().join("head.json");
    let out = run_ok(&[
        "--cache",
        cache.to_str().unwrap(),
        "--mesh",
        head.to_str().unwrap(),
        "--scene",
        scene.to_str().unwrap(),
        "-o",
        img.to_str().unwrap(),
        "--stats-json",
        stats.to_str().unwrap(),
    ]);
    println!("{out}");
    let st: serde_json::Value = serde_json::from_str(
        std::fs::read_to_string(&stats)
            .unwrap()
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(st["unresolved_samples"].as_u64(), Some(0));
    assert_eq!(st["unresolved_points"].as_u64(), Some(0));
    // The frame's peak memory as its stats report it: the mapped cache, which the single
    // frame reads whole (its checksums), and a few frame-sized buffers (the two shadow maps
    // alone are 32 MB). Measured: 139 MB for the 54 MB cache.
    let cache_bytes = std::fs::metadata(&cache).unwrap().len() as f64;
    if let Some(peak) = st["peak_resident_bytes"].as_f64() {
        println!(
            "peak resident {:.0} MB for a {:.0} MB cache",
            peak / 1e6,
            cache_bytes / 1e6
        );
        assert!(
            peak >= cache_bytes && peak <= 2.0 * cache_bytes + 150e6,
            "peak {peak}, cache {cache_bytes}"
        );
    }
    let (w, h, i) = read_exr(&img);
    assert_eq!((w, h), (512, 512));
    assert!(i.iter().all(|p| p.is_finite()));
    // The head is in the picture.
    let covered = i.iter().filter(|p| p.x > 0.0).count();
    assert!(covered > 512 * 512 / 10, "{covered}");
}

/// An EXR the frame wrote, read back with the `exr` crate: (width, height, linear RGB).
fn read_exr(path: &Path) -> (usize, usize, Vec<glam::Vec3>) {
    use exr::prelude::*;
    let image = read_first_rgba_layer_from_file(
        path,
        |res, _| {
            (
                res.width(),
                vec![glam::Vec3::ZERO; res.width() * res.height()],
            )
        },
        |(w, px), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            px[pos.y() * *w + pos.x()] = glam::Vec3::new(r, g, b)
        },
    )
    .unwrap();
    let size = image.layer_data.size;
    let (_, pixels) = image.layer_data.channel_data.pixels;
    (size.width(), size.height(), pixels)
}
