//! Re-tessellations of a mesh that keep its UV layout: what a studio's renderer does to a
//! character (RenderMan dices every frame; a subdivided render mesh rides a coarser rig).
//!
//! - [`linear`]: every triangle split into four at its edge midpoints. The surface is unchanged
//!   and every new vertex's uv is the midpoint of its edge's uvs, so the UV charts tile exactly
//!   the same region.
//! - [`loop_subdivide`]: Loop's scheme for positions (smooth; boundaries and seams by the curve
//!   rule), uvs interpolated linearly as in [`linear`], so the UV layout is unchanged while the
//!   surface moves a little.
//! - [`shuffle_vertices`]: the same mesh with its vertex numbering permuted (a re-export).
//!
//! Seams are respected: an edge is keyed by its two vertex indices, and a glTF seam already has
//! split vertices, so the two sides of a seam get separate midpoints with their own uvs.

use glam::{Vec2, Vec3};
use skin_core::mesh::{Mesh, Primitive};
use std::collections::HashMap;

/// Split every triangle into four; see the module comment. Primitives stay contiguous.
pub fn linear(m: &Mesh) -> Mesh {
    subdivide(m, false)
}

/// Loop subdivision of positions (normals recomputed), linear in uv; see the module comment.
pub fn loop_subdivide(m: &Mesh) -> Mesh {
    subdivide(m, true)
}

fn subdivide(m: &Mesh, smooth: bool) -> Mesh {
    // Geometric connectivity for Loop: vertices welded by exact position (seam copies are one
    // surface point), edges between welded ids.
    let mut weld: HashMap<[u32; 3], u32> = HashMap::new();
    let wid: Vec<u32> = m
        .positions
        .iter()
        .map(|p| {
            let n = weld.len() as u32;
            *weld
                .entry([p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
                .or_insert(n)
        })
        .collect();
    let nw = weld.len();
    let mut wpos = vec![Vec3::ZERO; nw];
    for (v, &w) in wid.iter().enumerate() {
        wpos[w as usize] = m.positions[v];
    }
    // Welded edges: the opposite corners of their (one or two) faces.
    let mut wedges: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    for t in &m.triangles {
        let w = t.map(|v| wid[v as usize]);
        for k in 0..3 {
            let (a, b, c) = (w[k], w[(k + 1) % 3], w[(k + 2) % 3]);
            wedges.entry((a.min(b), a.max(b))).or_default().push(c);
        }
    }
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); nw];
    let mut boundary_nb: Vec<Vec<u32>> = vec![Vec::new(); nw];
    for (&(a, b), opp) in &wedges {
        neighbours[a as usize].push(b);
        neighbours[b as usize].push(a);
        if opp.len() == 1 {
            boundary_nb[a as usize].push(b);
            boundary_nb[b as usize].push(a);
        }
    }
    // Loop's even (old vertex) and odd (edge) positions on the welded surface.
    let even: Vec<Vec3> = (0..nw)
        .map(|w| {
            if !smooth {
                return wpos[w];
            }
            let b = &boundary_nb[w];
            if b.len() >= 2 {
                return wpos[w] * 0.75 + (wpos[b[0] as usize] + wpos[b[1] as usize]) * 0.125;
            }
            let nb = &neighbours[w];
            let k = nb.len() as f32;
            if k < 3.0 {
                return wpos[w];
            }
            let beta = if nb.len() == 3 {
                3.0 / 16.0
            } else {
                3.0 / (8.0 * k)
            };
            wpos[w] * (1.0 - k * beta) + nb.iter().map(|&j| wpos[j as usize]).sum::<Vec3>() * beta
        })
        .collect();
    let odd = |a: u32, b: u32| -> Vec3 {
        let (pa, pb) = (wpos[a as usize], wpos[b as usize]);
        if !smooth {
            return (pa + pb) * 0.5;
        }
        match wedges.get(&(a.min(b), a.max(b))) {
            Some(opp) if opp.len() == 2 => {
                (pa + pb) * 0.375 + (wpos[opp[0] as usize] + wpos[opp[1] as usize]) * 0.125
            }
            _ => (pa + pb) * 0.5,
        }
    };
    let mut out = Mesh::default();
    for prim in &m.primitives {
        let v0 = prim.first_vertex as usize;
        let vn = prim.vertex_count as usize;
        let base = out.positions.len() as u32;
        for v in v0..v0 + vn {
            out.positions.push(even[wid[v] as usize]);
            out.normals.push(m.normals[v]);
            out.uvs.push(m.uvs[v]);
        }
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let first_triangle = out.triangles.len() as u32;
        let t0 = prim.first_triangle as usize;
        for t in &m.triangles[t0..t0 + prim.triangle_count as usize] {
            let mut e = [0u32; 3];
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let key = (a.min(b), a.max(b));
                e[k] = *mid.entry(key).or_insert_with(|| {
                    let i = out.positions.len() as u32;
                    out.positions.push(odd(wid[a as usize], wid[b as usize]));
                    out.normals.push(
                        (m.normals[a as usize] + m.normals[b as usize]).normalize_or(Vec3::Z),
                    );
                    out.uvs.push((m.uvs[a as usize] + m.uvs[b as usize]) * 0.5);
                    i
                });
            }
            let l = |v: u32| v - v0 as u32 + base;
            let [a, b, c] = *t;
            out.triangles.push([l(a), e[0], e[2]]);
            out.triangles.push([e[0], l(b), e[1]]);
            out.triangles.push([e[2], e[1], l(c)]);
            out.triangles.push([e[0], e[1], e[2]]);
        }
        let nt = out.triangles.len() as u32 - first_triangle;
        out.tri_primitive.extend(std::iter::repeat_n(
            out.primitives.len() as u32,
            nt as usize,
        ));
        out.primitives.push(Primitive {
            vertex_count: out.positions.len() as u32 - base,
            first_vertex: base,
            first_triangle,
            triangle_count: nt,
            ..prim.clone()
        });
    }
    if smooth {
        out.normals.iter_mut().for_each(|n| *n = Vec3::NAN);
        out.repair_normals(true);
    }
    out.tangents = vec![Vec3::X; out.positions.len()];
    out.compute_tangents();
    let _ = Vec2::ZERO;
    out
}

/// The same mesh with its vertices renumbered within each primitive by a fixed pseudo-random
/// permutation (`seed`) and its triangles listed in a shuffled order: what a re-export may do.
pub fn shuffle_vertices(m: &Mesh, seed: u64) -> Mesh {
    let mut out = m.clone();
    let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut new_index = vec![0u32; m.positions.len()];
    for prim in &m.primitives {
        let v0 = prim.first_vertex as usize;
        let n = prim.vertex_count as usize;
        let mut perm: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            perm.swap(i, (next() % (i as u64 + 1)) as usize);
        }
        for (new, &old) in perm.iter().enumerate() {
            new_index[v0 + old] = (v0 + new) as u32;
            out.positions[v0 + new] = m.positions[v0 + old];
            out.normals[v0 + new] = m.normals[v0 + old];
            out.uvs[v0 + new] = m.uvs[v0 + old];
            out.tangents[v0 + new] = m.tangents[v0 + old];
        }
        let t0 = prim.first_triangle as usize;
        let nt = prim.triangle_count as usize;
        let mut order: Vec<usize> = (0..nt).collect();
        for i in (1..nt).rev() {
            order.swap(i, (next() % (i as u64 + 1)) as usize);
        }
        for (k, &o) in order.iter().enumerate() {
            // Rotate the corners too (same triangle, same winding).
            let t = m.triangles[t0 + o].map(|v| new_index[v as usize]);
            let r = (next() % 3) as usize;
            out.triangles[t0 + k] = [t[r], t[(r + 1) % 3], t[(r + 2) % 3]];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use skin_core::uv::UvLayout;

    #[test]
    fn linear_subdivision_keeps_surface_and_layout() {
        let m = crate::shapes::uv_sphere(1.0, 16, 8);
        let s = linear(&m);
        assert_eq!(s.triangles.len(), 4 * m.triangles.len());
        s.validate().unwrap();
        let (a, b) = (UvLayout::analyse(&m, 256), UvLayout::analyse(&s, 256));
        assert_eq!(a.charts.len(), b.charts.len());
        for (x, y) in a.charts.iter().zip(&b.charts) {
            assert!((x.uv_min - y.uv_min).abs().max_element() < 1e-6);
            assert!((x.uv_max - y.uv_max).abs().max_element() < 1e-6);
        }
        // Total UV area and 3-D area are unchanged (linear: the same surface).
        let area = |m: &Mesh| {
            (0..m.triangles.len())
                .map(|t| m.triangle_area(t))
                .sum::<f32>()
        };
        let uv_area = |m: &Mesh| {
            (0..m.triangles.len())
                .map(|t| m.triangle_uv_area(t).abs())
                .sum::<f32>()
        };
        assert!((area(&m) - area(&s)).abs() < 1e-4 * area(&m));
        assert!((uv_area(&m) - uv_area(&s)).abs() < 1e-5);
    }

    #[test]
    fn loop_subdivision_moves_toward_the_sphere() {
        let m = crate::shapes::uv_sphere(1.0, 12, 6);
        let s = loop_subdivide(&m);
        s.validate().unwrap();
        assert_eq!(s.triangles.len(), 4 * m.triangles.len());
        // Loop shrinks a coarse sphere's vertices a little but keeps them near radius 1.
        for p in &s.positions {
            assert!((p.length() - 1.0).abs() < 0.1, "{p}");
        }
    }

    #[test]
    fn shuffling_keeps_every_triangle() {
        let m = crate::shapes::plane(1.0, 4);
        let s = shuffle_vertices(&m, 7);
        s.validate().unwrap();
        let key = |m: &Mesh, t: [u32; 3]| {
            let mut k: Vec<[u32; 2]> = t
                .iter()
                .map(|&v| [m.uvs[v as usize].x.to_bits(), m.uvs[v as usize].y.to_bits()])
                .collect();
            k.sort();
            k
        };
        let mut a: Vec<_> = m.triangles.iter().map(|&t| key(&m, t)).collect();
        let mut b: Vec<_> = s.triangles.iter().map(|&t| key(&s, t)).collect();
        a.sort();
        b.sort();
        assert_eq!(a, b);
        assert_ne!(m.triangles, s.triangles);
    }
}
