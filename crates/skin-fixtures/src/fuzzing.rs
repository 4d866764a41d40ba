//! The fuzz harnesses: one function per reader that takes arbitrary bytes and must never panic,
//! hang or allocate past the limits, whatever the bytes. The `cargo fuzz` targets under `fuzz/`
//! call these, and the stable test suite replays the committed corpus (`fuzz/corpus/<target>/`)
//! through the very same functions (`tests/fuzz_corpus.rs`), so a crash once found stays fixed.
//!
//! [`seeds`] writes the corpus's starting inputs, all made by the project's own code.

use skin_core::asset::container::Container;
use skin_core::asset::{Character, PoseAt};
use skin_core::cache::AlignedBuf;
use skin_core::limits::Limits;
use skin_core::scene::{Scene, SkinSelection};
use std::path::Path;

/// Limits a fuzzed input gets: small, so that a hostile size is refused quickly rather than
/// allocated (the readers check limits before allocating).
fn fuzz_limits() -> Limits {
    Limits {
        max_file_bytes: 1 << 22,
        max_vertices: 1 << 16,
        max_triangles: 1 << 17,
        max_accessor_elements: 1 << 18,
        max_image_pixels: 1 << 20,
        ..Limits::default()
    }
}

/// The cache reader: validate, then touch every record the view hands out.
pub fn cache_reader(data: &[u8]) {
    let buf = AlignedBuf::new(data);
    let Ok(v) = buf.view(Path::new("fuzz.skc")) else {
        return;
    };
    let mut acc = 0u64;
    for p in v.points.iter() {
        acc = acc.wrapping_add(p.tri as u64);
        let uv = v.rest_uv_at(p.tri, p.b1, p.b2);
        acc = acc.wrapping_add(uv.x.to_bits());
    }
    for set in [&v.front, &v.back] {
        for i in 0..set.len() {
            let s = set.get(i);
            let (uv, chart) = v.sample_uv(set, i);
            acc = acc
                .wrapping_add(s.tri as u64)
                .wrapping_add(chart as u64)
                .wrapping_add(uv.y.to_bits());
        }
    }
    std::hint::black_box(acc);
}

/// The scene parser: any UTF-8 text.
pub fn scene_parser(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(scene) = Scene::from_toml(text, Path::new("fuzz.toml")) {
        std::hint::black_box(scene.attenuation_per_unit());
        std::hint::black_box(scene.units_warning(1.0));
    }
}

/// The glTF conversion and playback: parse the container (no external files: the path points
/// into an empty folder), build the character, pose its rest and a few moments of each of its
/// first animations.
pub fn gltf_conversion(data: &[u8]) {
    let path = Path::new("/nonexistent-fuzz-folder/fuzz.glb");
    let limits = fuzz_limits();
    let Ok(c) = Container::from_bytes(path, data, &limits) else {
        return;
    };
    let Ok(ch) = Character::from_container(c, &SkinSelection::default(), &limits) else {
        return;
    };
    let (mesh, _) = ch.pose(PoseAt::Rest);
    std::hint::black_box(mesh.positions.len());
    for index in 0..ch.animations.len().min(3) {
        let (a, b) = (ch.animations[index].start, ch.animations[index].end);
        for t in [a - 1.0, a, 0.5 * (a + b), b, b + 1.0] {
            let (mesh, _) = ch.pose(PoseAt::Animation { index, time: t });
            std::hint::black_box(mesh.positions.len());
        }
    }
}

/// A harness: arbitrary bytes in, nothing out, never a panic.
pub type Harness = fn(&[u8]);

/// The harnesses by target name, as `fuzz/fuzz_targets/*.rs` and the corpus folders name them.
pub const TARGETS: [(&str, Harness); 3] = [
    ("cache_reader", cache_reader),
    ("scene_parser", scene_parser),
    ("gltf_conversion", gltf_conversion),
];

/// The corpus's glTF and scene starting inputs: target, file name, bytes. (Cache seeds need the
/// pre-pass, which this crate does not link: `tests/fuzz_corpus.rs` adds them.)
pub fn seeds() -> Vec<(&'static str, String, Vec<u8>)> {
    use crate::rig::{encode_rig, two_bone_cylinder, Encoding};
    let mut out = Vec::new();
    // glTF: a plain mesh, and a rig plain, quantised and meshopt-compressed.
    let glb = crate::glb::encode_glb(&crate::shapes::uv_sphere(1.0, 8, 4));
    out.push(("gltf_conversion", "sphere.glb".to_string(), glb));
    let rig = two_bone_cylinder();
    for (name, enc) in [
        ("rig-plain.glb", Encoding::default()),
        (
            "rig-quantised.glb",
            Encoding {
                quantise: true,
                meshopt: false,
            },
        ),
        (
            "rig-meshopt.glb",
            Encoding {
                quantise: true,
                meshopt: true,
            },
        ),
    ] {
        out.push(("gltf_conversion", name.to_string(), encode_rig(&rig, enc)));
    }
    // Scenes.
    out.push((
        "scene_parser",
        "demo.toml".to_string(),
        include_bytes!("../../../fixtures/demo-scene.toml").to_vec(),
    ));
    out.push((
        "scene_parser",
        "minimal.toml".to_string(),
        b"mm_per_unit = 18.0\n[[lights]]\nkind = \"spot\"\nposition = [0.0, 1.0, 2.0]\ncone_deg = 30.0\n[material]\npreset = \"skin2\"\n".to_vec(),
    ));
    out
}
