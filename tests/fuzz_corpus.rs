//! The fuzz corpus replayed on stable: every input committed under `fuzz/corpus/<target>/` goes
//! through the same harness `cargo fuzz` runs (`skin_fixtures::fuzzing`), so an input that once
//! crashed a reader, and was fixed, is checked on every run. The corpus's starting inputs
//! (`seed-*`) are made by the project's own code, and checked to be what it makes today.

use std::path::{Path, PathBuf};

fn corpus_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target)
}

#[test]
fn corpus_replays_through_the_harnesses() {
    for (target, harness) in skin_fixtures::fuzzing::TARGETS {
        let dir = corpus_dir(target);
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| {
                panic!(
                    "{}: {e}; the corpus is committed with the repository",
                    dir.display()
                )
            })
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file())
            .collect();
        files.sort();
        assert!(
            files.len() >= 2,
            "{}: only {} inputs; the corpus should hold the seeds at least",
            dir.display(),
            files.len()
        );
        for f in &files {
            let data = std::fs::read(f).unwrap();
            let r = std::panic::catch_unwind(|| harness(&data));
            assert!(
                r.is_ok(),
                "{target}: {} makes the harness panic",
                f.display()
            );
        }
        println!("{target}: {} inputs replayed", files.len());
    }
}

/// The seeds' caches: a small sphere's, quantised and full precision, vertex and texel points.
fn cache_seeds() -> Vec<(String, Vec<u8>)> {
    use skin_core::cache::PointsKind;
    let mesh = skin_fixtures::shapes::uv_sphere(1.0, 8, 4);
    let layout = skin_core::uv::UvLayout::analyse(&mesh, 64);
    let mut out = Vec::new();
    for (name, quantised, points) in [
        ("sphere-quantised.skc", true, PointsKind::Vertices),
        ("sphere-full.skc", false, PointsKind::Vertices),
        ("sphere-texels.skc", true, PointsKind::Texels(8)),
    ] {
        let p = skin_prepass::PrepassParams {
            front_probes: 4,
            back_rays: 2,
            quantised,
            points,
            ..skin_prepass::PrepassParams::from_scene(&skin_core::scene::Scene::default())
        };
        let r = skin_prepass::run(&mesh, &layout, &p, &|_| {});
        out.push((
            name.to_string(),
            skin_prepass::cache_contents(&mesh, &layout, &r, &p)
                .encode()
                .unwrap(),
        ));
    }
    out
}

/// The corpus's seeds are the project's own inputs, byte for byte: what the code generates today
/// is what is committed (a change to an encoder shows here, and the seeds are rewritten with
/// `SKIN_WRITE_SEEDS=1 cargo test --release -p skin-tests --test fuzz_corpus`).
#[test]
fn seeds_are_the_projects_own_inputs() {
    let mut all: Vec<(&str, String, Vec<u8>)> = skin_fixtures::fuzzing::seeds();
    for (name, bytes) in cache_seeds() {
        all.push(("cache_reader", name, bytes));
    }
    let write = std::env::var_os("SKIN_WRITE_SEEDS").is_some();
    for (target, name, bytes) in all {
        let dir = corpus_dir(target);
        let path = dir.join(format!("seed-{name}"));
        if write {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(&path, &bytes).unwrap();
        }
        let committed = std::fs::read(&path).unwrap_or_else(|e| {
            panic!(
                "{}: {e}; rewrite the seeds with SKIN_WRITE_SEEDS=1",
                path.display()
            )
        });
        assert!(
            committed == bytes,
            "{} differs from what the code generates; rewrite the seeds with SKIN_WRITE_SEEDS=1",
            path.display()
        );
    }
}
