//! The scatter's data laid out for its hot loop, which reads every cached sample of every frame.
//!
//! Per sequence ([`PackedSamples::new`], built once with the resolution): each resolved sample
//! as one 32-byte record holding the three corners of its frame triangle (already looked up),
//! its barycentrics, its triangle and `1 / pdf_uv`, in the cache's point order, with unresolved
//! samples dropped; and a renumbering of the frame mesh's vertices in order of first use by those
//! samples, so the corners of a point's samples sit near each other in memory. A single frame
//! ([`PackedSamples::lazy`]) keeps only a renumbering (a Morton order of the vertices) and decodes
//! each point's records into a small buffer as the scatter reaches it: LeePerrySmith's frame job
//! at K = 128, M = 64 took 83 ms instead of 106 that way (in-process, medians of 9,
//! alternating), the same sums bit for bit.
//!
//! Per frame ([`PackedVertex`]): position, shading normal and vertex irradiance of every vertex
//! side by side in that order (48 bytes, three SIMD registers), so one sample's corner costs one
//! or two cache lines instead of three scattered arrays.

use crate::resolve::{Addressing, Resolution, SampleSet};
use glam::{Vec3, Vec3A};
use rayon::prelude::*;
use skin_core::cache::view::Bary;
use skin_core::cache::{CacheView, PointRecord, Samples};
use skin_core::mesh::Mesh;

/// Whether a sequence of `frames` frames should pack its `samples` ([`PackedSamples::new`], a
/// [`HotSample`] each) given the memory `available` now: more than one frame, and the records
/// within half of it (the rest is for the mapped cache, the resolution, the images and the
/// other jobs of a render node). Otherwise each point's samples are decoded as the scatter
/// reaches them ([`PackedSamples::lazy`]), every frame: the same images bit for bit, a slower
/// scatter, and no 32 bytes a sample (a texels:1024 cache of a head at the defaults holds some
/// 550 M samples, 17.6 GB packed). Where the memory available is unknown, a sequence packs.
pub fn pack_for_sequence(frames: usize, samples: u64, available: Option<u64>) -> bool {
    let bytes = samples.saturating_mul(std::mem::size_of::<HotSample>() as u64);
    frames > 1 && available.is_none_or(|a| bytes <= a / 2)
}

/// One resolved sample as the hot loop reads it.
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Zeroable)]
#[repr(C, align(32))]
pub struct HotSample {
    /// The frame triangle's corners, in [`PackedSamples::order`] numbering.
    pub v: [u32; 3],
    /// The frame triangle.
    pub tri: u32,
    /// Barycentrics of corners 1 and 2 (corner 0 is `1 - b1 - b2`).
    pub b1: f32,
    pub b2: f32,
    pub inv_pdf: f32,
    /// Back hits: [`SampleSet::floor_scale`] (1 for front samples), in what would be padding.
    pub floor_scale: f32,
}

/// Where a sample set's records come from: the resolution's arrays (another tessellation), or
/// the mapped cache itself (the rest topology, whose records are the frame's as they are).
#[derive(Clone, Copy)]
enum Source<'a> {
    Resolved(&'a SampleSet),
    /// The set, and `1 / pdf` by density code ([`Samples::inv_pdf_by_code`]; empty for a
    /// full-precision set).
    Cache(&'a Samples<'a>, &'a [f32]),
}

impl<'a> Source<'a> {
    fn tri(&self) -> &'a [u32] {
        match self {
            Source::Resolved(s) => &s.tri,
            Source::Cache(c, _) => c.tri,
        }
    }

    /// Sample `j`'s barycentrics, `1 / pdf_uv` and floor scale.
    #[inline]
    fn record(&self, j: usize) -> (f32, f32, f32, f32) {
        match self {
            Source::Resolved(s) => (s.bary[j][0], s.bary[j][1], s.inv_pdf[j], s.floor_scale(j)),
            // A quantised set with its table never comes here ([`pack_quantised`] decodes it).
            Source::Cache(c, _) => {
                let (b1, b2) = c.bary(j);
                (b1, b2, 1.0 / c.pdf(j), 1.0)
            }
        }
    }
}

/// A frame vertex as the hot loop reads it (see the module comment).
#[derive(Debug, Clone, Copy)]
pub struct PackedVertex {
    pub p: Vec3A,
    /// The vertex's shading normal (as the mesh stores it; interpolated and renormalised per
    /// sample, as [`Mesh::shading_normal`] does).
    pub n: Vec3A,
    /// Irradiance at the vertex (zero where the frame evaluates every sample exactly).
    pub e: Vec3A,
}

/// Every resolved sample of a cache on one frame layout, packed (see the module comment).
pub struct PackedSamples {
    /// The records ([`PackedSamples::new`]); empty for [`PackedSamples::lazy`], which decodes a
    /// point's samples when the scatter reaches it ([`PackedSamples::point_samples`]).
    pub front: Vec<HotSample>,
    pub back: Vec<HotSample>,
    /// Whether `front` and `back` hold the records.
    pub packed: bool,
    /// Per frame triangle, its corners in packed numbering: a sample's three corners in one
    /// load, where looking up the triangle and then each corner's rank took four dependent ones.
    corners: Vec<[u32; 3]>,
    /// `1 / pdf` by density code of the front and back sets read from the cache itself
    /// ([`Samples::inv_pdf_by_code`], 256 kB each, bit for bit the per-sample decode; empty for
    /// full precision, a set resolved by uv, or an empty set): a sample's `exp2` and division
    /// were a tenth of a single frame job's time.
    inv_pdf: [Vec<f32>; 2],
    /// Per cached point, its samples: `front[front_range[i][0]..front_range[i][1]]` (empty for
    /// [`PackedSamples::lazy`]).
    pub front_range: Vec<[u32; 2]>,
    pub back_range: Vec<[u32; 2]>,
    /// Packed vertex -> frame mesh vertex.
    pub order: Vec<u32>,
}

impl PackedSamples {
    /// Two passes: the vertex renumbering by first use (blocks of points in parallel, joined in
    /// order) touches only the corners; the 32-byte records are then written in parallel, point
    /// by point, in the same order.
    pub fn new(cache: &CacheView, res: &Resolution, mesh: &Mesh) -> PackedSamples {
        Self::build(cache, res, mesh)
    }

    /// No records, and the vertices in Morton order of their positions: for a single frame.
    /// Writing every sample's record costs a fresh 32 bytes a sample (62 MB on LeePerrySmith at
    /// K = 128, M = 64), most of it in page faults, to be read once; decoding each point's
    /// samples into a small reused buffer as the scatter reaches them reads the cache directly. A
    /// sequence packs once and reads the records every frame
    /// ([`crate::FrameSettings::pack_samples`]).
    ///
    /// Why not the sequence's renumbering by first use: finding it walks every sample's corners,
    /// 16 to 33 ms of a LeePerrySmith frame job at K = 512, M = 64 (1.3 ms this way), and the
    /// image alone reads under half of them. A Morton order keeps a point's neighbourhood near
    /// in memory as well for one frame, whatever order the file lists its vertices in: that
    /// job's scatter took a median 61 ms so against 64 (five alternating runs), the same sums
    /// bit for bit.
    pub fn lazy(cache: &CacheView, res: &Resolution, mesh: &Mesh) -> PackedSamples {
        let order = skin_core::spatial::morton_order(&mesh.positions);
        let mut rank = vec![0u32; order.len()];
        for (r, &v) in order.iter().enumerate() {
            rank[v as usize] = r as u32;
        }
        PackedSamples {
            front: Vec::new(),
            back: Vec::new(),
            packed: false,
            corners: ranked_corners(mesh, &rank),
            inv_pdf: inv_pdf_tables(cache, res),
            front_range: Vec::new(),
            back_range: Vec::new(),
            order,
        }
    }

    /// Point `i`'s resolved front (or back) samples: a slice of the records, or, lazy, decoded
    /// into `buf` (cleared first).
    #[inline]
    pub fn point_samples<'s>(
        &'s self,
        cache: &'s CacheView,
        res: &'s Resolution,
        i: usize,
        back: bool,
        buf: &'s mut Vec<HotSample>,
    ) -> &'s [HotSample] {
        if self.packed {
            let ([a, b], set) = if back {
                (self.back_range[i], &self.back)
            } else {
                (self.front_range[i], &self.front)
            };
            return &set[a as usize..b as usize];
        }
        let rec = &cache.points[i];
        let (front_src, back_src) = sources(cache, res, &self.inv_pdf);
        let (src, first, count) = if back {
            (back_src, rec.back_first, rec.back_count)
        } else {
            (front_src, rec.front_first, rec.front_count)
        };
        buf.clear();
        buf.resize(count as usize, bytemuck::Zeroable::zeroed());
        let n = pack(src, &self.corners, first, count, buf);
        buf.truncate(n);
        buf
    }

    fn build(cache: &CacheView, res: &Resolution, mesh: &Mesh) -> PackedSamples {
        let inv_pdf = inv_pdf_tables(cache, res);
        let (front_src, back_src) = sources(cache, res, &inv_pdf);
        let nv = mesh.positions.len();
        // Pass 1: ranges of resolved samples per point, and the renumbering by first use. The
        // points are cut into blocks, each walked in parallel for its own first-use list and
        // ranges from zero; the blocks are then joined in order, a vertex taking its rank from
        // the first block that used it. That is the whole pass's first-use order exactly, and
        // the same at any thread count.
        const BLOCK: usize = 1024;
        let blocks: Vec<BlockUse> = cache
            .points
            .par_chunks(BLOCK)
            .enumerate()
            .map_init(
                || vec![u32::MAX; nv],
                |seen, (b, points)| {
                    // `seen[v] == b`: v is in this block's list already (no clearing between
                    // blocks: each stamps with its own index).
                    let stamp = b as u32;
                    let mut used = Vec::new();
                    let mut walk = |tris: &[u32], first: u32, count: u32, at: &mut u32| {
                        let start = *at;
                        for &tri in &tris[first as usize..(first + count) as usize] {
                            if tri == u32::MAX {
                                continue;
                            }
                            for v in mesh.triangles[tri as usize] {
                                if seen[v as usize] != stamp {
                                    seen[v as usize] = stamp;
                                    used.push(v);
                                }
                            }
                            *at += 1;
                        }
                        [start, *at]
                    };
                    let (mut nf, mut nb) = (0u32, 0u32);
                    let mut fr = Vec::with_capacity(points.len());
                    let mut br = Vec::with_capacity(points.len());
                    for rec in points {
                        fr.push(walk(
                            front_src.tri(),
                            rec.front_first,
                            rec.front_count,
                            &mut nf,
                        ));
                        br.push(walk(
                            back_src.tri(),
                            rec.back_first,
                            rec.back_count,
                            &mut nb,
                        ));
                    }
                    BlockUse { used, fr, br }
                },
            )
            .collect();
        let mut rank = vec![u32::MAX; nv];
        let mut order = Vec::with_capacity(nv);
        let mut number = |v: u32| {
            let r = &mut rank[v as usize];
            if *r == u32::MAX {
                *r = order.len() as u32;
                order.push(v);
            }
        };
        let (mut nf, mut nb) = (0u32, 0u32);
        let mut front_range = Vec::with_capacity(cache.points.len());
        let mut back_range = Vec::with_capacity(cache.points.len());
        for BlockUse { used, fr, br } in blocks {
            used.into_iter().for_each(&mut number);
            front_range.extend(fr.iter().map(|r| [r[0] + nf, r[1] + nf]));
            back_range.extend(br.iter().map(|r| [r[0] + nb, r[1] + nb]));
            nf += fr.last().map_or(0, |r| r[1]);
            nb += br.last().map_or(0, |r| r[1]);
        }
        // Vertices no sample uses still get a slot (the loop never reads them).
        for v in 0..nv as u32 {
            number(v);
        }
        // Pass 2: the records, in parallel, in point order.
        let corners = ranked_corners(mesh, &rank);
        let corners_ref = &corners;
        // The output cut into blocks of points (each block's records are contiguous), filled in
        // parallel.
        // Zeroed memory comes from the allocator untouched (calloc): the parallel fill below is
        // the first write of every page, so page faults are taken on both threads.
        let fill =
            |src: Source, ranges: &[[u32; 2]], total: u32, of: fn(&PointRecord) -> (u32, u32)| {
                let mut out: Vec<HotSample> = bytemuck::zeroed_vec(total as usize);
                const BLOCK: usize = 256;
                let mut slices = Vec::with_capacity(cache.points.len() / BLOCK + 1);
                let mut rest: &mut [HotSample] = &mut out;
                for (b, r) in ranges.chunks(BLOCK).enumerate() {
                    let len = (r[r.len() - 1][1] - r[0][0]) as usize;
                    let (head, tail) = std::mem::take(&mut rest).split_at_mut(len);
                    slices.push((b * BLOCK, head));
                    rest = tail;
                }
                slices.into_par_iter().for_each(|(p0, slice)| {
                    let mut at = 0;
                    for rec in &cache.points[p0..(p0 + BLOCK).min(cache.points.len())] {
                        let (first, count) = of(rec);
                        at += pack(src, corners_ref, first, count, &mut slice[at..]);
                    }
                });
                out
            };
        let (front, back) = rayon::join(
            || {
                fill(front_src, &front_range, nf, |r| {
                    (r.front_first, r.front_count)
                })
            },
            || fill(back_src, &back_range, nb, |r| (r.back_first, r.back_count)),
        );
        debug_assert_eq!((front.len(), back.len()), (nf as usize, nb as usize));
        PackedSamples {
            front,
            back,
            packed: true,
            corners,
            inv_pdf,
            front_range,
            back_range,
            order,
        }
    }

    /// The frame's vertices in packed order, with their irradiance where the frame has it.
    pub fn vertices(&self, mesh: &Mesh, vertex_e: Option<&[Vec3]>) -> Vec<PackedVertex> {
        self.order
            .par_iter()
            .with_min_len(4096)
            .map(|&v| {
                let v = v as usize;
                PackedVertex {
                    p: mesh.positions[v].into(),
                    n: mesh.normals[v].into(),
                    e: vertex_e.map_or(Vec3A::ZERO, |e| e[v].into()),
                }
            })
            .collect()
    }
}

/// One block of points in the renumbering pass ([`PackedSamples::new`]): the vertices its samples
/// use in order of first use, and its points' front and back ranges counted from the block's
/// start.
struct BlockUse {
    used: Vec<u32>,
    fr: Vec<[u32; 2]>,
    br: Vec<[u32; 2]>,
}

/// Where the front and back records come from on this layout (see [`Source`]).
fn sources<'a>(
    cache: &'a CacheView,
    res: &'a Resolution,
    inv_pdf: &'a [Vec<f32>; 2],
) -> (Source<'a>, Source<'a>) {
    match res.addressing {
        Addressing::SameTopology => (
            Source::Cache(&cache.front, &inv_pdf[0]),
            Source::Cache(&cache.back, &inv_pdf[1]),
        ),
        Addressing::ByUv => (Source::Resolved(&res.front), Source::Resolved(&res.back)),
    }
}

/// The tables of [`PackedSamples::inv_pdf`]: built where the records are read from the cache
/// itself, and only for a set that has samples.
fn inv_pdf_tables(cache: &CacheView, res: &Resolution) -> [Vec<f32>; 2] {
    let table = |s: &Samples| {
        if res.addressing == Addressing::SameTopology && !s.is_empty() {
            s.inv_pdf_by_code().unwrap_or_default()
        } else {
            Vec::new()
        }
    };
    [table(&cache.front), table(&cache.back)]
}

/// Every frame triangle's corners in packed numbering (`rank`: frame vertex -> packed vertex).
fn ranked_corners(mesh: &Mesh, rank: &[u32]) -> Vec<[u32; 3]> {
    mesh.triangles
        .par_iter()
        .with_min_len(4096)
        .map(|t| t.map(|v| rank[v as usize]))
        .collect()
}

/// Point records `first..first + count` of a set, resolved ones only, as the hot loop reads
/// them, written into `out` from its start (it has room for every resolved one); returns how
/// many. A plain loop into a slice: as a `filter_map` iterator extended into a vector, each
/// record was moved through stack temporaries on the way, which was most of a single-frame
/// job's decoding.
#[inline]
fn pack(src: Source, corners: &[[u32; 3]], first: u32, count: u32, out: &mut [HotSample]) -> usize {
    let range = first as usize..(first + count) as usize;
    if let Source::Cache(c, by_code) = src {
        if let (Bary::Quantised(q), Some(codes)) = (c.bary, c.pdf_codes()) {
            if !by_code.is_empty() {
                return pack_quantised(
                    &c.tri[range.clone()],
                    &q[range.clone()],
                    &codes[range],
                    by_code,
                    corners,
                    out,
                );
            }
        }
    }
    let tris = &src.tri()[range];
    let mut n = 0;
    for (j, &tri) in (first as usize..).zip(tris) {
        if tri == u32::MAX {
            continue;
        }
        let (b1, b2, inv_pdf, floor_scale) = src.record(j);
        out[n] = HotSample {
            v: corners[tri as usize],
            tri,
            b1,
            b2,
            inv_pdf,
            floor_scale,
        };
        n += 1;
    }
    n
}

/// [`pack`] of a quantised set's own records (the rest topology): every sample resolved (the
/// reader has checked each triangle), so there is nothing to skip, and eight barycentric pairs
/// are decoded at a time in a loop the compiler vectorises. One at a time, their two divisions
/// by 65535 were a latency chain per sample. The same `q / 65535` as [`Samples::bary`], bit for
/// bit.
fn pack_quantised(
    tris: &[u32],
    q: &[[u16; 2]],
    codes: &[u16],
    by_code: &[f32],
    corners: &[[u32; 3]],
    out: &mut [HotSample],
) -> usize {
    const CHUNK: usize = 8;
    let out = &mut out[..tris.len()];
    for (((out, tris), q), codes) in out
        .chunks_mut(CHUNK)
        .zip(tris.chunks(CHUNK))
        .zip(q.chunks(CHUNK))
        .zip(codes.chunks(CHUNK))
    {
        let mut b = [[0.0f32; 2]; CHUNK];
        for (b, q) in b.iter_mut().zip(q) {
            *b = [q[0] as f32 / 65535.0, q[1] as f32 / 65535.0];
        }
        for (((o, &tri), b), &code) in out.iter_mut().zip(tris).zip(&b).zip(codes) {
            *o = HotSample {
                v: corners[tri as usize],
                tri,
                b1: b[0],
                b2: b[1],
                inv_pdf: by_code[code as usize],
                floor_scale: 1.0,
            };
        }
    }
    tris.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One frame never packs; a sequence packs while its records fit in half the memory
    /// available, and when that is unknown. Mutations that fail it: the whole memory as the
    /// budget, or 16 bytes a record.
    #[test]
    fn a_sequence_packs_what_fits_in_half_the_memory() {
        let gb = 1u64 << 30;
        assert!(!pack_for_sequence(1, 1000, Some(64 * gb)));
        assert!(!pack_for_sequence(0, 1000, None));
        assert!(pack_for_sequence(2, 1000, None));
        // 32 bytes a sample: 2^28 samples are 8 GiB.
        let n = 1u64 << 28;
        assert!(pack_for_sequence(24, n, Some(16 * gb)));
        assert!(!pack_for_sequence(24, n, Some(16 * gb - 2)));
        assert!(!pack_for_sequence(24, n, Some(12 * gb)));
        assert!(!pack_for_sequence(24, u64::MAX, Some(u64::MAX)));
    }
}
