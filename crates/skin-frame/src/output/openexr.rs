//! The frame's EXR encoder: a single-part scan-line OpenEXR file of three 32-bit float channels
//! (B, G, R), RLE-compressed one scan line a block, the lines compressed in parallel.
//!
//! Why not the `exr` crate, which wrote the frames before: it took about 10 ms to encode a
//! 512 x 512 frame (RLE, its fastest lossless mode), the largest phase of a sequence frame after
//! the scatter. Its RLE compressor and its per-pixel channel closure are the cost; this file's
//! encoder writes the same format 7 to 9 times faster, about 1 ms (`cargo bench -p skin-frame
//! --bench exr`). The `exr` crate stays as a test dependency: every test decodes what this
//! writes with it, an independent reader (`tests` below).
//!
//! The layout, from the OpenEXR file-layout document ("The OpenEXR File Layout"): the magic
//! number and version field; the header, a list of attributes (name, type name, size, value)
//! ended by a null byte; the offset table, one u64 file offset per block; the blocks, each its
//! first line's y, the data's size and the data. A line holds every channel in alphabetical
//! order, each channel `width` little-endian floats. RLE (compression 1) reorders a block's
//! bytes (even-indexed bytes first, then odd-indexed), replaces each byte by its difference from
//! the one before (plus 128), then run-length codes the result; a block RLE would make larger is
//! stored as it is, which readers recognise by its size.

use glam::Vec3;
use rayon::prelude::*;

/// The OpenEXR magic number, then the version field: version 2, single-part scan lines, short
/// names (no flags).
const MAGIC: [u8; 4] = [0x76, 0x2f, 0x31, 0x01];
const VERSION: [u8; 4] = [2, 0, 0, 0];
/// Compression codes of the `compression` attribute.
const RLE_COMPRESSION: u8 = 1;
/// Pixel type FLOAT in a channel list.
const FLOAT: i32 = 2;
/// RLE's runs: at least 3 equal bytes are a run; at most 127 bytes in one record.
const MIN_RUN: usize = 3;
const MAX_RUN: usize = 127;
/// Lines per parallel task: enough that a task outweighs its scheduling.
const LINES_PER_TASK: usize = 16;

/// A worker thread's buffers: one line's bytes, reordered and predicted, and a task's finished
/// blocks. Kept from frame to frame, as the threads are. Allocated afresh in every task, they
/// were fresh memory every frame, which the kernel zeroes (in 2 MB pages where mimalloc asks for
/// transparent huge pages, for a task's 98 kB reserve of which it wrote a few kB): a 12-frame
/// LeePerrySmith sequence's encodes took 1.0 ms (median) that way, 0.8 ms this way.
#[derive(Default)]
struct Scratch {
    raw: Vec<u8>,
    reordered: Vec<u8>,
    predicted: Vec<u8>,
    packed: Vec<u8>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// Encode a linear RGB image (`pixels` row-major, y down, `width * height` of them) as an EXR
/// file's bytes. Channels are written as given, NaN and infinities included; the frame has
/// already replaced those by zero. An error only for pixels that are not `width * height`, or
/// a size the format cannot hold.
pub fn encode_rgb_f32(width: u32, height: u32, pixels: &[Vec3]) -> Result<Vec<u8>, String> {
    let (w, h) = (width as usize, height as usize);
    if pixels.len() as u64 != width as u64 * height as u64 {
        return Err(format!("{} pixels for {width} x {height}", pixels.len()));
    }
    if w == 0 || h == 0 || width > i32::MAX as u32 || height > i32::MAX as u32 {
        return Err(format!("an EXR cannot be {width} x {height} pixels"));
    }
    let mut out = header(width, height);
    // Each task's lines as finished blocks (y, size, data) in one buffer, with each block's
    // length: joined in line order, so the file is the same bytes whatever the threads did.
    let tasks: Vec<(Vec<u8>, Vec<usize>)> = pixels
        .par_chunks(w * LINES_PER_TASK)
        .enumerate()
        .map(|(task, rows)| {
            SCRATCH.with_borrow_mut(|s| {
                let line_bytes = w * 12;
                for b in [&mut s.raw, &mut s.reordered, &mut s.predicted] {
                    b.resize(line_bytes, 0);
                }
                s.packed.clear();
                let mut sizes = Vec::with_capacity(LINES_PER_TASK);
                for (i, row) in rows.chunks_exact(w).enumerate() {
                    let y = (task * LINES_PER_TASK + i) as i32;
                    line_bytes_bgr(row, &mut s.raw);
                    let start = s.packed.len();
                    s.packed.extend_from_slice(&y.to_le_bytes());
                    s.packed.extend_from_slice(&[0; 4]); // the size, filled in below
                    reorder_and_predict(&s.raw, &mut s.reordered, &mut s.predicted);
                    let data = s.packed.len();
                    rle_compress(&s.predicted, &mut s.packed);
                    if s.packed.len() - data >= line_bytes {
                        s.packed.truncate(data);
                        s.packed.extend_from_slice(&s.raw);
                    }
                    let size = (s.packed.len() - data) as i32;
                    s.packed[start + 4..start + 8].copy_from_slice(&size.to_le_bytes());
                    sizes.push(s.packed.len() - start);
                }
                (s.packed.clone(), sizes)
            })
        })
        .collect();
    // The offset table: each block's absolute offset in the file.
    let mut offset = (out.len() + 8 * h) as u64;
    out.reserve(8 * h + tasks.iter().map(|(b, _)| b.len()).sum::<usize>());
    for (_, sizes) in &tasks {
        for &s in sizes {
            out.extend_from_slice(&offset.to_le_bytes());
            offset += s as u64;
        }
    }
    for (blocks, _) in &tasks {
        out.extend_from_slice(blocks);
    }
    Ok(out)
}

/// The magic number, the version and the header: the eight attributes every OpenEXR file must
/// have, ended by a null byte.
fn header(width: u32, height: u32) -> Vec<u8> {
    let mut h = Vec::with_capacity(400);
    h.extend_from_slice(&MAGIC);
    h.extend_from_slice(&VERSION);
    let mut chlist = Vec::new();
    for name in [b"B", b"G", b"R"] {
        chlist.extend_from_slice(name);
        chlist.push(0);
        chlist.extend_from_slice(&FLOAT.to_le_bytes());
        chlist.extend_from_slice(&[0, 0, 0, 0]); // pLinear, then three reserved bytes
        chlist.extend_from_slice(&1i32.to_le_bytes()); // x sampling
        chlist.extend_from_slice(&1i32.to_le_bytes()); // y sampling
    }
    chlist.push(0);
    attribute(&mut h, "channels", "chlist", &chlist);
    attribute(&mut h, "compression", "compression", &[RLE_COMPRESSION]);
    let window: Vec<u8> = [0, 0, width as i32 - 1, height as i32 - 1]
        .iter()
        .flat_map(|v: &i32| v.to_le_bytes())
        .collect();
    attribute(&mut h, "dataWindow", "box2i", &window);
    attribute(&mut h, "displayWindow", "box2i", &window);
    attribute(&mut h, "lineOrder", "lineOrder", &[0]); // increasing y
    attribute(&mut h, "pixelAspectRatio", "float", &1.0f32.to_le_bytes());
    let centre: Vec<u8> = [0.0f32, 0.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    attribute(&mut h, "screenWindowCenter", "v2f", &centre);
    attribute(&mut h, "screenWindowWidth", "float", &1.0f32.to_le_bytes());
    h.push(0);
    h
}

fn attribute(out: &mut Vec<u8>, name: &str, kind: &str, value: &[u8]) {
    out.extend_from_slice(name.as_bytes());
    out.push(0);
    out.extend_from_slice(kind.as_bytes());
    out.push(0);
    out.extend_from_slice(&(value.len() as i32).to_le_bytes());
    out.extend_from_slice(value);
}

/// One line's bytes as the file stores them: all of B, then all of G, then all of R.
fn line_bytes_bgr(row: &[Vec3], out: &mut [u8]) {
    let w = row.len();
    let (b, rest) = out.split_at_mut(4 * w);
    let (g, r) = rest.split_at_mut(4 * w);
    for (((p, b), g), r) in row
        .iter()
        .zip(b.chunks_exact_mut(4))
        .zip(g.chunks_exact_mut(4))
        .zip(r.chunks_exact_mut(4))
    {
        b.copy_from_slice(&p.z.to_le_bytes());
        g.copy_from_slice(&p.y.to_le_bytes());
        r.copy_from_slice(&p.x.to_le_bytes());
    }
}

/// RLE's (and ZIP's) preconditioning: the even-indexed bytes, then the odd-indexed ones
/// (`reordered`, scratch; split by [`split_pairs`]), each byte then replaced by its difference
/// from the one before it, offset by 128 (mod 256), in `out` (a plain loop the compiler
/// vectorises).
fn reorder_and_predict(raw: &[u8], reordered: &mut [u8], out: &mut [u8]) {
    let half = raw.len().div_ceil(2);
    let (evens, odds) = reordered.split_at_mut(half);
    let done = split_pairs(raw, evens, odds);
    for ((pair, e), o) in raw[2 * done..]
        .chunks_exact(2)
        .zip(&mut evens[done..])
        .zip(&mut odds[done..])
    {
        *e = pair[0];
        *o = pair[1];
    }
    if raw.len() % 2 == 1 {
        evens[half - 1] = raw[raw.len() - 1];
    }
    if let (Some(first), Some(o)) = (reordered.first(), out.first_mut()) {
        *o = *first;
    }
    // Adding 128 mod 256 flips the top bit.
    let n = reordered.len().min(out.len());
    if n < 2 {
        return;
    }
    for ((o, cur), prev) in out[1..n]
        .iter_mut()
        .zip(&reordered[1..n])
        .zip(&reordered[..n - 1])
    {
        *o = cur.wrapping_sub(*prev) ^ 0x80;
    }
}

/// The first `16 k` byte pairs of `raw` split into `evens` and `odds`, 32 bytes a step with
/// SSE2 (in every x86-64): the low bytes of eight u16 lanes packed, then the high ones. The
/// compiler left the byte-by-byte loop scalar, and it was 60% of the encoder's time. Returns
/// how many pairs it split; the caller does the rest.
#[cfg(target_arch = "x86_64")]
fn split_pairs(raw: &[u8], evens: &mut [u8], odds: &mut [u8]) -> usize {
    use std::arch::x86_64::*;
    let steps = (raw.len() / 32).min(evens.len() / 16).min(odds.len() / 16);
    for k in 0..steps {
        // SAFETY: SSE2 is part of x86-64. Bytes 32 k .. 32 k + 32 of `raw` and 16 k .. 16 k + 16
        // of `evens` and `odds` are in bounds by the choice of `steps`; the loads and stores are
        // unaligned ones.
        unsafe {
            let low = _mm_set1_epi16(0x00ff);
            let a = _mm_loadu_si128(raw.as_ptr().add(32 * k).cast());
            let b = _mm_loadu_si128(raw.as_ptr().add(32 * k + 16).cast());
            let e = _mm_packus_epi16(_mm_and_si128(a, low), _mm_and_si128(b, low));
            let o = _mm_packus_epi16(_mm_srli_epi16(a, 8), _mm_srli_epi16(b, 8));
            _mm_storeu_si128(evens.as_mut_ptr().add(16 * k).cast(), e);
            _mm_storeu_si128(odds.as_mut_ptr().add(16 * k).cast(), o);
        }
    }
    16 * steps
}

#[cfg(not(target_arch = "x86_64"))]
fn split_pairs(_raw: &[u8], _evens: &mut [u8], _odds: &mut [u8]) -> usize {
    0
}

/// Eight bytes from `at` (the caller keeps `at + 8 <= input.len()`).
#[inline]
fn load8(input: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&input[at..at + 8]);
    u64::from_le_bytes(b)
}

/// The index (0 = lowest) of the first zero byte of `x`, or `None`: the classic has-zero-byte
/// test, which flags a zero byte by its top bit, exact for the lowest one (a borrow can flag a
/// higher byte falsely, but only above a true zero byte, and only the lowest flag is read).
#[inline]
fn first_zero_byte(x: u64) -> Option<usize> {
    const LO: u64 = 0x0101_0101_0101_0101;
    const HI: u64 = 0x8080_8080_8080_8080;
    let flags = x.wrapping_sub(LO) & !x & HI;
    (flags != 0).then(|| (flags.trailing_zeros() / 8) as usize)
}

/// How many bytes from `start` (at most `max`, within the input) equal `input[start]`.
fn run_length(input: &[u8], start: usize, max: usize) -> usize {
    let end = input.len().min(start + max);
    let splat = u64::from_le_bytes([input[start]; 8]);
    let mut i = start + 1;
    while i + 8 <= end {
        let diff = load8(input, i) ^ splat;
        if diff != 0 {
            return i + (diff.trailing_zeros() / 8) as usize - start;
        }
        i += 8;
    }
    while i < end && input[i] == input[start] {
        i += 1;
    }
    i - start
}

/// The first position in `from..limit` where three equal bytes begin, or `limit`: where a
/// literal record must end. Eight positions at a time: a position begins a run of three when
/// the bytes one and two after it equal it, i.e. both differences' bytes are zero there.
fn literal_end(input: &[u8], from: usize, limit: usize) -> usize {
    let n = input.len();
    let mut e = from;
    while e < limit && e + 10 <= n {
        let x = load8(input, e);
        let same = (x ^ load8(input, e + 1)) | (x ^ load8(input, e + 2));
        if let Some(k) = first_zero_byte(same) {
            return (e + k).min(limit);
        }
        e += 8;
    }
    while e < limit {
        if e + 2 < n && input[e] == input[e + 1] && input[e] == input[e + 2] {
            return e;
        }
        e += 1;
    }
    limit
}

/// OpenEXR's run-length code, appended to `out`: a run of 3 to 127 equal bytes is a count byte
/// (length - 1) and the byte; other bytes go in literal records of at most 127, a negative count
/// byte (-length) and the bytes. A literal record ends where a run of three begins.
fn rle_compress(input: &[u8], out: &mut Vec<u8>) {
    let n = input.len();
    let mut start = 0;
    while start < n {
        let run = run_length(input, start, MAX_RUN);
        if run >= MIN_RUN {
            out.push((run - 1) as u8);
            out.push(input[start]);
            start += run;
            continue;
        }
        let end = literal_end(input, start + 1, n.min(start + MAX_RUN));
        out.push((-((end - start) as i32)) as u8);
        out.extend_from_slice(&input[start..end]);
        start = end;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the `exr` crate reads from our bytes: (width, height, pixels).
    fn decode(bytes: &[u8]) -> (usize, usize, Vec<Vec3>) {
        use exr::prelude::*;
        let image = read()
            .no_deep_data()
            .largest_resolution_level()
            .rgb_channels(
                |res, _| (res.width(), vec![Vec3::ZERO; res.width() * res.height()]),
                |(w, px), pos, (r, g, b): (f32, f32, f32)| {
                    px[pos.y() * *w + pos.x()] = Vec3::new(r, g, b)
                },
            )
            .first_valid_layer()
            .all_attributes()
            .from_buffered(std::io::Cursor::new(bytes))
            .expect("the exr crate reads the file");
        let size = image.layer_data.size;
        let (_, pixels) = image.layer_data.channel_data.pixels;
        (size.width(), size.height(), pixels)
    }

    fn bits(p: &[Vec3]) -> Vec<[u32; 3]> {
        p.iter()
            .map(|c| [c.x.to_bits(), c.y.to_bits(), c.z.to_bits()])
            .collect()
    }

    /// Pixels of every kind a frame has: a black background (long runs), smooth gradients,
    /// noise that RLE cannot shrink (stored raw), and a few isolated values.
    fn frame_like(w: u32, h: u32, seed: u32) -> Vec<Vec3> {
        (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let hash = (i ^ seed).wrapping_mul(2_654_435_761) >> 8;
                let noise = hash as f32 / 16_777_216.0;
                match (x + y) % 7 {
                    0 | 1 => Vec3::ZERO,
                    2 => Vec3::splat(0.25),
                    3 => Vec3::new(x as f32 / w as f32, y as f32 / h as f32, 0.5),
                    _ => Vec3::new(noise, noise * noise, 1.0 - noise) * 3.0,
                }
            })
            .collect()
    }

    /// The `exr` crate, an independent reader, decodes every pixel bit for bit, at sizes that
    /// exercise the odd cases: one pixel, one line, one column, odd widths (an odd line length
    /// in bytes is impossible with floats, but not a line shorter than a record), more lines
    /// than a task and a partial last task.
    #[test]
    fn the_exr_crate_reads_back_every_pixel_bit_for_bit() {
        for (w, h) in [
            (1, 1),
            (7, 1),
            (1, 9),
            (3, 5),
            (64, 17),
            (517, 33),
            (512, 512),
        ] {
            let px = frame_like(w, h, w * 31 + h);
            let bytes = encode_rgb_f32(w, h, &px).expect("encodes");
            let (dw, dh, back) = decode(&bytes);
            assert_eq!((dw, dh), (w as usize, h as usize));
            assert!(bits(&back) == bits(&px), "{w} x {h}: pixels differ");
        }
    }

    /// Lines RLE cannot shrink are stored raw, and lines of one value shrink to a few records:
    /// both read back exactly. A frame's empty lines are most of the file's saving.
    #[test]
    fn raw_and_run_lines_both_read_back() {
        let (w, h) = (300u32, 4u32);
        let mut px = frame_like(w, h, 7);
        // Line 0: all black (runs); line 1: full-entropy noise (raw).
        for p in &mut px[..w as usize] {
            *p = Vec3::ZERO;
        }
        for (i, p) in px[w as usize..2 * w as usize].iter_mut().enumerate() {
            let hx = |k: u32| {
                f32::from_bits(((i as u32 * 3 + k).wrapping_mul(0x9E37_79B9) >> 9) | 0x3f80_0000)
            };
            *p = Vec3::new(hx(0), hx(1), hx(2));
        }
        let bytes = encode_rgb_f32(w, h, &px).expect("encodes");
        let (_, _, back) = decode(&bytes);
        assert!(bits(&back) == bits(&px));
        // The black line's block is tiny: 3600 bytes in runs of 127 are 29 records of 2 bytes.
        let first_block = header(w, h).len() + 8 * h as usize;
        let size = i32::from_le_bytes(bytes[first_block + 4..first_block + 8].try_into().unwrap());
        assert!(size < 80, "black line's block is {size} bytes");
        // The same pixels encoded again are the same bytes (the lines are joined in order).
        assert!(encode_rgb_f32(w, h, &px).expect("encodes") == bytes);
    }

    /// The run-length code against its definition, decoded here by hand: runs of exactly 2, 3,
    /// 127 and 128 equal bytes, literals longer than a record, an input of one byte.
    #[test]
    fn rle_records_decode_to_the_input() {
        let unrle = |code: &[u8]| {
            let mut out = Vec::new();
            let mut i = 0;
            while i < code.len() {
                let c = code[i] as i8;
                if c >= 0 {
                    out.extend(std::iter::repeat_n(code[i + 1], c as usize + 1));
                    i += 2;
                } else {
                    let n = (-(c as i32)) as usize;
                    assert!(n <= MAX_RUN);
                    out.extend_from_slice(&code[i + 1..i + 1 + n]);
                    i += 1 + n;
                }
            }
            out
        };
        let mut cases: Vec<Vec<u8>> = vec![
            vec![5],
            vec![1, 1],
            vec![2, 2, 2],
            vec![9; 127],
            vec![9; 128],
        ];
        cases.push((0..=255u8).cycle().take(1000).collect());
        cases.push([vec![1, 2, 3], vec![4; 3], vec![5, 6], vec![7; 300], vec![8]].concat());
        for input in cases {
            let mut code = Vec::new();
            rle_compress(&input, &mut code);
            assert_eq!(unrle(&code), input);
        }
        // A run of 127 is one record of two bytes.
        let mut code = Vec::new();
        rle_compress(&[9; 127], &mut code);
        assert_eq!(code, vec![126, 9]);
    }

    /// The word-at-a-time scans (`run_length`, `literal_end`) give the same records as the
    /// code's definition scanned one byte at a time: every record as short or long as the
    /// definition says, not merely a decodable stream. Inputs of every length to 300 with runs
    /// of 1 to 9 planted at random, so that run and literal boundaries fall at every offset of
    /// an 8-byte word.
    #[test]
    fn word_scans_give_the_records_of_the_byte_scan() {
        fn reference(input: &[u8], out: &mut Vec<u8>) {
            let n = input.len();
            let mut start = 0;
            while start < n {
                let run = input[start..n.min(start + MAX_RUN)]
                    .iter()
                    .take_while(|&&b| b == input[start])
                    .count();
                if run >= MIN_RUN {
                    out.extend_from_slice(&[(run - 1) as u8, input[start]]);
                    start += run;
                    continue;
                }
                let mut end = start + 1;
                while end < n
                    && end - start < MAX_RUN
                    && !(end + 2 < n
                        && input[end] == input[end + 1]
                        && input[end] == input[end + 2])
                {
                    end += 1;
                }
                out.push((-((end - start) as i32)) as u8);
                out.extend_from_slice(&input[start..end]);
                start = end;
            }
        }
        let mut state = 0x1234_5678u32;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state
        };
        for len in 0..300 {
            for _ in 0..4 {
                let mut input = Vec::with_capacity(len);
                while input.len() < len {
                    let (b, run) = ((next() % 3) as u8, 1 + next() as usize % 9);
                    input.extend(std::iter::repeat_n(b, run.min(len - input.len())));
                }
                let (mut fast, mut slow) = (Vec::new(), Vec::new());
                rle_compress(&input, &mut fast);
                reference(&input, &mut slow);
                assert_eq!(fast, slow, "{input:?}");
            }
        }
    }
}
