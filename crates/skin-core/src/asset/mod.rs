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

    /// The character posed at `at`, tangents (dPdu) included.
    pub fn pose(&self, at: PoseAt) -> (Mesh, GltfExtras) {
        let mut mesh = self.template.clone();
        let extras = self.pose_into(at, &mut mesh);
        mesh.compute_tangents();
        (mesh, extras)
    }

    /// Pose into `mesh` (a mesh from an earlier [`Self::pose`] of this character): positions,
    /// normals and normal-map tangents; the paper's dPdu tangents are left as they were (the frame
    /// pass does not use them). Returns the lights and camera at that moment.
    pub fn pose_into(&self, at: PoseAt, mesh: &mut Mesh) -> GltfExtras {
        let (world, weights) = self.node_state(at);
        // Joint matrices per skin.
        let joint_mats: Vec<Vec<Mat4>> = self
            .skins
            .iter()
            .map(|s| {
                s.joints
                    .iter()
                    .zip(&s.inverse_bind)
                    .map(|(&j, b)| world[j] * *b)
                    .collect()
            })
            .collect();
        let want_tangents = !mesh.normal_tangents.is_empty();
        for p in &self.prims {
            let nv = p.pos.len();
            let range = p.first_vertex..p.first_vertex + nv;
            let w: &[f32] = weights[p.node].as_deref().unwrap_or(&p.default_weights);
            let node_m = world[p.node];
            let jm = p.skin.map(|s| &joint_mats[s]);
            let pos = &mut mesh.positions[range.clone()];
            let nrm = &mut mesh.normals[range.clone()];
            let tan: &mut [Vec4] = if want_tangents {
                &mut mesh.normal_tangents[range.clone()]
            } else {
                &mut []
            };
            const CHUNK: usize = 1024;
            let pos_chunks = pos.par_chunks_mut(CHUNK);
            let nrm_chunks = nrm.par_chunks_mut(CHUNK);
            pos_chunks
                .zip(nrm_chunks)
                .enumerate()
                .for_each(|(ci, (pc, nc))| {
                    for k in 0..pc.len() {
                        let v = ci * CHUNK + k;
                        let mut x = p.pos[v];
                        let mut n = p.nrm.as_ref().map_or(Vec3::Z, |n| n[v]);
                        for (t, &wt) in p.targets.iter().zip(w) {
                            if wt != 0.0 {
                                x += t.dp[v] * wt;
                                if let Some(dn) = &t.dn {
                                    n += dn[v] * wt;
                                }
                            }
                        }
                        let m = match jm {
                            Some(jm) => {
                                let mut acc = Mat4::ZERO;
                                for i in 0..p.influences {
                                    let wi = p.weights[v * p.influences + i];
                                    if wi != 0.0 {
                                        acc += jm[p.joints[v * p.influences + i] as usize] * wi;
                                    }
                                }
                                acc
                            }
                            None => node_m,
                        };
                        pc[k] = m.transform_point3(x);
                        nc[k] = normal_matrix(m) * n;
                    }
                });
            if want_tangents {
                if let Some(t0) = &p.tan {
                    for (k, out) in tan.iter_mut().enumerate() {
                        let mut t = t0[k].truncate();
                        for (tg, &wt) in p.targets.iter().zip(w) {
                            if let Some(dt) = &tg.dt {
                                t += dt[k] * wt;
                            }
                        }
                        let m = match jm {
                            Some(jm) => {
                                let mut acc = Mat4::ZERO;
                                for i in 0..p.influences {
                                    acc += jm[p.joints[k * p.influences + i] as usize]
                                        * p.weights[k * p.influences + i];
                                }
                                acc
                            }
                            None => node_m,
                        };
                        *out = Mat3::from_mat4(m)
                            .mul_vec3(t)
                            .normalize_or(Vec3::X)
                            .extend(t0[k].w.signum());
                    }
                }
            }
        }
        // Normals: renormalise the transformed ones; recompute those the file lacks, and any
        // that a degenerate transform destroyed.
        let mut redo = self.computed_normals.clone();
        for (v, n) in mesh.normals.iter_mut().enumerate() {
            match n.try_normalize() {
                Some(u) if !redo[v] => *n = u,
                _ => redo[v] = true,
            }
        }
        if redo.iter().any(|&r| r) {
            let mut acc = vec![Vec3::ZERO; self.weld_groups];
            for t in 0..mesh.triangles.len() {
                let [a, b, c] = mesh.triangle_positions(t);
                let f = (b - a).cross(c - a);
                for &v in &mesh.triangles[t] {
                    acc[self.weld[v as usize] as usize] += f;
                }
            }
            for (v, n) in mesh.normals.iter_mut().enumerate() {
                if redo[v] {
                    *n = acc[self.weld[v] as usize].normalize_or(Vec3::Z);
                }
            }
        }
        if want_tangents {
            for (pi, set) in self.generated_tangents.iter().enumerate() {
                if let Some(set) = set {
                    generate_tangents(mesh, pi, *set);
                }
            }
        }
        self.extras(&world)
    }

    /// World matrices of every node and the morph weights animated on each, at `at`.
    fn node_state(&self, at: PoseAt) -> (Vec<Mat4>, Vec<Option<Vec<f32>>>) {
        let mut trs: Vec<Trs> = self.nodes.iter().map(|n| n.trs).collect();
        let mut driven = vec![false; self.nodes.len()];
        let mut weights: Vec<Option<Vec<f32>>> = vec![None; self.nodes.len()];
        if let PoseAt::Animation { index, time } = at {
            if let Some(a) = self.animations.get(index) {
                let mut buf = Vec::new();
                for ch in &a.channels {
                    buf.resize(ch.width, 0.0);
                    ch.sample(time, &mut buf);
                    let t = &mut trs[ch.node];
                    match ch.path {
                        AnimPath::Translation => t.t = Vec3::from_slice(&buf),
                        AnimPath::Rotation => t.r = Quat::from_slice(&buf),
                        AnimPath::Scale => t.s = Vec3::from_slice(&buf),
                        AnimPath::Weights => weights[ch.node] = Some(buf.clone()),
                    }
                    if ch.path != AnimPath::Weights {
                        driven[ch.node] = true;
                    }
                }
            }
        }
        let mut world = vec![Mat4::IDENTITY; self.nodes.len()];
        for &i in &self.order {
            let n = &self.nodes[i];
            let local = match (n.matrix, driven[i]) {
                (Some(m), false) => m,
                _ => trs[i].matrix(),
            };
            world[i] = match n.parent {
                Some(p) => world[p] * local,
                None => local,
            };
        }
        let _ = &self.morph_count;
        (world, weights)
    }

    /// Lights and the first camera, placed by their nodes' world matrices.
    fn extras(&self, world: &[Mat4]) -> GltfExtras {
        let mut extras = GltfExtras::default();
        for &i in &self.order {
            let n = &self.nodes[i];
            let w = world[i];
            if let Some(l) = n.light.and_then(|l| self.lights.get(l)) {
                let position = w.transform_point3(Vec3::ZERO);
                let direction = w.transform_vector3(Vec3::NEG_Z).normalize_or(Vec3::NEG_Z);
                extras.lights.push(Light {
                    kind: l.kind,
                    position: position.into(),
                    direction: direction.into(),
                    color: l.color,
                    intensity: l.intensity,
                    cone_deg: l.cone_deg,
                    shadows: true,
                });
            }
            if extras.camera.is_none() {
                if let Some(cam) = n
                    .camera
                    .and_then(|c| self.cameras.get(c))
                    .filter(|c| c.yfov > 0.0)
                {
                    let pos = w.transform_point3(Vec3::ZERO);
                    let fwd = w.transform_vector3(Vec3::NEG_Z).normalize_or(Vec3::NEG_Z);
                    let up = w.transform_vector3(Vec3::Y).normalize_or(Vec3::Y);
                    let aspect = cam
                        .aspect
                        .filter(|a| a.is_finite() && *a > 0.0)
                        .unwrap_or(1.0);
                    let height = 512;
                    extras.camera = Some(Camera {
                        position: pos.into(),
                        target: (pos + fwd).into(),
                        up: up.into(),
                        fov_deg: cam.yfov.to_degrees().clamp(1.0, 179.0),
                        width: ((height as f32 * aspect).round() as u32).clamp(1, 16384),
                        height,
                    });
                }
            }
        }
        extras
    }

    /// The triangles, uvs and primitives every pose shares (positions are the last pose's).
    pub fn template(&self) -> &Mesh {
        &self.template
    }
}

/// Normal-map tangents of primitive `pi` from the UV derivatives of TEXCOORD set `set` (where the
/// file gives no TANGENT): per triangle dP/du, area weighted at its corners, made orthogonal to
/// the normal; w is the bitangent's handedness, as glTF's TANGENT defines it.
fn generate_tangents(mesh: &mut Mesh, pi: usize, set: u32) {
    let p = &mesh.primitives[pi];
    let (v0, nv) = (p.first_vertex as usize, p.vertex_count as usize);
    let (t0, nt) = (p.first_triangle as usize, p.triangle_count as usize);
    let uv = |v: u32| {
        if set == 1 && !mesh.uv1.is_empty() {
            mesh.uv1[v as usize]
        } else {
            mesh.uvs[v as usize]
        }
    };
    let mut tacc = vec![Vec3::ZERO; nv];
    let mut bacc = vec![Vec3::ZERO; nv];
    for t in t0..t0 + nt {
        let [a, b, c] = mesh.triangles[t];
        let [pa, pb, pc] = mesh.triangle_positions(t);
        let (d1, d2) = (uv(b) - uv(a), uv(c) - uv(a));
        let det = d1.perp_dot(d2);
        if det.abs() <= f32::EPSILON {
            continue;
        }
        let (e1, e2) = (pb - pa, pc - pa);
        let tu = (e1 * d2.y - e2 * d1.y) / det;
        let tv = (e2 * d1.x - e1 * d2.x) / det;
        let w = 0.5 * e1.cross(e2).length();
        for v in [a, b, c] {
            let k = v as usize - v0;
            tacc[k] += tu.normalize_or_zero() * w;
            bacc[k] += tv.normalize_or_zero() * w;
        }
    }
    for k in 0..nv {
        let n = mesh.normals[v0 + k];
        let t = (tacc[k] - n * n.dot(tacc[k]))
            .try_normalize()
            .unwrap_or_else(|| n.any_orthonormal_vector());
        let w = if n.cross(t).dot(bacc[k]) < 0.0 {
            -1.0
        } else {
            1.0
        };
        mesh.normal_tangents[v0 + k] = t.extend(w);
    }
}

/// The matrix that carries normals under `m`: the inverse transpose of its 3 x 3 part, as the
/// cofactor matrix times the sign of the determinant (no division, so a singular blend gives a
/// zero normal to be recomputed rather than a NaN).
#[inline]
fn normal_matrix(m: Mat4) -> Mat3 {
    let a = Mat3::from_mat4(m);
    let (c0, c1, c2) = (a.x_axis, a.y_axis, a.z_axis);
    let cof = Mat3::from_cols(c1.cross(c2), c2.cross(c0), c0.cross(c1));
    let det = c0.dot(c1.cross(c2));
    cof * det.signum()
}

/// Read one primitive into `mesh` and return what posing it needs.
#[allow(clippy::too_many_arguments)]
fn load_primitive(
    c: &Container,
    views: &Views,
    node_index: usize,
    node: &json::Node,
    mesh_json: &json::Mesh,
    prim: &json::mesh::Primitive,
    label: &str,
    mesh_name: &str,
    skin: Option<usize>,
    skins: &[SkinDef],
    selection: &SkinSelection,
    flip: bool,
    uses_uv1: bool,
    mesh: &mut Mesh,
) -> Result<PrimDef, SkinError> {
    use json::mesh::{Mode, Semantic};
    let err = |m: String| c.err(format!("{label}: {m}"));
    if prim.mode != Checked::Valid(Mode::Triangles) {
        return Err(err(format!(
            "mode {:?} is not supported; export triangles",
            prim.mode
        )));
    }
    let material_name = prim
        .material
        .and_then(|m| c.root.materials.get(m.value()))
        .and_then(|m| m.name.clone())
        .unwrap_or_default();
    let is_skin = selection.is_skin(mesh_name, &material_name);
    let attr = |s: Semantic| prim.attributes.get(&Checked::Valid(s)).map(|a| a.value());
    let pos_acc =
        attr(Semantic::Positions).ok_or_else(|| err("has no POSITION attribute".into()))?;
    let pos = vec3s(&views.floats(pos_acc, &format!("{label} POSITION"), &[3])?);
    let n = pos.len();
    if let Some(v) = pos.iter().position(|p| !p.is_finite()) {
        return Err(SkinError::BadVertex {
            primitive: label.to_string(),
            vertex: v,
            what: format!("position {} is not finite", pos[v]),
        }
        .in_file(&c.path));
    }
    let read_uv = |set: u32| -> Result<Option<Vec<Vec2>>, SkinError> {
        match attr(Semantic::TexCoords(set)) {
            Some(a) => {
                let f = views.floats(a, &format!("{label} TEXCOORD_{set}"), &[2])?;
                if f.count != n {
                    return Err(err(format!(
                        "TEXCOORD_{set} has {} entries for {n} positions",
                        f.count
                    )));
                }
                Ok(Some(f.data.chunks_exact(2).map(Vec2::from_slice).collect()))
            }
            None => Ok(None),
        }
    };
    let uvs = match read_uv(0)? {
        Some(u) => u,
        None if is_skin => {
            return Err(err("is skin but has no TEXCOORD_0; the UV cache needs a UV layout (unwrap it, or leave it out of [skin] in the scene file)".into()))
        }
        None => vec![Vec2::ZERO; n],
    };
    if is_skin {
        if let Some(v) = uvs.iter().position(|u| !u.is_finite()) {
            return Err(SkinError::BadVertex {
                primitive: label.to_string(),
                vertex: v,
                what: format!("TEXCOORD_0 {} is not finite", uvs[v]),
            }
            .in_file(&c.path));
        }
    }
    let uv1 = if uses_uv1 { read_uv(1)? } else { None };
    let read3 = |a: Option<usize>, what: &str| -> Result<Option<Vec<Vec3>>, SkinError> {
        match a {
            Some(a) => {
                let f = views.floats(a, &format!("{label} {what}"), &[3])?;
                if f.count != n {
                    return Err(err(format!(
                        "{what} has {} entries for {n} positions",
                        f.count
                    )));
                }
                let v = vec3s(&f);
                if v.iter().any(|x| !x.is_finite()) {
                    return Err(err(format!("{what} has a non-finite entry")));
                }
                Ok(Some(v))
            }
            None => Ok(None),
        }
    };
    let nrm = read3(attr(Semantic::Normals), "NORMAL")?;
    let tan = match attr(Semantic::Tangents) {
        Some(a) => {
            let f = views.floats(a, &format!("{label} TANGENT"), &[4])?;
            if f.count != n {
                return Err(err(format!(
                    "TANGENT has {} entries for {n} positions",
                    f.count
                )));
            }
            Some(f.data.chunks_exact(4).map(Vec4::from_slice).collect())
        }
        None => None,
    };
    let indices: Vec<u32> = match prim.indices {
        Some(a) => views.uints(a.value(), &format!("{label} indices"), &[1])?.0,
        None => (0..n as u32).collect(),
    };
    if !indices.len().is_multiple_of(3) {
        return Err(err(format!(
            "{} indices is not a whole number of triangles",
            indices.len()
        )));
    }
    if let Some(bad) = indices.iter().position(|&i| i as usize >= n) {
        return Err(err(format!(
            "index {} (entry {bad}) is past its {n} vertices",
            indices[bad]
        )));
    }
    // Morph targets and their default weights (the node's, else the mesh's, else zero).
    let mut targets = Vec::new();
    for (ti, t) in prim.targets.iter().flatten().enumerate() {
        let what = format!("morph target {ti}");
        let dp = read3(t.positions.map(|a| a.value()), &format!("{what} POSITION"))?
            .unwrap_or_else(|| vec![Vec3::ZERO; n]);
        targets.push(TargetDef {
            dp,
            dn: read3(t.normals.map(|a| a.value()), &format!("{what} NORMAL"))?,
            dt: read3(t.tangents.map(|a| a.value()), &format!("{what} TANGENT"))?,
        });
    }
    let default_weights = node
        .weights
        .clone()
        .or_else(|| mesh_json.weights.clone())
        .unwrap_or_else(|| vec![0.0; targets.len()]);
    if default_weights.len() != targets.len() {
        return Err(err(format!(
            "{} default morph weights for {} targets",
            default_weights.len(),
            targets.len()
        )));
    }
    if default_weights.iter().any(|w| !w.is_finite()) {
        return Err(err("a default morph weight is not finite".into()));
    }
    // Skinning influences: every JOINTS_n / WEIGHTS_n set.
    let (mut joints, mut weights, mut influences) = (Vec::new(), Vec::new(), 0);
    if let Some(si) = skin {
        let joint_count = skins[si].joints.len();
        let mut sets = Vec::new();
        let mut set = 0;
        while let (Some(j), Some(w)) = (attr(Semantic::Joints(set)), attr(Semantic::Weights(set))) {
            let (jv, _) = views.uints(j, &format!("{label} JOINTS_{set}"), &[4])?;
            let wv = views.floats(w, &format!("{label} WEIGHTS_{set}"), &[4])?;
            if jv.len() != 4 * n || wv.count != n {
                return Err(err(format!(
                    "JOINTS_{set}/WEIGHTS_{set} do not have one entry per vertex"
                )));
            }
            sets.push((jv, wv.data));
            set += 1;
        }
        if sets.is_empty() {
            return Err(err(
                "its node has a skin but the primitive has no JOINTS_0 and WEIGHTS_0".into(),
            ));
        }
        influences = 4 * sets.len();
        joints = vec![0u16; n * influences];
        weights = vec![0.0f32; n * influences];
        for v in 0..n {
            let mut sum = 0.0;
            for (s, (jv, wv)) in sets.iter().enumerate() {
                for k in 0..4 {
                    let (j, w) = (jv[4 * v + k], wv[4 * v + k]);
                    if !(w.is_finite() && w >= 0.0) {
                        return Err(err(format!("vertex {v}: WEIGHTS_{s} has weight {w}; weights must be finite and non-negative")));
                    }
                    if w > 0.0 && j as usize >= joint_count {
                        return Err(err(format!(
                            "vertex {v}: JOINTS_{s} names joint {j} of a skin with {joint_count} joints; re-export the skin"
                        )));
                    }
                    joints[v * influences + 4 * s + k] = if (j as usize) < joint_count {
                        j as u16
                    } else {
                        0
                    };
                    weights[v * influences + 4 * s + k] = w;
                    sum += w;
                }
            }
            if sum <= 0.0 {
                return Err(err(format!(
                    "vertex {v}: all its skin weights are zero; weight it to at least one joint"
                )));
            }
            for w in &mut weights[v * influences..(v + 1) * influences] {
                *w /= sum;
            }
        }
    }
    // Append to the flat mesh. Triangle winding follows a mirroring node transform at rest.
    let base = mesh.positions.len() as u32;
    let first_triangle = mesh.triangles.len() as u32;
    mesh.positions.extend(&pos);
    mesh.normals.extend(std::iter::repeat_n(Vec3::Z, n));
    mesh.uvs.extend(&uvs);
    mesh.tangents.extend(std::iter::repeat_n(Vec3::X, n));
    if uses_uv1 {
        mesh.uv1.extend(uv1.unwrap_or_else(|| uvs.clone()));
    }
    let prim_index = mesh.primitives.len() as u32;
    for t in indices.chunks_exact(3) {
        mesh.triangles.push(if flip {
            [t[0] + base, t[2] + base, t[1] + base]
        } else {
            [t[0] + base, t[1] + base, t[2] + base]
        });
        mesh.tri_primitive.push(prim_index);
    }
    mesh.primitives.push(Primitive {
        label: label.to_string(),
        mesh_name: mesh_name.to_string(),
        material_name,
        is_skin,
        first_vertex: base,
        vertex_count: n as u32,
        first_triangle,
        triangle_count: (indices.len() / 3) as u32,
        material: prim.material.map(|m| m.value() as u32),
    });
    Ok(PrimDef {
        node: node_index,
        skin,
        first_vertex: base as usize,
        pos,
        nrm,
        tan,
        targets,
        default_weights,
        influences,
        joints,
        weights,
    })
}
