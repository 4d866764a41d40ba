//! Procedural meshes with known answers: a flat grid, a UV sphere, a slab. Tests build their
//! analytic cases from these, and the fixture generator builds the demo from them, so every
//! mesh the project ships or checks against is made by its own code.

use glam::{Vec2, Vec3};
use skin_core::mesh::{Mesh, Primitive};
use std::f32::consts::PI;

/// A single skin primitive from raw arrays. Normals are computed (area-weighted, welded by
/// position) where `normals` is None; tangents always.
pub fn mesh_from_parts(
    positions: Vec<Vec3>,
    uvs: Vec<Vec2>,
    normals: Option<Vec<Vec3>>,
    triangles: Vec<[u32; 3]>,
) -> Mesh {
    let n = positions.len();
    let nt = triangles.len();
    let mut m = Mesh {
        normals: normals.unwrap_or_else(|| vec![Vec3::NAN; n]),
        positions,
        uvs,
        tangents: vec![Vec3::X; n],
        tri_primitive: vec![0; nt],
        triangles,
        primitives: vec![Primitive {
            label: "mesh 'procedural' primitive 0".into(),
            mesh_name: "procedural".into(),
            material_name: "skin".into(),
            is_skin: true,
            first_vertex: 0,
            vertex_count: n as u32,
            first_triangle: 0,
            triangle_count: nt as u32,
            material: None,
        }],
        uv1: Vec::new(),
        normal_tangents: Vec::new(),
    };
    m.repair_normals(true);
    m.compute_tangents();
    m
}

/// An `n x n` grid of quads spanning `[-half, half]^2` on z = 0, normal +Z, uv over `[0,1]^2`.
pub fn plane(half: f32, n: u32) -> Mesh {
    let n = n.max(1) as usize;
    let mut pos = Vec::new();
    let mut uvs = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let uv = Vec2::new(i as f32 / n as f32, j as f32 / n as f32);
            pos.push(Vec3::new(
                (uv.x * 2.0 - 1.0) * half,
                (uv.y * 2.0 - 1.0) * half,
                0.0,
            ));
            uvs.push(uv);
        }
    }
    let idx = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut tris = Vec::new();
    for j in 0..n {
        for i in 0..n {
            tris.push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
            tris.push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
        }
    }
    let normals = vec![Vec3::Z; pos.len()];
    mesh_from_parts(pos, uvs, Some(normals), tris)
}

/// A UV sphere: `segments` around, `rings` from pole to pole, a seam at u = 0 = 1 (duplicated
/// vertices) and one vertex per segment at each pole (so no UV triangle is degenerate). Normals
/// are the exact sphere normals.
pub fn uv_sphere(radius: f32, segments: u32, rings: u32) -> Mesh {
    let (seg, rings) = (segments.max(3) as usize, rings.max(2) as usize);
    let mut pos = Vec::new();
    let mut uvs = Vec::new();
    let mut nrm = Vec::new();
    // Interior rings 1..rings-1 with seg+1 vertices (seam duplicated).
    for r in 1..rings {
        let theta = PI * r as f32 / rings as f32;
        for s in 0..=seg {
            let phi = 2.0 * PI * s as f32 / seg as f32;
            let n = Vec3::new(
                theta.sin() * phi.cos(),
                theta.cos(),
                -theta.sin() * phi.sin(),
            );
            pos.push(n * radius);
            nrm.push(n);
            uvs.push(Vec2::new(
                s as f32 / seg as f32,
                1.0 - r as f32 / rings as f32,
            ));
        }
    }
    let ring = |r: usize, s: usize| ((r - 1) * (seg + 1) + s) as u32;
    let mut tris = Vec::new();
    for r in 1..rings - 1 {
        for s in 0..seg {
            tris.push([ring(r, s), ring(r + 1, s), ring(r + 1, s + 1)]);
            tris.push([ring(r, s), ring(r + 1, s + 1), ring(r, s + 1)]);
        }
    }
    // Poles: one vertex per segment, uv at the segment's middle.
    for (pole_y, r, v) in [(1.0_f32, 1usize, 1.0_f32), (-1.0, rings - 1, 0.0)] {
        for s in 0..seg {
            let i = pos.len() as u32;
            pos.push(Vec3::new(0.0, pole_y * radius, 0.0));
            nrm.push(Vec3::new(0.0, pole_y, 0.0));
            uvs.push(Vec2::new((s as f32 + 0.5) / seg as f32, v));
            if pole_y > 0.0 {
                tris.push([i, ring(r, s), ring(r, s + 1)]);
            } else {
                tris.push([i, ring(r, s + 1), ring(r, s)]);
            }
        }
    }
    mesh_from_parts(pos, uvs, Some(nrm), tris)
}

/// An open cylinder of radius `radius` around the y axis, from y = 0 to y = `length`:
/// `segments` around, `rings` along, a seam at u = 0 = 1 (duplicated vertices), uv = (angle /
/// 2 pi, y / length), exact outward normals. Curved across, straight along: the tangent chords of
/// the MIS sampler's B1/B2 axes meet it, which a plane never gives them.
pub fn cylinder(radius: f32, length: f32, segments: u32, rings: u32) -> Mesh {
    let (seg, rings) = (segments.max(3) as usize, rings.max(1) as usize);
    let mut pos = Vec::new();
    let mut uvs = Vec::new();
    let mut nrm = Vec::new();
    for r in 0..=rings {
        let v = r as f32 / rings as f32;
        for s in 0..=seg {
            let u = s as f32 / seg as f32;
            let phi = 2.0 * PI * u;
            let n = Vec3::new(phi.cos(), 0.0, -phi.sin());
            pos.push(n * radius + Vec3::Y * (v * length));
            nrm.push(n);
            uvs.push(Vec2::new(u, v));
        }
    }
    let idx = |r: usize, s: usize| (r * (seg + 1) + s) as u32;
    let mut tris = Vec::new();
    for r in 0..rings {
        for s in 0..seg {
            tris.push([idx(r, s), idx(r, s + 1), idx(r + 1, s + 1)]);
            tris.push([idx(r, s), idx(r + 1, s + 1), idx(r + 1, s)]);
        }
    }
    mesh_from_parts(pos, uvs, Some(nrm), tris)
}

/// A closed box slab `[-half, half]^2 x [0, thickness]`: top face (+Z) and bottom face (-Z) as
/// `n x n` grids, and four side walls. UV charts: top in u < 0.5, bottom in u > 0.5, walls on a
/// thin strip, none overlapping.
pub fn slab(half: f32, thickness: f32, n: u32) -> Mesh {
    let n = n.max(1) as usize;
    let mut pos = Vec::new();
    let mut uvs = Vec::new();
    let mut nrm = Vec::new();
    let mut tris = Vec::new();
    let mut face = |corner: Vec3,
                    du: Vec3,
                    dv: Vec3,
                    normal: Vec3,
                    uv0: Vec2,
                    uv_size: Vec2,
                    nu: usize,
                    nv: usize| {
        let base = pos.len() as u32;
        for j in 0..=nv {
            for i in 0..=nu {
                let (a, b) = (i as f32 / nu as f32, j as f32 / nv as f32);
                pos.push(corner + du * a + dv * b);
                nrm.push(normal);
                uvs.push(uv0 + uv_size * Vec2::new(a, b));
            }
        }
        let idx = |i: usize, j: usize| base + (j * (nu + 1) + i) as u32;
        for j in 0..nv {
            for i in 0..nu {
                tris.push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
                tris.push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            }
        }
    };
    let h = half;
    let t = thickness;
    let w = 2.0 * h;
    // Top (+Z): u along +x, v along +y: counter-clockwise seen from +Z.
    face(
        Vec3::new(-h, -h, t),
        Vec3::X * w,
        Vec3::Y * w,
        Vec3::Z,
        Vec2::new(0.0, 0.0),
        Vec2::new(0.45, 0.9),
        n,
        n,
    );
    // Bottom (-Z): u along +y, v along +x, so the winding faces -Z.
    face(
        Vec3::new(-h, -h, 0.0),
        Vec3::Y * w,
        Vec3::X * w,
        -Vec3::Z,
        Vec2::new(0.5, 0.0),
        Vec2::new(0.45, 0.9),
        n,
        n,
    );
    // Walls.
    let walls = [
        (Vec3::new(-h, -h, 0.0), Vec3::X * w, Vec3::Z * t, -Vec3::Y),
        (Vec3::new(h, -h, 0.0), Vec3::Y * w, Vec3::Z * t, Vec3::X),
        (Vec3::new(h, h, 0.0), -Vec3::X * w, Vec3::Z * t, Vec3::Y),
        (Vec3::new(-h, h, 0.0), -Vec3::Y * w, Vec3::Z * t, -Vec3::X),
    ];
    for (k, (c, du, dv, nn)) in walls.into_iter().enumerate() {
        face(
            c,
            du,
            dv,
            nn,
            Vec2::new(0.24 * k as f32, 0.92),
            Vec2::new(0.22, 0.06),
            n,
            1,
        );
    }
    mesh_from_parts(pos, uvs, Some(nrm), tris)
}

/// Append `part` to `into` as a new skin primitive named `name`.
pub fn append_part(into: &mut Mesh, part: &Mesh, name: &str) {
    let base = into.positions.len() as u32;
    let first_triangle = into.triangles.len() as u32;
    into.positions.extend(&part.positions);
    into.normals.extend(&part.normals);
    into.uvs.extend(&part.uvs);
    into.tangents.extend(&part.tangents);
    into.triangles
        .extend(part.triangles.iter().map(|t| t.map(|i| i + base)));
    let prim = into.primitives.len() as u32;
    into.tri_primitive
        .extend(std::iter::repeat_n(prim, part.triangles.len()));
    into.primitives.push(Primitive {
        label: format!("mesh 'bust' primitive {prim} ({name})"),
        mesh_name: "bust".into(),
        material_name: name.into(),
        is_skin: true,
        first_vertex: base,
        vertex_count: part.positions.len() as u32,
        first_triangle,
        triangle_count: part.triangles.len() as u32,
        material: None,
    });
}

/// Map a part's uvs from [0,1]^2 into the box `lo..hi` of the layout.
fn place_uv(m: &mut Mesh, lo: Vec2, hi: Vec2) {
    for uv in &mut m.uvs {
        *uv = lo + *uv * (hi - lo);
    }
}

/// The demo's procedural bust, about 1 unit in head radius (use `mm_per_unit` ~ 90): a head with
/// a nose ridge, two thin ears (about 0.06 units thick, so light from behind glows through them)
/// whose UVs are mirror images sharing one UV region (the hard case of a mirrored layout), a neck
/// and shoulders. Every part has its own UV region otherwise; all parts are skin.
pub fn bust() -> Mesh {
    let mut out = Mesh::default();
    // Head: an ellipsoid with a nose displaced out of the front.
    let mut head = uv_sphere(1.0, 96, 64);
    for p in &mut head.positions {
        let n = p.normalize_or(Vec3::Y);
        let mut q = Vec3::new(p.x * 0.82, p.y * 1.08, p.z * 0.92);
        let front = n.z.max(0.0);
        let nose =
            0.34 * (-((p.x / 0.11).powi(2) + ((p.y + 0.08) / 0.26).powi(2))).exp() * front * front;
        let brow = 0.05 * (-(((p.y - 0.28) / 0.08).powi(2))).exp() * front;
        q.z += nose + brow;
        *p = q;
    }
    head.normals.iter_mut().for_each(|n| *n = Vec3::NAN);
    head.repair_normals(true);
    place_uv(&mut head, Vec2::new(0.01, 0.01), Vec2::new(0.61, 0.99));
    head.compute_tangents();
    append_part(&mut out, &head, "head");
    // Ears: thin ellipsoid flaps, the left one the mirror image of the right (same uvs).
    let mut ear = uv_sphere(1.0, 40, 20);
    let (c, s) = (0.35_f32.cos(), 0.35_f32.sin());
    for p in &mut ear.positions {
        let q = Vec3::new(p.x * 0.03, p.y * 0.30, p.z * 0.20);
        // Tilt the flap back a little, then put it on the side of the head.
        let q = Vec3::new(q.x * c + q.z * s, q.y, -q.x * s + q.z * c);
        *p = q + Vec3::new(0.84, 0.02, -0.06);
    }
    ear.normals.iter_mut().for_each(|n| *n = Vec3::NAN);
    ear.repair_normals(true);
    place_uv(&mut ear, Vec2::new(0.63, 0.20), Vec2::new(0.80, 0.80));
    ear.compute_tangents();
    let mut left = ear.clone();
    for p in &mut left.positions {
        p.x = -p.x;
    }
    for t in &mut left.triangles {
        t.swap(1, 2); // keep the normals outward after the mirror
    }
    left.normals.iter_mut().for_each(|n| *n = Vec3::NAN);
    left.repair_normals(true);
    left.compute_tangents();
    append_part(&mut out, &ear, "ear_right");
    append_part(&mut out, &left, "ear_left");
    // Neck and shoulders.
    let mut neck = uv_sphere(1.0, 48, 24);
    for p in &mut neck.positions {
        *p = Vec3::new(p.x * 0.42, p.y * 0.62 - 1.0, p.z * 0.42);
    }
    neck.normals.iter_mut().for_each(|n| *n = Vec3::NAN);
    neck.repair_normals(true);
    place_uv(&mut neck, Vec2::new(0.82, 0.51), Vec2::new(0.99, 0.99));
    neck.compute_tangents();
    append_part(&mut out, &neck, "neck");
    let mut torso = uv_sphere(1.0, 64, 32);
    for p in &mut torso.positions {
        *p = Vec3::new(p.x * 1.55, p.y * 0.5 - 1.55, p.z * 0.85);
    }
    torso.normals.iter_mut().for_each(|n| *n = Vec3::NAN);
    torso.repair_normals(true);
    place_uv(&mut torso, Vec2::new(0.82, 0.01), Vec2::new(0.99, 0.49));
    torso.compute_tangents();
    append_part(&mut out, &torso, "shoulders");
    out
}

/// The exact front(P) of a sphere of radius `rho` under uniform illumination E = 1, for one
/// channel of attenuation `s` and kernel radius `r_max`, by Simpson's rule over the polar angle t
/// from P: x at angle t has |P - x| = 2 rho sin(t/2), N.Nx = cos t, N.L = sin(t/2), and
/// dA = 2 pi rho^2 sin t dt; the domain is N.Nx > 0 (t < pi/2) and |P - x| <= r_max.
pub fn sphere_front_reference(rho: f64, s: f64, r_max: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let t_max = if r_max >= 2.0 * rho {
        FRAC_PI_2
    } else {
        (2.0 * (r_max / (2.0 * rho)).asin()).min(FRAC_PI_2)
    };
    let n = 20_000;
    let h = t_max / n as f64;
    let f = |t: f64| {
        let d = 2.0 * rho * (t / 2.0).sin();
        let r = s * s / (2.0 * PI) * (-s * d).exp();
        let ca = (1.0 - (1.0 - t.cos()) * (1.0 - (t / 2.0).sin()) / 2.0).clamp(0.0, 1.0);
        r * ca * 2.0 * PI * rho * rho * t.sin()
    };
    let mut sum = f(0.0) + f(t_max);
    for i in 1..n {
        sum += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    sum * h / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use skin_core::uv::UvLayout;

    #[test]
    fn shapes_are_valid_and_outward() {
        for m in [
            plane(1.0, 4),
            uv_sphere(1.0, 16, 8),
            slab(1.0, 0.2, 4),
            cylinder(1.0, 2.0, 16, 4),
        ] {
            m.validate().unwrap();
            // Winding agrees with the normals (outward).
            for t in 0..m.triangles.len() {
                let g = m.geometric_normal(t);
                let [a, b, c] = m.triangles[t];
                let n = m.normals[a as usize] + m.normals[b as usize] + m.normals[c as usize];
                assert!(g.dot(n) > 0.0, "triangle {t}");
            }
            let l = UvLayout::analyse(&m, 256);
            assert_eq!(l.stats.zero_area_triangles, 0);
            assert_eq!(l.stats.overlapping_charts, 0, "{:?}", l.stats);
        }
    }

    #[test]
    fn bust_has_mirrored_ears_and_no_other_overlap() {
        let b = bust();
        b.validate().unwrap();
        let l = UvLayout::analyse(&b, 512);
        assert_eq!(l.stats.zero_area_triangles, 0);
        // The two ears overlap each other in UV (mirrored), nothing else does.
        assert_eq!(l.stats.overlapping_charts, 2, "{:?}", l.stats);
        assert!(l.stats.flipped_charts >= 1);
    }

    /// Limits the reference must reach: a huge sphere is a plane (front -> mass within r_max of a
    /// plane, 0.999 at s r_max = 9.2335); the quadrature converges.
    #[test]
    fn sphere_reference_tends_to_the_plane() {
        let got = sphere_front_reference(1e4, 1.0, 9.2335);
        assert!((got - 0.999).abs() < 1e-3, "{got}");
        let a = sphere_front_reference(1.0, 3.0, 3.0);
        assert!(a > 0.5 && a < 1.0);
    }
}
