//! The triangle mesh both passes shade, and its loading from glTF 2.0.
//!
//! A [`Mesh`] is one flat list of vertices and triangles holding every primitive reachable from
//! the glTF's default scene with node transforms applied. Each triangle remembers its primitive,
//! which is the paper's "surface ID" (3.1.0): a probe ray that hits a primitive that is not skin
//! is rejected. Normals are computed where the file has none (welded by position, so a
//! non-indexed mesh such as the Fox still gets smooth normals); tangents are the paper's `dPdu`,
//! from UV derivatives.

use crate::scene::{Camera, Light, SkinSelection};
use crate::SkinError;
use glam::{Vec2, Vec3, Vec4};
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
    /// The glTF material, an index into [`crate::asset::Character::materials`].
    pub material: Option<u32>,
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
    /// TEXCOORD_1, where a material samples a texture with it (else empty).
    pub uv1: Vec<Vec2>,
    /// Normal-map tangents (glTF TANGENT: xyz and the bitangent sign in w), where a material has
    /// a normal texture (else empty).
    pub normal_tangents: Vec<Vec4>,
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
            (
                "uv1",
                if self.uv1.is_empty() {
                    nv
                } else {
                    self.uv1.len()
                },
            ),
            (
                "normal_tangents",
                if self.normal_tangents.is_empty() {
                    nv
                } else {
                    self.normal_tangents.len()
                },
            ),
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

/// Load the glTF's default scene in its rest pose (the nodes' own transforms, no animation;
/// skins and morph targets evaluated there), as one mesh with its lights and camera. See
/// [`crate::asset::Character`] for playback.
pub fn load_gltf(path: &Path, selection: &SkinSelection) -> Result<(Mesh, GltfExtras), SkinError> {
    let ch = crate::asset::Character::load(path, selection)?;
    let (mesh, extras) = ch.pose(crate::asset::PoseAt::Rest);
    mesh.validate().map_err(|e| e.in_file(path))?;
    Ok((mesh, extras))
}
