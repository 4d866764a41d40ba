//! The frame's EXR encoder against the `exr` crate's: `cargo bench -p skin-frame --bench exr`.
//!
//! A 512 x 512 frame-like image (a shaded sphere covering about 40% of a black background, with
//! per-pixel noise of 1e-3, as a Monte Carlo frame has), both encoders in alternating rounds, medians of 42.
//! Both are RLE: ours one scan line a block, the crate's in 64 x 64 tiles, its fastest lossless
//! mode, which `skin-frame` used before. Accuracy beside the speed: each file is decoded with the
//! `exr` crate and compared with the pixels bit for bit (the bench stops if one differs), and the
//! sizes are printed.

use glam::Vec3;
use skin_frame::output::encode_image;
use skin_frame::shade::Image;
use std::path::Path;
use std::time::Instant;

/// The allocator `skin-frame` runs on (see its `main.rs`): the bench measures the product.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn frame_like(w: u32, h: u32) -> Image {
    let l = Vec3::new(0.4, 0.7, 0.6).normalize();
    let pixels = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let (u, v) = (
                (x as f32 + 0.5) / w as f32 * 2.0 - 1.0,
                (y as f32 + 0.5) / h as f32 * 2.0 - 1.0,
            );
            let r2 = (u * u + v * v) / 0.5;
            if r2 >= 1.0 {
                return Vec3::ZERO;
            }
            let n = Vec3::new(u / 0.707, -v / 0.707, (1.0 - r2).sqrt());
            let noise = ((i.wrapping_mul(2_654_435_761) >> 8) as f32 / 16_777_216.0 - 0.5) * 1e-3;
            Vec3::new(0.8, 0.5, 0.4) * (n.dot(l).max(0.0) + 0.05 + noise)
        })
        .collect();
    Image {
        width: w,
        height: h,
        pixels,
    }
}

fn crate_encode(img: &Image) -> Vec<u8> {
    use exr::prelude::*;
    let w = img.width as usize;
    let px = &img.pixels;
    let channels = SpecificChannels::rgb(|Vec2(x, y)| {
        let c: Vec3 = px[y * w + x];
        (c.x, c.y, c.z)
    });
    let encoding = Encoding {
        line_order: LineOrder::Increasing,
        ..Encoding::FAST_LOSSLESS
    };
    let mut buf = std::io::Cursor::new(Vec::new());
    exr::image::Image::from_encoded_channels((w, img.height as usize), encoding, channels)
        .write()
        .to_buffered(&mut buf)
        .expect("the exr crate encodes");
    buf.into_inner()
}

fn decoded_bits(bytes: &[u8]) -> Vec<u32> {
    use exr::prelude::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .rgb_channels(
            |res, _| (res.width(), vec![[0u32; 3]; res.width() * res.height()]),
            |(w, px), pos, (r, g, b): (f32, f32, f32)| {
                px[pos.y() * *w + pos.x()] = [r.to_bits(), g.to_bits(), b.to_bits()]
            },
        )
        .first_valid_layer()
        .all_attributes()
        .from_buffered(std::io::Cursor::new(bytes))
        .expect("the exr crate reads the file");
    image.layer_data.channel_data.pixels.1.concat()
}

fn main() {
    let img = frame_like(512, 512);
    let want: Vec<u32> = img
        .pixels
        .iter()
        .flat_map(|c| [c.x.to_bits(), c.y.to_bits(), c.z.to_bits()])
        .collect();
    let path = Path::new("frame.exr");
    let ours_bytes = encode_image(&img, path).expect("encodes");
    let theirs_bytes = crate_encode(&img);
    assert!(
        decoded_bits(&ours_bytes) == want,
        "our EXR does not decode to the pixels"
    );
    assert!(
        decoded_bits(&theirs_bytes) == want,
        "the crate's EXR does not decode to the pixels"
    );
    // Rounds of 21 encodes each, alternating between the encoders by round, not by encode: the
    // crate builds a thread pool of its own for every file, whose threads are still winding
    // down when the next encode starts, and would slow whichever encode came right after it.
    let only = std::env::var("SKIN_BENCH_EXR").unwrap_or_default();
    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    for round in 0..4 {
        for _ in 0..21 {
            let t = Instant::now();
            if round % 2 == 0 && only != "crate" {
                std::hint::black_box(encode_image(&img, path).expect("encodes"));
                ours.push(t.elapsed().as_secs_f64() * 1e3);
            } else if round % 2 == 1 && only != "ours" {
                std::hint::black_box(crate_encode(&img));
                theirs.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let (ours_len, theirs_len) = (ours_bytes.len(), theirs_bytes.len());
    let (a, b) = (median(ours), median(theirs));
    println!(
        "512 x 512 RGB float, {} threads, medians of 42 (two rounds of 21 each, alternating); both decode bit for bit:",
        rayon::current_num_threads()
    );
    println!("  skin-frame's encoder  {a:.2} ms  {ours_len} bytes");
    println!("  exr crate (RLE tiles) {b:.2} ms  {theirs_len} bytes");
    println!("  ratio {:.1}x", b / a);
}
