//! The glTF materials at shading time: albedo from baseColorFactor times baseColorTexture (sRGB,
//! on its TEXCOORD set, through KHR_texture_transform) where the scene file gives no `albedo`
//! or `color_map`, and normal maps that perturb the shading normal of the reflection terms (D,
//! Is, Fresnel), never the scatter geometry.
//!
//! Textures are decoded once per sequence. One that cannot be decoded (KHR_texture_basisu,
//! a corrupt PNG) gives a warning, and the material falls back to its factor: the frame renders.

use crate::texture::Texture;
use glam::{Vec2, Vec3, Vec4};
use skin_core::asset::material::{ImageSource, TextureRef, UvTransform};
use skin_core::asset::Character;
use skin_core::mesh::Mesh;
use std::path::Path;

/// A decoded texture and how a material reads it.
pub struct MaterialTexture {
    pub texture: Texture,
    pub tex_coord: u32,
    pub transform: UvTransform,
}

impl MaterialTexture {
    pub fn sample(&self, uv0: Vec2, uv1: Vec2) -> Vec3 {
        let uv = if self.tex_coord == 1 { uv1 } else { uv0 };
        self.texture.sample(self.transform.apply(uv))
    }
}

/// One material as the shader needs it.
pub struct SurfaceMaterial {
    /// baseColorFactor's RGB (linear).
    pub factor: Vec3,
    pub base_color: Option<MaterialTexture>,
    /// The normal map and its scale.
    pub normal: Option<(MaterialTexture, f32)>,
}

impl SurfaceMaterial {
    pub fn albedo(&self, uv0: Vec2, uv1: Vec2) -> Vec3 {
        match &self.base_color {
            Some(t) => self.factor * t.sample(uv0, uv1),
            None => self.factor,
        }
    }
}

/// Every material of a character, indexed like `Primitive::material`.
#[derive(Default)]
pub struct GltfMaterials {
    pub list: Vec<SurfaceMaterial>,
}

impl GltfMaterials {
    /// Decode the character's textures; what cannot be decoded is a warning, not an error.
    pub fn from_character(ch: &Character, max_pixels: u64) -> (GltfMaterials, Vec<String>) {
        let mut warnings = Vec::new();
        let mut decoded: Vec<Option<Option<(Texture, bool)>>> = vec![None; 0];
        decoded.resize_with(ch.images.len(), || None);
        let mut texture = |r: &TextureRef,
                           srgb: bool,
                           what: &str,
                           warnings: &mut Vec<String>|
         -> Option<MaterialTexture> {
            let img = ch.images.get(r.image)?;
            let slot = &mut decoded[r.image];
            if slot.is_none() {
                *slot = Some(match &img.source {
                    ImageSource::Encoded { bytes, .. } => {
                        let name = Path::new(&img.name);
                        match Texture::decode(bytes, srgb, name, max_pixels) {
                            Ok(t) => Some((t, srgb)),
                            Err(e) => {
                                warnings.push(format!(
                                    "{}: {what}: {e}; using the material's factor instead",
                                    ch.path.display()
                                ));
                                None
                            }
                        }
                    }
                    ImageSource::Unsupported(why) => {
                        warnings.push(format!(
                            "{}: {what} ({}): {why}; using the material's factor instead",
                            ch.path.display(),
                            img.name
                        ));
                        None
                    }
                });
            }
            match slot.as_ref()?.as_ref() {
                // The same image used as colour (sRGB) and data (linear) is decoded per use.
                Some((t, s)) if *s == srgb => Some(MaterialTexture {
                    texture: t.clone(),
                    tex_coord: r.tex_coord,
                    transform: r.transform,
                }),
                Some(_) => match &img.source {
                    ImageSource::Encoded { bytes, .. } => {
                        Texture::decode(bytes, srgb, Path::new(&img.name), max_pixels)
                            .ok()
                            .map(|t| MaterialTexture {
                                texture: t,
                                tex_coord: r.tex_coord,
                                transform: r.transform,
                            })
                    }
                    ImageSource::Unsupported(_) => None,
                },
                None => None,
            }
        };
        let list = ch
            .materials
            .iter()
            .map(|m| {
                let f = m.base_color_factor;
                SurfaceMaterial {
                    factor: Vec3::new(f[0], f[1], f[2]),
                    base_color: m.base_color_texture.as_ref().and_then(|r| {
                        texture(
                            r,
                            true,
                            &format!("material '{}' baseColorTexture", m.name),
                            &mut warnings,
                        )
                    }),
                    normal: m.normal_texture.as_ref().and_then(|(r, scale)| {
                        texture(
                            r,
                            false,
                            &format!("material '{}' normalTexture", m.name),
                            &mut warnings,
                        )
                        .map(|t| (t, *scale))
                    }),
                }
            })
            .collect();
        (GltfMaterials { list }, warnings)
    }

    /// The material of triangle `t`, if its primitive has one.
    pub fn of_triangle(&self, mesh: &Mesh, t: usize) -> Option<&SurfaceMaterial> {
        let prim = mesh.primitives.get(*mesh.tri_primitive.get(t)? as usize)?;
        self.list.get(prim.material? as usize)
    }
}

/// The shading normal with a normal map applied: the map's tangent-space normal
/// `(2 c - 1) * (scale, scale, 1)` in the frame (T, B = w N x T, N) interpolated at the point.
pub fn perturb(n: Vec3, tangent: Vec4, mapped: Vec3, scale: f32) -> Vec3 {
    let t = (tangent.truncate() - n * n.dot(tangent.truncate())).normalize_or_zero();
    if t == Vec3::ZERO {
        return n;
    }
    let b = n.cross(t) * if tangent.w < 0.0 { -1.0 } else { 1.0 };
    let m = (mapped * 2.0 - Vec3::ONE) * Vec3::new(scale, scale, 1.0);
    (t * m.x + b * m.y + n * m.z).try_normalize().unwrap_or(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The flat colour of a normal map, (0.5, 0.5, 1), leaves the normal as it is; a map that
    /// leans along +x tilts it towards the tangent.
    #[test]
    fn flat_normal_map_is_identity() {
        let n = Vec3::Z;
        let t = Vec4::new(1.0, 0.0, 0.0, 1.0);
        assert!((perturb(n, t, Vec3::new(0.5, 0.5, 1.0), 1.0) - n).length() < 1e-6);
        let tilted = perturb(n, t, Vec3::new(1.0, 0.5, 1.0), 1.0);
        assert!(tilted.x > 0.5 && tilted.z > 0.5, "{tilted}");
        // w = -1 mirrors the bitangent.
        let up = perturb(n, t, Vec3::new(0.5, 1.0, 1.0), 1.0);
        let down = perturb(
            n,
            Vec4::new(1.0, 0.0, 0.0, -1.0),
            Vec3::new(0.5, 1.0, 1.0),
            1.0,
        );
        assert!(up.y > 0.0 && down.y < 0.0);
    }
}
