//! Texture maps (colour, specular, blocking): PNG (any colour type and depth, through the `png`
//! crate) or baseline and progressive JPEG (`zune-jpeg`), sampled bilinearly with repeat
//! addressing. glTF's uv origin is the image's top-left corner, so v = 0 is the first row. Colour
//! maps are sRGB-encoded and decoded to linear on load; specular and blocking maps are data and
//! read as they are.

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

const PNG_SIGNATURE: &[u8] = &[0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];

/// Pixels too many for `max_pixels`, refused before any pixel is allocated.
fn check_size(w: u32, h: u32, max_pixels: u64) -> Result<(), String> {
    if w as u64 * h as u64 > max_pixels {
        return Err(format!(
            "{w} x {h} pixels, more than the limit of {max_pixels}; raise it with --max-image-pixels if the image is genuine"
        ));
    }
    Ok(())
}

/// A PNG as RGB in [0, 1]: palettes and low bit depths expanded, 16-bit samples kept at full
/// precision, grey replicated, alpha dropped (a skin map's alpha carries nothing the model reads).
fn decode_png(bytes: &[u8], max_pixels: u64) -> Result<(u32, u32, Vec<f32>), String> {
    let bad = |e: png::DecodingError| format!("{e}; only PNG and JPEG images are read");
    let mut decoder = png::Decoder::new_with_limits(
        std::io::Cursor::new(bytes),
        png::Limits {
            bytes: usize::try_from(max_pixels.saturating_mul(8)).unwrap_or(usize::MAX),
        },
    );
    decoder.set_transformations(png::Transformations::EXPAND);
    let info = decoder.read_header_info().map_err(bad)?;
    check_size(info.width, info.height, max_pixels)?;
    let mut reader = decoder.read_info().map_err(bad)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| "its size overflows this machine's memory".to_string())?;
    let mut buf = vec![0u8; size];
    let frame = reader.next_frame(&mut buf).map_err(bad)?;
    let (w, h) = (frame.width as usize, frame.height as usize);
    let channels = frame.color_type.samples();
    let wide = frame.bit_depth == png::BitDepth::Sixteen;
    let sample = |i: usize| -> f32 {
        if wide {
            u16::from_be_bytes([buf[2 * i], buf[2 * i + 1]]) as f32 / 65535.0
        } else {
            buf[i] as f32 / 255.0
        }
    };
    let stride = frame.line_size / if wide { 2 } else { 1 };
    let mut out = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let i = y * stride + x * channels;
            match frame.color_type {
                png::ColorType::Grayscale | png::ColorType::GrayscaleAlpha => {
                    let g = sample(i);
                    out.extend_from_slice(&[g, g, g]);
                }
                _ => out.extend_from_slice(&[sample(i), sample(i + 1), sample(i + 2)]),
            }
        }
    }
    Ok((frame.width, frame.height, out))
}

/// A JPEG as RGB in [0, 1] (grey and CMYK converted by the decoder).
fn decode_jpeg(bytes: &[u8], max_pixels: u64) -> Result<(u32, u32, Vec<f32>), String> {
    use zune_jpeg::zune_core::{
        bytestream::ZCursor, colorspace::ColorSpace, options::DecoderOptions,
    };
    let bad =
        |e: zune_jpeg::errors::DecodeErrors| format!("{e:?}; only PNG and JPEG images are read");
    let options = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(bytes), options);
    decoder.decode_headers().map_err(bad)?;
    let info = decoder
        .info()
        .ok_or_else(|| "no frame header; only PNG and JPEG images are read".to_string())?;
    let (w, h) = (info.width as u32, info.height as u32);
    check_size(w, h, max_pixels)?;
    let pixels = decoder.decode().map_err(bad)?;
    if pixels.len() != w as usize * h as usize * 3 {
        return Err(format!(
            "decoded {} bytes for {w} x {h} RGB pixels; only PNG and JPEG images are read",
            pixels.len()
        ));
    }
    Ok((w, h, pixels.iter().map(|&b| b as f32 / 255.0).collect()))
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
        let (width, height, samples) = if bytes.starts_with(PNG_SIGNATURE) {
            decode_png(bytes, max_pixels)
        } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
            decode_jpeg(bytes, max_pixels)
        } else {
            Err("not a PNG or JPEG file (its first bytes are neither signature); only PNG and JPEG images are read".to_string())
        }
        .map_err(err)?;
        let texels = samples
            .chunks_exact(3)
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

    /// The texels, row by row from the image's top-left corner.
    pub fn texels(&self) -> &[Vec3] {
        &self.texels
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

    fn png_of(w: u32, h: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut e = png::Encoder::new(&mut out, w, h);
        e.set_color(color);
        e.set_depth(depth);
        if color == png::ColorType::Indexed {
            e.set_palette(vec![0u8, 0, 0, 255, 128, 0]);
        }
        let mut wr = e.write_header().unwrap();
        wr.write_image_data(data).unwrap();
        wr.finish().unwrap();
        out
    }

    /// Every PNG colour type a texture can arrive in reads as RGB in [0, 1]: 16-bit grey at full
    /// precision (a 1/65535 step survives), a 1-bit palette expanded, RGBA with its alpha dropped.
    #[test]
    fn pngs_of_every_colour_type_decode_to_rgb() {
        let name = Path::new("t.png");
        let grey16 = png_of(
            2,
            1,
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
            &[0, 1, 255, 255],
        );
        let t = Texture::decode(&grey16, false, name, 16).unwrap();
        assert_eq!(t.texels(), &[Vec3::splat(1.0 / 65535.0), Vec3::ONE]);
        let palette = png_of(
            3,
            1,
            png::ColorType::Indexed,
            png::BitDepth::One,
            &[0b0100_0000],
        );
        let t = Texture::decode(&palette, false, name, 16).unwrap();
        let orange = Vec3::new(1.0, 128.0 / 255.0, 0.0);
        assert_eq!(t.texels(), &[Vec3::ZERO, orange, Vec3::ZERO]);
        let rgba = png_of(
            1,
            1,
            png::ColorType::Rgba,
            png::BitDepth::Eight,
            &[255, 0, 51, 7],
        );
        let t = Texture::decode(&rgba, false, name, 16).unwrap();
        assert_eq!(t.texels(), &[Vec3::new(1.0, 0.0, 0.2)]);
        // sRGB decoding of a colour map: 0.2 encoded is 0.0331 linear.
        let t = Texture::decode(&rgba, true, name, 16).unwrap();
        assert!((t.texels()[0].z - 0.033_105).abs() < 1e-5);
    }

    /// A JPEG (encoded here at quality 100, 4:4:4) reads back within its quantisation: every
    /// texel within 3/255 of the flat colours encoded, in the right place (top-left origin).
    #[test]
    fn jpegs_decode_to_rgb_top_left_first() {
        let (w, h) = (16u16, 16u16);
        let mut rgb = Vec::new();
        for y in 0..h {
            for _ in 0..w {
                rgb.extend_from_slice(if y < 8 {
                    &[200, 40, 10]
                } else {
                    &[10, 90, 240]
                });
            }
        }
        let mut jpeg = Vec::new();
        let mut enc = jpeg_encoder::Encoder::new(&mut jpeg, 100);
        enc.set_sampling_factor(jpeg_encoder::SamplingFactor::R_4_4_4);
        enc.encode(&rgb, w, h, jpeg_encoder::ColorType::Rgb)
            .unwrap();
        let t = Texture::decode(&jpeg, false, Path::new("t.jpg"), 1 << 20).unwrap();
        assert_eq!((t.width, t.height), (16, 16));
        for (i, c) in t.texels().iter().enumerate() {
            let want = Vec3::from_array(
                rgb[3 * i..3 * i + 3]
                    .try_into()
                    .map(|a: [u8; 3]| a.map(|b| b as f32 / 255.0))
                    .unwrap(),
            );
            assert!(
                (*c - want).abs().max_element() <= 3.0 / 255.0,
                "texel {i}: {c} vs {want}"
            );
        }
    }

    /// Too many pixels, or bytes that are neither format, are refused with what to do.
    #[test]
    fn oversized_and_unknown_images_are_refused() {
        let rgba = png_of(4, 4, png::ColorType::Rgba, png::BitDepth::Eight, &[0; 64]);
        let e = Texture::decode(&rgba, false, Path::new("big.png"), 15)
            .err()
            .unwrap();
        assert!(e.to_string().contains("--max-image-pixels"), "{e}");
        let e = Texture::decode(b"GIF89a....", false, Path::new("x.gif"), 15)
            .err()
            .unwrap();
        assert!(e.to_string().contains("only PNG and JPEG"), "{e}");
    }
}
