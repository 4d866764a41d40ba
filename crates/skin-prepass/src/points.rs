//! Shading points on the rest mesh: one per skin vertex, or one per covered texel of an N x N
//! grid over the unit UV square (each point's uv first, as the paper's cacheFrontScatter stores
//! it).

use glam::{Vec2, Vec3};
use skin_core::cache::PointsKind;
use skin_core::mesh::Mesh;
use skin_core::uv::{for_each_texel_in_triangle, UvLayout, NO_CHART};
use std::collections::HashMap;

/// A shading point on the rest mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadingPoint {
    pub p: Vec3,
    pub n: Vec3,
    pub dpdu: Vec3,
    pub uv: Vec2,
    pub chart: u32,
    /// Mesh vertex, or u32::MAX for a texel point.
    pub vertex: u32,
    /// The rest triangle the point lies on, and its barycentrics there.
    pub tri: u32,
    pub bary: Vec3,
}

/// Place the shading points (each point's uv first, as cacheFrontScatter does).
pub fn shading_points(mesh: &Mesh, layout: &UvLayout, mode: PointsKind) -> Vec<ShadingPoint> {
    match mode {
        PointsKind::Vertices => {
            // First incident triangle of each vertex that has a chart, else any incident triangle.
            let mut incident = vec![(u32::MAX, u32::MAX); mesh.positions.len()];
            for (t, tri) in mesh.triangles.iter().enumerate() {
                if !mesh.is_skin_triangle(t) {
                    continue;
                }
                for &v in tri {
                    let e = &mut incident[v as usize];
                    if e.0 == u32::MAX {
                        e.0 = t as u32;
                    }
                    if e.1 == u32::MAX && layout.tri_chart[t] != NO_CHART {
                        e.1 = t as u32;
                    }
                }
            }
            let mut out = Vec::new();
            for (v, &(any, charted)) in incident.iter().enumerate() {
                if any == u32::MAX {
                    continue; // not on a skin triangle
                }
                let tri = if charted != u32::MAX { charted } else { any };
                let corner = mesh.triangles[tri as usize]
                    .iter()
                    .position(|&c| c as usize == v)
                    .unwrap_or(0);
                let mut bary = Vec3::ZERO;
                bary[corner] = 1.0;
                out.push(ShadingPoint {
                    p: mesh.positions[v],
                    n: mesh.normals[v],
                    dpdu: mesh.tangents[v],
                    uv: mesh.uvs[v],
                    chart: layout.tri_chart[tri as usize],
                    vertex: v as u32,
                    tri,
                    bary,
                });
            }
            out
        }
        PointsKind::Texels(n) => {
            let mut seen: HashMap<(u32, u32), ()> = HashMap::new();
            let mut out = Vec::new();
            for t in 0..mesh.triangles.len() {
                let chart = layout.tri_chart[t];
                if chart == NO_CHART {
                    continue;
                }
                for_each_texel_in_triangle(
                    mesh.triangle_uvs(t),
                    Vec2::ZERO,
                    Vec2::ONE,
                    n,
                    |ix, iy, b| {
                        let texel = (iy as u32) * n + ix as u32;
                        if seen.insert((texel, chart), ()).is_some() {
                            return;
                        }
                        let [a, bb, c] = mesh.triangle_positions(t);
                        let nrm = mesh.shading_normal(t, b);
                        out.push(ShadingPoint {
                            p: a * b.x + bb * b.y + c * b.z,
                            n: nrm,
                            dpdu: mesh.tangent_at(t, b, nrm),
                            uv: Vec2::new(
                                (ix as f32 + 0.5) / n as f32,
                                (iy as f32 + 0.5) / n as f32,
                            ),
                            chart,
                            vertex: u32::MAX,
                            tri: t as u32,
                            bary: b,
                        });
                    },
                );
            }
            // Texel order (then chart) keeps a scatter map's neighbours adjacent in the file.
            out.sort_by_key(|p| {
                let ix = (p.uv.x * n as f32) as u32;
                let iy = (p.uv.y * n as f32) as u32;
                (iy * n + ix, p.chart)
            });
            out
        }
    }
}
