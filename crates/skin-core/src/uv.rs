//! The UV layout: charts, their overlaps, and the fingerprint that ties a cache to a layout.
//!
//! The cache addresses sample points by (u,v) (paper 4.3, 4.4), so everything that can make a uv
//! ambiguous or unaddressable is found here, once, from the mesh the pre-pass traces:
//! - zero-UV-area triangles cannot be addressed by uv at all (their hits are rejected);
//! - flipped UV triangles and mirrored halves of a face give two surface points the same uv.
//!
//! A *chart* is a connected set of skin triangles that share UV edges (both end points equal in
//! position and uv) and have the same UV orientation. Splitting on orientation separates the two
//! halves of a mirrored face, which meet along the mirror line with identical uvs, and isolates
//! flipped triangles. Each cached sample carries its chart, and the frame pass looks a uv up only
//! among that chart's triangles, so a uv never resolves to the wrong half of a face.
//!
//! Chart numbering is deterministic (charts in order of their first triangle), and the cache
//! stores the triangle-to-chart table, so a frame mesh with the rest pose's triangles never
//! recomputes it.
//!
//! A frame mesh with other triangles (re-tessellated, subdivided, renumbered) is matched chart by
//! chart ([`match_charts`]): each of its charts must be one of the cache's, with the same UV
//! orientation, UV box, UV area and UV centroid within [`MATCH_TOLERANCE`] of the layout's
//! extent; charts whose UVs are identical (stacked islands) are told apart by their 3-D
//! centroids. Anything else is refused, naming what differs and which chart.

use crate::mesh::Mesh;
use glam::{Vec2, Vec3};
use std::collections::HashMap;

/// Chart index of a triangle that has none: not skin, or zero UV area.
pub const NO_CHART: u32 = u32::MAX;

pub const CHART_FLIPPED: u32 = 1;
pub const CHART_OVERLAPS_OTHER: u32 = 2;
pub const CHART_SELF_OVERLAP: u32 = 4;

/// Zero-UV-area test: |uv area| below this fraction of the squared UV edge lengths.
const DEGENERATE_UV: f32 = 1e-7;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chart {
    pub uv_min: Vec2,
    pub uv_max: Vec2,
    pub flags: u32,
    pub triangle_count: u32,
    /// UV area covered (sum of the triangles' |signed UV area|).
    pub uv_area: f32,
    /// Area-weighted UV centroid.
    pub uv_centroid: Vec2,
    /// UV-area-weighted 3-D centroid (of the mesh the layout was analysed on).
    pub centroid: Vec3,
    /// The chart's lowest triangle index (names it in messages).
    pub first_triangle: u32,
}

/// Relative tolerance of chart matching, as a fraction of the layout's UV extent (boxes and
/// centroids) or of the chart's UV area (areas). A re-tessellation whose new vertices take
/// interpolated uvs reproduces them to float rounding (1e-7); moving a chart by a texel of a
/// 4k map (2.4e-4) is a different layout.
pub const MATCH_TOLERANCE: f32 = 1e-4;

#[derive(Debug, Clone, Default, PartialEq)]
pub struct LayoutStats {
    pub skin_triangles: u32,
    pub zero_area_triangles: u32,
    pub flipped_triangles: u32,
    pub charts: u32,
    pub flipped_charts: u32,
    pub overlapping_charts: u32,
    /// Texel centres (of the overlap grid) covered by more than one chart, or folded within one.
    pub overlap_texels: u32,
    pub covered_texels: u32,
}

#[derive(Debug, Clone)]
pub struct UvLayout {
    /// Chart per triangle, [`NO_CHART`] for non-skin and zero-area triangles.
    pub tri_chart: Vec<u32>,
    pub charts: Vec<Chart>,
    /// [`topology_hash`] of the mesh.
    pub topology_hash: u64,
    pub stats: LayoutStats,
}

/// FNV-1a, 64 bit: a stable, documented hash for the file format (std's hasher may change).
pub struct Fnv64(pub u64);

impl Fnv64 {
    pub const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    pub fn new() -> Self {
        Fnv64(Self::OFFSET)
    }
    pub fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    pub fn write_u32(&mut self, v: u32) {
        self.write(&v.to_le_bytes());
    }
}

impl Default for Fnv64 {
    fn default() -> Self {
        Self::new()
    }
}

/// The topology hash (cache-format.md): FNV-1a 64 over the vertex count and the triangle count,
/// then for each triangle its three vertex indices, its skin flag and (skin triangles) the f32
/// bits of its three corner uvs. Positions and normals do not enter it: every pose of a character
/// shares its rest pose's hash. A frame mesh with the cache's hash has the rest pose's very
/// triangles, so samples address it by (triangle, barycentrics) with no lookup.
pub fn topology_hash(mesh: &Mesh) -> u64 {
    let mut h = Fnv64::new();
    h.write_u32(mesh.positions.len() as u32);
    h.write_u32(mesh.triangles.len() as u32);
    for t in 0..mesh.triangles.len() {
        for i in mesh.triangles[t] {
            h.write_u32(i);
        }
        let skin = mesh.is_skin_triangle(t);
        h.write_u32(skin as u32);
        if skin {
            for uv in mesh.triangle_uvs(t) {
                h.write_u32(uv.x.to_bits());
                h.write_u32(uv.y.to_bits());
            }
        }
    }
    h.0
}

/// FNV-1a 64 of the chart table: the count, then each chart's flags and UV box (f32 bits).
pub fn layout_hash(charts: &[Chart]) -> u64 {
    let mut h = Fnv64::new();
    h.write_u32(charts.len() as u32);
    for c in charts {
        h.write_u32(c.flags & CHART_FLIPPED);
        for v in [c.uv_min.x, c.uv_min.y, c.uv_max.x, c.uv_max.y] {
            h.write_u32(v.to_bits());
        }
    }
    h.0
}

/// What a chart of another mesh is compared by (a cache's chart records give the same).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChartSignature {
    pub uv_min: Vec2,
    pub uv_max: Vec2,
    pub flipped: bool,
    pub uv_area: f32,
    pub uv_centroid: Vec2,
    pub centroid: Vec3,
}

impl From<&Chart> for ChartSignature {
    fn from(c: &Chart) -> Self {
        ChartSignature {
            uv_min: c.uv_min,
            uv_max: c.uv_max,
            flipped: c.flags & CHART_FLIPPED != 0,
            uv_area: c.uv_area,
            uv_centroid: c.uv_centroid,
            centroid: c.centroid,
        }
    }
}

/// Map every chart of a frame mesh's layout to the cache chart it is (`frame chart -> cache
/// chart`), or say what differs: the chart counts, or the first chart of either side that has no
/// counterpart (its index, UV box, area and orientation, and the nearest candidate).
pub fn match_charts(cache: &[ChartSignature], frame: &UvLayout) -> Result<Vec<u32>, String> {
    let describe = |s: &ChartSignature| {
        format!(
            "uv box ({:.5}, {:.5})-({:.5}, {:.5}), uv area {:.6}{}",
            s.uv_min.x,
            s.uv_min.y,
            s.uv_max.x,
            s.uv_max.y,
            s.uv_area,
            if s.flipped { ", mirrored" } else { "" }
        )
    };
    let mut lo = Vec2::splat(f32::INFINITY);
    let mut hi = Vec2::splat(f32::NEG_INFINITY);
    for c in cache {
        lo = lo.min(c.uv_min);
        hi = hi.max(c.uv_max);
    }
    let extent = (hi - lo).max_element().max(1e-6);
    let tol = MATCH_TOLERANCE * extent;
    // How far apart two charts are, in units of the tolerance; None when they cannot match.
    let distance = |a: &ChartSignature, b: &ChartSignature| -> Option<f32> {
        if a.flipped != b.flipped {
            return None;
        }
        let box_d = (a.uv_min - b.uv_min)
            .abs()
            .max_element()
            .max((a.uv_max - b.uv_max).abs().max_element());
        let cen_d = (a.uv_centroid - b.uv_centroid).abs().max_element();
        let area_d = (a.uv_area - b.uv_area).abs()
            / (MATCH_TOLERANCE * a.uv_area.max(b.uv_area) + tol * tol);
        let d = (box_d / tol).max(cen_d / tol).max(area_d);
        (d <= 1.0).then_some(d)
    };
    let frame_sig: Vec<ChartSignature> = frame.charts.iter().map(ChartSignature::from).collect();
    // Candidate pairs, best first; identical UVs (distance ties) broken by 3-D centroid.
    let mut pairs: Vec<(f32, f32, usize, usize)> = Vec::new();
    for (fi, f) in frame_sig.iter().enumerate() {
        for (ci, c) in cache.iter().enumerate() {
            if let Some(d) = distance(f, c) {
                pairs.push((d, f.centroid.distance(c.centroid), fi, ci));
            }
        }
    }
    pairs.sort_by(|a, b| {
        a.0.total_cmp(&b.0)
            .then(a.1.total_cmp(&b.1))
            .then(a.2.cmp(&b.2))
            .then(a.3.cmp(&b.3))
    });
    // A near-tie in UV between candidates of one frame chart is decided by 3-D distance.
    let mut map = vec![u32::MAX; frame_sig.len()];
    let mut taken = vec![false; cache.len()];
    let mut groups: Vec<Vec<(f32, f32, usize, usize)>> = Vec::new();
    for p in pairs {
        match groups.last_mut() {
            Some(g) if (p.0 - g[0].0).abs() < 1e-3 => g.push(p),
            _ => groups.push(vec![p]),
        }
    }
    for mut g in groups {
        g.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.2.cmp(&b.2)).then(a.3.cmp(&b.3)));
        for (_, _, fi, ci) in g {
            if map[fi] == u32::MAX && !taken[ci] {
                map[fi] = ci as u32;
                taken[ci] = true;
            }
        }
    }
    if let Some(fi) = map.iter().position(|&m| m == u32::MAX) {
        let f = &frame_sig[fi];
        let nearest = cache
            .iter()
            .enumerate()
            .filter(|(_, c)| c.flipped == f.flipped)
            .min_by(|a, b| {
                let da = (a.1.uv_centroid - f.uv_centroid).length();
                let db = (b.1.uv_centroid - f.uv_centroid).length();
                da.total_cmp(&db)
            });
        let count = if frame_sig.len() != cache.len() {
            format!(
                "the mesh has {} UV charts, the cache {}; ",
                frame_sig.len(),
                cache.len()
            )
        } else {
            String::new()
        };
        return Err(format!(
            "{count}chart {fi} of the mesh (first triangle {}, {}) matches no chart of the cache{}",
            frame.charts[fi].first_triangle,
            describe(f),
            nearest.map_or(String::new(), |(ci, c)| format!(
                "; the nearest is cache chart {ci} ({})",
                describe(c)
            ))
        ));
    }
    if let Some(ci) = taken.iter().position(|&t| !t) {
        return Err(format!(
            "the mesh has {} UV charts, the cache {}; cache chart {ci} ({}) is missing from the mesh",
            frame_sig.len(),
            cache.len(),
            describe(&cache[ci])
        ));
    }
    Ok(map)
}

/// Whether triangle `t`'s UV triangle has (numerically) no area.
pub fn is_degenerate_uv(mesh: &Mesh, t: usize) -> bool {
    let [a, b, c] = mesh.triangle_uvs(t);
    let area2 = (b - a).perp_dot(c - a).abs();
    let scale = (b - a).length_squared() + (c - a).length_squared() + (c - b).length_squared();
    area2.is_nan() || area2 <= DEGENERATE_UV * scale || scale == 0.0
}

struct UnionFind(Vec<u32>);

impl UnionFind {
    fn find(&mut self, mut x: u32) -> u32 {
        while self.0[x as usize] != x {
            let p = self.0[x as usize];
            self.0[x as usize] = self.0[p as usize];
            x = p;
        }
        x
    }
    fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        // The smaller index becomes the root: keeps numbering independent of union order.
        if ra < rb {
            self.0[rb as usize] = ra;
        } else if rb < ra {
            self.0[ra as usize] = rb;
        }
    }
}

impl UvLayout {
    /// The charts only (no overlap raster): what matching a frame mesh to a cache needs.
    pub fn charts_only(mesh: &Mesh) -> UvLayout {
        UvLayout::analyse_with(mesh, None)
    }

    /// Analyse the mesh's layout: charts, flags, topology hash, and overlaps on a
    /// `grid x grid` raster of the layout's bounding box.
    pub fn analyse(mesh: &Mesh, grid: u32) -> UvLayout {
        UvLayout::analyse_with(mesh, Some(grid))
    }

    fn analyse_with(mesh: &Mesh, grid: Option<u32>) -> UvLayout {
        let nt = mesh.triangles.len();
        let mut stats = LayoutStats::default();
        // Canonical vertex ids: welded by exact position and uv.
        let mut weld: HashMap<[u32; 5], u32> = HashMap::with_capacity(mesh.positions.len());
        let canon: Vec<u32> = (0..mesh.positions.len())
            .map(|v| {
                let p = mesh.positions[v];
                let uv = mesh.uvs[v];
                let key = [
                    p.x.to_bits(),
                    p.y.to_bits(),
                    p.z.to_bits(),
                    uv.x.to_bits(),
                    uv.y.to_bits(),
                ];
                let n = weld.len() as u32;
                *weld.entry(key).or_insert(n)
            })
            .collect();
        let mut usable = vec![false; nt];
        let mut orient = vec![false; nt];
        for t in 0..nt {
            if !mesh.is_skin_triangle(t) {
                continue;
            }
            stats.skin_triangles += 1;
            if is_degenerate_uv(mesh, t) {
                stats.zero_area_triangles += 1;
                continue;
            }
            usable[t] = true;
            orient[t] = mesh.triangle_uv_area(t) < 0.0;
            stats.flipped_triangles += orient[t] as u32;
        }
        let mut uf = UnionFind((0..nt as u32).collect());
        let mut edges: HashMap<(u32, u32), u32> = HashMap::with_capacity(nt * 2);
        for t in 0..nt {
            if !usable[t] {
                continue;
            }
            let c = mesh.triangles[t].map(|v| canon[v as usize]);
            for k in 0..3 {
                let (a, b) = (c[k], c[(k + 1) % 3]);
                let key = (a.min(b), a.max(b));
                match edges.get(&key) {
                    Some(&other) if orient[other as usize] == orient[t] => {
                        uf.union(other, t as u32)
                    }
                    Some(_) => {}
                    None => {
                        edges.insert(key, t as u32);
                    }
                }
            }
        }
        let mut root_chart: HashMap<u32, u32> = HashMap::new();
        let mut tri_chart = vec![NO_CHART; nt];
        let mut charts: Vec<Chart> = Vec::new();
        let mut sums: Vec<(f64, glam::DVec2, glam::DVec3)> = Vec::new();
        for t in 0..nt {
            if !usable[t] {
                continue;
            }
            let r = uf.find(t as u32);
            let next = charts.len() as u32;
            let c = *root_chart.entry(r).or_insert_with(|| {
                charts.push(Chart {
                    uv_min: Vec2::splat(f32::INFINITY),
                    uv_max: Vec2::splat(f32::NEG_INFINITY),
                    flags: if orient[t] { CHART_FLIPPED } else { 0 },
                    triangle_count: 0,
                    uv_area: 0.0,
                    uv_centroid: Vec2::ZERO,
                    centroid: Vec3::ZERO,
                    first_triangle: t as u32,
                });
                sums.push(Default::default());
                next
            });
            tri_chart[t] = c;
            let ch = &mut charts[c as usize];
            let uvs = mesh.triangle_uvs(t);
            for uv in uvs {
                ch.uv_min = ch.uv_min.min(uv);
                ch.uv_max = ch.uv_max.max(uv);
            }
            ch.triangle_count += 1;
            // Sums in f64: a chart of 50k triangles summed in f32 is off by 3e-4, more than the
            // matching tolerance.
            let [u0, u1, u2] = uvs.map(|v| v.as_dvec2());
            let area = 0.5 * (u1 - u0).perp_dot(u2 - u0).abs();
            let acc = &mut sums[c as usize];
            acc.0 += area;
            acc.1 += (u0 + u1 + u2) * (area / 3.0);
            let [p0, p1, p2] = mesh.triangle_positions(t).map(|v| v.as_dvec3());
            acc.2 += (p0 + p1 + p2) * (area / 3.0);
        }
        for (ch, (area, uvc, pc)) in charts.iter_mut().zip(sums) {
            ch.uv_area = area as f32;
            if area > 0.0 {
                ch.uv_centroid = (uvc / area).as_vec2();
                ch.centroid = (pc / area).as_vec3();
            }
        }
        stats.charts = charts.len() as u32;
        stats.flipped_charts = charts
            .iter()
            .filter(|c| c.flags & CHART_FLIPPED != 0)
            .count() as u32;
        let mut layout = UvLayout {
            tri_chart,
            charts,
            topology_hash: topology_hash(mesh),
            stats,
        };
        if let Some(grid) = grid {
            layout.find_overlaps(mesh, grid.max(1));
        }
        layout
    }

    /// Rasterise every chart's triangles at texel centres; a centre covered by two charts marks both
    /// as overlapping, one covered twice by the same chart (strictly inside both triangles) marks a
    /// fold. Overlaps smaller than a texel can go unseen: they are harmless to the frame pass,
    /// which disambiguates every lookup by chart, and this pass only reports them.
    fn find_overlaps(&mut self, mesh: &Mesh, grid: u32) {
        let Some((lo, hi)) = self.bounds() else {
            return;
        };
        let size = (hi - lo).max(Vec2::splat(1e-12));
        let g = grid as usize;
        // Per texel: chart + 1 of its first cover (0 = none), and the triangle that covered it.
        let mut owner = vec![(0u32, 0u32); g * g];
        let mut flags = vec![0u32; self.charts.len()];
        for t in 0..mesh.triangles.len() {
            let c = self.tri_chart[t];
            if c == NO_CHART {
                continue;
            }
            for_each_texel_in_triangle(mesh.triangle_uvs(t), lo, size, grid, |ix, iy, bary| {
                let cell = &mut owner[iy * g + ix];
                if cell.0 == 0 {
                    *cell = (c + 1, t as u32);
                    self.stats.covered_texels += 1;
                } else if cell.0 != c + 1 {
                    flags[c as usize] |= CHART_OVERLAPS_OTHER;
                    flags[(cell.0 - 1) as usize] |= CHART_OVERLAPS_OTHER;
                    self.stats.overlap_texels += 1;
                } else if cell.1 != t as u32 && bary.min_element() > 1e-3 {
                    flags[c as usize] |= CHART_SELF_OVERLAP;
                    self.stats.overlap_texels += 1;
                }
            });
        }
        for (ch, f) in self.charts.iter_mut().zip(flags) {
            ch.flags |= f;
        }
        self.stats.overlapping_charts = self
            .charts
            .iter()
            .filter(|c| c.flags & CHART_OVERLAPS_OTHER != 0)
            .count() as u32;
    }

    /// Bounding box of all charts, or None when there are none.
    pub fn bounds(&self) -> Option<(Vec2, Vec2)> {
        let lo = self
            .charts
            .iter()
            .fold(Vec2::splat(f32::INFINITY), |a, c| a.min(c.uv_min));
        let hi = self
            .charts
            .iter()
            .fold(Vec2::splat(f32::NEG_INFINITY), |a, c| a.max(c.uv_max));
        (lo.is_finite() && hi.is_finite()).then_some((lo, hi))
    }
}

/// Barycentrics of `p` in the 2-D triangle `uv` (None where it is degenerate).
pub fn barycentric_2d(uv: [Vec2; 3], p: Vec2) -> Option<Vec3> {
    let [a, b, c] = uv;
    let det = (b - a).perp_dot(c - a);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let l1 = (p - a).perp_dot(c - a) / det;
    let l2 = (b - a).perp_dot(p - a) / det;
    Some(Vec3::new(1.0 - l1 - l2, l1, l2))
}

/// Calls `f(ix, iy, barycentrics)` for every texel centre `lo + (i + 0.5) size / grid` that lies
/// inside (or on an edge of) the UV triangle.
pub fn for_each_texel_in_triangle(
    uv: [Vec2; 3],
    lo: Vec2,
    size: Vec2,
    grid: u32,
    mut f: impl FnMut(usize, usize, Vec3),
) {
    let g = grid as f32;
    let to_grid = |p: Vec2| (p - lo) / size * g - Vec2::splat(0.5);
    let (a, b, c) = (to_grid(uv[0]), to_grid(uv[1]), to_grid(uv[2]));
    let mn = a.min(b).min(c).ceil().max(Vec2::ZERO);
    let mx = a.max(b).max(c).floor().min(Vec2::splat(g - 1.0));
    if mn.x > mx.x || mn.y > mx.y {
        return;
    }
    for iy in mn.y as usize..=mx.y as usize {
        for ix in mn.x as usize..=mx.x as usize {
            let p = Vec2::new(ix as f32, iy as f32);
            if let Some(bary) = barycentric_2d([a, b, c], p) {
                if bary.min_element() >= -1e-6 {
                    f(
                        ix,
                        iy,
                        bary.max(Vec3::ZERO) / bary.max(Vec3::ZERO).element_sum(),
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
