//! What the skin model takes from a glTF material: the albedo (baseColorFactor times
//! baseColorTexture, sRGB, on its own TEXCOORD set, through KHR_texture_transform) and the normal
//! map (normalTexture, which perturbs the shading normal of the reflection terms, never the
//! scatter geometry). Everything else a material may say (metallic-roughness, emissive,
//! occlusion, alpha) has no place in the paper's model and is listed in a one-line note.
//!
//! Images are carried as their encoded bytes (embedded in a buffer view, a `data:` URI, or a
//! file beside the asset, confined as buffers are); decoding belongs to the frame pass. An image
//! in a format no decoder here reads (KHR_texture_basisu's KTX2) is marked unsupported, and the
//! frame warns and falls back to the factor.

use super::accessor::Views;
use super::container::{confined_path, data_uri, read_limited, Container};
use crate::limits::Limits;
use crate::SkinError;
use glam::{Mat3, Vec2, Vec3};
use gltf::json;
use std::path::Path;

/// KHR_texture_transform: `uv' = offset + R(rotation) (scale * uv)` (the extension's
/// translation * rotation * scale, with its rotation sense).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UvTransform {
    pub offset: Vec2,
    pub rotation: f32,
    pub scale: Vec2,
}

impl Default for UvTransform {
    fn default() -> Self {
        UvTransform {
            offset: Vec2::ZERO,
            rotation: 0.0,
            scale: Vec2::ONE,
        }
    }
}

impl UvTransform {
    pub fn matrix(&self) -> Mat3 {
        let (s, c) = self.rotation.sin_cos();
        // Column-major: columns are the images of u, v and the origin.
        Mat3::from_cols(
            Vec3::new(c * self.scale.x, -s * self.scale.x, 0.0),
            Vec3::new(s * self.scale.y, c * self.scale.y, 0.0),
            Vec3::new(self.offset.x, self.offset.y, 1.0),
        )
    }

    pub fn apply(&self, uv: Vec2) -> Vec2 {
        let (s, c) = self.rotation.sin_cos();
        let q = uv * self.scale;
        Vec2::new(c * q.x + s * q.y, -s * q.x + c * q.y) + self.offset
    }
}

/// A texture as a material uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct TextureRef {
    /// Index into [`super::Character::images`].
    pub image: usize,
    /// TEXCOORD set (0 or 1; others fall back to 0 with a note).
    pub tex_coord: u32,
    pub transform: UvTransform,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MaterialDesc {
    pub name: String,
    /// Linear RGBA.
    pub base_color_factor: [f32; 4],
    pub base_color_texture: Option<TextureRef>,
    /// The normal map and its `scale` (applied to the map's x and y).
    pub normal_texture: Option<(TextureRef, f32)>,
}

/// An image's bytes, or why it cannot be decoded here.
#[derive(Debug, Clone, PartialEq)]
pub enum ImageSource {
    Encoded {
        mime: Option<String>,
        bytes: Vec<u8>,
    },
    Unsupported(String),
}

#[derive(Debug, Clone, PartialEq)]
pub struct ImageDesc {
    pub name: String,
    pub source: ImageSource,
}

#[allow(clippy::too_many_arguments)]
fn texture_ref(
    c: &Container,
    info_index: usize,
    tex_coord: u32,
    transform: Option<&json::extensions::texture::TextureTransform>,
    images: &mut Vec<(usize, ImageDesc)>,
    what: &str,
    notes: &mut Vec<String>,
    views: &Views,
    limits: &Limits,
) -> Result<Option<TextureRef>, SkinError> {
    let tex = c
        .root
        .textures
        .get(info_index)
        .ok_or_else(|| c.err(format!("{what}: texture {info_index} does not exist")))?;
    let basisu = tex
        .extensions
        .as_ref()
        .and_then(|e| e.others.get("KHR_texture_basisu"));
    let source = tex.source.value();
    let image_index = if source < c.root.images.len() {
        source
    } else if basisu.is_some() {
        usize::MAX
    } else {
        return Err(c.err(format!(
            "{what}: texture {info_index} names image {source}, which does not exist"
        )));
    };
    let (mut tex_coord, transform) = match transform {
        Some(t) => (
            t.tex_coord.unwrap_or(tex_coord),
            UvTransform {
                offset: Vec2::from(t.offset.0),
                rotation: t.rotation.0,
                scale: Vec2::from(t.scale.0),
            },
        ),
        None => (tex_coord, UvTransform::default()),
    };
    if tex_coord > 1 {
        notes.push(format!(
            "{what} uses TEXCOORD_{tex_coord}; only sets 0 and 1 are read, set 0 is used"
        ));
        tex_coord = 0;
    }
    let slot = match images.iter().position(|(i, _)| *i == image_index) {
        Some(s) => s,
        None => {
            let desc = if image_index == usize::MAX {
                ImageDesc {
                    name: format!("texture {info_index}"),
                    source: ImageSource::Unsupported(
                        "KHR_texture_basisu (KTX2 / Basis Universal) has no decoder here".into(),
                    ),
                }
            } else {
                load_image(c, image_index, views, limits)?
            };
            images.push((image_index, desc));
            images.len() - 1
        }
    };
    Ok(Some(TextureRef {
        image: slot,
        tex_coord,
        transform,
    }))
}

fn load_image(
    c: &Container,
    i: usize,
    views: &Views,
    limits: &Limits,
) -> Result<ImageDesc, SkinError> {
    let img = &c.root.images[i];
    let name = img.name.clone().unwrap_or_else(|| format!("image {i}"));
    let what = format!("image {i} ('{name}')");
    let mime = img.mime_type.as_ref().map(|m| m.0.clone());
    if mime.as_deref() == Some("image/ktx2") {
        return Ok(ImageDesc {
            name,
            source: ImageSource::Unsupported(
                "KTX2 (KHR_texture_basisu) has no decoder here".into(),
            ),
        });
    }
    let bytes = if let Some(v) = img.buffer_view {
        views.view(v.value(), &what)?.0.to_vec()
    } else if let Some(uri) = img.uri.as_deref() {
        if uri.starts_with("data:") {
            data_uri(&c.path, uri, &what, limits.max_file_bytes)?
        } else {
            let dir = c.path.parent().unwrap_or(Path::new("."));
            let file = confined_path(&c.path, dir, uri, &what)?;
            match read_limited(&c.path, &file, limits.max_file_bytes, "--max-file-mb") {
                Ok(b) => b,
                Err(e) => {
                    return Ok(ImageDesc {
                        name,
                        source: ImageSource::Unsupported(format!("cannot be read: {e}")),
                    })
                }
            }
        }
    } else {
        return Err(c.err(format!("{what} has neither a bufferView nor a uri")));
    };
    Ok(ImageDesc {
        name,
        source: ImageSource::Encoded { mime, bytes },
    })
}

/// Every material of the document, and the images they use.
pub fn load(
    c: &Container,
    views: &Views,
    limits: &Limits,
    notes: &mut Vec<String>,
) -> Result<(Vec<MaterialDesc>, Vec<ImageDesc>), SkinError> {
    let mut images: Vec<(usize, ImageDesc)> = Vec::new();
    let mut out = Vec::with_capacity(c.root.materials.len());
    for (mi, m) in c.root.materials.iter().enumerate() {
        let name = m.name.clone().unwrap_or_else(|| format!("#{mi}"));
        let what = format!("material '{name}'");
        let pbr = &m.pbr_metallic_roughness;
        let base_color_texture = match &pbr.base_color_texture {
            Some(info) => texture_ref(
                c,
                info.index.value(),
                info.tex_coord,
                info.extensions
                    .as_ref()
                    .and_then(|e| e.texture_transform.as_ref()),
                &mut images,
                &format!("{what} baseColorTexture"),
                notes,
                views,
                limits,
            )?,
            None => None,
        };
        let normal_texture = match &m.normal_texture {
            Some(nt) => texture_ref(
                c,
                nt.index.value(),
                nt.tex_coord,
                None,
                &mut images,
                &format!("{what} normalTexture"),
                notes,
                views,
                limits,
            )?
            .map(|t| (t, nt.scale)),
            None => None,
        };
        let mut ignored = Vec::new();
        if pbr.metallic_roughness_texture.is_some()
            || pbr.metallic_factor.0 != 1.0
            || pbr.roughness_factor.0 != 1.0
        {
            ignored.push("metallic-roughness");
        }
        if m.emissive_texture.is_some() || m.emissive_factor.0 != [0.0; 3] {
            ignored.push("emissive");
        }
        if m.occlusion_texture.is_some() {
            ignored.push("occlusion");
        }
        if !matches!(
            m.alpha_mode,
            json::validation::Checked::Valid(json::material::AlphaMode::Opaque)
        ) {
            ignored.push("alpha");
        }
        if !ignored.is_empty() {
            notes.push(format!(
                "{what}: {} ignored (the skin model's reflection is ambient, Lambert, Blinn and Fresnel)",
                ignored.join(", ")
            ));
        }
        out.push(MaterialDesc {
            name,
            base_color_factor: pbr.base_color_factor.0,
            base_color_texture,
            normal_texture,
        });
    }
    Ok((out, images.into_iter().map(|(_, d)| d).collect()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The extension's example: rotate a quarter turn, then the matrix and the direct form agree.
    #[test]
    fn texture_transform_matches_its_matrix() {
        let t = UvTransform {
            offset: Vec2::new(0.5, 0.25),
            rotation: std::f32::consts::FRAC_PI_2,
            scale: Vec2::new(2.0, 0.5),
        };
        for uv in [Vec2::ZERO, Vec2::X, Vec2::Y, Vec2::new(0.3, 0.7)] {
            let a = t.apply(uv);
            let b = (t.matrix() * uv.extend(1.0)).truncate();
            assert!((a - b).length() < 1e-6);
        }
        // u = 1 scaled to 2, rotated by +90 degrees in the extension's sense goes to -v.
        let a = t.apply(Vec2::X);
        assert!((a - Vec2::new(0.5, 0.25 - 2.0)).length() < 1e-6, "{a}");
    }
}
