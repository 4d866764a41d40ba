//! Encoding [`CacheContents`] into the bytes of a `.skc` file (cache-format.md, "Layout").
//!
//! The sample sections are most of a cache (54 MB for LeePerrySmith at 512/64) and were the
//! serial tail of every pre-pass: each is now encoded in place into the file's buffer in
//! parallel, record by record, and checksummed by parallel CRC-32 chunks combined in order, so
//! that the bytes are the serial encoder's whatever the thread count (test
//! `parallel_encoding_is_the_serial_definition`). On LeePerrySmith the encoding went from
//! 0.27-0.38 s to 0.135-0.155 s at 512/64 and from 0.68-0.71 to 0.23 s at K = 1024 (2 threads,
//! a few runs each on a busy machine), the caches byte-identical.

use super::*;
use crate::SkinError;
use glam::Vec3;
use rayon::prelude::*;
use std::path::PathBuf;

/// Samples per task of the encoder's parallel passes: each is a few microseconds of work.
const ENCODE_CHUNK: usize = 1 << 14;

/// What the pre-pass hands the writer.
#[derive(Debug, Clone)]
pub struct CacheContents {
    pub quantised: bool,
    pub sampler: SamplerKind,
    /// Where the shading points are.
    pub points: PointsKind,
    pub front_probes: u32,
    pub back_rays: u32,
    pub seed: u64,
    pub topology_hash: u64,
    pub layout_hash: u64,
    pub triangle_count: u32,
    pub vertex_count: u32,
    pub mm_per_unit: f32,
    pub attenuation: Vec3,
    pub r_max: f32,
    pub back_cone_deg: f32,
    pub front_enabled: bool,
    pub back_enabled: bool,
    pub point_records: Vec<PointRecord>,
    pub charts: Vec<ChartRecord>,
    /// Chart of every rest triangle (`uv::NO_CHART` for none).
    pub tri_chart: Vec<u32>,
    /// The three corner uvs of every rest triangle: the (u,v) of every sample is read here.
    pub rest_uv: Vec<[f32; 6]>,
    /// The shading point at each corner of every rest triangle (vertex caches; empty for texels).
    pub rest_points: Vec<[u32; 3]>,
    pub front: Vec<Sample>,
    pub back: Vec<Sample>,
    /// The ratio estimator's normalisation, one record per point, or empty for none.
    pub norm: Vec<NormRecord>,
    /// The probes and rays the normalisation's masses were estimated with (0 when `norm` is empty).
    pub norm_front_probes: u32,
    pub norm_back_rays: u32,
}

/// The log2 scale that spans exactly the densities present: (min, step). The least and the
/// greatest are the same in any order, so the parallel pass gives the serial one's bytes.
fn pdf_scale(samples: &SampleParts) -> (f32, f32) {
    let (lmin, lmax) = samples
        .pieces()
        .map(|(_, piece)| {
            piece
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), s| {
                    let l = s.pdf_uv.log2();
                    (lo.min(l), hi.max(l))
                })
        })
        .reduce(
            || (f32::INFINITY, f32::NEG_INFINITY),
            |a, b| (a.0.min(b.0), a.1.max(b.1)),
        );
    if !lmin.is_finite() {
        return (0.0, 1e-9);
    }
    (lmin, ((lmax - lmin) / 65535.0).max(1e-9))
}

/// A sample set in its order as runs of slices, wherever they were made: the contents' own
/// vector as one run ([`CacheContents::encode`]), or each point's run where the pre-pass made it
/// ([`CacheContents::encode_samples`]), so that no vector need hold the whole set while it is
/// encoded: on LeePerrySmith at K = 1024 the pre-pass's peak memory fell from 557 to 317 MB
/// with the bytes the same.
pub struct SampleParts<'a> {
    runs: Vec<&'a [Sample]>,
    /// `starts[i]`: the index in the set of `runs[i]`'s first sample; then the set's length.
    starts: Vec<usize>,
}

impl<'a> SampleParts<'a> {
    /// The runs, in order (empty ones allowed).
    pub fn new(runs: Vec<&'a [Sample]>) -> SampleParts<'a> {
        let mut starts = Vec::with_capacity(runs.len() + 1);
        let mut at = 0;
        for r in &runs {
            starts.push(at);
            at += r.len();
        }
        starts.push(at);
        SampleParts { runs, starts }
    }

    /// The whole set as one run.
    pub fn one(samples: &'a [Sample]) -> SampleParts<'a> {
        SampleParts::new(vec![samples])
    }

    pub fn len(&self) -> usize {
        self.starts.last().copied().unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Pieces of at most [`ENCODE_CHUNK`] samples, each with its first sample's index, for the
    /// parallel passes.
    fn pieces(&self) -> impl ParallelIterator<Item = (usize, &'a [Sample])> + '_ {
        self.runs
            .par_iter()
            .zip(self.starts.par_iter())
            .flat_map_iter(|(run, &start)| {
                run.chunks(ENCODE_CHUNK)
                    .enumerate()
                    .map(move |(k, piece)| (start + k * ENCODE_CHUNK, piece))
            })
    }

    /// The index of the first sample where `bad` holds, as a serial scan finds it.
    fn first_bad(&self, bad: impl Fn(&Sample) -> bool + Sync) -> Option<usize> {
        self.pieces()
            .find_map_first(|(start, piece)| piece.iter().position(&bad).map(|i| start + i))
    }

    /// Sample `i`.
    fn get(&self, i: usize) -> &'a Sample {
        let k = self.starts.partition_point(|&s| s <= i) - 1;
        &self.runs[k][i - self.starts[k]]
    }

    /// `f` of every sample of `range` (within the set), in order.
    fn each_in(&self, range: std::ops::Range<usize>, mut f: impl FnMut(&Sample)) {
        // The last run starting at or before the range's: empty runs start where the next does.
        let mut k = self
            .starts
            .partition_point(|&s| s <= range.start)
            .saturating_sub(1);
        let mut i = range.start;
        while i < range.end {
            let (run, first) = (self.runs[k], self.starts[k]);
            let to = (range.end - first).min(run.len());
            run[i - first..to].iter().for_each(&mut f);
            i = first + to;
            k += 1;
        }
    }
}

/// A section's content: bytes to copy, or one record per sample encoded in place.
enum Content<'a> {
    Bytes(&'a [u8]),
    Tri(&'a SampleParts<'a>),
    Bary(&'a SampleParts<'a>, bool),
    Pdf(&'a SampleParts<'a>, Option<(f32, f32)>),
}

impl Content<'_> {
    /// Its length in bytes.
    fn len(&self) -> usize {
        match self {
            Content::Bytes(b) => b.len(),
            Content::Tri(s) => 4 * s.len(),
            Content::Bary(s, quantised) => (if *quantised { 4 } else { 8 }) * s.len(),
            Content::Pdf(s, scale) => (if scale.is_some() { 2 } else { 4 }) * s.len(),
        }
    }

    /// Write it into `out` (exactly [`Self::len`] bytes) and return its CRC-32: in parallel,
    /// chunk by chunk, each record encoded on its own and the chunks' CRCs combined in order,
    /// so the bytes and the checksum are the serial encoder's.
    fn write(&self, out: &mut [u8]) -> u32 {
        match *self {
            Content::Bytes(b) => out.copy_from_slice(b),
            Content::Tri(s) => records(out, s, |s| s.tri.to_ne_bytes()),
            Content::Bary(s, true) => {
                records::<4>(out, s, |s| bytemuck::cast(quantise_bary(s.b1, s.b2)))
            }
            Content::Bary(s, false) => records::<8>(out, s, |s| bytemuck::cast([s.b1, s.b2])),
            Content::Pdf(s, Some((lmin, step))) => records(out, s, |s| {
                let q = ((s.pdf_uv.log2() - lmin) / step)
                    .round()
                    .clamp(0.0, 65535.0) as u16;
                q.to_ne_bytes()
            }),
            Content::Pdf(s, None) => records(out, s, |s| s.pdf_uv.to_ne_bytes()),
        }
        super::crc32(out)
    }
}

/// One `N`-byte record per sample, `record(sample)`, into `out` in sample order.
fn records<const N: usize>(
    out: &mut [u8],
    samples: &SampleParts,
    record: impl Fn(&Sample) -> [u8; N] + Sync,
) {
    out.par_chunks_mut(ENCODE_CHUNK * N)
        .enumerate()
        .for_each(|(k, bytes)| {
            let (first, count) = (k * ENCODE_CHUNK, bytes.len() / N);
            let mut at = bytes.chunks_exact_mut(N);
            samples.each_in(first..first + count, |s| {
                if let Some(b) = at.next() {
                    b.copy_from_slice(&record(s));
                }
            });
        });
}

impl CacheContents {
    /// Serialise to the bytes of a `.skc` file.
    pub fn encode(&self) -> Result<Vec<u8>, SkinError> {
        self.encode_samples(
            &SampleParts::one(&self.front),
            &SampleParts::one(&self.back),
        )
    }

    /// [`Self::encode`] with the sample sets given as runs ([`SampleParts`]) in place of the
    /// contents' own `front` and `back`, which are not read (leave them empty): the same bytes
    /// as encoding the runs' concatenation.
    pub fn encode_samples(
        &self,
        front: &SampleParts,
        back: &SampleParts,
    ) -> Result<Vec<u8>, SkinError> {
        let total = front.len().max(back.len());
        if total > u32::MAX as usize {
            return Err(SkinError::Cache {
                path: PathBuf::new(),
                message: "more than 2^32 samples; split the character or lower --front/--back"
                    .into(),
            });
        }
        let bad_density = |s: &Sample| !(s.pdf_uv.is_finite() && s.pdf_uv > 0.0);
        let bad = front
            .first_bad(bad_density)
            .map(|i| front.get(i))
            .or_else(|| back.first_bad(bad_density).map(|i| back.get(i)));
        if let Some(bad) = bad {
            return Err(SkinError::Cache {
                path: PathBuf::new(),
                message: format!(
                    "a sample has density {}: a pre-pass bug, please report it",
                    bad.pdf_uv
                ),
            });
        }
        if !self.norm.is_empty() && self.norm.len() != self.point_records.len() {
            return Err(SkinError::Cache {
                path: PathBuf::new(),
                message: format!(
                    "{} normalisation records for {} points: a pre-pass bug, please report it",
                    self.norm.len(),
                    self.point_records.len()
                ),
            });
        }
        if let Some(bad) = self
            .norm
            .iter()
            .flat_map(|r| r.front.iter().chain(&r.back))
            .find(|v| !(v.is_finite() && **v >= 0.0))
        {
            return Err(SkinError::Cache {
                path: PathBuf::new(),
                message: format!(
                    "a normalisation factor is {bad}: a pre-pass bug, please report it"
                ),
            });
        }
        let fscale = pdf_scale(front);
        let bscale = pdf_scale(back);
        let q = self.quantised;
        let mut sections: Vec<([u8; 4], u32, Content)> = vec![
            (
                TAG_POINTS,
                std::mem::size_of::<PointRecord>() as u32,
                Content::Bytes(bytemuck::cast_slice(&self.point_records)),
            ),
            (
                TAG_CHARTS,
                std::mem::size_of::<ChartRecord>() as u32,
                Content::Bytes(bytemuck::cast_slice(&self.charts)),
            ),
            (
                TAG_TRI_CHART,
                4,
                Content::Bytes(bytemuck::cast_slice(&self.tri_chart)),
            ),
            (
                TAG_REST_UV,
                24,
                Content::Bytes(bytemuck::cast_slice(&self.rest_uv)),
            ),
            (
                TAG_REST_POINTS,
                12,
                Content::Bytes(bytemuck::cast_slice(&self.rest_points)),
            ),
        ];
        // A sample set's three sections: triangles, barycentrics, densities.
        let set = |[t, b, p]: [[u8; 4]; 3], samples, scale| {
            [
                (t, 4, Content::Tri(samples)),
                (b, if q { 4 } else { 8 }, Content::Bary(samples, q)),
                (
                    p,
                    if q { 2 } else { 4 },
                    Content::Pdf(samples, q.then_some(scale)),
                ),
            ]
        };
        let front_tags = [TAG_FRONT_TRI, TAG_FRONT_BARY, TAG_FRONT_PDF];
        sections.extend(set(front_tags, front, fscale));
        let back_tags = [TAG_BACK_TRI, TAG_BACK_BARY, TAG_BACK_PDF];
        sections.extend(set(back_tags, back, bscale));
        let normalised =
            !self.norm.is_empty() && (self.norm_front_probes > 0 || self.norm_back_rays > 0);
        if normalised {
            sections.push((
                TAG_NORM,
                std::mem::size_of::<NormRecord>() as u32,
                Content::Bytes(bytemuck::cast_slice(&self.norm)),
            ));
        }
        let table_size = sections.len() * std::mem::size_of::<SectionEntry>();
        let mut offset = (HEADER_SIZE + table_size).div_ceil(SECTION_ALIGN) * SECTION_ALIGN;
        // Every section written in place into the file's bytes (zero padding between them), its
        // CRC taken as it is written.
        let starts: Vec<usize> = sections
            .iter()
            .map(|(_, _, content)| {
                let at = offset;
                offset += content.len().div_ceil(SECTION_ALIGN) * SECTION_ALIGN;
                at
            })
            .collect();
        let mut out = vec![0u8; offset];
        let mut crcs = Vec::with_capacity(sections.len());
        {
            let mut rest = &mut out[..];
            let mut at = 0;
            for ((_, _, content), &start) in sections.iter().zip(&starts) {
                let (_, tail) = std::mem::take(&mut rest).split_at_mut(start - at);
                let (bytes, tail) = tail.split_at_mut(content.len());
                crcs.push(content.write(bytes));
                at = start + content.len();
                rest = tail;
            }
        }
        let entries: Vec<SectionEntry> = sections
            .iter()
            .zip(&starts)
            .zip(&crcs)
            .map(
                |(((tag, record_size, content), &start), &crc32)| SectionEntry {
                    tag: *tag,
                    record_size: *record_size,
                    offset: start as u64,
                    length: content.len() as u64,
                    crc32,
                    reserved: 0,
                },
            )
            .collect();
        let mut flags = 0;
        if self.quantised {
            flags |= FLAG_QUANTISED;
        }
        if self.front_enabled {
            flags |= FLAG_FRONT;
        }
        if self.back_enabled {
            flags |= FLAG_BACK;
        }
        let (points_kind, texel_res) = self.points.to_header();
        let mut header = Header {
            magic: MAGIC,
            version: VERSION,
            endian: ENDIAN_MARK,
            header_size: HEADER_SIZE as u32,
            flags,
            sampler: self.sampler as u32,
            points_kind,
            texel_res,
            front_probes: self.front_probes,
            back_rays: self.back_rays,
            section_count: sections.len() as u32,
            seed: self.seed,
            topology_hash: self.topology_hash,
            layout_hash: self.layout_hash,
            front_sample_count: front.len() as u64,
            back_sample_count: back.len() as u64,
            point_count: self.point_records.len() as u32,
            chart_count: self.charts.len() as u32,
            triangle_count: self.triangle_count,
            vertex_count: self.vertex_count,
            mm_per_unit: self.mm_per_unit,
            attenuation: self.attenuation.into(),
            r_max: self.r_max,
            back_cone_deg: self.back_cone_deg,
            front_pdf_log2_min: fscale.0,
            front_pdf_log2_step: fscale.1,
            back_pdf_log2_min: bscale.0,
            back_pdf_log2_step: bscale.1,
            header_crc: 0,
            norm_front_probes: if normalised {
                self.norm_front_probes
            } else {
                0
            },
            norm_back_rays: if normalised { self.norm_back_rays } else { 0 },
            reserved: 0,
        };
        header.header_crc = crc32fast::hash(bytemuck::bytes_of(&header));
        let head = bytemuck::bytes_of(&header);
        let table: &[u8] = bytemuck::cast_slice(&entries);
        out[..head.len()].copy_from_slice(head);
        out[head.len()..head.len() + table.len()].copy_from_slice(table);
        Ok(out)
    }
}
