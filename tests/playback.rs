//! glTF playback (`skin_core::asset`) against closed forms, hand-computed keys and an
//! independent evaluation written from the specification (`spec_reference.rs`).

#[path = "spec_reference.rs"]
mod spec_reference;

use glam::{Quat, Vec3};
use skin_core::asset::{Character, PoseAt};
use skin_core::scene::SkinSelection;
use skin_fixtures::rig::{
    self, AnimationDef, ChannelDef, Encoding, Interpolation, Joint, MorphTarget, Rig, Target,
};
use std::path::{Path, PathBuf};

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn load(p: &Path) -> Character {
    Character::load(p, &SkinSelection::default()).unwrap()
}

fn pose(ch: &Character, anim: &str, t: f32) -> Vec<Vec3> {
    let index = ch.find_animation(anim).unwrap();
    ch.pose(PoseAt::Animation { index, time: t }).0.positions
}

/// The largest of |a - b| over the vertices, relative to `scale`.
fn worst(a: &[Vec3], b: &[Vec3]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| x.distance(*y))
        .fold(0.0, f32::max)
}

/// The bent cylinder in closed form: the upper joint turns by `angle` about z through (0, 1, 0);
/// a vertex with upper weight w (after renormalisation) goes to (1 - w) p + w (c + R (p - c)).
fn bent_cylinder(rest: &Rig, angle: f32) -> Vec<Vec3> {
    let r = Quat::from_rotation_z(angle);
    let c = Vec3::Y;
    rest.mesh
        .positions
        .iter()
        .zip(&rest.influences)
        .map(|(p, inf)| {
            let sum: f32 = inf.iter().map(|x| x.1).sum();
            let w = inf[1].1 / sum;
            *p * (1.0 - w) + (c + r * (*p - c)) * w
        })
        .collect()
}

/// A two-bone cylinder bent 90 degrees at the joint: every vertex where the closed form puts it,
/// at the end of the bend (90 degrees) and half way (45, the slerp's midpoint), with weights that
/// sum to 2 in the file. Plain floats within 1e-5; quantised (i16 positions, u8 weights) and
/// meshopt-compressed copies within their quantisation steps: positions to 3e-5 (i16 over the
/// 2.2-unit extent), weights to 1/510 (u8), which moves a vertex of the 0.2-unit blend band by
/// up to 1/510 of its 0.7-unit swing: 2e-3 in all.
#[test]
fn two_bone_cylinder_bends_as_the_closed_form_says() {
    let dir = tempfile::tempdir().unwrap();
    let rest = rig::two_bone_cylinder();
    for (enc, tol) in [
        (Encoding::default(), 1e-5),
        (
            Encoding {
                quantise: true,
                meshopt: false,
            },
            2e-3,
        ),
        (
            Encoding {
                quantise: true,
                meshopt: true,
            },
            2e-3,
        ),
    ] {
        let p = write(dir.path(), "cyl.glb", &rig::encode_rig(&rest, enc));
        let ch = load(&p);
        let (rest_pose, _) = ch.pose(PoseAt::Rest);
        let e0 = worst(&rest_pose.positions, &rest.mesh.positions);
        let e90 = worst(
            &pose(&ch, "bend", 1.0),
            &bent_cylinder(&rest, std::f32::consts::FRAC_PI_2),
        );
        let e45 = worst(
            &pose(&ch, "bend", 0.5),
            &bent_cylinder(&rest, std::f32::consts::FRAC_PI_4),
        );
        println!("{enc:?}: rest {e0:.2e}, 45 deg {e45:.2e}, 90 deg {e90:.2e}");
        assert!(
            e0 < tol && e45 < tol && e90 < tol,
            "{enc:?}: {e0} {e45} {e90}"
        );
        // Held after the last key.
        assert!(worst(&pose(&ch, "bend", 3.0), &pose(&ch, "bend", 1.0)) < 1e-6);
        // Normals of the upper half turn with it: at the tip (y > 1.5) they lie in the plane
        // z = const rotated by 90 degrees, i.e. their old x component is now along y.
        let (m, _) = ch.pose(PoseAt::Animation {
            index: 0,
            time: 1.0,
        });
        for (v, p) in rest.mesh.positions.iter().enumerate() {
            if p.y > 1.5 {
                let want =
                    Quat::from_rotation_z(std::f32::consts::FRAC_PI_2) * rest.mesh.normals[v];
                assert!(
                    m.normals[v].dot(want) > 0.999,
                    "normal {v}: {} vs {want}",
                    m.normals[v]
                );
            }
        }
    }
}

fn morph_plane() -> Rig {
    let mesh = skin_fixtures::shapes::plane(1.0, 8);
    let dp: Vec<Vec3> = mesh
        .positions
        .iter()
        .map(|p| Vec3::new(0.0, 0.0, 0.5 * (1.0 - p.length_squared())))
        .collect();
    Rig {
        name: "morph".into(),
        mesh,
        joints: Vec::new(),
        influences: Vec::new(),
        morphs: vec![MorphTarget {
            name: "dome".into(),
            dp,
            dn: None,
        }],
        default_weights: vec![0.25],
        animations: vec![AnimationDef {
            name: "grow".into(),
            channels: vec![ChannelDef {
                target: Target::Weights,
                interpolation: Interpolation::Linear,
                times: vec![0.0, 2.0],
                values: vec![0.0, 1.0],
            }],
        }],
    }
}

/// A morph target at weight 0.5 gives the midpoint of base and target; with no animation the
/// mesh's default weight (0.25) applies. The plane is not skinned, so a quantised copy is
/// dequantised by its node's matrix: there positions match within 3e-5 (i16 over the 2-unit
/// extent, the delta on the same scale).
#[test]
fn morph_target_at_half_weight_is_the_midpoint() {
    let dir = tempfile::tempdir().unwrap();
    let r = morph_plane();
    for (enc, tol) in [
        (Encoding::default(), 1e-6),
        (
            Encoding {
                quantise: true,
                meshopt: false,
            },
            3e-5,
        ),
        (
            Encoding {
                quantise: true,
                meshopt: true,
            },
            3e-5,
        ),
    ] {
        let p = write(dir.path(), "morph.glb", &rig::encode_rig(&r, enc));
        let ch = load(&p);
        let mid: Vec<Vec3> = r
            .mesh
            .positions
            .iter()
            .zip(&r.morphs[0].dp)
            .map(|(p, d)| *p + *d * 0.5)
            .collect();
        let e = worst(&pose(&ch, "grow", 1.0), &mid);
        assert!(e < tol, "{enc:?}: {e}");
        let quarter: Vec<Vec3> = r
            .mesh
            .positions
            .iter()
            .zip(&r.morphs[0].dp)
            .map(|(p, d)| *p + *d * 0.25)
            .collect();
        assert!(
            worst(&ch.pose(PoseAt::Rest).0.positions, &quarter) < tol,
            "{enc:?}"
        );
    }
}

/// STEP, LINEAR and CUBICSPLINE translation channels on one joint that carries the whole mesh:
/// the mesh's displacement is the channel's value, checked against values worked by hand.
#[test]
fn step_linear_and_cubic_channels_match_hand_values() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = skin_fixtures::shapes::plane(1.0, 2);
    let n = mesh.positions.len();
    let chan = |interp, values: Vec<f32>| AnimationDef {
        name: format!("{interp:?}"),
        channels: vec![ChannelDef {
            target: Target::JointTranslation(0),
            interpolation: interp,
            times: vec![1.0, 3.0],
            values,
        }],
    };
    let r = Rig {
        name: "keys".into(),
        mesh: mesh.clone(),
        joints: vec![Joint {
            name: "j".into(),
            parent: None,
            translation: Vec3::ZERO,
            rotation: Quat::IDENTITY,
            scale: Vec3::ONE,
        }],
        influences: vec![[(0, 1.0), (0, 0.0), (0, 0.0), (0, 0.0)]; n],
        morphs: Vec::new(),
        default_weights: Vec::new(),
        animations: vec![
            chan(Interpolation::Step, vec![2.0, 0.0, 0.0, 6.0, 0.0, 0.0]),
            chan(Interpolation::Linear, vec![2.0, 0.0, 0.0, 6.0, 0.0, 0.0]),
            // in, value, out per key: p0 = 2 with out-tangent 1, p1 = 6 with in-tangent -2.
            chan(
                Interpolation::CubicSpline,
                vec![
                    9.0, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, 0.0, 0.0, -2.0, 0.0, 0.0, 6.0, 0.0, 0.0,
                    9.0, 0.0, 0.0,
                ],
            ),
        ],
    };
    let p = write(
        dir.path(),
        "keys.glb",
        &rig::encode_rig(&r, Encoding::default()),
    );
    let ch = load(&p);
    let dx = |anim: &str, t: f32| pose(&ch, anim, t)[0].x - mesh.positions[0].x;
    // STEP holds the earlier key up to the next one.
    assert!((dx("Step", 2.9) - 2.0).abs() < 1e-6);
    assert!((dx("Step", 3.0) - 6.0).abs() < 1e-6);
    // LINEAR at a quarter of the interval: 2 + 0.25 * 4 = 3; before the first key, the first.
    assert!((dx("Linear", 1.5) - 3.0).abs() < 1e-5);
    assert!((dx("Linear", 0.0) - 2.0).abs() < 1e-6);
    // CUBICSPLINE half way, dt = 2: 0.5*2 + 0.125*2*1 + 0.5*6 + (-0.125)*2*(-2) = 4.75.
    assert!(
        (dx("CubicSpline", 2.0) - 4.75).abs() < 1e-5,
        "{}",
        dx("CubicSpline", 2.0)
    );
}

/// The Fox's Walk (skinned: 24 joints, rotations and translations) against the independent
/// evaluation at five times across the cycle, within 1e-4 of the bounding-box diagonal.
#[test]
fn fox_walk_matches_an_independent_evaluation() {
    let Some(fox) = skin_fixtures::shared::fixture("Fox/Fox.glb") else {
        return;
    };
    let ch = load(&fox);
    let doc = spec_reference::open(&fox);
    let walk = ch.find_animation("Walk").unwrap();
    let (rest, _) = ch.pose(PoseAt::Rest);
    let (lo, hi) = rest.bounds();
    let diag = (hi - lo).length();
    // The Fox stands up: its skeleton turns the Z-up mesh Y-up (rest height along y).
    assert!(
        hi.y - lo.y > 0.5 * diag * 0.5,
        "the Fox lies down: bounds {lo} {hi}"
    );
    let duration = ch.animations[walk].end;
    for k in 0..5 {
        let t = duration * k as f32 / 4.0;
        let ours = ch
            .pose(PoseAt::Animation {
                index: walk,
                time: t,
            })
            .0
            .positions;
        let theirs = doc.positions(1, t, Some(walk));
        let e = worst(&ours, &theirs) / diag;
        println!("Fox Walk t = {t:.3}: worst {e:.2e} of the diagonal");
        assert!(e < 1e-4, "t = {t}: {e}");
    }
}

/// The morph sphere's Globe animation (two targets, weights LINEAR; no skin) against the
/// independent evaluation at three times.
#[test]
fn morph_sphere_matches_an_independent_evaluation() {
    let Some(sphere) =
        skin_fixtures::shared::fixture("AnimatedMorphSphere/AnimatedMorphSphere.gltf")
    else {
        return;
    };
    // It has no TEXCOORD_0, so it can only be loaded as a non-skin primitive... which the
    // loader refuses (no primitive would be skin). Select nothing as skin but keep playback:
    // the test reads it through a selection that names no mesh, and expects exactly that error,
    // then checks playback with a selection that makes it skin-free via the material name.
    let e = Character::load(&sphere, &SkinSelection::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("TEXCOORD_0"), "{e}");
    let sel = SkinSelection {
        meshes: vec!["no such mesh".into()],
        materials: Vec::new(),
    };
    let e = Character::load(&sphere, &sel).err().unwrap().to_string();
    assert!(e.contains("no primitive is selected as skin"), "{e}");
    let ch = Character::load_for_playback(&sphere).unwrap();
    let doc = spec_reference::open(&sphere);
    let globe = ch.find_animation("Globe").unwrap();
    let (rest, _) = ch.pose(PoseAt::Rest);
    let (lo, hi) = rest.bounds();
    let diag = (hi - lo).length();
    let still = ch
        .pose(PoseAt::Animation {
            index: globe,
            time: 0.0,
        })
        .0
        .positions;
    for t in [0.0, 1.7, 4.9] {
        let ours = ch
            .pose(PoseAt::Animation {
                index: globe,
                time: t,
            })
            .0
            .positions;
        if t > 0.0 {
            assert!(
                worst(&ours, &still) > 1e-3 * diag,
                "t = {t}: the morphs did not move the sphere"
            );
        }
        let theirs = doc.positions(0, t, Some(globe));
        let e = worst(&ours, &theirs) / diag;
        println!("morph sphere t = {t}: worst {e:.2e} of the diagonal");
        assert!(e < 1e-5, "t = {t}: {e}");
    }
}

/// A quantised and a meshopt-compressed copy of the generated character decode to the plain one
/// within the quantisation step: positions i16 over the character's 3.8-unit extent (6e-5 per
/// axis), morph deltas on the same scale, weights u8 (1/255 of the influence times the joint
/// swing), rotations i16 or the 16-bit quaternion filter. 1e-3 units covers the weight step
/// (1/510 of a joint's 0.4-unit swing at the head).
#[test]
fn quantised_and_meshopt_copies_decode_to_the_plain_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let r = rig::crowd_character();
    let plain = load(&write(
        dir.path(),
        "plain.glb",
        &rig::encode_rig(&r, Encoding::default()),
    ));
    let q = load(&write(
        dir.path(),
        "q.glb",
        &rig::encode_rig(
            &r,
            Encoding {
                quantise: true,
                meshopt: false,
            },
        ),
    ));
    let mo_bytes = rig::encode_rig(
        &r,
        Encoding {
            quantise: true,
            meshopt: true,
        },
    );
    let mo = load(&write(dir.path(), "mo.glb", &mo_bytes));
    let plain_size = std::fs::metadata(dir.path().join("plain.glb"))
        .unwrap()
        .len();
    println!("plain {plain_size} bytes, meshopt {} bytes", mo_bytes.len());
    assert!((mo_bytes.len() as u64) < plain_size / 2);
    for t in [0.0f32, 0.7, 1.3] {
        let at = PoseAt::Animation { index: 0, time: t };
        let a = plain.pose(at).0;
        for (name, other) in [("quantised", &q), ("meshopt", &mo)] {
            let b = other.pose(at).0;
            let e = worst(&a.positions, &b.positions);
            println!("{name} t = {t}: worst position error {e:.2e}");
            assert!(e < 1e-3, "{name} t = {t}: {e}");
            // meshoptimizer's triangle codec may rotate a triangle's corners (same triangle,
            // same winding): compare each triangle in its canonical rotation.
            let canon = |t: &[u32; 3]| {
                let k = (0..3).min_by_key(|&k| t[k]).unwrap();
                [t[k], t[(k + 1) % 3], t[(k + 2) % 3]]
            };
            assert!(
                a.triangles
                    .iter()
                    .zip(&b.triangles)
                    .all(|(x, y)| canon(x) == canon(y)),
                "{name}: triangles differ"
            );
            assert!(a.uvs.iter().zip(&b.uvs).all(|(x, y)| x.distance(*y) < 2e-5));
        }
    }
}
