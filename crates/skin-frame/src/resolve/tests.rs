//! Tests of the parent module.

use super::*;
use glam::DVec2;
use skin_fixtures::shapes;

fn index_for(mesh: &Mesh) -> (UvIndex, UvLayout) {
    let l = UvLayout::analyse(mesh, 64);
    let ext: Vec<f32> = l
        .charts
        .iter()
        .map(|c| (c.uv_max - c.uv_min).max_element())
        .collect();
    (UvIndex::new(mesh, &l.tri_chart, l.charts.len(), &ext), l)
}

#[test]
fn every_interior_uv_resolves_to_its_own_triangle() {
    let m = shapes::uv_sphere(1.0, 24, 12);
    let (idx, l) = index_for(&m);
    for t in 0..m.triangles.len() {
        let uv = m.triangle_uvs(t);
        let b = Vec3::new(0.2, 0.3, 0.5);
        let p = uv[0] * b.x + uv[1] * b.y + uv[2] * b.z;
        let (r, how) = idx.lookup(p.as_dvec2(), l.tri_chart[t]);
        assert_eq!(how, Lookup::Inside);
        assert_eq!(r.tri, t as u32);
        assert!((r.bary() - b).abs().max_element() < 1e-4);
    }
}

#[test]
fn near_misses_snap_and_far_ones_do_not() {
    let m = shapes::plane(1.0, 4);
    let (idx, l) = index_for(&m);
    // Just outside the chart's left border (uv in [0,1]): 1 quantisation step out.
    let (r, how) = idx.lookup(DVec2::new(-1.0 / 65535.0, 0.5), l.tri_chart[0]);
    assert_eq!(how, Lookup::Snapped);
    assert!(r.is_resolved());
    let (r, how) = idx.lookup(DVec2::new(-0.01, 0.5), l.tri_chart[0]);
    assert_eq!(how, Lookup::Unresolved);
    assert!(!r.is_resolved());
    // A chart that does not exist.
    assert_eq!(idx.lookup(DVec2::splat(0.5), 99).1, Lookup::Unresolved);
}

/// The rule the module states for a uv that several triangles contain: the larger smallest
/// barycentric wins, ties go to the lower triangle index. At a grid vertex every incident
/// triangle has smallest barycentric 0, so the lowest incident index must win; on an edge
/// shared by two triangles, the lower of the two; a hair inside one of them, that one.
#[test]
fn shared_edges_and_vertices_follow_the_tie_break_rule() {
    let m = shapes::plane(1.0, 4);
    let (idx, l) = index_for(&m);
    let chart = l.tri_chart[0];
    // A grid vertex (uv 0.5, 0.5 is vertex (2, 2) of the 5 x 5 grid): up to six triangles.
    let v = 2 * 5 + 2;
    let lowest = (0..m.triangles.len())
        .find(|&t| m.triangles[t].contains(&v))
        .unwrap() as u32;
    let (r, how) = idx.lookup(DVec2::new(0.5, 0.5), chart);
    assert_eq!(how, Lookup::Inside);
    assert_eq!(r.tri, lowest, "vertex: not the lowest incident triangle");
    let [p0, p1, p2] = m.triangle_positions(r.tri as usize);
    let b = r.bary();
    assert!((p0 * b.x + p1 * b.y + p2 * b.z).distance(Vec3::ZERO) < 1e-6);
    // The diagonal edge of the first quad, between triangles 0 and 1: its midpoint.
    let uv = |t: usize, k: usize| m.uvs[m.triangles[t][k] as usize];
    let (a, c) = (uv(0, 0), uv(0, 2));
    assert!(
        m.triangles[1].contains(&m.triangles[0][0]) && m.triangles[1].contains(&m.triangles[0][2])
    );
    let mid = ((a + c) * 0.5).as_dvec2();
    assert_eq!(idx.lookup(mid, chart).0.tri, 0, "edge: not the lower index");
    // Just inside triangle 1 (towards its third corner): triangle 1 has the larger smallest
    // barycentric and wins although 0 is the lower index.
    let inward = (uv(1, 2).as_dvec2() - mid) * 1e-3;
    assert_eq!(
        idx.lookup(mid + inward, chart).0.tri,
        1,
        "interior: not the containing triangle"
    );
}
