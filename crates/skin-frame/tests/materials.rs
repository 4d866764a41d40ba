//! glTF materials and animated lights at frame time: the base colour is the albedo where the
//! scene file gives none; a normal map bends the reflection terms and never the scatter; lights
//! on animated nodes move with them.

use glam::Vec3;
use skin_core::asset::{Character, PoseAt};
use skin_core::cache::AlignedBuf;
use skin_core::scene::{Light, LightKind, Scene};
use skin_fixtures::shapes;
use skin_frame::{FrameSettings, Renderer};
use std::path::Path;

/// A plane facing the camera, written as .glb with its JSON edited by `edit`.
fn plane_glb(
    dir: &Path,
    name: &str,
    edit: impl FnOnce(&mut serde_json::Value),
) -> std::path::PathBuf {
    let mesh = shapes::plane(1.0, 8);
    let bytes =
        skin_fixtures::glb::edit_glb_json(&skin_fixtures::glb::encode_glb(&mesh), edit).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// A PNG of `w x h` pixels, all `rgb`, appended to a .glb's binary chunk as an embedded image.
fn png(rgb: [u8; 3]) -> Vec<u8> {
    skin_frame::output::encode_png_rgb8(4, 4, &rgb.repeat(16)).unwrap()
}

/// A scene that shows the albedo alone: ambient light 1, no lights, no scatter, no specular, so
/// every lit pixel is `albedo * ka * La`.
fn flat_scene(albedo: Option<[f32; 3]>) -> Scene {
    let mut s = Scene {
        mm_per_unit: Some(1.0),
        ambient: [1.0, 1.0, 1.0],
        ..Scene::default()
    };
    s.material.front = false;
    s.material.back = false;
    s.material.ks = 0.0;
    s.material.albedo = albedo;
    s.lights = vec![Light {
        intensity: 0.0,
        shadows: false,
        ..Light::default()
    }];
    s
}

fn centre_pixel(glb: &Path, scene: &Scene) -> (Vec3, Vec<String>) {
    let ch = Character::load(glb, &scene.skin).unwrap();
    let (mesh, extras) = ch.pose(PoseAt::Rest);
    let layout = skin_core::uv::UvLayout::analyse(&mesh, 64);
    let params = skin_prepass::PrepassParams {
        front_probes: 1,
        back_rays: 1,
        ..skin_prepass::PrepassParams::from_scene(scene)
    };
    let res = skin_prepass::run(&mesh, &layout, &params, &|_| {});
    let buf = AlignedBuf::new(
        &skin_prepass::cache_contents(&mesh, &layout, &res, &params)
            .encode()
            .unwrap(),
    );
    let mut r = Renderer::new(
        buf.view(Path::new("m.skc")).unwrap(),
        Path::new("m.skc"),
        scene.clone(),
        FrameSettings::default(),
    )
    .unwrap();
    r.use_materials(&ch);
    let f = r
        .evaluate(
            &mesh,
            &extras,
            "m",
            skin_frame::Wants::PointsAndImage,
            Default::default(),
        )
        .expect("the frame evaluates");
    let img = f.image.unwrap();
    let c = img.pixels[(img.height / 2 * img.width + img.width / 2) as usize];
    (c, r.warnings.clone())
}

/// baseColorFactor is the albedo when the scene has none; times baseColorTexture (decoded from
/// sRGB: 128 -> 0.2158) when there is one; the scene's `albedo` overrides both.
#[test]
fn base_colour_is_the_albedo_unless_the_scene_says_otherwise() {
    let dir = tempfile::tempdir().unwrap();
    let factor = plane_glb(dir.path(), "factor.glb", |d| {
        d["materials"][0]["pbrMetallicRoughness"] =
            serde_json::json!({"baseColorFactor": [0.2, 0.4, 0.6, 1.0]});
    });
    let (c, _) = centre_pixel(&factor, &flat_scene(None));
    assert!(
        (c - Vec3::new(0.2, 0.4, 0.6)).abs().max_element() < 1e-5,
        "{c}"
    );
    let (c, _) = centre_pixel(&factor, &flat_scene(Some([0.9, 0.1, 0.1])));
    assert!(
        (c - Vec3::new(0.9, 0.1, 0.1)).abs().max_element() < 1e-5,
        "{c}"
    );
    // An embedded PNG of sRGB 128 grey times a factor of 0.5.
    let img = png([128, 128, 128]);
    let textured = plane_glb(dir.path(), "tex.glb", |d| {
        append_image(d, &img);
        d["materials"][0]["pbrMetallicRoughness"] = serde_json::json!({"baseColorFactor": [0.5, 0.5, 0.5, 1.0], "baseColorTexture": {"index": 0}});
    });
    let (c, w) = centre_pixel(&textured, &flat_scene(None));
    let want = 0.5 * ((128.0f32 / 255.0 + 0.055) / 1.055).powf(2.4);
    assert!(
        (c - Vec3::splat(want)).abs().max_element() < 1e-4,
        "{c} vs {want}; warnings {w:?}"
    );
}

/// Put `png` into the document as buffer 1 (a data: URI) with a view, an image and a texture.
fn append_image(d: &mut serde_json::Value, png: &[u8]) {
    use base64::Engine;
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(png)
    );
    d["buffers"]
        .as_array_mut()
        .unwrap()
        .push(serde_json::json!({"byteLength": png.len(), "uri": uri}));
    let v = d["bufferViews"].as_array().unwrap().len();
    d["bufferViews"]
        .as_array_mut()
        .unwrap()
        .push(serde_json::json!({"buffer": 1, "byteLength": png.len()}));
    d["images"] = serde_json::json!([{"bufferView": v, "mimeType": "image/png"}]);
    d["textures"] = serde_json::json!([{"source": 0}]);
}

/// A normal map that tilts every normal 45 degrees towards +u changes the diffuse term (the
/// plane lit from straight ahead darkens by cos 45) and leaves front and back scatter exactly
/// as they were: the scatter geometry is the mesh's.
#[test]
fn normal_maps_bend_reflection_not_scatter() {
    let dir = tempfile::tempdir().unwrap();
    // Tangent-space (1, 0, 1)/sqrt 2 encoded as (n + 1)/2: (0.854, 0.5, 0.854).
    let img = png([218, 128, 218]);
    let plain = plane_glb(dir.path(), "plain.glb", |_| {});
    let mapped = plane_glb(dir.path(), "mapped.glb", |d| {
        append_image(d, &img);
        d["materials"][0]["normalTexture"] = serde_json::json!({"index": 0});
    });
    let mut scene = Scene {
        mm_per_unit: Some(20.0),
        ambient: [0.0; 3],
        ..Scene::default()
    };
    scene.material.ks = 0.0;
    scene.material.front_mix = 0.0; // the image shows D alone
    scene.lights = vec![Light {
        kind: LightKind::Directional,
        direction: [0.0, 0.0, -1.0],
        shadows: false,
        ..Light::default()
    }];
    let run = |glb: &Path| {
        let ch = Character::load(glb, &scene.skin).unwrap();
        let (mesh, extras) = ch.pose(PoseAt::Rest);
        let layout = skin_core::uv::UvLayout::analyse(&mesh, 64);
        let params = skin_prepass::PrepassParams {
            front_probes: 8,
            back_rays: 4,
            seed: 1,
            ..skin_prepass::PrepassParams::from_scene(&scene)
        };
        let res = skin_prepass::run(&mesh, &layout, &params, &|_| {});
        let buf = AlignedBuf::new(
            &skin_prepass::cache_contents(&mesh, &layout, &res, &params)
                .encode()
                .unwrap(),
        );
        let mut r = Renderer::new(
            buf.view(Path::new("m.skc")).unwrap(),
            Path::new("m.skc"),
            scene.clone(),
            FrameSettings::default(),
        )
        .unwrap();
        r.use_materials(&ch);
        let f = r
            .evaluate(
                &mesh,
                &extras,
                "m",
                skin_frame::Wants::PointsAndImage,
                Default::default(),
            )
            .expect("the frame evaluates");
        let img = f.image.unwrap();
        (
            img.pixels[(img.height / 2 * img.width + img.width / 2) as usize],
            f.points,
        )
    };
    let (c0, s0) = run(&plain);
    let (c1, s1) = run(&mapped);
    println!("plain {c0}, mapped {c1}");
    let ratio = c1.x / c0.x;
    assert!(
        (ratio - std::f32::consts::FRAC_1_SQRT_2).abs() < 0.01,
        "diffuse ratio {ratio}"
    );
    for (a, b) in s0.iter().zip(&s1) {
        assert_eq!(
            (a.front, a.back),
            (b.front, b.back),
            "the normal map changed the scatter"
        );
    }
}

/// A KHR_lights_punctual light on the cylinder's upper joint moves with the joint: at the end of
/// the bend (90 degrees about z through (0, 1, 0)) a light at (0, 2, 0) in the joint's parent
/// frame is at (-1, 1, 0), and its direction (-Z, unrotated about z) is unchanged.
#[test]
fn lights_on_animated_nodes_move_with_them() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = skin_fixtures::rig::encode_rig(
        &skin_fixtures::rig::two_bone_cylinder(),
        Default::default(),
    );
    let bytes = skin_fixtures::glb::edit_glb_json(&bytes, |d| {
        // Joint `upper` is node 3 (root 0, mesh 1, lower 2, upper 3): a child light node at +1 y.
        let n = d["nodes"].as_array().unwrap().len();
        d["nodes"].as_array_mut().unwrap().push(serde_json::json!({"name": "lamp", "translation": [0.0, 1.0, 0.0], "extensions": {"KHR_lights_punctual": {"light": 0}}}));
        d["nodes"][3]["children"] = serde_json::json!([n]);
        d["extensions"] = serde_json::json!({"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 2.0}]}});
        d["extensionsUsed"] = serde_json::json!(["KHR_lights_punctual"]);
    })
    .unwrap();
    let p = dir.path().join("lamp.glb");
    std::fs::write(&p, bytes).unwrap();
    let ch = Character::load(&p, &Default::default()).unwrap();
    let (_, rest) = ch.pose(PoseAt::Rest);
    assert!((Vec3::from(rest.lights[0].position) - Vec3::new(0.0, 2.0, 0.0)).length() < 1e-5);
    let (_, bent) = ch.pose(PoseAt::Animation {
        index: 0,
        time: 1.0,
    });
    let l = &bent.lights[0];
    assert!(
        (Vec3::from(l.position) - Vec3::new(-1.0, 1.0, 0.0)).length() < 1e-5,
        "{:?}",
        l.position
    );
    assert!((Vec3::from(l.direction) - Vec3::NEG_Z).length() < 1e-5);
    assert_eq!(l.intensity, 2.0);
}
