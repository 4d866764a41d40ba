//! `skin-prepass` as a farm runs it: SIGINT mid-pass, a full disk, and two pre-passes writing
//! the same cache while readers map it.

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

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

/// SIGINT while tracing: status 130, the previous cache untouched, no temporary file.
#[test]
fn sigint_mid_pass_exits_130_and_keeps_the_previous_cache() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_mesh(dir.path(), "s.glb", &shapes::uv_sphere(1.0, 160, 80));
    let cache = dir.path().join("c.skc");
    std::fs::write(&cache, b"the previous cache").unwrap();
    // K = 4096 on 13k points: tens of seconds, so the signal lands while tracing.
    let child = bin()
        .args([s(&mesh), "-o", s(&cache), "--front", "4096", "--back", "64"])
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(800));
    assert!(Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("SIGINT"), "{err}");
    assert_eq!(std::fs::read(&cache).unwrap(), b"the previous cache");
    assert!(temporaries(dir.path()).is_empty());
}

/// A full disk: status 3, the message names the cache and says what to do, the previous cache
/// is untouched and no temporary file is left. Needs a small tmpfs (root); elsewhere it says
/// why it cannot run.
#[test]
fn a_full_disk_keeps_the_previous_cache() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_mesh(dir.path(), "s.glb", &shapes::uv_sphere(1.0, 64, 32));
    let small = dir.path().join("small");
    let _disk = match skin_fixtures::disk::SmallDisk::mount(&small, "64k") {
        Ok(d) => d,
        Err(why) => {
            println!("cannot mount a small tmpfs here ({why}); the full-disk case is not run");
            return;
        }
    };
    let cache = small.join("c.skc");
    std::fs::write(&cache, b"the previous cache").unwrap();
    // 2k points at K = 64: about 1.5 MB of samples, far over 64 kB.
    let out = bin()
        .args([s(&mesh), "-o", s(&cache), "--front", "64", "--back", "8"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(
        err.contains("c.skc") && err.contains("No space left") && err.contains("free space"),
        "{err}"
    );
    assert_eq!(std::fs::read(&cache).unwrap(), b"the previous cache");
    assert!(temporaries(&small).is_empty(), "{:?}", temporaries(&small));
}

/// Two pre-passes write the same cache path at once, over and over, while readers map it and
/// validate it whole: no reader ever faults or sees a partial file (a file is never truncated in
/// place: each write is a new file renamed over the old), both writers succeed, and the cache
/// left is one of the two, whole.
#[test]
fn concurrent_writers_and_mapped_readers() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_mesh(dir.path(), "s.glb", &shapes::uv_sphere(1.0, 48, 24));
    let cache = dir.path().join("c.skc");
    let write = |seed: &str| {
        bin()
            .args([s(&mesh), "-o", s(&cache), "--front", "24", "--seed", seed])
            .output()
            .unwrap()
    };
    assert!(write("1").status.success());
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let readers: Vec<_> = (0..2)
        .map(|_| {
            let (cache, stop) = (cache.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut reads = 0u32;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let c = Cache::open(&cache).unwrap_or_else(|e| panic!("read {reads}: {e}"));
                    let v = c.view().unwrap_or_else(|e| panic!("read {reads}: {e}"));
                    // Touch every sample record of the mapping.
                    let n: u64 = v.front.tri.iter().map(|&t| t as u64 % 2).sum();
                    assert!(v.front_len() > 0 && n < u64::MAX);
                    reads += 1;
                }
                reads
            })
        })
        .collect();
    for round in 0..4 {
        let (a, b) = std::thread::scope(|sc| {
            let a = sc.spawn(|| write(&format!("{}", 10 + round)));
            let b = sc.spawn(|| write(&format!("{}", 20 + round)));
            (a.join().unwrap(), b.join().unwrap())
        });
        for o in [a, b] {
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        }
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for r in readers {
        let reads = r.join().expect("a reader saw a broken cache");
        assert!(reads > 4, "a reader only got {reads} reads in");
    }
    let last = std::fs::read(&cache).unwrap();
    let c = Cache::open(&cache).unwrap();
    assert!(c.view().is_ok(), "the cache left is not whole");
    let mut alone = Vec::new();
    for seed in ["13", "23"] {
        let p = dir.path().join(format!("alone{seed}.skc"));
        let o = bin()
            .args([s(&mesh), "-o", s(&p), "--front", "24", "--seed", seed])
            .output()
            .unwrap();
        assert!(o.status.success());
        alone.push(std::fs::read(&p).unwrap());
    }
    assert!(
        alone.contains(&last),
        "the cache left is neither writer's last"
    );
    assert!(temporaries(dir.path()).is_empty());
}

/// Limits are checked before allocation, and the error names the limit and the flag that raises
/// it: samples per point and texels:N are usage errors (status 2), a mesh over `--max-vertices`
/// or a cache over `--max-cache-mb` is bad input (status 1); nothing is written.
#[test]
fn limits_name_the_flag_that_raises_them() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_mesh(dir.path(), "s.glb", &shapes::uv_sphere(1.0, 32, 16));
    let cache = dir.path().join("c.skc");
    for (args, code, want) in [
        (vec!["--front", "70000"], 2, "--max-samples"),
        (
            vec!["--points", "texels:9000", "--max-texels", "4096"],
            2,
            "--max-texels",
        ),
        (vec!["--max-vertices", "100"], 1, "--max-vertices"),
        (vec!["--max-cache-mb", "0"], 1, "--max-cache-mb"),
    ] {
        let out = bin()
            .args([s(&mesh), "-o", s(&cache)])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
        assert!(
            err.contains(want) && err.contains("limit"),
            "{args:?}: {err}"
        );
        assert!(!cache.exists(), "{args:?} wrote a cache");
    }
}
