//! Rigged characters as glTF: a mesh with a joint hierarchy, per-vertex joint influences, morph
//! targets and animations, written as a .glb plainly, quantised (KHR_mesh_quantization) or
//! quantised and compressed (EXT_meshopt_compression, with meshoptimizer's own encoders and
//! filters). The tests build their animated inputs with it; the playback code reads them back.
//!
//! - [`Rig`]: the description; [`encode_rig`]: the .glb.
//! - [`two_bone_cylinder`]: a cylinder skinned to two joints, whose bend is known in closed form.
//! - [`crowd_character`]: a generated character of 30k+ vertices for playback timing.

use glam::{Mat4, Quat, Vec2, Vec3};
use serde_json::{json, Value};
use skin_core::mesh::Mesh;

mod encode;
pub use encode::{encode_rig, Encoding};

/// A joint of the skeleton, with its rest local transform.
#[derive(Debug, Clone)]
pub struct Joint {
    pub name: String,
    pub parent: Option<usize>,
    pub translation: Vec3,
    pub rotation: Quat,
    pub scale: Vec3,
}

#[derive(Debug, Clone)]
pub struct MorphTarget {
    pub name: String,
    pub dp: Vec<Vec3>,
    pub dn: Option<Vec<Vec3>>,
}

/// What a channel drives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    JointTranslation(usize),
    JointRotation(usize),
    JointScale(usize),
    /// The mesh node's morph weights.
    Weights,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    Step,
    Linear,
    CubicSpline,
}

impl Interpolation {
    fn name(self) -> &'static str {
        match self {
            Interpolation::Step => "STEP",
            Interpolation::Linear => "LINEAR",
            Interpolation::CubicSpline => "CUBICSPLINE",
        }
    }
}

#[derive(Debug, Clone)]
pub struct ChannelDef {
    pub target: Target,
    pub interpolation: Interpolation,
    pub times: Vec<f32>,
    /// Flattened values (3 per key for T/S, 4 for R, one per morph target for weights; three
    /// times that for CUBICSPLINE: in-tangent, value, out-tangent).
    pub values: Vec<f32>,
}

#[derive(Debug, Clone)]
pub struct AnimationDef {
    pub name: String,
    pub channels: Vec<ChannelDef>,
}

/// A character: the mesh (positions, normals, uvs, triangles of one primitive), its skeleton
/// and skin weights (up to 4 influences per vertex, any sum: the reader renormalises), its morph
/// targets and animations. With no joints the mesh node is animated by nothing but weights.
#[derive(Debug, Clone)]
pub struct Rig {
    pub name: String,
    pub mesh: Mesh,
    pub joints: Vec<Joint>,
    pub influences: Vec<[(u16, f32); 4]>,
    pub morphs: Vec<MorphTarget>,
    pub default_weights: Vec<f32>,
    pub animations: Vec<AnimationDef>,
}

impl Rig {
    /// Rest world matrix of each joint.
    pub fn joint_world(&self) -> Vec<Mat4> {
        let mut w = vec![Mat4::IDENTITY; self.joints.len()];
        for (i, j) in self.joints.iter().enumerate() {
            let local = Mat4::from_scale_rotation_translation(j.scale, j.rotation, j.translation);
            w[i] = match j.parent {
                Some(p) => w[p] * local,
                None => local,
            };
        }
        w
    }
}

/// A cylinder of radius 0.25 along +y from 0 to 2, skinned to two joints: `lower` at the origin
/// and `upper` at y = 1 (its child). Vertices below y = 0.9 follow `lower` only, above 1.1
/// `upper` only, and blend linearly in between; the weights are written unnormalised (they sum
/// to 2) to check the reader renormalises. One animation `bend` rotates `upper` about z from 0
/// to 90 degrees over one second (LINEAR).
pub fn two_bone_cylinder() -> Rig {
    let mesh = crate::shapes::cylinder(0.25, 2.0, 24, 40);
    let influences = mesh
        .positions
        .iter()
        .map(|p| {
            let t = ((p.y - 0.9) / 0.2).clamp(0.0, 1.0);
            [(0u16, 2.0 * (1.0 - t)), (1, 2.0 * t), (0, 0.0), (0, 0.0)]
        })
        .collect();
    let joints = vec![
        Joint {
            name: "lower".into(),
            parent: None,
            translation: Vec3::ZERO,
            rotation: Quat::IDENTITY,
            scale: Vec3::ONE,
        },
        Joint {
            name: "upper".into(),
            parent: Some(0),
            translation: Vec3::Y,
            rotation: Quat::IDENTITY,
            scale: Vec3::ONE,
        },
    ];
    let q1 = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
    let bend = AnimationDef {
        name: "bend".into(),
        channels: vec![ChannelDef {
            target: Target::JointRotation(1),
            interpolation: Interpolation::Linear,
            times: vec![0.0, 1.0],
            values: [Quat::IDENTITY.to_array(), q1.to_array()].concat(),
        }],
    };
    Rig {
        name: "cylinder".into(),
        mesh,
        joints,
        influences,
        morphs: Vec::new(),
        default_weights: Vec::new(),
        animations: vec![bend],
    }
}

/// A generated character for playback timing: the demo bust subdivided to 30k+ vertices, a
/// spine of four joints up the neck and head (smooth weights), a jaw-open and a cheek-puff morph
/// target, and a 2-second animation `talk` (head turn on the joints, LINEAR; the morphs on
/// CUBICSPLINE weights).
pub fn crowd_character() -> Rig {
    let mut mesh = crate::shapes::bust();
    while mesh.positions.len() < 30_000 {
        mesh = crate::subdivide::linear(&mesh);
    }
    let n = mesh.positions.len();
    let (lo, hi) = mesh.bounds();
    let heights = [-1.6f32, -0.9, -0.3, 0.3];
    let joints: Vec<Joint> = heights
        .iter()
        .enumerate()
        .map(|(i, &h)| Joint {
            name: format!("spine{i}"),
            parent: if i == 0 { None } else { Some(i - 1) },
            translation: if i == 0 {
                Vec3::new(0.0, h, 0.0)
            } else {
                Vec3::new(0.0, h - heights[i - 1], 0.0)
            },
            rotation: Quat::IDENTITY,
            scale: Vec3::ONE,
        })
        .collect();
    let influences = mesh
        .positions
        .iter()
        .map(|p| {
            // Hat functions over the joint heights: at most two joints per vertex.
            let mut w = [(0u16, 0.0f32); 4];
            let mut k = 0;
            for (i, &h) in heights.iter().enumerate() {
                let prev = if i == 0 { lo.y - 1.0 } else { heights[i - 1] };
                let next = heights.get(i + 1).copied().unwrap_or(hi.y + 1.0);
                let x = if p.y < h {
                    (p.y - prev) / (h - prev)
                } else {
                    1.0 - (p.y - h) / (next - h)
                };
                if x > 0.0 && k < 4 {
                    w[k] = (i as u16, x.min(1.0));
                    k += 1;
                }
            }
            if k == 0 {
                w[0] = (0, 1.0);
            }
            w
        })
        .collect();
    let jaw: Vec<Vec3> = mesh
        .positions
        .iter()
        .map(|p| {
            let f = (-((p.y + 0.35) / 0.2).powi(2)).exp() * p.z.max(0.0);
            Vec3::new(0.0, -0.08 * f, 0.02 * f)
        })
        .collect();
    let puff: Vec<Vec3> = mesh
        .positions
        .iter()
        .map(|p| {
            let d = Vec2::new(p.x.abs() - 0.45, p.y + 0.15).length();
            let f = (-(d / 0.18).powi(2)).exp() * (p.z > 0.0) as u32 as f32;
            Vec3::new(p.x.signum() * 0.05 * f, 0.0, 0.02 * f)
        })
        .collect();
    let key = |a: f32| Quat::from_rotation_y(a).to_array();
    let talk = AnimationDef {
        name: "talk".into(),
        channels: vec![
            ChannelDef {
                target: Target::JointRotation(2),
                interpolation: Interpolation::Linear,
                times: vec![0.0, 0.5, 1.0, 1.5, 2.0],
                values: [key(0.0), key(0.2), key(0.0), key(-0.2), key(0.0)].concat(),
            },
            ChannelDef {
                target: Target::JointRotation(3),
                interpolation: Interpolation::Linear,
                times: vec![0.0, 1.0, 2.0],
                values: [key(0.0), key(0.15), key(0.0)].concat(),
            },
            ChannelDef {
                target: Target::Weights,
                interpolation: Interpolation::CubicSpline,
                times: vec![0.0, 1.0, 2.0],
                // Per key: in-tangents (2), values (2), out-tangents (2).
                values: vec![
                    0.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                    0.0, 0.0,
                ],
            },
        ],
    };
    let _ = n;
    Rig {
        name: "crowd".into(),
        mesh,
        joints,
        influences,
        morphs: vec![
            MorphTarget {
                name: "jaw_open".into(),
                dp: jaw,
                dn: None,
            },
            MorphTarget {
                name: "cheek_puff".into(),
                dp: puff,
                dn: None,
            },
        ],
        default_weights: vec![0.0, 0.0],
        animations: vec![talk],
    }
}
