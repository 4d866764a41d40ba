//! The per-band inner loops of [`super::rasterize`] and [`super::rasterize_depth`]: one band's
//! triangles scanned into its rows, eight pixel centres at a time, compiled for AVX-512 and for
//! AVX2 where the CPU has them (checked once per band, within
//! [`skin_core::fastmath::set_simd_limit`]) and for the baseline target elsewhere.
//!
//! Both loops narrow each row to the span the three edge functions leave open ([`row_span`])
//! and decide each pixel there by the exact inclusive test, so they cover the same pixels. The
//! depth loop also skips what is hidden: it draws the triangles facing the view first, then
//! each other one only over the tiles of the band that are not already nearer ([`unhidden`]).

use super::{ceil_clamped, edge, floor_clamped, Setup};
use glam::Vec2;

// The copies (`skin_core::widest_simd_fn`): AVX-512, AVX2 and the baseline. Every copy decides
// each pixel by the same exact test, so the maps and G-buffers are the same bit for bit. The
// AVX-512 copy, for its 32 registers (the pixels stay eight a row step): on LeePerrySmith's
// 12-frame sequence at 64/32 the raster phase 5.12 -> 4.88 ms, medians of 66 frames
// alternating with the AVX2-only binary, the images the same.
use skin_core::widest_simd_fn;

widest_simd_fn! {
    /// The band's triangles (`bin`, indices into `setups`) into its rows of a depth map (`dep`,
    /// starting at row `by0`), in two passes: first the triangles that face the view, then the
    /// others, each drawn (when `cull` is set) only over the tiles of the band where the map
    /// is not already nearer than any depth it could write ([`unhidden`]), and skipped where
    /// there are none. A depth map is the minimum over the triangles whatever their order, so
    /// the passes and the skipping leave it the same bit for bit. The triangles skipped whole
    /// are counted into `culled`, and the columns the others were scanned over (the only ones
    /// written) are `drawn`, `[lo, hi]` (`lo > hi`: none).
    ///
    /// Why: seen from a light, a head's far side lies behind its near side, and drawing both
    /// doubled the map's work (LeePerrySmith in the bench's key light's 2048 x 2048 map: 1.79 M
    /// texels drawn for 0.80 M covered).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn depth_band(
        setups: &[Setup],
        bin: &[u32],
        by0: i32,
        by1: i32,
        width: u32,
        dep: &mut [f32],
        cull: bool,
        culled: &mut u32,
        drawn: &mut (u32, u32),
    ) {
        *drawn = (u32::MAX, 0);
        let mut draw = |st: &Setup, rows, window, dep: &mut [f32]| {
            if let Some((x0, x1)) = depth_triangle(st, rows, window, by0, width, dep) {
                *drawn = (drawn.0.min(x0 as u32), drawn.1.max(x1 as u32));
            }
        };
        // Front faces: counter-clockwise in glTF's convention, which the screen's y axis (down)
        // turns into a negative screen area.
        let all = (0, width as i32 - 1);
        for &i in bin {
            let st = &setups[i as usize];
            if edge(st.s[0], st.s[1], st.s[2]) < 0.0 {
                draw(st, (by0.max(st.y0), by1.min(st.y1)), all, dep);
            }
        }
        let mut tiles = Tiles::new(width, by0, by1, cull);
        for &i in bin {
            let st = &setups[i as usize];
            if edge(st.s[0], st.s[1], st.s[2]) >= 0.0 {
                let rows = (by0.max(st.y0), by1.min(st.y1));
                if !cull {
                    draw(st, rows, all, dep);
                    continue;
                }
                match unhidden(st, rows, by0, width, dep, &mut tiles) {
                    Some((rows, window)) => draw(st, rows, window, dep),
                    None => *culled += 1,
                }
            }
        }
    }
}

/// One triangle into a depth band's rows (from `by0`), within rows `[y0, y1]` and columns
/// `window`; the columns it was scanned over (`None`: no pixel box).
#[inline(always)]
fn depth_triangle(
    st: &Setup,
    (y0, y1): (i32, i32),
    window: (i32, i32),
    by0: i32,
    width: u32,
    dep: &mut [f32],
) -> Option<(i32, i32)> {
    // An orthographic face (directional lights) has w = 1 at every corner: its depth is linear
    // in screen space and needs no per-pixel division.
    if st.inv_w[0] == st.inv_w[1] && st.inv_w[1] == st.inv_w[2] {
        scan_depth::<false>(st, y0, y1, window, width, dep, by0)
    } else {
        scan_depth::<true>(st, y0, y1, window, width, dep, by0)
    }
}

/// A depth band's tiles of [`TILE_H`] rows by [`TILE_W`] columns: each tile's greatest depth,
/// found when [`unhidden`] first asks (NaN until then).
struct Tiles {
    max: Vec<f32>,
    /// Tiles across the band.
    across: usize,
}

impl Tiles {
    /// The tiles of a band of `width` columns and rows `[by0, by1]`, none computed yet (no tiles
    /// at all when not `cull`).
    fn new(width: u32, by0: i32, by1: i32, cull: bool) -> Tiles {
        let across = (width as usize).div_ceil(TILE_W);
        let down = ((by1 - by0 + 1).max(0) as usize).div_ceil(TILE_H);
        Tiles {
            max: if cull {
                vec![f32::NAN; across * down]
            } else {
                Vec::new()
            },
            across,
        }
    }
}

const TILE_W: usize = 32;
const TILE_H: usize = 8;

/// The part of triangle `st`'s rows `[y0, y1]` (in the band from row `by0`) and of its pixel
/// box's columns where it might still write: the tiles there whose depths are not all nearer
/// than a lower bound of any depth it would write, as rows and a column window; `None` where
/// there is no such tile. The bound is the nearest corner's depth less a margin (a thousandth
/// of the corners' depth range and a ten-thousandth of the depth), far wider than the rounding
/// of an interpolated depth: a convex combination of the corners' depths whose weights (the
/// edge functions, non-negative where the triangle covers) are good to about 1e-6 for a
/// triangle filling at least 1/32 of its box. A sliver, whose edge functions run larger and
/// rounder across its box, keeps its whole box. Depths only decrease as triangles are drawn,
/// so a tile's maximum found earlier stays an upper bound.
#[inline(always)]
fn unhidden(
    st: &Setup,
    (y0, y1): (i32, i32),
    by0: i32,
    width: u32,
    dep: &[f32],
    tiles: &mut Tiles,
) -> Option<((i32, i32), (i32, i32))> {
    let all = Some(((y0, y1), (0, width as i32 - 1)));
    // No pixel box: the scan draws nothing anyway.
    let Some((x0, x1, inv_area)) = columns(st, width) else {
        return all;
    };
    let [a, b, c] = st.s;
    let xmin = a.x.min(b.x).min(c.x);
    let xmax = a.x.max(b.x).max(c.x);
    let ymin = a.y.min(b.y).min(c.y);
    let ymax = a.y.max(b.y).max(c.y);
    let well_shaped = 32.0 >= inv_area.abs() * (xmax - xmin + 1.0) * (ymax - ymin + 1.0);
    if !well_shaped || y1 < y0 {
        return all;
    }
    let dmin = st.d[0].min(st.d[1]).min(st.d[2]);
    let dmax = st.d[0].max(st.d[1]).max(st.d[2]);
    let bound = dmin - 1e-3 * (dmax - dmin) - 1e-4 * dmin.abs();
    let wpx = width as usize;
    let (r0, r1) = ((y0 - by0) as usize / TILE_H, (y1 - by0) as usize / TILE_H);
    let (t0, t1) = (x0 as usize / TILE_W, x1 as usize / TILE_W);
    // The bounding range of the tiles not hidden.
    let (mut rlo, mut rhi, mut tlo, mut thi) = (usize::MAX, 0, usize::MAX, 0);
    for r in r0..=r1 {
        for t in t0..=t1 {
            let m = &mut tiles.max[r * tiles.across + t];
            if m.is_nan() {
                let (c0, c1) = (t * TILE_W, ((t + 1) * TILE_W).min(wpx));
                let rows = r * TILE_H..((r + 1) * TILE_H).min(dep.len() / wpx);
                *m = greatest(dep, rows, c0..c1, wpx);
            }
            // False for a NaN bound: it hides nothing.
            let hidden = bound > *m;
            if !hidden {
                (rlo, rhi, tlo, thi) = (rlo.min(r), rhi.max(r), tlo.min(t), thi.max(t));
            }
        }
    }
    if rlo > rhi {
        return None;
    }
    let rows = (
        y0.max(by0 + (rlo * TILE_H) as i32),
        y1.min(by0 + ((rhi + 1) * TILE_H) as i32 - 1),
    );
    let window = ((tlo * TILE_W) as i32, ((thi + 1) * TILE_W) as i32 - 1);
    Some((rows, window))
}

/// The greatest value of `dep`'s `rows` (of `wpx`) over `cols`, eight lanes at a time (a depth
/// map holds no NaN, so a plain comparison is `max`, and vectorises where `f32::max` did not).
#[inline(always)]
fn greatest(
    dep: &[f32],
    rows: std::ops::Range<usize>,
    cols: std::ops::Range<usize>,
    wpx: usize,
) -> f32 {
    let mut most = [f32::NEG_INFINITY; 8];
    for row in rows {
        let line = &dep[row * wpx + cols.start..row * wpx + cols.end];
        let mut chunks = line.chunks_exact(8);
        for chunk in &mut chunks {
            for (m, &d) in most.iter_mut().zip(chunk) {
                *m = if d > *m { d } else { *m };
            }
        }
        for (m, &d) in most.iter_mut().zip(chunks.remainder()) {
            *m = if d > *m { d } else { *m };
        }
    }
    most.iter()
        .fold(f32::NEG_INFINITY, |a, &b| if b > a { b } else { a })
}

widest_simd_fn! {
    /// The band's triangles into its rows of a G-buffer (nearest triangle, barycentrics, depth).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn gbuffer_band(
        setups: &[Setup],
        bin: &[u32],
        by0: i32,
        by1: i32,
        width: u32,
        tri: &mut [u32],
        bary: &mut [[f32; 2]],
        dep: &mut [f32],
    ) {
        for &i in bin {
            let st = &setups[i as usize];
            let (y0, y1) = (by0.max(st.y0), by1.min(st.y1));
            scan_gbuffer(st, y0, y1, width, by0, tri, bary, dep);
        }
    }
}

/// The pixel box of a setup's columns, `[x0, x1]` (empty when `x1 < x0`), the inverse of its
/// doubled screen area, or `None` for a degenerate triangle.
#[inline(always)]
fn columns(st: &Setup, width: u32) -> Option<(i32, i32, f32)> {
    let [a, b, c] = st.s;
    let area = edge(a, b, c);
    if area == 0.0 || !area.is_finite() {
        return None;
    }
    let xmin = a.x.min(b.x).min(c.x);
    let xmax = a.x.max(b.x).max(c.x);
    let x0 = ceil_clamped(xmin - 0.5, 0.0, width as f32);
    let x1 = floor_clamped(xmax - 0.5, -1.0, width as f32 - 1.0);
    (x1 >= x0).then_some((x0, x1, 1.0 / area))
}

/// A row's covered span `[ka, kb]` (pixels from the box's left column `x0`) from each edge's
/// root (`l_i(x0 + k) = l0_i + k step_i >= 0`, the root `-l0_i / step_i` taken as
/// `-l0_i * inv_step_i`), widened by one pixel each side: the exact test decides the boundary
/// pixels, so the span only saves the tests of the box's empty corners, and the reciprocal's
/// rounding (under 3e-4 pixel across 2048) stays far inside that pixel. `None` where an edge
/// closes the whole row. The reciprocals are the triangle's, taken once: three divisions a row,
/// whose latency led to the conversions after them, were the depth raster's hottest lines.
#[inline(always)]
fn row_span(l0: [f32; 3], step: [f32; 3], inv_step: [f32; 3], width: i32) -> Option<(i32, i32)> {
    let span = width as f32;
    let (mut ka, mut kb) = (0i32, width);
    // A box at most eight pixels wide is one chunk whatever the span: the exact test decides
    // every pixel, and the span would save nothing.
    for i in 0..if width < 8 { 0 } else { 3 } {
        if step[i] > 0.0 {
            ka = ka.max(floor_clamped(-l0[i] * inv_step[i], -1.0, span + 1.0) - 1);
        } else if step[i] < 0.0 {
            kb = kb.min(floor_clamped(-l0[i] * inv_step[i], -2.0, span) + 2);
        } else if l0[i] < 0.0 {
            return None;
        }
    }
    (ka <= kb).then_some((ka, kb))
}

/// `1 / step` per edge (infinite for a zero step, which [`row_span`] does not divide by).
#[inline(always)]
fn reciprocals(step: [f32; 3]) -> [f32; 3] {
    step.map(|s| 1.0 / s)
}

/// The three normalised edge functions at the centre of pixel `(x, y)` (`l0` from edge (b, c),
/// `l1` from (c, a), `l2` from (a, b)), and their steps per pixel in x: `edge(u, v, p)` changes
/// by `-(v - u).y` per unit of `p.x`.
#[inline(always)]
fn edges_at(s: [Vec2; 3], inv_area: f32, x: i32, y: i32) -> ([f32; 3], [f32; 3]) {
    let [a, b, c] = s;
    let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
    (
        [
            edge(b, c, p) * inv_area,
            edge(c, a, p) * inv_area,
            edge(a, b, p) * inv_area,
        ],
        [
            -(c.y - b.y) * inv_area,
            -(a.y - c.y) * inv_area,
            -(b.y - a.y) * inv_area,
        ],
    )
}

/// One triangle into a G-buffer band (rows from `y_base`): the nearest triangle per pixel
/// centre, its perspective-correct barycentrics and linear depth. Each lane evaluates the edge
/// functions at its own pixel centre, in the same operations and order as a one-pixel-at-a-time
/// scan would (`edge(u, v, p) = (v - u).x (p - u).y - (v - u).y (p - u).x`), so the G-buffer
/// is the same bit for bit whatever the SIMD width; where two triangles give a pixel the same
/// depth the first in setup order keeps it.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn scan_gbuffer(
    st: &Setup,
    y0: i32,
    y1: i32,
    width: u32,
    y_base: i32,
    tri: &mut [u32],
    bary: &mut [[f32; 2]],
    dep: &mut [f32],
) {
    let Some((x0, x1, inv_area)) = columns(st, width) else {
        return;
    };
    let wpx = width as usize;
    let [a, b, c] = st.s;
    // The three edges as (origin, direction): l0 from (b, c), l1 from (c, a), l2 from (a, b).
    let (o, e) = ([b, c, a], [c - b, a - c, b - a]);
    // The steps are the same on every row (they depend on the edges alone).
    let inv_step = reciprocals(edges_at(st.s, inv_area, x0, y0).1);
    for y in y0..=y1 {
        let py = y as f32 + 0.5;
        let (l_start, step) = edges_at(st.s, inv_area, x0, y);
        let Some((ka, kb)) = row_span(l_start, step, inv_step, x1 - x0) else {
            continue;
        };
        // The row's part of each edge function, `(v - u).x (p - u).y`.
        let rows = [0, 1, 2].map(|i| e[i].x * (py - o[i].y));
        let base = (y - y_base) as usize * wpx;
        let mut k = ka;
        while k <= kb {
            let mut d = [f32::INFINITY; 8];
            let mut bb = [[0.0f32; 2]; 8];
            let mut ok = [false; 8];
            for j in 0..8 {
                let x = x0 + k + j as i32;
                let px = x as f32 + 0.5;
                let l = [0, 1, 2].map(|i| (rows[i] - e[i].y * (px - o[i].x)) * inv_area);
                let q = [l[0] * st.inv_w[0], l[1] * st.inv_w[1], l[2] * st.inv_w[2]];
                let qs = q[0] + q[1] + q[2];
                // `&`, not `&&`: one mask, no branch per lane (as in `scan_depth`).
                ok[j] = (l[0] >= 0.0) & (l[1] >= 0.0) & (l[2] >= 0.0) & (x <= x1) & (qs > 0.0);
                let q = q.map(|q| q / qs);
                // `b0 q0 + b1 q1 + b2 q2`, per component, as glam's Vec3 sums it.
                let [b0, b1, b2] = st.b;
                bb[j] = [
                    b0.y * q[0] + b1.y * q[1] + b2.y * q[2],
                    b0.z * q[0] + b1.z * q[1] + b2.z * q[2],
                ];
                d[j] = st.d[0] * q[0] + st.d[1] * q[1] + st.d[2] * q[2];
            }
            for j in 0..8 {
                let i = base + (x0 + k) as usize + j;
                if ok[j] && d[j] < dep[i] {
                    dep[i] = d[j];
                    tri[i] = st.tri;
                    bary[i] = bb[j];
                }
            }
            k += 8;
        }
    }
}

/// Depth alone, into `out` (rows from `y_base`): on each row only the span the three edges leave
/// open ([`row_span`]), eight pixels at a time, with the edge functions and the two linear
/// quantities of the perspective-correct depth (`sum l_i d_i / w_i` and `sum l_i / w_i`)
/// evaluated from the row start.
#[inline(always)]
fn scan_depth<const PERSPECTIVE: bool>(
    st: &Setup,
    y0: i32,
    y1: i32,
    (wx0, wx1): (i32, i32),
    width: u32,
    out: &mut [f32],
    y_base: i32,
) -> Option<(i32, i32)> {
    let (x0, x1, inv_area) = columns(st, width)?;
    let wpx = width as usize;
    let dw = [
        st.d[0] * st.inv_w[0],
        st.d[1] * st.inv_w[1],
        st.d[2] * st.inv_w[2],
    ];
    let w_ortho = 1.0 / st.inv_w[0];
    // The steps are the same on every row (they depend on the edges alone).
    let inv_step = reciprocals(edges_at(st.s, inv_area, x0, y0).1);
    for y in y0..=y1 {
        let (l0, step) = edges_at(st.s, inv_area, x0, y);
        let Some((ka, kb)) = row_span(l0, step, inv_step, x1 - x0) else {
            continue;
        };
        // Only the window's columns, stepped from the box's left column as ever: a pixel's
        // depth does not depend on the window.
        let (ka, kb) = (ka.max(wx0 - x0), kb.min(wx1 - x0));
        // Eight pixels at a time: the edge functions and depth terms at x0 + ka + j are the row
        // start plus j steps (a form the compiler vectorises), the depth test a masked minimum.
        let row = &mut out[(y - y_base) as usize * wpx..];
        let mut k = ka;
        let last = kb as f32;
        while k <= kb {
            let base = k as f32;
            let mut d = [f32::INFINITY; 8];
            for (j, dj) in d.iter_mut().enumerate() {
                let t = base + j as f32;
                let e0 = l0[0] + step[0] * t;
                let e1 = l0[1] + step[1] * t;
                let e2 = l0[2] + step[2] * t;
                let num = e0 * dw[0] + e1 * dw[1] + e2 * dw[2];
                // `&`, not `&&`, and every lane's depth computed before the select: the
                // short-circuit form compiled to a branch per lane (the perspective faces'
                // divisions one at a time). Lane indices are exact as floats.
                let inside = (e0 >= 0.0) & (e1 >= 0.0) & (e2 >= 0.0) & (t <= last);
                *dj = if PERSPECTIVE {
                    let den = e0 * st.inv_w[0] + e1 * st.inv_w[1] + e2 * st.inv_w[2];
                    let z = num / den;
                    if inside & (den > 0.0) {
                        z
                    } else {
                        f32::INFINITY
                    }
                } else {
                    // sum e_i = 1: den is inv_w, the same at each corner (1 for an
                    // orthographic face), and num * w the depth.
                    let z = num * w_ortho;
                    if inside {
                        z
                    } else {
                        f32::INFINITY
                    }
                };
            }
            let x = (x0 + k) as usize;
            // A whole chunk is one masked minimum; only the row's last may be short.
            if let Some(slot) = row.get_mut(x..x + 8) {
                for (slot, &dj) in slot.iter_mut().zip(&d) {
                    *slot = slot.min(dj);
                }
            } else {
                for (slot, &dj) in row[x..].iter_mut().zip(&d) {
                    *slot = slot.min(dj);
                }
            }
            k += 8;
        }
    }
    // Every pixel written lies in the box and the window.
    Some((x0.max(wx0), x1.min(wx1)))
}
