//! `skin-frame` as a farm runs it: frame lists split into chunks, resumption with
//! `--skip-existing`, the `--log-json` progress lines, exit statuses that tell the failure kind,
//! a full disk, and SIGTERM in the middle of a sequence.

use skin_fixtures::shapes;
use std::path::{Path, PathBuf};
use std::process::Command;

fn frame() -> Command {
    Command::new(env!("CARGO_BIN_EXE_skin-frame"))
}

const FRAMES: u32 = 6;

/// A rest mesh, `FRAMES` deformed frames of it (`f.####.glb`) and a cache of the rest mesh.
fn setup(dir: &Path) -> PathBuf {
    setup_n(dir, FRAMES)
}

fn setup_n(dir: &Path, frames: u32) -> PathBuf {
    let mesh = shapes::uv_sphere(1.0, 48, 24);
    for f in 1..=frames {
        let d = skin_fixtures::deform::Deformer::new(
            skin_fixtures::deform::Deformation::Twist,
            0.05 * f as f32,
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
    cache
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The arguments of a sequence render of `frames` into `out`.
fn sequence(dir: &Path, cache: &Path, out: &Path, frames: &str) -> Vec<String> {
    [
        "--cache",
        s(cache),
        "--mesh",
        &format!("{}/f.####.glb", dir.display()),
        "--frames",
        frames,
        "-o",
        &format!("{}/img.####.png", out.display()),
        "--dump-points",
        &format!("{}/pts.####.csv", out.display()),
        "--shadow-res",
        "256",
    ]
    .iter()
    .map(|x| x.to_string())
    .collect()
}

fn run(args: &[String]) -> (i32, String, String) {
    let o = frame().args(args).output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

fn no_temporaries(dir: &Path) {
    let stray: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(stray.is_empty(), "temporary files left: {stray:?}");
}

/// Chunks 1/3, 2/3 and 3/3 of a frame list render exactly the frames one process renders, byte
/// for byte; `--skip-existing` then renders only the frames whose outputs are missing, and the
/// `--log-json` lines say which were rendered and which skipped.
#[test]
fn chunks_cover_the_list_and_skip_existing_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let cache = setup(dir.path());
    let (whole, split) = (dir.path().join("whole"), dir.path().join("split"));
    std::fs::create_dir_all(&whole).unwrap();
    std::fs::create_dir_all(&split).unwrap();
    let list = format!("1-{FRAMES}");
    let (code, _, err) = run(&sequence(dir.path(), &cache, &whole, &list));
    assert_eq!(code, 0, "{err}");
    for i in 1..=3 {
        let mut a = sequence(dir.path(), &cache, &split, &list);
        a.extend(["--chunk".to_string(), format!("{i}/3")]);
        let (code, out, err) = run(&a);
        assert_eq!(code, 0, "{err}");
        // 6 frames in 3 chunks: two each.
        assert_eq!(out.matches("wrote ").count(), 4, "chunk {i}: {out}");
    }
    let (a, b) = (files(&whole), files(&split));
    assert_eq!(a.len(), 2 * FRAMES as usize);
    assert!(
        a == b,
        "the chunked render differs from the whole one: {:?} vs {:?}",
        a.iter().map(|x| &x.0).collect::<Vec<_>>(),
        b.iter().map(|x| &x.0).collect::<Vec<_>>()
    );

    // A killed task left frames 4 and 5 without their image.
    std::fs::remove_file(split.join("img.0004.png")).unwrap();
    std::fs::remove_file(split.join("img.0005.png")).unwrap();
    let log = dir.path().join("log.jsonl");
    let mut a = sequence(dir.path(), &cache, &split, &list);
    a.extend([
        "--skip-existing".to_string(),
        "--log-json".to_string(),
        s(&log).to_string(),
    ]);
    let (code, out, err) = run(&a);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        out.matches("skipped frame").count(),
        FRAMES as usize - 2,
        "{out}"
    );
    assert!(files(&split) == files(&whole), "the resumed render differs");
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), FRAMES as usize);
    for l in &lines {
        let f = l["frame"].as_u64().unwrap();
        let want = if f == 4 || f == 5 {
            "rendered"
        } else {
            "skipped"
        };
        assert_eq!(l["status"], want, "{l}");
        assert_eq!(l["outputs"].as_array().unwrap().len(), 2, "{l}");
        if want == "rendered" {
            assert!(l["timings_ms"]["scatter"].as_f64().unwrap() > 0.0, "{l}");
            assert!(l["samples"].as_u64().unwrap() > 0, "{l}");
            assert!(l["warnings"].is_array(), "{l}");
        }
    }
}

/// The exit status tells the failure kind: 2 for a wrong command line, 1 for a bad input file,
/// 3 for an output that cannot be written.
#[test]
fn exit_statuses_tell_the_failure_kind() {
    let dir = tempfile::tempdir().unwrap();
    let cache = setup(dir.path());
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    let mut a = sequence(dir.path(), &cache, &out, "1-2");
    a.extend(["--spp".to_string(), "99".to_string()]);
    assert_eq!(run(&a).0, 2, "a bad flag value");
    let a = sequence(dir.path(), &cache, &out, "1-two");
    assert_eq!(run(&a).0, 2, "a bad frame list");
    let (code, _, err) = run(&["--no-such-flag".to_string()]);
    assert_eq!(code, 2, "{err}");
    // A cache over --max-cache-mb: refused before it is mapped, naming the flag.
    let mut a = sequence(dir.path(), &cache, &out, "1-2");
    a.extend(["--max-cache-mb".to_string(), "0".to_string()]);
    let (code, _, err) = run(&a);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("--max-cache-mb") && err.contains("c.skc"),
        "{err}"
    );
    let a = sequence(dir.path(), &cache, &out, "1-9");
    let (code, _, err) = run(&a);
    assert_eq!(code, 1, "a missing frame mesh: {err}");
    assert!(err.contains("f.0007.glb"), "{err}");
    // An output where a directory stands: the write fails (status 3) and names the file.
    let _ = std::fs::remove_file(out.join("img.0001.png"));
    std::fs::create_dir_all(out.join("img.0001.png")).unwrap();
    let a = sequence(dir.path(), &cache, &out, "1");
    let (code, _, err) = run(&a);
    assert_eq!(code, 3, "{err}");
    assert!(
        err.contains("img.0001.png") && err.contains("writing"),
        "{err}"
    );
    no_temporaries(&out);
}

/// A sequence writes each frame's files while the next frame computes. A write that fails there
/// (frame 2's image, where a directory stands) still ends the run with status 3 naming the file,
/// once frame 3 has computed: the frames before are whole and announced (`wrote`, the log line),
/// the failed frame and those after it are neither written nor announced, and no temporary file
/// is left.
#[test]
fn a_failed_write_behind_the_next_frame_stops_the_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let cache = setup(dir.path());
    let (clean, out) = (dir.path().join("clean"), dir.path().join("out"));
    std::fs::create_dir_all(&clean).unwrap();
    std::fs::create_dir_all(out.join("img.0002.png")).unwrap();
    let (code, _, err) = run(&sequence(dir.path(), &cache, &clean, "1-4"));
    assert_eq!(code, 0, "{err}");
    let log = dir.path().join("log.jsonl");
    let mut a = sequence(dir.path(), &cache, &out, "1-4");
    a.extend(["--log-json".to_string(), s(&log).to_string()]);
    let (code, stdout, err) = run(&a);
    assert_eq!(code, 3, "{err}");
    assert!(
        err.contains("img.0002.png") && err.contains("writing"),
        "{err}"
    );
    assert!(stdout.contains("img.0001.png"), "{stdout}");
    assert!(
        !stdout.contains("img.0002.png") && !stdout.contains("0003"),
        "{stdout}"
    );
    for name in ["img.0001.png", "pts.0001.csv"] {
        assert_eq!(
            std::fs::read(out.join(name)).unwrap(),
            std::fs::read(clean.join(name)).unwrap(),
            "{name} differs from a clean run's"
        );
    }
    for name in [
        "pts.0002.csv",
        "img.0003.png",
        "pts.0003.csv",
        "img.0004.png",
    ] {
        assert!(!out.join(name).exists(), "{name} was written");
    }
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert_eq!(lines[0]["frame"], 1);
    assert_eq!(lines[0]["status"], "rendered");
    no_temporaries(&out);
}

/// A full disk: the frame says so (status 3), names the file, and leaves the previous outputs
/// whole and no temporary file. Needs a small tmpfs (root); elsewhere it says why it cannot run.
#[test]
fn a_full_disk_leaves_previous_outputs_whole() {
    let dir = tempfile::tempdir().unwrap();
    let cache = setup(dir.path());
    let small = dir.path().join("small");
    let _disk = match skin_fixtures::disk::SmallDisk::mount(&small, "96k") {
        Ok(d) => d,
        Err(why) => {
            println!("cannot mount a small tmpfs here ({why}); the full-disk case is not run");
            return;
        }
    };
    // A previous, complete image of frame 1 (a 64 x 64 PNG: small), then frame 1 again at a
    // size whose points CSV (about 100 kB) cannot fit.
    let img = small.join("img.0001.png");
    let base = [
        "--cache".to_string(),
        s(&cache).to_string(),
        "--mesh".to_string(),
        format!("{}/f.0001.glb", dir.path().display()),
        "--shadow-res".to_string(),
        "256".to_string(),
    ];
    let mut a = base.to_vec();
    a.extend(["-o".to_string(), s(&img).to_string()]);
    let scene = dir.path().join("scene.toml");
    std::fs::write(
        &scene,
        "mm_per_unit = 20.0\n[camera]\nposition = [0.0, 0.0, 4.0]\nwidth = 64\nheight = 64\n",
    )
    .unwrap();
    a.extend(["--scene".to_string(), s(&scene).to_string()]);
    let (code, _, err) = run(&a);
    assert_eq!(code, 0, "{err}");
    let before = std::fs::read(&img).unwrap();
    let mut a = a.clone();
    a.extend([
        "--dump-points".to_string(),
        s(&small.join("pts.csv")).to_string(),
    ]);
    let (code, _, err) = run(&a);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("pts.csv") && err.contains("writing"), "{err}");
    assert_eq!(
        std::fs::read(&img).unwrap(),
        before,
        "the previous image changed"
    );
    assert!(!small.join("pts.csv").exists());
    no_temporaries(&small);
}

/// SIGTERM in the middle of a sequence: the frames finished before it are kept whole, nothing is
/// half-written, and the status is 143.
#[test]
fn sigterm_keeps_finished_frames_and_exits_143() {
    let dir = tempfile::tempdir().unwrap();
    let cache = setup_n(dir.path(), 40);
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    // 40 frames of 1024 x 1024 (a tenth of a second or more each), so that the signal lands
    // mid-sequence.
    let scene = dir.path().join("scene.toml");
    std::fs::write(
        &scene,
        "mm_per_unit = 20.0\n[camera]\nposition = [0.0, 0.0, 4.0]\nwidth = 1024\nheight = 1024\n",
    )
    .unwrap();
    let mut args = sequence(dir.path(), &cache, &out, "1-40");
    args.extend(["--scene".to_string(), s(&scene).to_string()]);
    let child = frame()
        .args(&args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while !out.join("img.0002.png").exists() {
        assert!(
            t0.elapsed().as_secs() < 60,
            "no frame was written in a minute"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&status.stderr);
    assert_eq!(status.status.code(), Some(143), "{err}");
    assert!(err.contains("SIGTERM"), "{err}");
    no_temporaries(&out);
    let images = files(&out).iter().filter(|f| f.0.ends_with(".png")).count();
    assert!(
        (2..40).contains(&images),
        "{images} images: the signal did not land mid-sequence"
    );
    for (name, bytes) in files(&out).iter().filter(|f| f.0.ends_with(".png")) {
        skin_frame::texture::Texture::decode(bytes, false, Path::new(name), u64::MAX)
            .unwrap_or_else(|e| panic!("{name} is not whole: {e}"));
    }
}
