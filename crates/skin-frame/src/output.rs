//! The bytes of the files a frame writes: the image (EXR linear float or PNG sRGB, by
//! extension), the scatter map over the UV layout (texel points) and the per-point CSV dump for
//! other tools. [`crate::renderer::EncodedFrame::write`] writes them, each atomically.

use crate::scatter::PointScatter;
use crate::shade::Image;
use std::path::Path;

mod openexr;

#[derive(Debug, thiserror::Error)]
#[error("output {}: {message}", path.display())]
pub struct OutputError {
    pub path: std::path::PathBuf,
    pub message: String,
}

fn err(path: &Path, message: impl Into<String>) -> OutputError {
    OutputError {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

fn linear_to_srgb(c: f32) -> f32 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.003_130_8 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// A linear value's 8-bit sRGB code: `(linear_to_srgb(v) * 255 + 0.5) as u8`.
fn srgb_byte(v: f32) -> u8 {
    (linear_to_srgb(v) * 255.0 + 0.5) as u8
}

/// [`srgb_byte`] without a `powf`: every code's least linear value (found once per process by
/// bisection over the f32s, with [`srgb_byte`] itself), and a table of 4096 equal steps of
/// [0, 1] giving the code at each step's start, from which a value climbs past at most a few
/// thresholds. The same byte as [`srgb_byte`] for every f32 (test
/// `srgb_table_is_the_formula_for_every_float`): the formula is monotone, so the code of `v` is
/// the number of thresholds at or below it. A PNG frame's three `powf` a pixel were 5% of a
/// LeePerrySmith sequence's time at 64/32.
struct SrgbTable {
    /// `least[k]`: the least v in [0, 1] whose code is k (k = 1..=255; `least[0] = 0`).
    least: [f32; 256],
    /// The code of `i / STEPS`.
    start: Vec<u8>,
}

const STEPS: usize = 4096;

impl SrgbTable {
    fn new() -> SrgbTable {
        let mut least = [0.0f32; 256];
        for (k, l) in least.iter_mut().enumerate().skip(1) {
            // Bisection on the bit patterns of [0, 1] (ordered as integers for positive floats).
            let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if (srgb_byte(f32::from_bits(mid)) as usize) < k {
                    lo = mid + 1;
                } else {
                    hi = mid;
                }
            }
            *l = f32::from_bits(lo);
        }
        let start = (0..=STEPS)
            .map(|i| srgb_byte(i as f32 / STEPS as f32))
            .collect();
        SrgbTable { least, start }
    }

    #[inline]
    fn byte(&self, v: f32) -> u8 {
        // NaN and everything below 0 is code 0, above 1 code 255, as the formula's clamp.
        if v.is_nan() || v <= 0.0 {
            return 0;
        }
        if v >= 1.0 {
            return 255;
        }
        let mut k = self.start[(v * STEPS as f32) as usize] as usize;
        while k < 255 && self.least[k + 1] <= v {
            k += 1;
        }
        k as u8
    }
}

fn srgb_table() -> &'static SrgbTable {
    static TABLE: std::sync::OnceLock<SrgbTable> = std::sync::OnceLock::new();
    TABLE.get_or_init(SrgbTable::new)
}

/// Which format a path asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Exr,
    Png,
}

pub fn format_of(path: &Path) -> Result<Format, OutputError> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .as_deref()
    {
        Some("exr") => Ok(Format::Exr),
        Some("png") => Ok(Format::Png),
        _ => Err(err(
            path,
            "unknown image format; name the file .exr (linear float) or .png (sRGB 8-bit)",
        )),
    }
}

/// Encode an image in the format its path names.
pub fn encode_image(img: &Image, path: &Path) -> Result<Vec<u8>, OutputError> {
    match format_of(path)? {
        Format::Exr => {
            openexr::encode_rgb_f32(img.width, img.height, &img.pixels).map_err(|e| err(path, e))
        }
        Format::Png => {
            use rayon::prelude::*;
            let table = srgb_table();
            let mut rgb = vec![0u8; img.pixels.len() * 3];
            rgb.par_chunks_mut(3 * 4096)
                .zip(img.pixels.par_chunks(4096))
                .for_each(|(out, px)| {
                    for (o, c) in out.chunks_exact_mut(3).zip(px) {
                        o.copy_from_slice(&[c.x, c.y, c.z].map(|v| table.byte(v)));
                    }
                });
            encode_png_rgb8(img.width, img.height, &rgb).map_err(|e| err(path, e))
        }
    }
}

/// An 8-bit sRGB PNG of `width x height` pixels from packed RGB bytes (also the workbench's
/// plots). The `png` crate alone: the `image` crate's colour management cost about a minute of
/// every cold build for nothing a frame uses.
pub fn encode_png_rgb8(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, String> {
    if rgb.len() as u64 != width as u64 * height as u64 * 3 {
        return Err(format!(
            "{} bytes for {width} x {height} RGB pixels",
            rgb.len()
        ));
    }
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
    // fdeflate's PNG-tuned compressor rather than the default zlib level: a frame is written
    // every frame (LeePerrySmith at 512 x 512: the write phase, fsync included, about 40 -> 11 ms).
    encoder.set_compression(png::Compression::Fast);
    let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(rgb).map_err(|e| e.to_string())?;
    writer.finish().map_err(|e| e.to_string())?;
    Ok(out)
}

/// The CSV dump: exactly `u,v,x,y,z,front_r,front_g,front_b,back_r,back_g,back_b`, one row per
/// shading point in cache order (front and back before tints and mix, back including Kb).
pub fn encode_points_csv(points: &[PointScatter]) -> Vec<u8> {
    use std::fmt::Write;
    let mut s = String::with_capacity(points.len() * 120 + 64);
    s.push_str("u,v,x,y,z,front_r,front_g,front_b,back_r,back_g,back_b\n");
    for p in points {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{}",
            p.uv.x,
            p.uv.y,
            p.p.x,
            p.p.y,
            p.p.z,
            p.front.x,
            p.front.y,
            p.front.z,
            p.back.x,
            p.back.y,
            p.back.z
        );
    }
    s.into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// The same image encoded again gives the same EXR bytes, although its lines are compressed
    /// on every core. (With the `exr` crate's default line order, the tiles came out in the
    /// order the threads finished them: two encodes of a LeePerrySmith frame differed in 95 896
    /// bytes.)
    #[test]
    fn an_exr_is_the_same_bytes_every_time() {
        let (w, h) = (512u32, 512u32);
        let pixels = (0..w * h)
            .map(|i| {
                let x = (i.wrapping_mul(2_654_435_761) >> 8) as f32 / 16_777_216.0;
                Vec3::new(x, x * x, 1.0 - x)
            })
            .collect();
        let img = Image {
            width: w,
            height: h,
            pixels,
        };
        let path = Path::new("frame.exr");
        let first = encode_image(&img, path).expect("encodes");
        for _ in 0..8 {
            assert!(encode_image(&img, path).expect("encodes") == first);
        }
    }

    /// The table gives the formula's byte wherever the byte changes (every f32 within 4096 ulps
    /// of each code's threshold, each side: where a non-monotone `powf` or an off-by-one climb
    /// would show), at every 251st f32 of [0, 1] between, and for values outside it and NaN.
    #[test]
    fn srgb_table_is_the_formula_for_every_float() {
        let t = srgb_table();
        let check = |bits: u32| {
            let v = f32::from_bits(bits);
            assert_eq!(t.byte(v), srgb_byte(v), "at {v:e} (bits {bits:#x})");
        };
        let one = 1.0f32.to_bits();
        for k in 1..256 {
            let b = t.least[k].to_bits();
            for bits in b.saturating_sub(4096)..=(b + 4096).min(one) {
                check(bits);
            }
        }
        for bits in (0..=one).step_by(251) {
            check(bits);
        }
        for v in [
            -1.0,
            -0.0,
            1.0,
            1.5,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ] {
            assert_eq!(t.byte(v), srgb_byte(v), "at {v}");
        }
    }
}
