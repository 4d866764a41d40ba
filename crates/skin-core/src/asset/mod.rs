//! A glTF character and its playback: the default scene flattened into one [`Mesh`], posed at any
//! time of any of its animations (glTF 2.0 "Animations", "Skins", "Morph Targets").
//!
//! - [`container`]: the .glb/.gltf container and its buffers (URIs confined to the folder).
//! - [`accessor`]: accessors as numbers, quantised and meshopt-compressed ones included.
//! - [`meshopt`]: EXT_meshopt_compression buffer views.
//! - [`anim`]: animation channels and their interpolation.
//! - [`material`]: what the skin model takes from a material (albedo, normal map).
//! - this module: [`Character`], the node hierarchy, skins and morph targets, and [`Character::pose`].
//!
//! Posing moves positions, normals and tangents only: triangles, uvs and vertex numbering are the
//! rest pose's, so every frame of a character has its rest pose's UV layout and the cache made
//! from one frame fits them all. A pose is evaluated as the specification says:
//! - node local transforms from their own TRS (or matrix), overridden by the animation's channels;
//! - morph targets: `p = p0 + sum w_k dp_k` (normals and tangents likewise), weights from the
//!   animation, else the node's `weights`, else the mesh's;
//! - skins: linear blend skinning `p' = sum_i w_i (J_i B_i) p` over every JOINTS_n/WEIGHTS_n set,
//!   weights renormalised to sum 1, with `J_i` the joint's world matrix and `B_i` its inverse bind
//!   matrix; the skinned mesh's own node transform is ignored;
//! - normals by the blended matrix's inverse transpose, renormalised; where the file has no
//!   normals they are recomputed on the posed surface (area weighted, welded by rest position).

pub mod accessor;
pub mod anim;
pub mod container;
pub mod material;
pub mod meshopt;
mod pose;
mod primitive;

use crate::limits::Limits;
use crate::mesh::{GltfExtras, Mesh, Primitive};
use crate::scene::{Camera, Light, LightKind, SkinSelection};
use crate::SkinError;
use accessor::Views;
use anim::{Animation, Path as AnimPath, Trs};
use container::Container;
use glam::{Mat3, Mat4, Quat, Vec2, Vec3, Vec4};
use gltf::json;
use gltf::json::validation::Checked;
use material::{ImageDesc, MaterialDesc};
use primitive::load_primitive;
use rayon::prelude::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// One node of the scene, as loaded.
#[derive(Debug, Clone)]
struct NodeDef {
    name: String,
    /// The node's own transform as TRS (a `matrix` node is decomposed, for channels).
    trs: Trs,
    /// A `matrix` node's matrix, used as it is unless a channel drives the node.
    matrix: Option<Mat4>,
    parent: Option<usize>,
    light: Option<usize>,
    camera: Option<usize>,
}

#[derive(Debug, Clone)]
struct SkinDef {
    joints: Vec<usize>,
    inverse_bind: Vec<Mat4>,
}

#[derive(Debug, Clone)]
struct TargetDef {
    dp: Vec<Vec3>,
    dn: Option<Vec<Vec3>>,
    dt: Option<Vec<Vec3>>,
}

/// A primitive of a mesh instance and everything needed to pose it.
#[derive(Debug, Clone)]
struct PrimDef {
    node: usize,
    skin: Option<usize>,
    first_vertex: usize,
    pos: Vec<Vec3>,
    nrm: Option<Vec<Vec3>>,
    tan: Option<Vec<Vec4>>,
    targets: Vec<TargetDef>,
    default_weights: Vec<f32>,
    /// Influences per vertex (4 per JOINTS_n/WEIGHTS_n set).
    influences: usize,
    joints: Vec<u16>,
    weights: Vec<f32>,
}

#[derive(Debug, Clone)]
struct LightDef {
    kind: LightKind,
    color: [f32; 3],
    intensity: f32,
    cone_deg: f32,
}

#[derive(Debug, Clone)]
struct CameraDef {
    yfov: f32,
    aspect: Option<f32>,
}

/// Which moment of the character to pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoseAt {
    /// The default scene with the nodes' own transforms and no animation (most rigs' bind pose).
    Rest,
    /// Animation `index` at `time` seconds.
    Animation { index: usize, time: f32 },
}

/// A loaded glTF character, ready to pose.
pub struct Character {
    pub path: PathBuf,
    pub animations: Vec<Animation>,
    pub materials: Vec<MaterialDesc>,
    pub images: Vec<ImageDesc>,
    /// One-line notes on what was read but is not used (ignored material inputs...).
    pub notes: Vec<String>,
    nodes: Vec<NodeDef>,
    /// Scene nodes, parents before children.
    order: Vec<usize>,
    /// Mesh node of every instance, and morph-target count per node (0: none).
    morph_count: Vec<usize>,
    skins: Vec<SkinDef>,
    prims: Vec<PrimDef>,
    lights: Vec<LightDef>,
    cameras: Vec<CameraDef>,
    /// Triangles, uvs and primitive table: every pose shares them.
    template: Mesh,
    /// Vertices whose normals are recomputed on every pose (the file has none for them).
    computed_normals: Vec<bool>,
    /// Weld group of every vertex (same rest position), for recomputed normals.
    weld: Vec<u32>,
    weld_groups: usize,
    /// Per primitive: the TEXCOORD set of its normal map, where it needs generated tangents
    /// (a normal texture but no TANGENT attribute).
    generated_tangents: Vec<Option<u32>>,
    pub selection: SkinSelection,
}

fn name_of(name: &Option<String>, kind: &str, i: usize) -> String {
    name.clone().unwrap_or_else(|| format!("{kind} #{i}"))
}

fn vec3s(f: &accessor::Floats) -> Vec<Vec3> {
    f.data.chunks_exact(3).map(Vec3::from_slice).collect()
}

impl Character {
    /// Load `path` with default limits.
    pub fn load(path: &Path, selection: &SkinSelection) -> Result<Character, SkinError> {
        Character::load_with(path, selection, &Limits::default())
    }

    /// Load `path`: parse, check every index and count, read every attribute, and pose the rest.
    pub fn load_with(
        path: &Path,
        selection: &SkinSelection,
        limits: &Limits,
    ) -> Result<Character, SkinError> {
        let c = Container::open(path, limits)?;
        Character::from_container(c, selection, limits)
    }

    /// Load `path` for playback only: no primitive is skin, so no UV layout is required (a
    /// morph-animated prop, the AnimatedMorphSphere sample). The pre-pass and the frame refuse
    /// such a character; tools that only pose it do not need to.
    pub fn load_for_playback(path: &Path) -> Result<Character, SkinError> {
        let c = Container::open(path, &Limits::default())?;
        let none = SkinSelection {
            meshes: vec![String::new()],
            materials: vec!["\u{0}no material has this name".into()],
        };
        Character::build(c, &none, &Limits::default(), false)
    }

    pub fn from_container(
        c: Container,
        selection: &SkinSelection,
        limits: &Limits,
    ) -> Result<Character, SkinError> {
        Character::build(c, selection, limits, true)
    }

    fn build(
        c: Container,
        selection: &SkinSelection,
        limits: &Limits,
        require_skin: bool,
    ) -> Result<Character, SkinError> {
        let views = Views::new(&c, limits)?;
        let root = &c.root;
        let scene_index = root.scene.map(|s| s.value()).unwrap_or(0);
        let scene = root.scenes.get(scene_index).ok_or_else(|| {
            c.err("the file has no scene; export it with a scene holding the character")
        })?;
        // Nodes and their parents, checked for range and cycles.
        let mut nodes: Vec<NodeDef> = Vec::with_capacity(root.nodes.len());
        for (i, n) in root.nodes.iter().enumerate() {
            let (matrix, trs) = match n.matrix {
                Some(m) => {
                    let m = Mat4::from_cols_array(&m);
                    let (s, r, t) = m.to_scale_rotation_translation();
                    (Some(m), Trs { t, r, s })
                }
                None => (
                    None,
                    Trs {
                        t: Vec3::from(n.translation.unwrap_or([0.0; 3])),
                        r: Quat::from_array(
                            n.rotation.map(|q| q.0).unwrap_or([0.0, 0.0, 0.0, 1.0]),
                        )
                        .normalize(),
                        s: Vec3::from(n.scale.unwrap_or([1.0; 3])),
                    },
                ),
            };
            let bad = !(trs.t.is_finite() && trs.r.is_finite() && trs.s.is_finite())
                || matrix.is_some_and(|m| !m.is_finite());
            if bad {
                return Err(c.err(format!(
                    "node {i} ('{}') has a non-finite transform",
                    name_of(&n.name, "node", i)
                )));
            }
            nodes.push(NodeDef {
                name: name_of(&n.name, "node", i),
                trs,
                matrix,
                parent: None,
                light: n
                    .extensions
                    .as_ref()
                    .and_then(|e| e.khr_lights_punctual.as_ref())
                    .map(|l| l.light.value()),
                camera: n.camera.map(|c| c.value()),
            });
        }
        let mut order = Vec::new();
        let mut seen = vec![false; nodes.len()];
        let mut stack: Vec<(usize, Option<usize>)> = Vec::new();
        for r in scene.nodes.iter().rev() {
            stack.push((r.value(), None));
        }
        while let Some((i, parent)) = stack.pop() {
            if i >= nodes.len() {
                return Err(c.err(format!("the scene names node {i}, which does not exist")));
            }
            if seen[i] {
                return Err(c.err(format!("node {i} ('{}') appears twice in the scene hierarchy (a cycle or a shared child)", nodes[i].name)));
            }
            seen[i] = true;
            nodes[i].parent = parent;
            order.push(i);
            if let Some(children) = &root.nodes[i].children {
                for ch in children.iter().rev() {
                    stack.push((ch.value(), Some(i)));
                }
            }
        }
        // Morph target counts per node (for weights channels).
        let mut morph_count = vec![0usize; nodes.len()];
        for (i, n) in root.nodes.iter().enumerate() {
            if let Some(m) = n.mesh.and_then(|m| root.meshes.get(m.value())) {
                morph_count[i] = m
                    .primitives
                    .first()
                    .and_then(|p| p.targets.as_ref())
                    .map_or(0, |t| t.len());
            }
        }
        let mut notes = Vec::new();
        let (materials, images) = material::load(&c, &views, limits, &mut notes)?;
        let uses_uv1 = materials.iter().any(|m| {
            m.base_color_texture
                .as_ref()
                .is_some_and(|t| t.tex_coord == 1)
                || m.normal_texture
                    .as_ref()
                    .is_some_and(|t| t.0.tex_coord == 1)
        });
        let wants_normal_tangents = materials.iter().any(|m| m.normal_texture.is_some());
        // Skins.
        let mut skins = Vec::with_capacity(root.skins.len());
        for (si, s) in root.skins.iter().enumerate() {
            let what = format!("skin {si} ('{}')", name_of(&s.name, "skin", si));
            let joints: Vec<usize> = s.joints.iter().map(|j| j.value()).collect();
            if let Some(&j) = joints.iter().find(|&&j| j >= nodes.len()) {
                return Err(c.err(format!("{what}: joint node {j} does not exist")));
            }
            let inverse_bind = match s.inverse_bind_matrices {
                Some(a) => {
                    let f =
                        views.floats(a.value(), &format!("{what} inverseBindMatrices"), &[16])?;
                    if f.count != joints.len() {
                        return Err(c.err(format!(
                            "{what}: {} inverse bind matrices for {} joints",
                            f.count,
                            joints.len()
                        )));
                    }
                    let m: Vec<Mat4> = f.data.chunks_exact(16).map(Mat4::from_cols_slice).collect();
                    if m.iter().any(|m| !m.is_finite()) {
                        return Err(c.err(format!("{what}: an inverse bind matrix is not finite")));
                    }
                    m
                }
                None => vec![Mat4::IDENTITY; joints.len()],
            };
            skins.push(SkinDef {
                joints,
                inverse_bind,
            });
        }
        // Mesh instances, in scene order.
        let mut template = Mesh::default();
        let mut prims = Vec::new();
        let mut computed_normals = Vec::new();
        let mut generated_tangents = Vec::new();
        // Rest world matrices: a mirroring node transform flips its instance's winding.
        let mut rest_world = vec![Mat4::IDENTITY; nodes.len()];
        for &i in &order {
            let local = nodes[i].matrix.unwrap_or_else(|| nodes[i].trs.matrix());
            rest_world[i] = nodes[i].parent.map_or(local, |p| rest_world[p] * local);
        }
        for &ni in &order {
            let n = &root.nodes[ni];
            let Some(mi) = n.mesh.map(|m| m.value()) else {
                continue;
            };
            let mesh = root
                .meshes
                .get(mi)
                .ok_or_else(|| c.err(format!("node {ni} names mesh {mi}, which does not exist")))?;
            let skin = n.skin.map(|s| s.value());
            if let Some(s) = skin {
                if s >= skins.len() {
                    return Err(c.err(format!("node {ni} names skin {s}, which does not exist")));
                }
            }
            let mesh_name = mesh.name.clone().unwrap_or_else(|| format!("#{mi}"));
            for (pi, prim) in mesh.primitives.iter().enumerate() {
                let label = format!("mesh '{mesh_name}' primitive {pi}");
                let flip = skin.is_none() && Mat3::from_mat4(rest_world[ni]).determinant() < 0.0;
                let p = load_primitive(
                    &c,
                    &views,
                    ni,
                    n,
                    mesh,
                    prim,
                    &label,
                    &mesh_name,
                    skin,
                    &skins,
                    selection,
                    flip,
                    uses_uv1,
                    &mut template,
                )?;
                let nv = p.pos.len();
                computed_normals.extend(std::iter::repeat_n(p.nrm.is_none(), nv));
                let normal_set = prim
                    .material
                    .and_then(|m| materials.get(m.value()))
                    .and_then(|m| m.normal_texture.as_ref())
                    .map(|t| t.0.tex_coord);
                generated_tangents.push(if p.tan.is_none() { normal_set } else { None });
                prims.push(p);
                if template.positions.len() as u64 > limits.max_vertices {
                    return Err(c.err(format!(
                        "more than {} vertices; raise the limit with --max-vertices if the asset is genuine",
                        limits.max_vertices
                    )));
                }
                if template.triangles.len() as u64 > limits.max_triangles {
                    return Err(c.err(format!(
                        "more than {} triangles; raise the limit with --max-triangles if the asset is genuine",
                        limits.max_triangles
                    )));
                }
            }
        }
        if template.triangles.is_empty() {
            return Err(c.err("the default scene holds no triangles"));
        }
        if require_skin && !template.primitives.iter().any(|p| p.is_skin) {
            return Err(c.err(
                "no primitive is selected as skin; check [skin] meshes/materials in the scene file",
            ));
        }
        if wants_normal_tangents {
            template.normal_tangents =
                vec![Vec4::new(1.0, 0.0, 0.0, 1.0); template.positions.len()];
        }
        // Weld groups by rest position (filled by the first pose).
        let animations = anim::load(&c, &views, &morph_count)?;
        let lights = match root
            .extensions
            .as_ref()
            .and_then(|e| e.khr_lights_punctual.as_ref())
        {
            Some(l) => l
                .lights
                .iter()
                .map(|l| {
                    use json::extensions::scene::khr_lights_punctual::Type;
                    let (kind, cone_deg) = match l.type_ {
                        Checked::Valid(Type::Directional) => (LightKind::Directional, 30.0),
                        Checked::Valid(Type::Spot) => (
                            LightKind::Spot,
                            l.spot
                                .as_ref()
                                .map_or(45.0, |s| s.outer_cone_angle.to_degrees()),
                        ),
                        _ => (LightKind::Point, 30.0),
                    };
                    LightDef {
                        kind,
                        color: l.color,
                        intensity: l.intensity,
                        cone_deg,
                    }
                })
                .collect(),
            None => Vec::new(),
        };
        let cameras = root
            .cameras
            .iter()
            .map(|cam| {
                cam.perspective.as_ref().map_or(
                    CameraDef {
                        yfov: 0.0,
                        aspect: None,
                    },
                    |p| CameraDef {
                        yfov: p.yfov,
                        aspect: p.aspect_ratio,
                    },
                )
            })
            .collect();
        let nv = template.positions.len();
        let mut ch = Character {
            path: c.path.clone(),
            animations,
            materials,
            images,
            notes,
            nodes,
            order,
            morph_count,
            skins,
            prims,
            lights,
            cameras,
            template,
            computed_normals,
            weld: vec![0; nv],
            weld_groups: 0,
            generated_tangents,
            selection: selection.clone(),
        };
        ch.weld_by_rest_position();
        Ok(ch)
    }

    /// Group vertices by their rest position (before any node or skin transform is applied, the
    /// one position a vertex has for sure), so recomputed normals are smooth across the split
    /// vertices of a non-indexed mesh such as the Fox.
    fn weld_by_rest_position(&mut self) {
        let mut map: HashMap<(usize, [u32; 3]), u32> = HashMap::new();
        for (pi, p) in self.prims.iter().enumerate() {
            // Vertices of one instance weld among themselves; two instances of a mesh do not.
            let key_owner = if p.skin.is_some() {
                usize::MAX - p.skin.unwrap_or(0)
            } else {
                pi
            };
            for (k, v) in p.pos.iter().enumerate() {
                let key = (key_owner, [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()]);
                let next = map.len() as u32;
                self.weld[p.first_vertex + k] = *map.entry(key).or_insert(next);
            }
        }
        self.weld_groups = map.len();
    }

    /// Find an animation by name, or by index (`3` or `#3`). The error lists those that exist.
    pub fn find_animation(&self, key: &str) -> Result<usize, SkinError> {
        if let Some(i) = self.animations.iter().position(|a| a.name == key) {
            return Ok(i);
        }
        if let Ok(i) = key.trim_start_matches('#').parse::<usize>() {
            if i < self.animations.len() {
                return Ok(i);
            }
        }
        let list = if self.animations.is_empty() {
            "it has no animations".to_string()
        } else {
            format!(
                "it has {}",
                self.animations
                    .iter()
                    .enumerate()
                    .map(|(i, a)| format!("{i}: '{}' ({:.3}-{:.3} s)", a.name, a.start, a.end))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        Err(SkinError::Gltf {
            path: self.path.clone(),
            message: format!("no animation named `{key}`; {list}"),
        })
    }

    /// The triangles, uvs and primitives every pose shares (positions are the last pose's).
    pub fn template(&self) -> &Mesh {
        &self.template
    }
}
