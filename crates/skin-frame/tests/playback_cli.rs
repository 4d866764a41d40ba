//! `skin-frame --animation`: a rigged glTF's own animation rendered frame by frame from one
//! cache, and what it does with rigs and materials that are broken.

use skin_core::asset::{Character, PoseAt};
use skin_core::scene::{Scene, SkinSelection};
use skin_fixtures::rig::{self, ChannelDef, Encoding, Interpolation, Target};
use std::path::{Path, PathBuf};
use std::process::Command;

fn frame() -> Command {
    Command::new(env!("CARGO_BIN_EXE_skin-frame"))
}

fn run(args: &[&str]) -> (i32, String, String) {
    let out = frame().args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A cache of `glb`'s rest pose (K = 16, M = 8: these tests check playback, not noise).
fn cache_for(glb: &Path, scene: &Scene, out: &Path) {
    let ch = Character::load(glb, &scene.skin).unwrap();
    let (mesh, _) = ch.pose(PoseAt::Rest);
    let layout = skin_core::uv::UvLayout::analyse(&mesh, 256);
    let params = skin_prepass::PrepassParams {
        front_probes: 16,
        back_rays: 8,
        ..skin_prepass::PrepassParams::from_scene(scene)
    };
    let res = skin_prepass::run(&mesh, &layout, &params, &|_| {});
    let bytes = skin_prepass::cache_contents(&mesh, &layout, &res, &params)
        .encode()
        .unwrap();
    skin_core::atomic::write_atomic(out, &bytes).unwrap();
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The Fox's Walk, frames 1-24 at 24 fps (the 0.71 s cycle and then held), from one cache made
/// of its rest pose: 24 images and 24 JSON reports; the uv resolution is computed for frame 1
/// only; no sample is unresolved; each report carries its frame and time f / 24; the character
/// moves between frames.
#[test]
fn fox_walk_renders_the_whole_cycle_from_one_cache_resolving_once() {
    let Some(fox) = skin_fixtures::shared::fixture("Fox/Fox.glb") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let scene_path = dir.path().join("scene.toml");
    std::fs::write(&scene_path, "mm_per_unit = 5.0\n[camera]\nposition = [0.0, 60.0, 300.0]\ntarget = [0.0, 40.0, 0.0]\nwidth = 128\nheight = 128\n").unwrap();
    let scene = Scene::load(&scene_path).unwrap();
    let cache = dir.path().join("fox.skc");
    cache_for(&fox, &scene, &cache);
    let img = dir.path().join("fox.####.png");
    let json = dir.path().join("st.####.json");
    let (code, out, err) = run(&[
        "--cache",
        s(&cache),
        "--mesh",
        s(&fox),
        "--scene",
        s(&scene_path),
        "--animation",
        "Walk",
        "--frames",
        "1-24",
        "-o",
        s(&img),
        "--stats-json",
        s(&json),
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        out.lines().filter(|l| l.starts_with("skin-frame:")).count(),
        24,
        "{out}"
    );
    for f in 1..=24u32 {
        assert!(
            dir.path().join(format!("fox.{f:04}.png")).exists(),
            "frame {f}"
        );
        let r: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join(format!("st.{f:04}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(r["frame"], f);
        assert!((r["time_s"].as_f64().unwrap() - f as f64 / 24.0).abs() < 1e-6);
        assert_eq!(r["resolved_now"], f == 1, "frame {f}: {r}");
        assert_eq!(r["unresolved_samples"], 0, "frame {f}");
    }
    let a = std::fs::read(dir.path().join("fox.0001.png")).unwrap();
    let b = std::fs::read(dir.path().join("fox.0009.png")).unwrap();
    assert_ne!(a, b, "frames 1 and 9 of the walk are the same image");
}

/// An animation that does not exist: exit 1, naming it and listing the ones that do.
#[test]
fn unknown_animation_lists_those_that_exist() {
    let dir = tempfile::tempdir().unwrap();
    let cyl = dir.path().join("cyl.glb");
    std::fs::write(
        &cyl,
        rig::encode_rig(&rig::two_bone_cylinder(), Encoding::default()),
    )
    .unwrap();
    let scene = Scene {
        mm_per_unit: Some(20.0),
        ..Scene::default()
    };
    let cache = dir.path().join("c.skc");
    cache_for(&cyl, &scene, &cache);
    let (code, _, err) = run(&[
        "--cache",
        s(&cache),
        "--mesh",
        s(&cyl),
        "--animation",
        "jump",
        "--frames",
        "1",
        "-o",
        s(&dir.path().join("x.png")),
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("no animation named `jump`") && err.contains("'bend'"),
        "{err}"
    );
    assert!(!dir.path().join("x.png").exists());
    // And by index: 0 is `bend`; a single --frames 12 fills in `####`.
    let out = dir.path().join("pts.####.csv");
    let (code, _, err) = run(&[
        "--cache",
        s(&cache),
        "--mesh",
        s(&cyl),
        "--animation",
        "0",
        "--frames",
        "12",
        "--dump-points",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(dir.path().join("pts.0012.csv").exists());
}

/// Broken rigs are refused at load, exit 1, with a message naming the item: a joint index past
/// the skin, a vertex whose weights are all zero, a NaN in a keyframe. Nothing is written.
#[test]
fn broken_rigs_are_refused_naming_the_item() {
    let dir = tempfile::tempdir().unwrap();
    let good = rig::two_bone_cylinder();
    let cyl = dir.path().join("good.glb");
    std::fs::write(&cyl, rig::encode_rig(&good, Encoding::default())).unwrap();
    let scene = Scene {
        mm_per_unit: Some(20.0),
        ..Scene::default()
    };
    let cache = dir.path().join("c.skc");
    cache_for(&cyl, &scene, &cache);
    let mut joint_out = good.clone();
    joint_out.influences[3] = [(5, 1.0), (0, 0.0), (0, 0.0), (0, 0.0)];
    let mut zero = good.clone();
    zero.influences[7] = [(0, 0.0); 4];
    let mut nan = good.clone();
    nan.animations[0].channels = vec![ChannelDef {
        target: Target::JointRotation(1),
        interpolation: Interpolation::Linear,
        times: vec![0.0, 1.0],
        values: vec![0.0, 0.0, 0.0, 1.0, f32::NAN, 0.0, 0.0, 1.0],
    }];
    for (name, r, want) in [
        (
            "joint",
            &joint_out,
            "vertex 3: JOINTS_0 names joint 5 of a skin with 2 joints",
        ),
        ("zero", &zero, "vertex 7: all its skin weights are zero"),
        (
            "nan",
            &nan,
            "animation 'bend' channel 0: key 1 has a value that is not a number",
        ),
    ] {
        let p = dir.path().join(format!("{name}.glb"));
        std::fs::write(&p, rig::encode_rig(r, Encoding::default())).unwrap();
        let img = dir.path().join(format!("{name}.png"));
        let (code, _, err) = run(&[
            "--cache",
            s(&cache),
            "--mesh",
            s(&p),
            "--animation",
            "bend",
            "--frames",
            "1",
            "-o",
            s(&img),
        ]);
        assert_eq!(code, 1, "{name}: {err}");
        assert!(
            err.contains(want) && err.contains(&format!("{name}.glb")),
            "{name}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
        assert!(!img.exists());
    }
}

/// A base-colour texture that cannot be decoded (bytes that are not an image; a KTX2 image of
/// KHR_texture_basisu) warns, naming it, falls back to the material's factor, and renders.
#[test]
fn undecodable_textures_warn_and_render() {
    let dir = tempfile::tempdir().unwrap();
    let base = rig::encode_rig(&rig::two_bone_cylinder(), Encoding::default());
    let scene = Scene {
        mm_per_unit: Some(20.0),
        ..Scene::default()
    };
    let plain = dir.path().join("plain.glb");
    std::fs::write(&plain, &base).unwrap();
    let cache = dir.path().join("c.skc");
    cache_for(&plain, &scene, &cache);
    for (name, basisu) in [("garbage", false), ("basisu", true)] {
        let bytes = skin_fixtures::glb::edit_glb_json(&base, |doc| {
            // The image points at the index buffer view's bytes: not a PNG.
            doc["images"] = if basisu {
                serde_json::json!([{"bufferView": 0, "mimeType": "image/ktx2"}])
            } else {
                serde_json::json!([{"bufferView": 0, "mimeType": "image/png"}])
            };
            doc["textures"] = if basisu {
                serde_json::json!([{"extensions": {"KHR_texture_basisu": {"source": 0}}}])
            } else {
                serde_json::json!([{"source": 0}])
            };
            doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] =
                serde_json::json!({"index": 0});
            if basisu {
                doc["extensionsUsed"] = serde_json::json!(["KHR_texture_basisu"]);
            }
        })
        .unwrap();
        let p = dir.path().join(format!("{name}.glb"));
        std::fs::write(&p, bytes).unwrap();
        let img = dir.path().join(format!("{name}.png"));
        let (code, _, err) = run(&[
            "--cache",
            s(&cache),
            "--mesh",
            s(&p),
            "--animation",
            "bend",
            "--frames",
            "1",
            "-o",
            s(&img),
        ]);
        assert_eq!(code, 0, "{name}: {err}");
        assert!(
            err.contains("warning") && err.contains("baseColorTexture") && err.contains("factor"),
            "{name}: {err}"
        );
        assert!(img.exists());
    }
    // The morph sphere has no TEXCOORD_0: refused for the cache it cannot have.
    if let Some(sphere) =
        skin_fixtures::shared::fixture("AnimatedMorphSphere/AnimatedMorphSphere.gltf")
    {
        let e = Character::load(&sphere, &SkinSelection::default())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("TEXCOORD_0"), "{e}");
    }
    let _: PathBuf = plain;
}
