//! Front scatter (paper 3.1) and back scatter (paper 3.2) sixteen samples at a time ([`W`]):
//! the frame pass's hot loops.
//!
//! The samples of one point are gathered sixteen at a time: each sample's position, normal and
//! irradiance interpolated from its corners (one SIMD register per attribute), spread into
//! struct-of-arrays lanes; then the rest of the per-sample formula of
//! [`skin_core::model::front_scatter_sample`] runs lane-parallel on fixed-size arrays: the
//! renormalised shading normal, the distance, the concave attenuation and the kernel's three
//! `exp`. Written as plain loops over `[f32; 16]`, which the compiler turns into SIMD: one
//! 512-bit register a lane array in an AVX-512 copy, two 256-bit ones in an AVX2 copy (each
//! chosen at run time where the CPU has it), four 128-bit SSE2 ones (the x86-64 baseline)
//! otherwise, scalar elsewhere. No allocation, no intrinsics.
//!
//! A sample on a terminator's triangle adds the triangle's correction to its interpolated
//! irradiance while gathering ([`crate::scatter::Terminator`]). One across a shadow edge
//! ([`crate::scatter::SampleIrradiance::LookedUp`]) is set aside, and the set-aside samples are
//! evaluated with their shadow lookups sixteen at a time
//! ([`crate::lighting::Lighting::irradiance_known_lanes`]) and summed in chunks of their own. An
//! interpolated normal that vanishes is handled apart, after the lanes, with the triangle's
//! geometric normal, as [`skin_core::mesh::Mesh::shading_normal`] does.

use crate::packed::{HotSample, PackedVertex};
use crate::scatter::FrameSurface;
use glam::{Mat4, Vec3, Vec3A, Vec4};
use skin_core::fastmath::exp1;
use skin_core::kernel::KernelProfile;
use skin_core::model::BackCone;
use skin_core::widest_simd_fn;

/// Lanes per chunk of samples: sixteen, one AVX-512 register of `f32`. On LeePerrySmith at
/// 64/32 (the scatter over every point, medians of eight alternating runs) the AVX-512 copy took
/// 5.83 ms with eight lanes and 5.00 with sixteen, at 512/64 28.2 and 22.6 ms; the AVX2 copy
/// (forced on the same CPU) 5.92 and 6.01 ms. The lane count is the same in every copy, so that
/// the sums do not depend on the CPU.
pub const W: usize = 16;

/// Per-point constants of the front sum.
pub struct FrontPoint {
    pub p: Vec3,
    pub n: Vec3,
}

/// Per-frame constants: the kernel at frame time and where the irradiance comes from.
pub struct FrontFrame<'a> {
    pub kernel: &'a KernelProfile,
    pub verts: &'a [PackedVertex],
    /// Per triangle `dA'/dUV` and its terminator record ([`TriangleWeight`]).
    pub tri_w: &'a [TriangleWeight],
    pub surf: &'a FrameSurface<'a>,
}

/// A frame triangle as the gathers read it: `dA'/dUV`, its sign bit set where E is looked up
/// rather than interpolated, and the place of its [`crate::scatter::Terminator`] record (the
/// zero record, [`crate::scatter::NO_TERMINATOR`], if none): one load where the weight and a
/// second array's index were two (the scatter over every point 2% faster at 64/32, 5% at
/// 512/64).
#[derive(Debug, Clone, Copy)]
#[repr(C, align(8))]
pub struct TriangleWeight {
    pub w: f32,
    pub terminator: u32,
}

/// A chunk of samples, struct of arrays: position, interpolated (not yet renormalised) normal and
/// irradiance at each sample, component by component.
#[derive(Default)]
struct Lanes {
    x: [[f32; W]; 3],
    m: [[f32; W]; 3],
    e: [[f32; W]; 3],
    /// `dA'/dUV / pdf_uv`; 0 in an unused lane or a sample outside the domain.
    w: [f32; W],
    /// 1 where `e` is interpolated (and is renormalised with the normal), 0 where it was
    /// evaluated at the sample.
    interp: [f32; W],
    /// The sample's frame triangle.
    tri: [u32; W],
}

impl Lanes {
    /// An unused lane: weight 0 and harmless finite values, so it computes no NaN.
    #[inline(always)]
    fn clear_lane(&mut self, i: usize) {
        self.w[i] = 0.0;
        self.interp[i] = 0.0;
        self.tri[i] = 0;
        for k in 0..3 {
            self.x[k][i] = 0.0;
            self.m[k][i] = 1.0;
            self.e[k][i] = 0.0;
        }
    }

    /// Lane `j` of `from`, gathered and waiting for its lookups, into lane `i`.
    #[inline(always)]
    fn take_lane(&mut self, i: usize, from: &Lanes, j: usize) {
        self.w[i] = from.w[j];
        self.interp[i] = 0.0;
        self.tri[i] = from.tri[j];
        for k in 0..3 {
            self.x[k][i] = from.x[k][j];
            self.m[k][i] = from.m[k][j];
        }
    }
}

widest_simd_fn! {
    /// Sum over `samples` of `E(x) R(|P - x|) Ca(P, x) dA'/dUV / pdf_uv` (paper 3.1; divide by
    /// K for front), in the widest SIMD the CPU has.
    pub fn front_sum(pt: &FrontPoint, samples: &[HotSample], fr: &FrontFrame) -> Vec3 {
        front_sum_lanes(pt, samples, fr)
    }
}

/// The body of each of [`front_sum`]'s copies.
///
/// Samples across a shadow edge are set aside as the chunks reach them and summed in chunks of
/// their own once a chunk's worth are waiting (and at the end), their lookups a chunk at once
/// ([`look_up`]): they are 5% of LeePerrySmith's samples, a lane or two of the chunks that have
/// any, and one at a time their lookups took a quarter of the front's time.
#[inline(always)]
fn front_sum_lanes(pt: &FrontPoint, samples: &[HotSample], fr: &FrontFrame) -> Vec3 {
    // R(0) per channel, once: evaluated inside `accumulate`, its `exp` ran for every chunk.
    let norm = fr.kernel.eval(0.0);
    let mut acc = [[0.0f32; W]; 3];
    let mut lanes = Lanes::default();
    let mut waiting = Lanes::default();
    let mut n_waiting = 0;
    for chunk in samples.chunks(W) {
        let mut set_aside = gather(&mut lanes, chunk, fr);
        while set_aside != 0 {
            let i = set_aside.trailing_zeros() as usize;
            set_aside &= set_aside - 1;
            waiting.take_lane(n_waiting, &lanes, i);
            lanes.w[i] = 0.0; // summed with the waiting lanes instead
            n_waiting += 1;
            if n_waiting == W {
                n_waiting = 0;
                look_up(&mut waiting, u32::MAX >> (32 - W), fr.surf);
                chunk_sum(&mut acc, &waiting, pt, fr, norm);
            }
        }
        chunk_sum(&mut acc, &lanes, pt, fr, norm);
    }
    if n_waiting > 0 {
        for j in n_waiting..W {
            waiting.clear_lane(j);
        }
        look_up(&mut waiting, (1 << n_waiting) - 1, fr.surf);
        chunk_sum(&mut acc, &waiting, pt, fr, norm);
    }
    let sum = |c: usize| acc[c].iter().sum::<f32>();
    Vec3::new(sum(0), sum(1), sum(2))
}

/// One gathered chunk into `acc`: the per-sample formula on all its lanes, then the lanes
/// whose normal vanished, apart with the triangle's geometric normal.
#[inline(always)]
fn chunk_sum(acc: &mut [[f32; W]; 3], l: &Lanes, pt: &FrontPoint, fr: &FrontFrame, norm: Vec3) {
    let mut bad = accumulate(acc, l, pt, fr.kernel, norm, fr.surf.ambient_e);
    while bad != 0 {
        let i = bad.trailing_zeros() as usize;
        bad &= bad - 1;
        if l.w[i] > 0.0 {
            let g = fr.surf.face_normal[l.tri[i] as usize];
            let c = degenerate_lane(l, i, pt, fr.kernel, g);
            for (k, a) in acc.iter_mut().enumerate() {
                a[i] += c[k];
            }
        }
    }
}

/// The irradiance of the lanes in `mask` evaluated at their samples with their shadow lookups
/// ([`crate::lighting::Lighting::irradiance_known_lanes`]), from their positions and their
/// un-normalised normals: a vanished normal is the triangle's geometric normal, as
/// `Mesh::shading_normal` has it.
#[inline(always)]
fn look_up(l: &mut Lanes, mask: u32, surf: &FrameSurface) {
    let n = shading_normals(&l.m, &l.tri, mask, surf);
    let sig = l.tri.map(|t| surf.tri_sig[t as usize]);
    surf.lighting
        .irradiance_known_lanes(&l.x, &n, &sig, mask, &mut l.e);
}

/// The unit normals of the lanes in `mask` (`m` normalised, or the triangle's geometric normal
/// where `m` vanishes, as `Vec3A::try_normalize` decides it); the other lanes' are garbage.
#[inline(always)]
fn shading_normals(
    m: &[[f32; W]; 3],
    tri: &[u32; W],
    mask: u32,
    surf: &FrameSurface,
) -> [[f32; W]; 3] {
    // Without branches (a `&&` or a bit set inside this loop kept it scalar).
    let mut rcp = [0.0f32; W];
    for j in 0..W {
        rcp[j] = 1.0 / (m[0][j] * m[0][j] + m[1][j] * m[1][j] + m[2][j] * m[2][j]).sqrt();
    }
    let mut n = [[0.0f32; W]; 3];
    for k in 0..3 {
        for j in 0..W {
            n[k][j] = m[k][j] * rcp[j];
        }
    }
    let mut vanished = 0u32;
    for (j, r) in rcp.iter().enumerate() {
        vanished |= (!((*r <= f32::MAX) & (*r > 0.0)) as u32) << j;
    }
    let mut left = mask & vanished;
    while left != 0 {
        let j = left.trailing_zeros() as usize;
        left &= left - 1;
        let g = surf.face_normal[tri[j] as usize];
        for k in 0..3 {
            n[k][j] = g[k];
        }
    }
    n
}

/// Fill the lanes from up to [`W`] samples (unused lanes get weight 0). The corners are
/// interpolated here, one SIMD register per attribute (positions, normals and irradiance sit in
/// `Vec3A`s), and only the results are spread into lanes, by transposes ([`spread`]). A sample
/// across a terminator adds its triangle's correction ([`crate::scatter::Terminator`]). Returns
/// the lanes across a shadow edge, whose irradiance is to be looked up ([`look_up`]). (Those
/// outside the domain are looked up too, and weighted 0 with the others: testing each one's
/// normalised normal here took more time than their lookups.)
#[inline(always)]
fn gather(l: &mut Lanes, chunk: &[HotSample], fr: &FrontFrame) -> u32 {
    let mut set_aside = 0;
    // Position, normal and irradiance of each sample as a row, spread into lanes by transposes.
    let mut rows = [[Vec4::ZERO; W]; 3];
    #[allow(clippy::needless_range_loop)] // one index over the lanes and the rows
    for i in 0..W {
        let Some(s) = chunk.get(i) else {
            // An unused lane (see `Lanes::clear_lane`).
            l.w[i] = 0.0;
            l.interp[i] = 0.0;
            l.tri[i] = 0;
            rows[1][i] = Vec4::ONE;
            continue;
        };
        let (a, b, c) = (
            &fr.verts[s.v[0] as usize],
            &fr.verts[s.v[1] as usize],
            &fr.verts[s.v[2] as usize],
        );
        let b0 = 1.0 - s.b1 - s.b2;
        let x = a.p * b0 + b.p * s.b1 + c.p * s.b2;
        let m = a.n * b0 + b.n * s.b1 + c.n * s.b2;
        let tw = fr.tri_w[s.tri as usize];
        l.w[i] = tw.w.abs() * s.inv_pdf;
        l.tri[i] = s.tri;
        let (e, looked_up) = interpolated_e(fr.surf, s, b0, tw, [a, b, c]);
        l.interp[i] = if looked_up { 0.0 } else { 1.0 };
        set_aside |= (looked_up as u32) << i;
        rows[0][i] = x.extend(0.0);
        rows[1][i] = m.extend(0.0);
        rows[2][i] = e.extend(0.0);
    }
    spread(&rows[0], &mut l.x);
    spread(&rows[1], &mut l.m);
    spread(&rows[2], &mut l.e);
    set_aside
}

/// A sample's irradiance from its corners (before the renormalisation the lanes do), with its
/// triangle's terminator correction (zero on a triangle without one,
/// [`crate::scatter::NO_TERMINATOR`]), and whether it is to be evaluated at the sample instead (a shadow edge:
/// [`crate::scatter::SampleIrradiance::LookedUp`]; its E here is finite and unused). No
/// branch: `tw` is the sample's triangle's [`TriangleWeight`].
#[inline(always)]
fn interpolated_e(
    surf: &FrameSurface,
    s: &HotSample,
    b0: f32,
    tw: TriangleWeight,
    [a, b, c]: [&PackedVertex; 3],
) -> (Vec3A, bool) {
    let t = &surf.terminators[tw.terminator as usize];
    let e = a.e * b0 + b.e * s.b1 + c.e * s.b2 + t.correction(b0, s.b1, s.b2);
    (e, tw.w.is_sign_negative())
}

/// [`W`] rows (a sample's x, y, z and a spare) into three lanes of `W`, four rows at a time
/// by a 4 x 4 transpose (eight shuffles, three 16-byte stores). Spreading each sample's
/// components into the lanes one by one took nine scalar stores and six extracts a sample, and
/// the lanes' 32-byte loads that followed waited on those stores.
#[inline(always)]
fn spread(rows: &[Vec4; W], lanes: &mut [[f32; W]; 3]) {
    for h in 0..W / 4 {
        let r = &rows[4 * h..4 * h + 4];
        let t = Mat4::from_cols(r[0], r[1], r[2], r[3]).transpose();
        lanes[0][4 * h..4 * h + 4].copy_from_slice(&t.x_axis.to_array());
        lanes[1][4 * h..4 * h + 4].copy_from_slice(&t.y_axis.to_array());
        lanes[2][4 * h..4 * h + 4].copy_from_slice(&t.z_axis.to_array());
    }
}

/// The contribution of lane `i` computed on its own, with the triangle's geometric normal: for a
/// sample whose interpolated normal vanishes (the lanes give it no weight).
#[cold]
#[inline(never)]
fn degenerate_lane(l: &Lanes, i: usize, pt: &FrontPoint, kernel: &KernelProfile, g: Vec3) -> Vec3 {
    let x = Vec3::new(l.x[0][i], l.x[1][i], l.x[2][i]);
    let e = Vec3::new(l.e[0][i], l.e[1][i], l.e[2][i]);
    skin_core::model::front_scatter_sample(pt.p, pt.n, x, g, e, kernel, l.w[i])
}

/// The per-sample formula on a chunk's lanes, added into `acc` (per channel, per lane), interpolated
/// irradiance renormalised with the normal (`ambient` the part it leaves alone; `norm` is
/// `R(0)`, the kernel's factor before its `exp`). Returns the lanes whose interpolated normal
/// vanished (given no weight here).
#[inline(always)]
fn accumulate(
    acc: &mut [[f32; W]; 3],
    l: &Lanes,
    pt: &FrontPoint,
    kernel: &KernelProfile,
    norm: Vec3,
    ambient: Vec3,
) -> u32 {
    let mut rcps = [0.0f32; W];
    let (p, n) = (pt.p, pt.n);
    let neg_s = -kernel.s;
    for i in 0..W {
        // Plain expressions only: a closure or `array::from_fn` here would be compiled outside
        // the AVX2 copy and called per lane.
        let (x0, x1, x2) = (l.x[0][i], l.x[1][i], l.x[2][i]);
        let (m0, m1, m2) = (l.m[0][i], l.m[1][i], l.m[2][i]);
        let (e0, e1, e2) = (l.e[0][i], l.e[1][i], l.e[2][i]);
        // Renormalised shading normal at the sample.
        let rcp = 1.0 / (m0 * m0 + m1 * m1 + m2 * m2).sqrt();
        rcps[i] = rcp;
        // Interpolated E renormalised: A + (E - A) / |m| (a vanished normal keeps E, as the
        // plain implementation does).
        let fix = if rcp <= f32::MAX {
            l.interp[i] * (rcp - 1.0)
        } else {
            0.0
        };
        let e0 = e0 + (e0 - ambient.x) * fix;
        let e1 = e1 + (e1 - ambient.y) * fix;
        let e2 = e2 + (e2 - ambient.z) * fix;
        let cos_n = (n.x * m0 + n.y * m1 + n.z * m2) * rcp;
        let (dx, dy, dz) = (p.x - x0, p.y - x1, p.z - x2);
        let d = (dx * dx + dy * dy + dz * dz).sqrt();
        let n_dot_l = if d > 0.0 {
            (n.x * dx + n.y * dy + n.z * dz) / d
        } else {
            0.0
        };
        // Concave attenuation (paper 3.1.0), as skin_core::model::concave_attenuation.
        let ca = (1.0 - (1.0 - cos_n) * (1.0 - n_dot_l) * 0.5).clamp(0.0, 1.0);
        // Outside the domain on this frame (N . Nx <= 0), or a vanished normal (rcp infinite or
        // NaN, handled apart): no contribution.
        let w = if cos_n > 0.0 && rcp <= f32::MAX {
            ca * l.w[i]
        } else {
            0.0
        };
        acc[0][i] += e0 * (norm.x * exp1(neg_s.x * d)) * w;
        acc[1][i] += e1 * (norm.y * exp1(neg_s.y * d)) * w;
        acc[2][i] += e2 * (norm.z * exp1(neg_s.z * d)) * w;
    }
    let mut bad = 0;
    for (i, r) in rcps.iter().enumerate() {
        bad |= ((r.is_nan() || *r > f32::MAX) as u32) << i;
    }
    bad
}

/// Per-frame constants of the back sum (paper 3.2 with the cone check and reweighting of
/// [`crate::scatter`]'s module comment).
pub struct BackFrame<'a> {
    pub verts: &'a [PackedVertex],
    /// As in [`FrontFrame`].
    pub tri_w: &'a [TriangleWeight],
    /// Per triangle: geometric normal (xyz) and longest edge (w).
    pub tri_geo: &'a [Vec4],
    pub surf: &'a FrameSurface<'a>,
    pub cone: BackCone,
    /// `-s` per channel.
    pub neg_s: Vec3,
    /// Reweighted by the Jacobian of the rest density (else the paper's plain mean).
    pub reweighted: bool,
}

/// A chunk of back hits, struct of arrays.
#[derive(Default)]
struct BackLanes {
    /// The hit point and `x - P`.
    x: [[f32; W]; 3],
    d: [[f32; W]; 3],
    /// The interpolated normal before normalisation, and 1 where `e` is interpolated (and is
    /// renormalised with it), 0 where it was evaluated at the hit.
    m: [[f32; W]; 3],
    interp: [f32; W],
    e: [[f32; W]; 3],
    /// The hit triangle's geometric normal, and its longest edge at the rest tessellation's
    /// scale (the contact floor's unit).
    g: [[f32; W]; 3],
    edge: [f32; W],
    /// `dA'/dUV / pdf_uv` (reweighted) or 1 (plain); 0 in an unused lane.
    w: [f32; W],
    /// The hit's frame triangle.
    tri: [u32; W],
}

widest_simd_fn! {
    /// Sum over a point's cached back hits of `E(x) exp(-s |P - x|) w` (paper 3.2; times Kb / M
    /// for back), the hits that left P's cone counting as misses, in the widest SIMD the CPU
    /// has.
    pub fn back_sum(pt: &FrontPoint, samples: &[HotSample], fr: &BackFrame) -> Vec3 {
        back_sum_lanes(pt, samples, fr)
    }
}

/// The body of each of [`back_sum`]'s copies. Hits across a shadow edge wait for their lookups
/// as the front's samples do ([`front_sum_lanes`]).
#[inline(always)]
fn back_sum_lanes(pt: &FrontPoint, samples: &[HotSample], fr: &BackFrame) -> Vec3 {
    let mut acc = [[0.0f32; W]; 3];
    let mut l = BackLanes::default();
    let mut waiting = BackLanes::default();
    let mut n_waiting = 0;
    for chunk in samples.chunks(W) {
        let mut set_aside = back_gather(&mut l, chunk, pt, fr);
        while set_aside != 0 {
            let i = set_aside.trailing_zeros() as usize;
            set_aside &= set_aside - 1;
            waiting.take_lane(n_waiting, &l, i);
            l.w[i] = 0.0; // summed with the waiting lanes instead
            n_waiting += 1;
            if n_waiting == W {
                n_waiting = 0;
                back_look_up(&mut waiting, u32::MAX >> (32 - W), fr.surf);
                back_accumulate(&mut acc, &waiting, pt, fr);
            }
        }
        back_accumulate(&mut acc, &l, pt, fr);
    }
    if n_waiting > 0 {
        for j in n_waiting..W {
            waiting.clear_lane(j);
        }
        back_look_up(&mut waiting, (1 << n_waiting) - 1, fr.surf);
        back_accumulate(&mut acc, &waiting, pt, fr);
    }
    let sum = |c: usize| acc[c].iter().sum::<f32>();
    Vec3::new(sum(0), sum(1), sum(2))
}

impl BackLanes {
    /// An unused lane: weight 0 and harmless finite values (`x - P` of length 1).
    #[inline(always)]
    fn clear_lane(&mut self, i: usize) {
        self.w[i] = 0.0;
        self.interp[i] = 0.0;
        self.edge[i] = 0.0;
        self.tri[i] = 0;
        for k in 0..3 {
            self.x[k][i] = 0.0;
            self.d[k][i] = if k == 0 { 1.0 } else { 0.0 };
            self.m[k][i] = 1.0;
            self.e[k][i] = 0.0;
            self.g[k][i] = 0.0;
        }
    }

    /// Lane `j` of `from`, gathered and waiting for its lookups, into lane `i`.
    #[inline(always)]
    fn take_lane(&mut self, i: usize, from: &BackLanes, j: usize) {
        self.w[i] = from.w[j];
        self.interp[i] = 0.0;
        self.edge[i] = from.edge[j];
        self.tri[i] = from.tri[j];
        for k in 0..3 {
            self.x[k][i] = from.x[k][j];
            self.d[k][i] = from.d[k][j];
            self.m[k][i] = from.m[k][j];
            self.g[k][i] = from.g[k][j];
        }
    }
}

/// Fill the lanes from up to [`W`] hits, as the front's [`gather`]: hit point, normal,
/// irradiance and geometric normal as rows, spread into lanes by transposes. Returns the lanes
/// across a shadow edge, whose irradiance is to be looked up ([`back_look_up`]).
#[inline(always)]
fn back_gather(l: &mut BackLanes, chunk: &[HotSample], pt: &FrontPoint, fr: &BackFrame) -> u32 {
    let p = Vec3A::from(pt.p);
    let mut set_aside = 0;
    let mut rows = [[Vec4::ZERO; W]; 4];
    #[allow(clippy::needless_range_loop)] // one index over the lanes and the rows
    for i in 0..W {
        let Some(s) = chunk.get(i) else {
            // An unused lane (see `BackLanes::clear_lane`).
            l.w[i] = 0.0;
            l.interp[i] = 0.0;
            l.edge[i] = 0.0;
            l.tri[i] = 0;
            rows[0][i] = (p + Vec3A::X).extend(0.0);
            rows[1][i] = Vec4::ONE;
            continue;
        };
        let (a, b, c) = (
            &fr.verts[s.v[0] as usize],
            &fr.verts[s.v[1] as usize],
            &fr.verts[s.v[2] as usize],
        );
        let b0 = 1.0 - s.b1 - s.b2;
        let x = a.p * b0 + b.p * s.b1 + c.p * s.b2;
        let m = a.n * b0 + b.n * s.b1 + c.n * s.b2;
        let t = s.tri as usize;
        let geo = fr.tri_geo[t];
        let tw = fr.tri_w[t];
        l.tri[i] = s.tri;
        let (e, looked_up) = interpolated_e(fr.surf, s, b0, tw, [a, b, c]);
        l.interp[i] = if looked_up { 0.0 } else { 1.0 };
        set_aside |= (looked_up as u32) << i;
        l.w[i] = if fr.reweighted {
            tw.w.abs() * s.inv_pdf
        } else {
            1.0
        };
        rows[0][i] = x.extend(0.0);
        rows[1][i] = m.extend(0.0);
        rows[2][i] = e.extend(0.0);
        rows[3][i] = geo;
        l.edge[i] = geo.w * s.floor_scale;
    }
    spread(&rows[0], &mut l.x);
    spread(&rows[1], &mut l.m);
    spread(&rows[2], &mut l.e);
    spread(&rows[3], &mut l.g);
    for k in 0..3 {
        for i in 0..W {
            l.d[k][i] = l.x[k][i] - p[k];
        }
    }
    set_aside
}

/// The irradiance of the back lanes in `mask` at their hits with their shadow lookups, as the
/// front's [`look_up`].
#[inline(always)]
fn back_look_up(l: &mut BackLanes, mask: u32, surf: &FrameSurface) {
    let n = shading_normals(&l.m, &l.tri, mask, surf);
    let sig = l.tri.map(|t| surf.tri_sig[t as usize]);
    surf.lighting
        .irradiance_known_lanes(&l.x, &n, &sig, mask, &mut l.e);
}

/// [`BackCone::hit_density`], [`BackCone::keeps`] and [`skin_core::model::back_scatter_sample`]
/// on a chunk's lanes.
#[inline(always)]
fn back_accumulate(acc: &mut [[f32; W]; 3], l: &BackLanes, pt: &FrontPoint, fr: &BackFrame) {
    let n = pt.n;
    let pdf = fr.cone.pdf();
    let keep_cos = fr.cone.keep_cos();
    let s = fr.neg_s;
    let ambient = fr.surf.ambient_e;
    #[allow(clippy::needless_range_loop)] // one index over several arrays: the vectorised form
    for i in 0..W {
        let (dx, dy, dz) = (l.d[0][i], l.d[1][i], l.d[2][i]);
        let d2 = dx * dx + dy * dy + dz * dz;
        let d = d2.sqrt();
        let inv = 1.0 / d;
        let (wx, wy, wz) = (dx * inv, dy * inv, dz * inv);
        let floor = BackCone::NEAR_FLOOR * l.edge[i];
        let contact = d2 < floor * floor;
        let cos = if contact {
            1.0
        } else {
            (l.g[0][i] * wx + l.g[1][i] * wy + l.g[2][i] * wz).abs()
        };
        let dist2 = if contact { floor * floor } else { d2 };
        let density = pdf * cos.max(BackCone::COS_FLOOR) / dist2;
        // Still inside the frame's cone around -N, and a real hit (d2 > 0, not NaN).
        let kept = -(n.x * wx + n.y * wy + n.z * wz) >= keep_cos && d2 > 0.0;
        let w = if !kept {
            0.0
        } else if fr.reweighted {
            density * l.w[i]
        } else {
            l.w[i]
        };
        // Interpolated E renormalised, as in the front sum.
        let (m0, m1, m2) = (l.m[0][i], l.m[1][i], l.m[2][i]);
        let rcp = 1.0 / (m0 * m0 + m1 * m1 + m2 * m2).sqrt();
        let fix = if rcp <= f32::MAX {
            l.interp[i] * (rcp - 1.0)
        } else {
            0.0
        };
        let e0 = l.e[0][i] + (l.e[0][i] - ambient.x) * fix;
        let e1 = l.e[1][i] + (l.e[1][i] - ambient.y) * fix;
        let e2 = l.e[2][i] + (l.e[2][i] - ambient.z) * fix;
        acc[0][i] += e0 * exp1(s.x * d) * w;
        acc[1][i] += e1 * exp1(s.y * d) * w;
        acc[2][i] += e2 * exp1(s.z * d) * w;
    }
}
