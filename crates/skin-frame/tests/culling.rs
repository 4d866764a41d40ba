//! A frame whose only output is the image ([`Wants::Image`]) scatters only at the shading points
//! the camera sees, and its image is the one shaded from every point, bit for bit: vertex points
//! on the rest topology, vertex points through another tessellation (the corners' cached
//! points), and texel points (the bilinear lookup's texels).
//!
//! Bit-for-bit equality is the right tolerance: each point's sums read only that point's samples,
//! so leaving other points out cannot change a computed one, and a point the image reads but the
//! culling left out would put S = 0 into its pixels.

use skin_core::cache::{AlignedBuf, PointsKind};
use skin_core::mesh::{GltfExtras, Mesh};
use skin_core::scene::Scene;
use skin_core::uv::UvLayout;
use skin_fixtures::deform::{Deformation, Deformer};
use skin_fixtures::{shapes, subdivide};
use skin_frame::resolve::Addressing;
use skin_frame::{Frame, FrameSettings, Renderer, Wants};
use skin_prepass::PrepassParams;
use std::path::Path;

fn demo_scene() -> Scene {
    Scene::from_toml(
        include_str!("../../../fixtures/demo-scene.toml"),
        Path::new("demo"),
    )
    .unwrap()
}

fn cache(mesh: &Mesh, scene: &Scene, points: PointsKind) -> AlignedBuf {
    let layout = UvLayout::analyse(mesh, 256);
    let p = PrepassParams {
        points,
        front_probes: 24,
        back_rays: 12,
        seed: 5,
        ..PrepassParams::from_scene(scene)
    };
    let r = skin_prepass::run(mesh, &layout, &p, &|_| {});
    AlignedBuf::new(
        &skin_prepass::cache_contents(mesh, &layout, &r, &p)
            .encode()
            .unwrap(),
    )
}

/// The frame evaluated for `wants` on a fresh renderer, and the addressing it resolved with.
fn evaluate(buf: &AlignedBuf, scene: &Scene, mesh: &Mesh, wants: Wants) -> (Frame, Addressing) {
    let cache = buf.view(Path::new("t.skc")).unwrap();
    let mut r = Renderer::new(
        cache,
        Path::new("t.skc"),
        scene.clone(),
        FrameSettings::default(),
    )
    .unwrap();
    let f = r
        .evaluate(mesh, &GltfExtras::default(), "t", wants, Default::default())
        .unwrap();
    let addressing = r.resolution().unwrap().addressing;
    (f, addressing)
}

/// The image alone against every point and the image, on one cache and frame mesh.
fn image_alone_is_the_same(buf: &AlignedBuf, scene: &Scene, mesh: &Mesh, what: &str) -> Addressing {
    let (alone, addressing) = evaluate(buf, scene, mesh, Wants::Image);
    let (all, _) = evaluate(buf, scene, mesh, Wants::PointsAndImage);
    assert!(all.seen.is_none(), "{what}: every point was asked for");
    let seen = alone.seen.as_ref().expect("the image alone culls");
    let n_seen = seen.iter().filter(|&&s| s).count();
    let n = all.points.len();
    // The demo camera sees the bust from one side: most of the back of the head and the far
    // shoulder are hidden, but well over a tenth of the skin is in view.
    assert!(
        n_seen > n / 10 && n_seen < n * 4 / 5,
        "{what}: {n_seen} of {n} points seen"
    );
    assert_eq!(alone.report.points_shaded, n_seen, "{what}");
    assert!(alone.report.samples < all.report.samples, "{what}");
    for (i, ((a, b), &s)) in alone.points.iter().zip(&all.points).zip(seen).enumerate() {
        if s {
            assert_eq!(
                a, b,
                "{what}: point {i}, seen, differs from the full frame's"
            );
        } else {
            assert!(
                a.front == glam::Vec3::ZERO && a.back == glam::Vec3::ZERO,
                "{what}: point {i} was not seen and yet scattered"
            );
        }
    }
    let bits = |f: &Frame| -> Vec<u32> {
        f.image
            .as_ref()
            .unwrap()
            .pixels
            .iter()
            .flat_map(|p| p.to_array().map(f32::to_bits))
            .collect()
    };
    let (a, b) = (bits(&alone), bits(&all));
    let differing = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    assert_eq!(differing, 0, "{what}: {differing} pixel channels differ");
    // The scatter shows in the image: a culled point it read would have changed it.
    let skin_pixels = all
        .image
        .as_ref()
        .unwrap()
        .pixels
        .iter()
        .filter(|p| p.max_element() > 0.0)
        .count();
    assert!(
        skin_pixels > 10_000,
        "{what}: only {skin_pixels} lit pixels"
    );
    addressing
}

#[test]
fn the_image_alone_scatters_the_vertex_points_the_camera_sees() {
    let scene = demo_scene();
    let rest = shapes::bust();
    let buf = cache(&rest, &scene, PointsKind::Vertices);
    let frame = Deformer::new(Deformation::Squash, 0.1, &rest).deform(&rest);
    let a = image_alone_is_the_same(&buf, &scene, &frame, "vertex points, rest topology");
    assert_ne!(a, Addressing::ByUv);
}

#[test]
fn the_image_alone_scatters_the_points_another_tessellation_reads() {
    let scene = demo_scene();
    let rest = shapes::bust();
    let buf = cache(&rest, &scene, PointsKind::Vertices);
    let frame = Deformer::new(Deformation::Squash, 0.1, &rest).deform(&rest);
    let fine = subdivide::shuffle_vertices(&subdivide::linear(&frame), 7);
    let a = image_alone_is_the_same(&buf, &scene, &fine, "vertex points, subdivided frame");
    assert_eq!(
        a,
        Addressing::ByUv,
        "another tessellation is addressed by uv"
    );
}

#[test]
fn the_image_alone_scatters_the_texels_its_lookups_read() {
    let scene = demo_scene();
    let rest = shapes::bust();
    let buf = cache(&rest, &scene, PointsKind::Texels(96));
    let frame = Deformer::new(Deformation::Squash, 0.1, &rest).deform(&rest);
    image_alone_is_the_same(&buf, &scene, &frame, "texel points");
}
