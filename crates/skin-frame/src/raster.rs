//! Triangle rasterisation, shared by the camera image and the shadow maps: clip against the near
//! plane, edge functions over each triangle's pixel box, perspective-correct barycentrics of the
//! *original* triangle. Two-sided (no culling), inclusive edges (no cracks between neighbours;
//! the depth test settles the doubly covered pixels).
//!
//! The frame is split into horizontal bands rasterised in parallel; each band owns its rows of
//! every buffer, so no two threads ever write the same pixel. Shadow maps take the depth-only
//! path ([`rasterize_depth`]), with triangles binned to bands.

use glam::{Mat4, Vec2, Vec3, Vec4};
use rayon::prelude::*;

/// A visible-surface buffer: per pixel the nearest triangle, its barycentrics and a depth.
pub struct GBuffer {
    pub width: u32,
    pub height: u32,
    /// Triangle per pixel, u32::MAX where nothing was drawn.
    pub tri: Vec<u32>,
    pub bary: Vec<[f32; 2]>,
    /// Linear depth along the view direction (what `depth` gave per vertex, interpolated).
    pub depth: Vec<f32>,
}

/// One clipped, projected triangle ready to scan.
#[derive(Clone, Copy)]
struct Setup {
    /// Screen positions (pixels, y down).
    s: [Vec2; 3],
    /// 1/w at each corner.
    inv_w: [f32; 3],
    /// Barycentrics of the original triangle at each corner.
    b: [Vec3; 3],
    /// Linear depth at each corner.
    d: [f32; 3],
    tri: u32,
    y0: i32,
    y1: i32,
}

#[derive(Clone, Copy)]
struct ClipVert {
    c: Vec4,
    b: Vec3,
    d: f32,
}

fn lerp(a: ClipVert, b: ClipVert, t: f32) -> ClipVert {
    ClipVert {
        c: a.c.lerp(b.c, t),
        b: a.b.lerp(b.b, t),
        d: a.d + (b.d - a.d) * t,
    }
}

/// Clip a triangle to the half-space z_clip >= 0 (the near plane of glam's `_rh` projections,
/// which map depth to [0, 1]); returns up to 4 vertices of a convex polygon.
fn clip_near(v: [ClipVert; 3], out: &mut [ClipVert; 4]) -> usize {
    let mut n = 0;
    for i in 0..3 {
        let (a, b) = (v[i], v[(i + 1) % 3]);
        let (da, db) = (a.c.z, b.c.z);
        if da >= 0.0 {
            out[n] = a;
            n += 1;
        }
        if (da >= 0.0) != (db >= 0.0) {
            let t = da / (da - db);
            out[n] = lerp(a, b, t);
            n += 1;
        }
    }
    n
}

fn setups(clip: &[[Vec4; 3]], depth: &[[f32; 3]], width: u32, height: u32) -> Vec<Setup> {
    let (w, h) = (width as f32, height as f32);
    clip.par_iter()
        .zip(depth.par_iter())
        .enumerate()
        .flat_map_iter(|(t, (c, d))| {
            let mut out = [None, None];
            // Outside one clip plane at all three corners (clip coordinates are linear in the
            // position, so the whole triangle is): no pixel centre, and no clipping or setup.
            // Most of a point light's cube faces see little of the mesh.
            let all = |f: fn(&Vec4) -> bool| c.iter().all(f);
            if all(|v| v.x > v.w)
                || all(|v| v.x < -v.w)
                || all(|v| v.y > v.w)
                || all(|v| v.y < -v.w)
                || all(|v| v.z < 0.0)
            {
                return out.into_iter().flatten();
            }
            let verts = [
                ClipVert {
                    c: c[0],
                    b: Vec3::X,
                    d: d[0],
                },
                ClipVert {
                    c: c[1],
                    b: Vec3::Y,
                    d: d[1],
                },
                ClipVert {
                    c: c[2],
                    b: Vec3::Z,
                    d: d[2],
                },
            ];
            let mut poly = [verts[0]; 4];
            let n = clip_near(verts, &mut poly);
            if n >= 3 {
                for (k, slot) in out.iter_mut().enumerate().take(n - 2) {
                    let tri = [poly[0], poly[k + 1], poly[k + 2]];
                    let mut s = [Vec2::ZERO; 3];
                    let mut inv_w = [0.0; 3];
                    let mut ok = true;
                    for j in 0..3 {
                        let cw = tri[j].c.w;
                        if cw <= 1e-12 || !tri[j].c.is_finite() {
                            ok = false;
                            break;
                        }
                        inv_w[j] = 1.0 / cw;
                        let ndc = tri[j].c.truncate() * inv_w[j];
                        s[j] = Vec2::new((ndc.x * 0.5 + 0.5) * w, (0.5 - ndc.y * 0.5) * h);
                    }
                    if !ok {
                        continue;
                    }
                    let ymin = s[0].y.min(s[1].y).min(s[2].y);
                    let ymax = s[0].y.max(s[1].y).max(s[2].y);
                    let y0 = ceil_clamped(ymin - 0.5, 0.0, h - 1.0);
                    let y1 = floor_clamped(ymax - 0.5, -1.0, h - 1.0);
                    if y1 < y0 {
                        continue;
                    }
                    *slot = Some(Setup {
                        s,
                        inv_w,
                        b: [tri[0].b, tri[1].b, tri[2].b],
                        d: [tri[0].d, tri[1].d, tri[2].d],
                        tri: t as u32,
                        y0,
                        y1,
                    });
                }
            }
            out.into_iter().flatten()
        })
        .collect()
}

/// Rasterise triangles given in clip space (`clip[t]`, e.g. `proj * view * p`) with a linear
/// depth per corner, keeping the nearest per pixel centre.
pub fn rasterize(clip: &[[Vec4; 3]], depth: &[[f32; 3]], width: u32, height: u32) -> GBuffer {
    let setups = setups(clip, depth, width, height);
    let n = (width * height) as usize;
    let mut g = GBuffer {
        width,
        height,
        tri: vec![u32::MAX; n],
        bary: vec![[0.0; 2]; n],
        depth: vec![f32::INFINITY; n],
    };
    const BAND: usize = 16;
    let wpx = width as usize;
    g.tri
        .par_chunks_mut(BAND * wpx)
        .zip(g.bary.par_chunks_mut(BAND * wpx))
        .zip(g.depth.par_chunks_mut(BAND * wpx))
        .enumerate()
        .for_each(|(band, ((tri, bary), dep))| {
            let by0 = (band * BAND) as i32;
            let by1 = by0 + (tri.len() / wpx) as i32 - 1;
            for st in &setups {
                if st.y1 < by0 || st.y0 > by1 {
                    continue;
                }
                scan(st, by0.max(st.y0), by1.min(st.y1), width, |x, y, b, d| {
                    let i = (y - by0) as usize * wpx + x as usize;
                    if d < dep[i] {
                        dep[i] = d;
                        tri[i] = st.tri;
                        bary[i] = [b.y, b.z];
                    }
                });
            }
        });
    g
}

/// Depth-only rasterisation for shadow maps: the nearest linear depth per pixel centre and
/// nothing else (4 bytes a texel against the 16 of a [`GBuffer`]). Triangles are binned to
/// bands of [`DEPTH_BAND`] rows, each band rasterised by one task over only its own triangles,
/// with edge functions and depth stepped incrementally along each row. Same coverage rule as
/// [`rasterize`] (pixel centres, inclusive edges, near-plane clipping), so a shadow map agrees
/// with the G-buffer's depth to rounding.
///
/// The map is written into `buffer` (cleared and resized: pass a previous map to recycle its
/// memory). Where no triangle reaches the view the buffer comes back empty (length 0), which
/// callers read as "nothing drawn", without clearing megabytes for nothing.
pub fn rasterize_depth(
    clip: &[[Vec4; 3]],
    depth: &[[f32; 3]],
    width: u32,
    height: u32,
    buffer: Vec<f32>,
) -> Vec<f32> {
    let setups = setups(clip, depth, width, height);
    let mut out = buffer;
    if setups.is_empty() {
        out.clear();
        return out;
    }
    let bands = (height as usize).div_ceil(DEPTH_BAND);
    let mut bins: Vec<Vec<u32>> = vec![Vec::new(); bands];
    for (i, st) in setups.iter().enumerate() {
        for bin in bins
            .iter_mut()
            .take(st.y1 as usize / DEPTH_BAND + 1)
            .skip(st.y0 as usize / DEPTH_BAND)
        {
            bin.push(i as u32);
        }
    }
    let wpx = width as usize;
    let n = wpx * height as usize;
    // A recycled map is used as it is, resized within its capacity (its stale depths are
    // overwritten below). A new one comes zeroed from the OS, untouched: its pages fault in
    // inside the parallel band tasks, not in a serial memset here.
    if out.capacity() >= n {
        out.resize(n, 0.0);
    } else {
        out = vec![0.0; n];
    }
    // Each band clears its own rows and rasterises into them while they are in cache: one pass
    // over the map's memory instead of two, on every core.
    out.par_chunks_mut(DEPTH_BAND * wpx)
        .zip(bins.par_iter())
        .enumerate()
        .for_each(|(band, (dep, bin))| {
            dep.fill(f32::INFINITY);
            let by0 = (band * DEPTH_BAND) as i32;
            let by1 = by0 + (dep.len() / wpx) as i32 - 1;
            scan_band(&setups, bin, by0, by1, width, dep);
        });
    out
}

/// Rasterise a band's triangles into its rows (`dep`, starting at row `by0`), with the widest
/// SIMD the CPU has (the eight-pixel loop of [`scan_depth`] compiled for AVX2 where present).
fn scan_band(setups: &[Setup], bin: &[u32], by0: i32, by1: i32, width: u32, dep: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { scan_band_avx2(setups, bin, by0, by1, width, dep) };
            return;
        }
    }
    scan_band_any(setups, bin, by0, by1, width, dep);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn scan_band_avx2(
    setups: &[Setup],
    bin: &[u32],
    by0: i32,
    by1: i32,
    width: u32,
    dep: &mut [f32],
) {
    scan_band_any(setups, bin, by0, by1, width, dep);
}

#[inline(always)]
fn scan_band_any(setups: &[Setup], bin: &[u32], by0: i32, by1: i32, width: u32, dep: &mut [f32]) {
    for &i in bin {
        let st = &setups[i as usize];
        let (y0, y1) = (by0.max(st.y0), by1.min(st.y1));
        // An orthographic face (directional lights) has w = 1 at every corner: its depth is
        // linear in screen space and needs no per-pixel division.
        if st.inv_w[0] == st.inv_w[1] && st.inv_w[1] == st.inv_w[2] {
            scan_depth::<false>(st, y0, y1, width, dep, by0);
        } else {
            scan_depth::<true>(st, y0, y1, width, dep, by0);
        }
    }
}

/// Rows per band of [`rasterize_depth`].
pub const DEPTH_BAND: usize = 32;

/// [`scan`] for depth alone, into `out` (rows from `y_base`): on each row only the span the three
/// edges leave open, eight pixels at a time, with the edge functions and the two linear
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
    let wpx = width as usize;
    let [a, b, c] = st.s;
    let area = edge(a, b, c);
    if area == 0.0 || !area.is_finite() {
        return;
    }
    let inv_area = 1.0 / area;
    let xmin = a.x.min(b.x).min(c.x);
    let xmax = a.x.max(b.x).max(c.x);
    let x0 = ceil_clamped(xmin - 0.5, 0.0, width as f32);
    let x1 = floor_clamped(xmax - 0.5, -1.0, width as f32 - 1.0);
    if x1 < x0 {
        return;
    }
    // Per-pixel steps in x of each normalised edge function: edge(u, v, p) changes by
    // -(v - u).y per unit of p.x.
    let step = [
        -(c.y - b.y) * inv_area,
        -(a.y - c.y) * inv_area,
        -(b.y - a.y) * inv_area,
    ];
    let dw = [
        st.d[0] * st.inv_w[0],
        st.d[1] * st.inv_w[1],
        st.d[2] * st.inv_w[2],
    ];
    let w_ortho = 1.0 / st.inv_w[0];
    for y in y0..=y1 {
        let p = Vec2::new(x0 as f32 + 0.5, y as f32 + 0.5);
        let l0 = [
            edge(b, c, p) * inv_area,
            edge(c, a, p) * inv_area,
            edge(a, b, p) * inv_area,
        ];
        // The row's covered span from each edge's root (l_i(x0 + k) = l0_i + k step_i >= 0),
        // widened by one pixel each side: the exact test below decides the boundary pixels, so
        // the span only saves the tests of the bounding box's empty corners.
        let span = (x1 - x0) as f32;
        let (mut ka, mut kb) = (0i32, x1 - x0);
        // A bounding box at most eight pixels wide is one chunk whatever the span: the exact
        // test decides every pixel, and the span's three divisions would save nothing.
        for i in 0..if x1 - x0 < 8 { 0 } else { 3 } {
            if step[i] > 0.0 {
                ka = ka.max(floor_clamped(-l0[i] / step[i], -1.0, span + 1.0) - 1);
            } else if step[i] < 0.0 {
                kb = kb.min(floor_clamped(-l0[i] / step[i], -2.0, span) + 2);
            } else if l0[i] < 0.0 {
                ka = i32::MAX;
            }
        }
        if ka > kb {
            continue;
        }
        // Eight pixels at a time: the edge functions and depth terms at x0 + ka + j are the row
        // start plus j steps (a form the compiler vectorises), the depth test a masked minimum.
        let row = &mut out[(y - y_base) as usize * wpx..];
        let mut k = ka;
        while k <= kb {
            let base = k as f32;
            let mut d = [f32::INFINITY; 8];
            for (j, dj) in d.iter_mut().enumerate() {
                let t = base + j as f32;
                let e0 = l0[0] + step[0] * t;
                let e1 = l0[1] + step[1] * t;
                let e2 = l0[2] + step[2] * t;
                let num = e0 * dw[0] + e1 * dw[1] + e2 * dw[2];
                let inside = e0 >= 0.0 && e1 >= 0.0 && e2 >= 0.0 && k + (j as i32) <= kb;
                *dj = if PERSPECTIVE {
                    let den = e0 * st.inv_w[0] + e1 * st.inv_w[1] + e2 * st.inv_w[2];
                    if inside && den > 0.0 {
                        num / den
                    } else {
                        f32::INFINITY
                    }
                } else if inside {
                    // sum e_i = 1: den is inv_w, the same at each corner (1 for an
                    // orthographic face), and num * w the depth.
                    num * w_ortho
                } else {
                    f32::INFINITY
                };
            }
            let x = (x0 + k) as usize;
            let n = (wpx - x).min(8);
            for (slot, &dj) in row[x..x + n].iter_mut().zip(&d) {
                *slot = slot.min(dj);
            }
            k += 8;
        }
    }
}

#[inline(always)]
fn floor_clamped(x: f32, lo: f32, hi: f32) -> i32 {
    let x = x.max(lo).min(hi);
    let i = x as i32;
    if (i as f32) > x {
        i - 1
    } else {
        i
    }
}

/// `ceil(x)` clamped to [lo, hi], as an integer; NaN gives `lo`.
#[inline(always)]
fn ceil_clamped(x: f32, lo: f32, hi: f32) -> i32 {
    let x = x.max(lo).min(hi);
    let i = x as i32;
    if (i as f32) < x {
        i + 1
    } else {
        i
    }
}

#[inline(always)]
fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b - a).perp_dot(p - a)
}

fn scan(st: &Setup, y0: i32, y1: i32, width: u32, mut f: impl FnMut(u32, i32, Vec3, f32)) {
    let [a, b, c] = st.s;
    let area = edge(a, b, c);
    if area == 0.0 || !area.is_finite() {
        return;
    }
    let inv_area = 1.0 / area;
    let xmin = a.x.min(b.x).min(c.x);
    let xmax = a.x.max(b.x).max(c.x);
    let x0 = ceil_clamped(xmin - 0.5, 0.0, width as f32);
    let x1 = floor_clamped(xmax - 0.5, -1.0, width as f32 - 1.0);
    for y in y0..=y1 {
        let py = y as f32 + 0.5;
        for x in x0..=x1 {
            let p = Vec2::new(x as f32 + 0.5, py);
            let l0 = edge(b, c, p) * inv_area;
            let l1 = edge(c, a, p) * inv_area;
            let l2 = edge(a, b, p) * inv_area;
            if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
                continue;
            }
            // Perspective-correct: interpolate attribute/w and 1/w linearly in screen space.
            let q = Vec3::new(l0 * st.inv_w[0], l1 * st.inv_w[1], l2 * st.inv_w[2]);
            let qs = q.x + q.y + q.z;
            if qs <= 0.0 {
                continue;
            }
            let q = q / qs;
            let bary = st.b[0] * q.x + st.b[1] * q.y + st.b[2] * q.z;
            let d = st.d[0] * q.x + st.d[1] * q.y + st.d[2] * q.z;
            f(x as u32, y, bary, d);
        }
    }
}

/// Right-handed view matrix (looking down -Z, Y up), as glam's `camera::rh::view`.
pub fn look_at(eye: Vec3, target: Vec3, up: Vec3) -> Mat4 {
    glam::camera::rh::view::look_at_mat4(eye, target, up)
}

/// Perspective projection with depth in [0, 1] (near to far) and NDC y up.
pub fn perspective(fov_y: f32, aspect: f32, near: f32, far: f32) -> Mat4 {
    glam::camera::rh::proj::directx::perspective(fov_y, aspect, near, far)
}

/// Orthographic projection with depth in [0, 1] and NDC y up.
pub fn orthographic(left: f32, right: f32, bottom: f32, top: f32, near: f32, far: f32) -> Mat4 {
    glam::camera::rh::proj::directx::orthographic(left, right, bottom, top, near, far)
}

/// A pinhole or orthographic view: `view` maps world to view space (looking down -Z).
#[derive(Debug, Clone, Copy)]
pub struct View {
    pub view: Mat4,
    pub proj: Mat4,
    pub width: u32,
    pub height: u32,
}

impl View {
    pub fn view_proj(&self) -> Mat4 {
        self.proj * self.view
    }

    /// Clip-space corners and linear view depths of every triangle of `positions`.
    pub fn project(
        &self,
        positions: &[Vec3],
        triangles: &[[u32; 3]],
    ) -> (Vec<[Vec4; 3]>, Vec<[f32; 3]>) {
        let vp = self.view_proj();
        let clip: Vec<Vec4> = positions.par_iter().map(|p| vp * p.extend(1.0)).collect();
        let depth: Vec<f32> = positions
            .par_iter()
            .map(|p| -(self.view.transform_point3(*p)).z)
            .collect();
        let c = triangles
            .par_iter()
            .map(|t| t.map(|i| clip[i as usize]))
            .collect();
        let d = triangles
            .par_iter()
            .map(|t| t.map(|i| depth[i as usize]))
            .collect();
        (c, d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_triangles_of_a_quad_cover_it_without_gaps() {
        let view = View {
            view: Mat4::IDENTITY,
            proj: orthographic(-1.0, 1.0, -1.0, 1.0, -1.0, 1.0),
            width: 64,
            height: 64,
        };
        let pos = [
            Vec3::new(-0.5, -0.5, 0.0),
            Vec3::new(0.5, -0.5, 0.0),
            Vec3::new(0.5, 0.5, 0.0),
            Vec3::new(-0.5, 0.5, 0.0),
        ];
        let tris = [[0, 1, 2], [0, 2, 3]];
        let (c, d) = view.project(&pos, &tris);
        let g = rasterize(&c, &d, 64, 64);
        let covered = g.tri.iter().filter(|&&t| t != u32::MAX).count();
        assert_eq!(covered, 32 * 32);
    }

    #[test]
    fn perspective_barycentrics_are_correct() {
        // A plane tilted away from the camera: the uv midpoint of a far triangle is not the
        // screen midpoint, and the recovered world point must lie on the plane.
        let view = View {
            view: look_at(Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y),
            proj: perspective(1.0, 1.0, 0.1, 10.0),
            width: 128,
            height: 128,
        };
        let pos = [
            Vec3::new(-1.0, -1.0, 1.0),
            Vec3::new(1.0, -1.0, 1.0),
            Vec3::new(0.0, 1.0, -4.0),
        ];
        let (c, d) = view.project(&pos, &[[0, 1, 2]]);
        let g = rasterize(&c, &d, 128, 128);
        let mut checked = 0;
        for y in 0..128 {
            for x in 0..128 {
                let i = y * 128 + x;
                if g.tri[i] == u32::MAX {
                    continue;
                }
                let b = Vec3::new(
                    1.0 - g.bary[i][0] - g.bary[i][1],
                    g.bary[i][0],
                    g.bary[i][1],
                );
                let p = pos[0] * b.x + pos[1] * b.y + pos[2] * b.z;
                // Reproject p: it must land on this pixel's centre.
                let q = view.view_proj().project_point3(p);
                let sx = (q.x * 0.5 + 0.5) * 128.0;
                let sy = (0.5 - q.y * 0.5) * 128.0;
                assert!(
                    (sx - (x as f32 + 0.5)).abs() < 1e-2 && (sy - (y as f32 + 0.5)).abs() < 1e-2
                );
                // And the linear depth is the view-space depth of p.
                assert!((g.depth[i] - (3.0 - p.z)).abs() < 1e-3);
                checked += 1;
            }
        }
        assert!(checked > 500);
    }

    /// The depth-only raster covers exactly the G-buffer's pixels, with the same depth to
    /// rounding (incremental stepping against per-pixel evaluation), in perspective and
    /// orthographic views of a jagged sheet of triangles.
    #[test]
    fn depth_only_matches_the_gbuffer() {
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        let n = 24;
        for j in 0..=n {
            for i in 0..=n {
                let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                positions.push(Vec3::new(
                    u * 2.0 - 1.0,
                    v * 2.0 - 1.0,
                    0.3 * (7.0 * u).sin() * (5.0 * v).cos(),
                ));
            }
        }
        for j in 0..n {
            for i in 0..n {
                let k = (j * (n + 1) + i) as u32;
                triangles.push([k, k + 1, k + n as u32 + 2]);
                triangles.push([k, k + n as u32 + 2, k + n as u32 + 1]);
            }
        }
        for ortho in [false, true] {
            let view = View {
                view: look_at(Vec3::new(0.4, -0.3, 3.0), Vec3::ZERO, Vec3::Y),
                proj: if ortho {
                    orthographic(-1.5, 1.5, -1.5, 1.5, 0.0, 6.0)
                } else {
                    perspective(0.9, 1.0, 0.1, 10.0)
                },
                width: 200,
                height: 160,
            };
            let (clip, depth) = view.project(&positions, &triangles);
            let g = rasterize(&clip, &depth, view.width, view.height);
            let d = rasterize_depth(&clip, &depth, view.width, view.height, Vec::new());
            // A recycled buffer (a previous frame's map; here all -1, nearer than anything
            // drawn) gives the same map bit for bit: no stale depth survives.
            let again =
                rasterize_depth(&clip, &depth, view.width, view.height, vec![-1.0; d.len()]);
            assert!(again == d, "a recycled buffer changed the map");
            let mut covered = 0;
            for (k, (&gd, &dd)) in g.depth.iter().zip(&d).enumerate() {
                // Stepping may round a pixel exactly on an edge to the other side: allow a
                // handful of such pixels, and compare depth where both cover.
                if gd.is_finite() && dd.is_finite() {
                    covered += 1;
                    assert!(
                        (gd - dd).abs() <= 1e-4 * gd.abs().max(1.0),
                        "pixel {k}: {gd} vs {dd}"
                    );
                }
            }
            let g_cov = g.depth.iter().filter(|d| d.is_finite()).count();
            let d_cov = d.iter().filter(|d| d.is_finite()).count();
            assert!(
                covered > 10_000,
                "the sheet covers too little to prove anything"
            );
            assert!(g_cov.abs_diff(d_cov) <= 20, "coverage {g_cov} vs {d_cov}");
        }
    }

    #[test]
    fn triangles_through_the_near_plane_are_clipped_not_dropped() {
        let view = View {
            view: look_at(Vec3::ZERO, Vec3::NEG_Z, Vec3::Y),
            proj: perspective(1.5, 1.0, 0.1, 100.0),
            width: 32,
            height: 32,
        };
        // A floor that starts behind the camera and runs ahead.
        let pos = [
            Vec3::new(-5.0, -1.0, 5.0),
            Vec3::new(5.0, -1.0, 5.0),
            Vec3::new(0.0, -1.0, -50.0),
        ];
        let (c, d) = view.project(&pos, &[[0, 1, 2]]);
        let g = rasterize(&c, &d, 32, 32);
        assert!(g.tri.iter().filter(|&&t| t == 0).count() > 100);
        assert!(g.depth.iter().all(|d| d.is_finite() || *d == f32::INFINITY));
    }

    /// Only a triangle outside one clip plane at all three corners is culled: one whose corners
    /// lie outside different planes (here beyond the left, right and top edges) still covers the
    /// view, and one wholly beyond the right edge draws nothing.
    #[test]
    fn culling_drops_only_triangles_outside_one_plane() {
        let view = View {
            view: Mat4::IDENTITY,
            proj: orthographic(-1.0, 1.0, -1.0, 1.0, 0.0, 10.0),
            width: 16,
            height: 16,
        };
        let pos = [
            Vec3::new(-3.0, -3.0, -1.0),
            Vec3::new(3.0, -3.0, -1.0),
            Vec3::new(0.0, 3.0, -1.0),
            Vec3::new(1.5, -0.5, -1.0),
            Vec3::new(2.5, -0.5, -1.0),
            Vec3::new(2.0, 0.5, -1.0),
        ];
        let (c, d) = view.project(&pos, &[[0, 1, 2], [3, 4, 5]]);
        let g = rasterize(&c, &d, 16, 16);
        assert_eq!(g.tri[8 * 16 + 8], 0, "the big triangle covers the centre");
        assert!(
            g.tri.iter().all(|&t| t != 1),
            "the triangle beyond the edge drew"
        );
        let depth = rasterize_depth(&c, &d, 16, 16, Vec::new());
        assert!(depth[8 * 16 + 8].is_finite());
    }
}
