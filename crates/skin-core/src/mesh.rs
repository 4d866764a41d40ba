//! The triangle mesh both passes shade, and its loading from glTF 2.0.
//!
//! A [`Mesh`] is one flat list of vertices and triangles holding every primitive reachable from
//! the glTF's default scene with node transforms applied. Each triangle remembers its primitive,
//! which is the paper's "surface ID" (3.1.0): a probe ray that hits a primitive that is not skin
//! is rejected. Normals are computed where the file has none (welded by position, so a
//! non-indexed mesh such as the Fox still gets smooth normals); tangents are the paper's `dPdu`,
//! from UV derivatives.

use crate::scene::{Camera, Light, LightKind, SkinSelection};
use crate::SkinError;
use glam::{Mat3, Mat4, Vec2, Vec3};
use std::collections::HashMap;
use std::path::Path;

/// One glTF primitive's place in the flat [`Mesh`].
#[derive(Debug, Clone)]
pub struct Primitive {
    /// `mesh 'Name' primitive 0`: how errors and summaries name it.
    pub label: String,
    pub mesh_name: String,
    pub material_name: String,
    pub is_skin: bool,
    pub first_vertex: u32,
    pub vertex_count: u32,
    pub first_triangle: u32,
    pub triangle_count: u32,
}

#[derive(Debug, Clone, Default)]
pub struct Mesh {
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
    pub uvs: Vec<Vec2>,
    /// Unit tangent along increasing u (the paper's dPdu direction), orthogonal to the normal.
    /// Where dPdu is undefined (zero UV area around the vertex) any unit vector orthogonal to N.
    pub tangents: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
    /// Index into `primitives` for each triangle.
    pub tri_primitive: Vec<u32>,
    pub primitives: Vec<Primitive>,
}

/// What a glTF file gives besides the mesh: its punctual lights and first camera.
#[derive(Debug, Clone, Default)]
pub struct GltfExtras {
    pub lights: Vec<Light>,
    pub camera: Option<Camera>,
}

impl Mesh {
    pub fn triangle_positions(&self, t: usize) -> [Vec3; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }

    pub fn triangle_uvs(&self, t: usize) -> [Vec2; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.uvs[a as usize],
            self.uvs[b as usize],
            self.uvs[c as usize],
        ]
    }

    /// Area of triangle `t` in scene units^2.
    pub fn triangle_area(&self, t: usize) -> f32 {
        let [a, b, c] = self.triangle_positions(t);
        0.5 * (b - a).cross(c - a).length()
    }

    /// Signed area of triangle `t` in UV space: negative for a flipped (mirrored) UV triangle.
    pub fn triangle_uv_area(&self, t: usize) -> f32 {
        let [a, b, c] = self.triangle_uvs(t);
        0.5 * (b - a).perp_dot(c - a)
    }

    pub fn is_skin_triangle(&self, t: usize) -> bool {
        self.primitives[self.tri_primitive[t] as usize].is_skin
    }

    /// Bounding box of the positions.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        for p in &self.positions {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        (lo, hi)
    }

    /// The point at barycentrics `b` of triangle `t`.
    #[inline]
    pub fn point_at(&self, t: usize, b: Vec3) -> Vec3 {
        let [p0, p1, p2] = self.triangle_positions(t);
        p0 * b.x + p1 * b.y + p2 * b.z
    }

    /// Interpolated, normalised shading normal at barycentrics `b` of triangle `t`
    /// (the geometric normal where the interpolation vanishes).
    pub fn shading_normal(&self, t: usize, b: Vec3) -> Vec3 {
        let [i, j, k] = self.triangles[t];
        let n = self.normals[i as usize] * b.x
            + self.normals[j as usize] * b.y
            + self.normals[k as usize] * b.z;
        n.try_normalize()
            .unwrap_or_else(|| self.geometric_normal(t))
    }

    pub fn geometric_normal(&self, t: usize) -> Vec3 {
        let [a, b, c] = self.triangle_positions(t);
        (b - a).cross(c - a).normalize_or(Vec3::Z)
    }

    /// Checks every invariant the passes rely on; the loader calls it, and so should any code that
    /// builds a mesh by hand.
    pub fn validate(&self) -> Result<(), SkinError> {
        let nv = self.positions.len();
        for (name, len) in [
            ("normals", self.normals.len()),
            ("uvs", self.uvs.len()),
            ("tangents", self.tangents.len()),
        ] {
            if len != nv {
                return Err(SkinError::Mesh(format!(
                    "{name} has {len} entries for {nv} vertices"
                )));
            }
        }
        if self.tri_primitive.len() != self.triangles.len() {
            return Err(SkinError::Mesh(
                "tri_primitive and triangles differ in length".into(),
            ));
        }
        for prim in &self.primitives {
            let r = prim.first_vertex as usize..(prim.first_vertex + prim.vertex_count) as usize;
            for v in r {
                let p = self.positions[v];
                if !p.is_finite() {
                    return Err(SkinError::BadVertex {
                        primitive: prim.label.clone(),
                        vertex: v - prim.first_vertex as usize,
                        what: format!("position {p} is not finite"),
                    });
                }
                if prim.is_skin && !self.uvs[v].is_finite() {
                    return Err(SkinError::BadVertex {
                        primitive: prim.label.clone(),
                        vertex: v - prim.first_vertex as usize,
                        what: format!("TEXCOORD_0 {} is not finite", self.uvs[v]),
                    });
                }
            }
        }
        for (t, tri) in self.triangles.iter().enumerate() {
            if tri.iter().any(|&i| i as usize >= nv) {
                return Err(SkinError::Mesh(format!(
                    "triangle {t} indexes past the {nv} vertices"
                )));
            }
        }
        Ok(())
    }

    /// Recompute normals (area-weighted, welded by exact position so that split seam vertices and
    /// non-indexed meshes are smooth) for vertices whose normal is missing or not unit length.
    pub fn repair_normals(&mut self, only_invalid: bool) {
        let mut weld: HashMap<[u32; 3], u32> = HashMap::with_capacity(self.positions.len());
        let group: Vec<u32> = self
            .positions
            .iter()
            .map(|p| {
                let key = [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
                let n = weld.len() as u32;
                *weld.entry(key).or_insert(n)
            })
            .collect();
        let mut acc = vec![Vec3::ZERO; weld.len()];
        for t in 0..self.triangles.len() {
            let [a, b, c] = self.triangle_positions(t);
            let n = (b - a).cross(c - a); // length = 2 area: area weighting
            for &v in &self.triangles[t] {
                acc[group[v as usize] as usize] += n;
            }
        }
        for v in 0..self.positions.len() {
            let bad =
                !(self.normals[v].is_finite() && (self.normals[v].length() - 1.0).abs() < 1e-2);
            if !only_invalid || bad {
                self.normals[v] = acc[group[v] as usize].normalize_or(Vec3::Z);
            } else {
                self.normals[v] = self.normals[v].normalize();
            }
        }
    }

    /// Per-vertex dPdu from UV derivatives (the paper's B1, 3.1.0), Gram-Schmidt against the
    /// normal. Zero-UV-area triangles contribute nothing; a vertex left without a tangent gets an
    /// arbitrary unit vector orthogonal to its normal.
    pub fn compute_tangents(&mut self) {
        let mut acc = vec![Vec3::ZERO; self.positions.len()];
        for t in 0..self.triangles.len() {
            if let Some(dpdu) = self.triangle_dpdu(t) {
                // Weight by 3D area so large triangles dominate.
                let w = self.triangle_area(t);
                for &v in &self.triangles[t] {
                    acc[v as usize] += dpdu * w;
                }
            }
        }
        self.tangents = acc
            .iter()
            .zip(&self.normals)
            .map(|(&t, &n)| {
                let t = t - n * n.dot(t);
                t.try_normalize()
                    .unwrap_or_else(|| n.any_orthonormal_vector())
            })
            .collect();
    }

    /// dP/du of triangle `t` (unit length), or None where the UV triangle is degenerate.
    pub fn triangle_dpdu(&self, t: usize) -> Option<Vec3> {
        let [p0, p1, p2] = self.triangle_positions(t);
        let [t0, t1, t2] = self.triangle_uvs(t);
        let (e1, e2) = (p1 - p0, p2 - p0);
        let (d1, d2) = (t1 - t0, t2 - t0);
        let det = d1.perp_dot(d2);
        if det.abs() <= f32::EPSILON * (d1.length_squared() + d2.length_squared()) {
            return None;
        }
        (e1 * d2.y - e2 * d1.y)
            .try_normalize()
            .map(|v| v * det.signum())
    }

    /// Unit tangent at barycentrics `b` of triangle `t`, orthogonal to `n`.
    pub fn tangent_at(&self, t: usize, b: Vec3, n: Vec3) -> Vec3 {
        let [i, j, k] = self.triangles[t];
        let v = self.tangents[i as usize] * b.x
            + self.tangents[j as usize] * b.y
            + self.tangents[k as usize] * b.z;
        let v = v - n * n.dot(v);
        v.try_normalize()
            .unwrap_or_else(|| n.any_orthonormal_vector())
    }
}

/// Load every mesh primitive reachable from the glTF's default scene (or its first scene),
/// with node transforms applied. Skinned meshes are taken in their bind pose (glTF ignores the
/// node transform of a skinned mesh).
pub fn load_gltf(path: &Path, selection: &SkinSelection) -> Result<(Mesh, GltfExtras), SkinError> {
    let bytes = std::fs::read(path).map_err(|e| SkinError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let gltf_err = |e: gltf::Error| SkinError::Gltf {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let gltf = gltf::Gltf::from_slice(&bytes).map_err(gltf_err)?;
    let buffers =
        gltf::import_buffers(&gltf.document, path.parent(), gltf.blob.clone()).map_err(gltf_err)?;
    let doc = &gltf.document;
    let scene = doc
        .default_scene()
        .or_else(|| doc.scenes().next())
        .ok_or_else(|| SkinError::Gltf {
            path: path.to_path_buf(),
            message: "the file has no scene; export it with a scene holding the character".into(),
        })?;

    let mut mesh = Mesh::default();
    let mut extras = GltfExtras::default();
    let mut stack: Vec<(gltf::Node, Mat4)> = scene.nodes().map(|n| (n, Mat4::IDENTITY)).collect();
    // Depth-first, in document order, so vertex numbering is stable run to run.
    stack.reverse();
    while let Some((node, parent)) = stack.pop() {
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if let Some(m) = node.mesh() {
            let xf = if node.skin().is_some() {
                Mat4::IDENTITY
            } else {
                world
            };
            for prim in m.primitives() {
                add_primitive(&mut mesh, path, &m, &prim, xf, &buffers, selection)?;
            }
        }
        if let Some(light) = node.light() {
            extras.lights.push(convert_light(&light, world));
        }
        if extras.camera.is_none() {
            if let Some(cam) = node.camera() {
                if let gltf::camera::Projection::Perspective(p) = cam.projection() {
                    let pos = world.transform_point3(Vec3::ZERO);
                    let fwd = world
                        .transform_vector3(Vec3::NEG_Z)
                        .normalize_or(Vec3::NEG_Z);
                    let up = world.transform_vector3(Vec3::Y).normalize_or(Vec3::Y);
                    let aspect = p.aspect_ratio().unwrap_or(1.0);
                    let height = 512;
                    extras.camera = Some(Camera {
                        position: pos.into(),
                        target: (pos + fwd).into(),
                        up: up.into(),
                        fov_deg: p.yfov().to_degrees(),
                        width: ((height as f32 * aspect).round() as u32).clamp(1, 16384),
                        height,
                    });
                }
            }
        }
        let mut kids: Vec<_> = node.children().map(|c| (c, world)).collect();
        kids.reverse();
        stack.extend(kids);
    }
    if mesh.triangles.is_empty() {
        return Err(SkinError::Gltf {
            path: path.to_path_buf(),
            message: "the default scene holds no triangles".into(),
        });
    }
    if !mesh.primitives.iter().any(|p| p.is_skin) {
        return Err(SkinError::Gltf {
            path: path.to_path_buf(),
            message:
                "no primitive is selected as skin; check [skin] meshes/materials in the scene file"
                    .into(),
        });
    }
    // Normals: computed (welded by position) for primitives that had none, and for any vertex
    // whose authored normal is broken; authored normals are kept elsewhere.
    mesh.repair_normals(true);
    mesh.compute_tangents();
    mesh.validate().map_err(|e| e.in_file(path))?;
    Ok((mesh, extras))
}

/// Append one primitive. Missing normals are left NaN for [`Mesh::repair_normals`].
fn add_primitive(
    mesh: &mut Mesh,
    path: &Path,
    m: &gltf::Mesh,
    prim: &gltf::Primitive,
    xf: Mat4,
    buffers: &[gltf::buffer::Data],
    selection: &SkinSelection,
) -> Result<(), SkinError> {
    let mesh_name = m
        .name()
        .map(str::to_owned)
        .unwrap_or_else(|| format!("#{}", m.index()));
    let material_name = prim
        .material()
        .name()
        .map(str::to_owned)
        .unwrap_or_default();
    let label = format!("mesh '{}' primitive {}", mesh_name, prim.index());
    let is_skin = selection.is_skin(&mesh_name, &material_name);
    let err = |message: String| SkinError::Gltf {
        path: path.to_path_buf(),
        message: format!("{label}: {message}"),
    };
    if prim.mode() != gltf::mesh::Mode::Triangles {
        return Err(err(format!(
            "mode {:?} is not supported; export triangles",
            prim.mode()
        )));
    }
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    let positions: Vec<Vec3> = reader
        .read_positions()
        .ok_or_else(|| err("has no POSITION attribute".into()))?
        .map(Vec3::from)
        .collect();
    let n = positions.len();
    let uvs: Vec<Vec2> = match reader.read_tex_coords(0) {
        Some(t) => t.into_f32().map(Vec2::from).collect(),
        None if is_skin => {
            return Err(err("is skin but has no TEXCOORD_0; the UV cache needs a UV layout (unwrap it, or leave it out of [skin] in the scene file)".into()))
        }
        None => vec![Vec2::ZERO; n],
    };
    if uvs.len() != n {
        return Err(err(format!(
            "TEXCOORD_0 has {} entries for {n} positions",
            uvs.len()
        )));
    }
    let normals: Option<Vec<Vec3>> = reader.read_normals().map(|it| it.map(Vec3::from).collect());
    let indices: Vec<u32> = match reader.read_indices() {
        Some(i) => i.into_u32().collect(),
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
    // Reject non-finite input before the transform could hide which vertex it was.
    for (v, p) in positions.iter().enumerate() {
        if !p.is_finite() {
            return Err(SkinError::BadVertex {
                primitive: label.clone(),
                vertex: v,
                what: format!("position {p} is not finite"),
            }
            .in_file(path));
        }
    }
    let normal_xf = Mat3::from_mat4(xf).inverse().transpose();
    let flip = Mat3::from_mat4(xf).determinant() < 0.0;
    let base = mesh.positions.len() as u32;
    let first_triangle = mesh.triangles.len() as u32;
    mesh.positions
        .extend(positions.iter().map(|p| xf.transform_point3(*p)));
    match normals {
        Some(ns) if ns.len() == n => mesh
            .normals
            .extend(ns.iter().map(|v| (normal_xf * *v).normalize_or(Vec3::NAN))),
        _ => mesh.normals.extend(std::iter::repeat_n(Vec3::NAN, n)),
    }
    mesh.uvs.extend(uvs);
    mesh.tangents.extend(std::iter::repeat_n(Vec3::X, n));
    let prim_index = mesh.primitives.len() as u32;
    for t in indices.chunks_exact(3) {
        let tri = if flip {
            [t[0] + base, t[2] + base, t[1] + base]
        } else {
            [t[0] + base, t[1] + base, t[2] + base]
        };
        mesh.triangles.push(tri);
        mesh.tri_primitive.push(prim_index);
    }
    mesh.primitives.push(Primitive {
        label,
        mesh_name,
        material_name,
        is_skin,
        first_vertex: base,
        vertex_count: n as u32,
        first_triangle,
        triangle_count: (indices.len() / 3) as u32,
    });
    Ok(())
}

fn convert_light(light: &gltf::khr_lights_punctual::Light, world: Mat4) -> Light {
    use gltf::khr_lights_punctual::Kind;
    let position = world.transform_point3(Vec3::ZERO);
    let direction = world
        .transform_vector3(Vec3::NEG_Z)
        .normalize_or(Vec3::NEG_Z);
    let (kind, cone_deg) = match light.kind() {
        Kind::Directional => (LightKind::Directional, 30.0),
        Kind::Point => (LightKind::Point, 30.0),
        Kind::Spot {
            outer_cone_angle, ..
        } => (LightKind::Spot, outer_cone_angle.to_degrees()),
    };
    Light {
        kind,
        position: position.into(),
        direction: direction.into(),
        color: light.color(),
        intensity: light.intensity(),
        cone_deg,
        shadows: true,
    }
}
