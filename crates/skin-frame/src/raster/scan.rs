//! The per-band inner loops of [`super::rasterize`] and [`super::rasterize_depth`]: one band's
//! triangles scanned into its rows, eight pixel centres at a time, compiled for AVX2 where the
//! CPU has it (checked once per band) and for the baseline target elsewhere.
//!
//! Both loops narrow each row to the span the three edge functions leave open ([`row_span`])
//! and decide each pixel there by the exact inclusive test, so they cover the same pixels.

use super::{ceil_clamped, edge, floor_clamped, Setup};
use glam::Vec2;

/// A function whose body (calls of `#[inline(always)]` loops) is compiled twice: for AVX2, run
/// where the CPU has it, and for the baseline target.
macro_rules! widest_simd_fn {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) $body
                if is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2 (checked just above).
                    unsafe { avx2($($arg),*) };
                    return;
                }
            }
            $body
        }
    };
}

widest_simd_fn! {
    /// The band's triangles (`bin`, indices into `setups`) into its rows of a depth map (`dep`,
    /// starting at row `by0`).
    pub(super) fn depth_band(
        setups: &[Setup],
        bin: &[u32],
        by0: i32,
        by1: i32,
        width: u32,
        dep: &mut [f32],
    ) {
        for &i in bin {
            let st = &setups[i as usize];
            let (y0, y1) = (by0.max(st.y0), by1.min(st.y1));
            // An orthographic face (directional lights) has w = 1 at every corner: its depth
            // is linear in screen space and needs no per-pixel division.
            if st.inv_w[0] == st.inv_w[1] && st.inv_w[1] == st.inv_w[2] {
                scan_depth::<false>(st, y0, y1, width, dep, by0);
            } else {
                scan_depth::<true>(st, y0, y1, width, dep, by0);
            }
        }
    }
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
    width: u32,
    out: &mut [f32],
    y_base: i32,
) {
    let Some((x0, x1, inv_area)) = columns(st, width) else {
        return;
    };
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
}
