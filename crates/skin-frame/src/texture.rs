//! Texture maps (colour, specular, blocking): PNG or any format the `image` crate reads, sampled
//! bilinearly with repeat addressing. glTF's uv origin is the image's top-left corner, so
//! v = 0 is the first row. Colour maps are sRGB-encoded and decoded to linear on load; specular and
//! blocking maps are data and read as they are.

use glam::{Vec2, Vec3};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("texture {}: {message}", path.display())]
pub struct TextureError {
    pub path: PathBuf,
    pub message: String,
}

#[derive(Clone)]
pub struct Texture {
    pub width: u32,
    pub height: u32,
    texels: Vec<Vec3>,
}

fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

impl Texture {
    /// Read and decode a PNG or JPEG of at most `max_pixels` (`--max-image-pixels`).
    pub fn load(path: &Path, srgb: bool, max_pixels: u64) -> Result<Texture, TextureError> {
        let bytes = std::fs::read(path).map_err(|e| TextureError {
            path: path.to_path_buf(),
            message: format!("{e}; give a PNG the scene file's path points to"),
        })?;
        Texture::decode(&bytes, srgb, path, max_pixels)
    }

    /// Decode an encoded image (PNG or JPEG), refusing one of more than `max_pixels` before its
    /// pixels are allocated. `name` names it in errors.
    pub fn decode(
        bytes: &[u8],
        srgb: bool,
        name: &Path,
        max_pixels: u64,
    ) -> Result<Texture, TextureError> {
        let err = |m: String| TextureError {
            path: name.to_path_buf(),
            message: m,
        };
        let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| err(e.to_string()))?;
        let (w, h) = reader
            .into_dimensions()
            .map_err(|e| err(format!("{e}; only PNG and JPEG images are read")))?;
        if w as u64 * h as u64 > max_pixels {
            return Err(err(format!(
                "{w} x {h} pixels, more than the limit of {max_pixels}; raise it with --max-image-pixels if the image is genuine"
            )));
        }
        let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| err(e.to_string()))?;
        let mut limits = image::Limits::default();
        limits.max_alloc = Some(max_pixels.saturating_mul(16));
        reader.limits(limits);
        let img = reader
            .decode()
            .map_err(|e| err(format!("{e}; only PNG and JPEG images are read")))?;
        let rgb = img.to_rgb32f();
        let (width, height) = rgb.dimensions();
        let texels = rgb
            .pixels()
            .map(|p| {
                let v = Vec3::new(p[0], p[1], p[2]);
                if srgb {
                    Vec3::new(
                        srgb_to_linear(v.x),
                        srgb_to_linear(v.y),
                        srgb_to_linear(v.z),
                    )
                } else {
                    v
                }
            })
            .collect();
        Ok(Texture {
            width,
            height,
            texels,
        })
    }

    pub fn from_texels(width: u32, height: u32, texels: Vec<Vec3>) -> Texture {
        assert_eq!(texels.len(), (width * height) as usize);
        Texture {
            width,
            height,
            texels,
        }
    }

    fn at(&self, x: i64, y: i64) -> Vec3 {
        let (w, h) = (self.width as i64, self.height as i64);
        self.texels[(y.rem_euclid(h) * w + x.rem_euclid(w)) as usize]
    }

    /// Bilinear lookup at `uv` with repeat addressing.
    pub fn sample(&self, uv: Vec2) -> Vec3 {
        if !uv.is_finite() {
            return Vec3::ZERO;
        }
        let x = uv.x * self.width as f32 - 0.5;
        let y = uv.y * self.height as f32 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let a = self.at(x0, y0).lerp(self.at(x0 + 1, y0), fx);
        let b = self.at(x0, y0 + 1).lerp(self.at(x0 + 1, y0 + 1), fx);
        a.lerp(b, fy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_lookup_interpolates_and_wraps() {
        let t = Texture::from_texels(2, 1, vec![Vec3::ZERO, Vec3::ONE]);
        assert!((t.sample(Vec2::new(0.25, 0.5)) - Vec3::ZERO).length() < 1e-6);
        assert!((t.sample(Vec2::new(0.5, 0.5)) - Vec3::splat(0.5)).length() < 1e-6);
        assert!((t.sample(Vec2::new(1.25, 0.5)) - Vec3::ZERO).length() < 1e-6);
    }
}
