//! Triangle rasterisation, shared by the camera image and the shadow maps: clip against the near
//! plane, edge functions over each triangle's pixel box, perspective-correct barycentrics of the
//! *original* triangle. Two-sided (no culling), inclusive edges (no cracks between neighbours;
//! the depth test settles the doubly covered pixels).
//!
//! The frame is split into horizontal bands rasterised in parallel; each band owns its rows of
//! every buffer, so no two threads ever write the same pixel, and scans only the triangles
//! binned to it (the loops themselves, eight pixels at a time, are in `raster/scan.rs`). Shadow
//! maps take the depth-only path ([`rasterize_depth`]).

use glam::{Mat4, Vec2, Vec3, Vec4};
use rayon::prelude::*;

mod scan;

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
    // Chunks of triangles, each pushing into one vector of its own sized for them, joined once:
    // a flat_map's growing vectors cost a copy of every setup (and fresh pages) more than this.
    const CHUNK: usize = 2048;
    let chunks: Vec<Vec<Setup>> = clip
        .par_chunks(CHUNK)
        .zip(depth.par_chunks(CHUNK))
        .enumerate()
        .map(|(ci, (clip, depth))| {
            let mut out = Vec::with_capacity(clip.len() + clip.len() / 8);
            for (k, (c, d)) in clip.iter().zip(depth).enumerate() {
                setup_triangle(ci * CHUNK + k, c, d, w, h, &mut out);
            }
            out
        })
        .collect();
    chunks.concat()
}

/// The setups of triangle `t` (clip-space corners `c`, linear depths `d`) on a `w x h` screen,
/// pushed onto `out`: none where it is outside one clip plane or covers no pixel row, two where
/// the near plane cuts a corner off.
#[inline]
fn setup_triangle(t: usize, c: &[Vec4; 3], d: &[f32; 3], w: f32, h: f32, out: &mut Vec<Setup>) {
    // Outside one clip plane at all three corners (clip coordinates are linear in the
    // position, so the whole triangle is): no pixel centre, and no clipping or setup. Most of
    // a point light's cube faces see little of the mesh. Written out plane by plane: the
    // `iter().all` of a function pointer per plane, and the near-plane clip of a triangle it
    // does not cut (nearly all of them), were a fifth of a fitted shadow map's raster.
    let [c0, c1, c2] = *c;
    let outside = (c0.x > c0.w && c1.x > c1.w && c2.x > c2.w)
        | (c0.x < -c0.w && c1.x < -c1.w && c2.x < -c2.w)
        | (c0.y > c0.w && c1.y > c1.w && c2.y > c2.w)
        | (c0.y < -c0.w && c1.y < -c1.w && c2.y < -c2.w)
        | (c0.z < 0.0 && c1.z < 0.0 && c2.z < 0.0);
    if outside {
        return;
    }
    let verts = [
        ClipVert {
            c: c0,
            b: Vec3::X,
            d: d[0],
        },
        ClipVert {
            c: c1,
            b: Vec3::Y,
            d: d[1],
        },
        ClipVert {
            c: c2,
            b: Vec3::Z,
            d: d[2],
        },
    ];
    if c0.z >= 0.0 && c1.z >= 0.0 && c2.z >= 0.0 {
        // In front of the near plane: the clip would return the corners as they are.
        push_setup(t, verts, w, h, out);
        return;
    }
    let mut poly = [verts[0]; 4];
    let n = clip_near(verts, &mut poly);
    if n >= 3 {
        for k in 0..n - 2 {
            push_setup(t, [poly[0], poly[k + 1], poly[k + 2]], w, h, out);
        }
    }
}

/// The setup of one (clipped) triangle `tri` of triangle `t`, pushed onto `out` unless a corner
/// is at or behind the eye or not finite, or it covers no pixel row.
#[inline(always)]
fn push_setup(t: usize, tri: [ClipVert; 3], w: f32, h: f32, out: &mut Vec<Setup>) {
    let mut s = [Vec2::ZERO; 3];
    let mut inv_w = [0.0; 3];
    for j in 0..3 {
        let cw = tri[j].c.w;
        if cw <= 1e-12 || !tri[j].c.is_finite() {
            return;
        }
        inv_w[j] = 1.0 / cw;
        let ndc = tri[j].c.truncate() * inv_w[j];
        s[j] = Vec2::new((ndc.x * 0.5 + 0.5) * w, (0.5 - ndc.y * 0.5) * h);
    }
    let ymin = s[0].y.min(s[1].y).min(s[2].y);
    let ymax = s[0].y.max(s[1].y).max(s[2].y);
    let y0 = ceil_clamped(ymin - 0.5, 0.0, h - 1.0);
    let y1 = floor_clamped(ymax - 0.5, -1.0, h - 1.0);
    if y1 < y0 {
        return;
    }
    out.push(Setup {
        s,
        inv_w,
        b: [tri[0].b, tri[1].b, tri[2].b],
        d: [tri[0].d, tri[1].d, tri[2].d],
        tri: t as u32,
        y0,
        y1,
    });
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
    let wpx = width as usize;
    let bins = bin_bands(&setups, height, BAND);
    g.tri
        .par_chunks_mut(BAND * wpx)
        .zip(g.bary.par_chunks_mut(BAND * wpx))
        .zip(g.depth.par_chunks_mut(BAND * wpx))
        .zip(bins.par_iter())
        .enumerate()
        .for_each(|(band, (((tri, bary), dep), bin))| {
            let by0 = (band * BAND) as i32;
            let by1 = by0 + (tri.len() / wpx) as i32 - 1;
            scan::gbuffer_band(&setups, bin, by0, by1, width, tri, bary, dep);
        });
    g
}

/// Depth-only rasterisation for shadow maps: the nearest linear depth per pixel centre and
/// nothing else (4 bytes a texel against the 16 of a [`GBuffer`]). Triangles are binned to
/// bands of [`DEPTH_BAND`] rows, each band rasterised by one task over only its own triangles,
/// with edge functions and depth stepped incrementally along each row. Same coverage rule as
/// [`rasterize`] (pixel centres, inclusive edges, near-plane clipping), so a shadow map agrees
/// with the G-buffer's depth to rounding. Each band draws the triangles facing the view first,
/// then the others only where they are not hidden behind what is drawn (the map is a minimum,
/// the same bit for bit in any order and with the hidden parts skipped: test
/// `culled_depth_maps_are_the_whole_rasters`). From the frame bench's two shadowed lights,
/// LeePerrySmith's far side is 46% and 66% of its triangles; skipping it took the 2048 x 2048
/// map from 7.46 to 5.89 ms and the fitted 1024 x 1024 one from 2.76 to 2.19 ms (medians of
/// 60 alternating rounds, 2 threads).
///
/// The map is written into `buffer` (pass a previous map to recycle its memory). Where no
/// triangle reaches the view the map comes back empty (no texels), which callers read as
/// "nothing drawn", without clearing megabytes for nothing.
pub fn rasterize_depth(
    clip: &[[Vec4; 3]],
    depth: &[[f32; 3]],
    width: u32,
    height: u32,
    buffer: DepthMap,
) -> DepthMap {
    rasterize_depth_culling(clip, depth, width, height, buffer, true).0
}

/// A depth map ([`rasterize_depth`]): its texels, row-major, and where it drew.
#[derive(Default)]
pub struct DepthMap {
    pub texels: Vec<f32>,
    /// Per band of [`DEPTH_BAND`] rows, the columns `[lo, hi]` its triangles were drawn over
    /// (`lo > hi`: none); every other texel of the band is infinite. Empty where
    /// that is not known (a buffer from elsewhere). A recycled map clears only these columns:
    /// a head fills a fifth of its light's map, and clearing the whole 16 MB of a 2048 x 2048
    /// map was a sixth of its raster.
    drawn: Vec<(u32, u32)>,
    /// The width and height `drawn` is of.
    size: (u32, u32),
}

impl DepthMap {
    /// A map of `texels` whose drawn part is not known (the next raster into it clears it all).
    pub fn from_texels(texels: Vec<f32>) -> DepthMap {
        DepthMap {
            texels,
            drawn: Vec::new(),
            size: (0, 0),
        }
    }
}

/// [`rasterize_depth`], skipping the hidden triangles or not (`cull`), and how many it skipped.
fn rasterize_depth_culling(
    clip: &[[Vec4; 3]],
    depth: &[[f32; 3]],
    width: u32,
    height: u32,
    buffer: DepthMap,
    cull: bool,
) -> (DepthMap, usize) {
    let setups = setups(clip, depth, width, height);
    let DepthMap {
        texels: mut out,
        drawn: before,
        size,
    } = buffer;
    if setups.is_empty() {
        out.clear();
        return (DepthMap::from_texels(out), 0);
    }
    let bins = bin_bands(&setups, height, DEPTH_BAND);
    let wpx = width as usize;
    let n = wpx * height as usize;
    // A recycled map of this width and height that says where it drew is cleared there only,
    // any other whole (below, band by band). A recycled buffer is resized within its capacity;
    // a new one comes zeroed from the OS, untouched: its pages fault in inside the parallel
    // band tasks, not in a serial memset here.
    let before = if size == (width, height) && out.len() == n && before.len() == bins.len() {
        before
    } else {
        vec![(0, width - 1); bins.len()]
    };
    if out.capacity() >= n {
        out.resize(n, 0.0);
    } else {
        out = vec![0.0; n];
    }
    // Each band clears its own rows and rasterises into them while they are in cache: one pass
    // over the map's memory instead of two, on every core.
    let (drawn, culled): (Vec<(u32, u32)>, Vec<u32>) = out
        .par_chunks_mut(DEPTH_BAND * wpx)
        .zip(bins.par_iter())
        .zip(before.par_iter())
        .enumerate()
        .map(|(band, ((dep, bin), &(lo, hi)))| {
            if lo <= hi {
                for row in dep.chunks_mut(wpx) {
                    row[lo as usize..=hi as usize].fill(f32::INFINITY);
                }
            }
            let by0 = (band * DEPTH_BAND) as i32;
            let by1 = by0 + (dep.len() / wpx) as i32 - 1;
            let (mut culled, mut drawn) = (0, (u32::MAX, 0));
            scan::depth_band(
                &setups,
                bin,
                by0,
                by1,
                width,
                dep,
                cull,
                &mut culled,
                &mut drawn,
            );
            (drawn, culled)
        })
        .unzip();
    let culled = culled.iter().map(|&c| c as usize).sum();
    let size = (width, height);
    (
        DepthMap {
            texels: out,
            drawn,
            size,
        },
        culled,
    )
}

/// The setups that reach each band of `band` rows, in setup order (so that where two triangles
/// give a pixel the same depth, the first still wins, band by band as over the whole frame).
fn bin_bands(setups: &[Setup], height: u32, band: usize) -> Vec<Vec<u32>> {
    let mut bins: Vec<Vec<u32>> = vec![Vec::new(); (height as usize).div_ceil(band)];
    for (i, st) in setups.iter().enumerate() {
        for bin in bins
            .iter_mut()
            .take(st.y1 as usize / band + 1)
            .skip(st.y0 as usize / band)
        {
            bin.push(i as u32);
        }
    }
    bins
}

/// Rows per band of [`rasterize`]'s G-buffer (16 bytes a pixel: a band of a 2048-wide image
/// stays within L2).
const BAND: usize = 16;

/// Rows per band of [`rasterize_depth`].
pub const DEPTH_BAND: usize = 32;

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
            let d = rasterize_depth(&clip, &depth, view.width, view.height, DepthMap::default());
            // A recycled buffer (a previous frame's map; here all -1, nearer than anything
            // drawn) gives the same map bit for bit: no stale depth survives.
            let buffer = DepthMap::from_texels(vec![-1.0; d.texels.len()]);
            let again = rasterize_depth(&clip, &depth, view.width, view.height, buffer);
            assert!(
                again.texels == d.texels,
                "a recycled buffer changed the map"
            );
            let d = d.texels;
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

    /// Skipping a depth map's hidden triangles changes no texel. Random triangle soups (every
    /// orientation and size, interpenetrating, slivers among them) and a closed sphere, in an
    /// orthographic and a perspective view, are rasterised with and without the skipping and
    /// compared bit for bit; on the sphere the skipping must take most of the far side, or the
    /// comparison would prove nothing.
    #[test]
    fn culled_depth_maps_are_the_whole_rasters() {
        let unit = |i: u32| {
            let h = i.wrapping_mul(0x9E37_79B9) ^ (i >> 15);
            let h = h.wrapping_mul(0x85EB_CA6B) ^ (h >> 13);
            (h.wrapping_mul(0xC2B2_AE35) >> 8) as f32 / (1 << 24) as f32
        };
        let views = [
            View {
                view: look_at(Vec3::new(0.3, 0.2, 4.0), Vec3::ZERO, Vec3::Y),
                proj: orthographic(-1.6, 1.6, -1.6, 1.6, 0.0, 8.0),
                width: 256,
                height: 224,
            },
            View {
                view: look_at(Vec3::new(-0.5, 0.4, 3.5), Vec3::ZERO, Vec3::Y),
                proj: perspective(1.0, 1.0, 0.5, 10.0),
                width: 240,
                height: 256,
            },
        ];
        let sphere = skin_fixtures::shapes::uv_sphere(1.0, 96, 48);
        for (seed, view) in (0..6).zip(views.iter().cycle()) {
            let mut positions = Vec::new();
            for t in 0..3000u32 {
                let k = seed * 100_000 + t * 10;
                let c = Vec3::new(unit(k), unit(k + 1), unit(k + 2)) * 2.4 - 1.2;
                let size = 0.02 + 0.4 * unit(k + 3).powi(3);
                for v in 0..3 {
                    let j = k + 4 + v * 2;
                    let d = Vec3::new(unit(j) - 0.5, unit(j + 1) - 0.5, unit(j + 5) - 0.5);
                    positions.push(c + d * size);
                }
                if t % 7 == 0 {
                    // A sliver: its third corner almost on the line of the first two.
                    let n = positions.len();
                    positions[n - 1] =
                        positions[n - 3].lerp(positions[n - 2], unit(k + 9)) + Vec3::splat(1e-4);
                }
            }
            let triangles: Vec<[u32; 3]> =
                (0..3000).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect();
            let (clip, depth) = view.project(&positions, &triangles);
            let (w, h) = (view.width, view.height);
            let fresh = DepthMap::default;
            let (whole, none) = rasterize_depth_culling(&clip, &depth, w, h, fresh(), false);
            let (culled, _) = rasterize_depth_culling(&clip, &depth, w, h, fresh(), true);
            let (whole, culled) = (whole.texels, culled.texels);
            assert_eq!(none, 0);
            assert!(whole.iter().filter(|d| d.is_finite()).count() > 10_000);
            let differ = whole
                .iter()
                .zip(&culled)
                .filter(|(a, b)| a.to_bits() != b.to_bits());
            assert_eq!(
                differ.count(),
                0,
                "soup {seed}: the skipping changed texels"
            );
        }
        for view in &views {
            // Fine enough texels that the tiles along the rim (never all nearer) are few.
            let view = &View {
                width: 1024,
                height: 1024,
                ..*view
            };
            let (clip, depth) = view.project(&sphere.positions, &sphere.triangles);
            let (w, h) = (view.width, view.height);
            let (whole, _) =
                rasterize_depth_culling(&clip, &depth, w, h, DepthMap::default(), false);
            let (culled, skipped) =
                rasterize_depth_culling(&clip, &depth, w, h, DepthMap::default(), true);
            assert!(whole.texels == culled.texels, "the sphere's map changed");
            // Half the sphere faces away; all but its rim should be skipped.
            let n = sphere.triangles.len();
            assert!(skipped * 5 > n * 2, "skipped {skipped} of {n} triangles");
        }
    }

    /// A map recycled from another frame clears only the columns that frame drew, and keeps no
    /// stale depth: a sphere's map drawn into the map of a plane that filled the view (and the
    /// plane's into the sphere's) is the map drawn into a fresh buffer, bit for bit; and so is
    /// one drawn into a map of another shape with as many texels and bands (whose drawn
    /// columns say nothing of this shape's).
    #[test]
    fn a_recycled_map_keeps_no_stale_depth() {
        let view = View {
            view: look_at(Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, Vec3::Y),
            proj: orthographic(-1.5, 1.5, -1.5, 1.5, 0.0, 8.0),
            width: 200,
            height: 180,
        };
        let plane = skin_fixtures::shapes::plane(1.4, 8);
        let mut sphere = skin_fixtures::shapes::uv_sphere(0.3, 24, 12);
        for p in &mut sphere.positions {
            *p += Vec3::new(0.8, -0.7, 0.5);
        }
        let map = |m: &skin_core::mesh::Mesh, view: View, buffer| {
            let (c, d) = view.project(&m.positions, &m.triangles);
            rasterize_depth(&c, &d, view.width, view.height, buffer)
        };
        let same = |a: &DepthMap, b: &DepthMap| {
            a.texels.len() == b.texels.len()
                && a.texels
                    .iter()
                    .zip(&b.texels)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
        };
        for (first, then) in [(&plane, &sphere), (&sphere, &plane)] {
            let fresh = map(then, view, DepthMap::default());
            let recycled = map(then, view, map(first, view, DepthMap::default()));
            assert!(fresh.texels.iter().any(|d| d.is_finite()));
            assert!(same(&fresh, &recycled), "a stale depth survived");
        }
        // A map of another shape with as many texels and bands: its columns are not these.
        let (wide, tall) = (
            View {
                width: 60,
                height: 40,
                ..view
            },
            View {
                width: 50,
                height: 48,
                ..view
            },
        );
        let fresh = map(&sphere, tall, DepthMap::default());
        let recycled = map(&sphere, tall, map(&plane, wide, DepthMap::default()));
        assert!(
            same(&fresh, &recycled),
            "a stale depth survived a change of shape"
        );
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
        let depth = rasterize_depth(&c, &d, 16, 16, DepthMap::default());
        assert!(depth.texels[8 * 16 + 8].is_finite());
    }
}
