//! Tests of the parent module.

use super::*;
use crate::mesh::Primitive;

/// Two quads side by side in 3D whose UVs are mirror images sharing the middle edge, as a
/// mirrored face is laid out.
fn mirrored_strip() -> Mesh {
    let positions = vec![
        Vec3::new(-1.0, 0.0, 0.0),
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(-1.0, 1.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
        Vec3::new(1.0, 1.0, 0.0),
    ];
    // u = |x| mirrored about x = 0.
    let uvs = positions
        .iter()
        .map(|p| Vec2::new(1.0 - p.x.abs(), p.y))
        .collect();
    let triangles = vec![[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]];
    let n = positions.len();
    let mut m = Mesh {
        positions,
        normals: vec![Vec3::Z; n],
        uvs,
        tangents: vec![Vec3::X; n],
        tri_primitive: vec![0; 4],
        triangles,
        primitives: vec![Primitive {
            label: "test".into(),
            mesh_name: "m".into(),
            material_name: String::new(),
            is_skin: true,
            first_vertex: 0,
            vertex_count: n as u32,
            first_triangle: 0,
            triangle_count: 4,
            material: None,
        }],
        uv1: Vec::new(),
        normal_tangents: Vec::new(),
    };
    m.compute_tangents();
    m
}

#[test]
fn mirrored_halves_are_separate_overlapping_charts() {
    let m = mirrored_strip();
    let l = UvLayout::analyse(&m, 64);
    assert_eq!(l.charts.len(), 2, "{:?}", l.charts);
    assert_eq!(l.tri_chart[0], l.tri_chart[1]);
    assert_eq!(l.tri_chart[2], l.tri_chart[3]);
    assert_ne!(l.tri_chart[0], l.tri_chart[2]);
    assert_eq!(l.stats.overlapping_charts, 2);
    assert_eq!(l.stats.flipped_charts, 1);
    assert!(l.stats.overlap_texels > 0);
}

#[test]
fn zero_area_uv_triangles_have_no_chart() {
    let mut m = mirrored_strip();
    // Collapse triangle 0's UVs onto a line.
    m.uvs[0] = Vec2::new(0.5, 0.5);
    m.uvs[1] = Vec2::new(0.5, 0.5);
    let l = UvLayout::analyse(&m, 16);
    assert_eq!(l.tri_chart[0], NO_CHART);
    assert_eq!(l.stats.zero_area_triangles, 1);
}

fn signatures(l: &UvLayout) -> Vec<ChartSignature> {
    l.charts.iter().map(ChartSignature::from).collect()
}

/// Chart matching: the same layout on a renumbered mesh maps every chart to itself (the
/// mirrored halves by their orientation, never swapped); a moved chart is refused, naming it.
#[test]
fn charts_match_by_layout_and_moved_ones_are_refused() {
    let m = mirrored_strip();
    let l = UvLayout::analyse(&m, 64);
    let sig = signatures(&l);
    // Renumber: reverse the vertex order.
    let mut r = m.clone();
    let n = r.positions.len() as u32;
    r.positions.reverse();
    r.normals.reverse();
    r.uvs.reverse();
    r.tangents.reverse();
    r.triangles
        .iter_mut()
        .for_each(|t| *t = t.map(|v| n - 1 - v));
    let lr = UvLayout::analyse(&r, 64);
    assert_ne!(topology_hash(&m), topology_hash(&r));
    let map = match_charts(&sig, &lr).unwrap();
    for t in 0..m.triangles.len() {
        assert_eq!(
            map[lr.tri_chart[t] as usize], l.tri_chart[t],
            "triangle {t}"
        );
    }
    // Move one chart's uvs by 1% of the layout: refused, naming the chart and its box.
    let mut moved = m.clone();
    for v in [2usize, 5] {
        moved.uvs[v].y += 0.01;
    }
    let e = match_charts(&sig, &UvLayout::analyse(&moved, 64)).unwrap_err();
    assert!(
        e.contains("matches no chart of the cache") && e.contains("uv box"),
        "{e}"
    );
    // One chart fewer (a half deleted): the counts are named.
    let mut half = m.clone();
    half.triangles.truncate(2);
    half.tri_primitive.truncate(2);
    half.primitives[0].triangle_count = 2;
    let e = match_charts(&sig, &UvLayout::analyse(&half, 64)).unwrap_err();
    assert!(e.contains("the mesh has 1 UV charts, the cache 2"), "{e}");
}

/// Two charts with identical UVs and orientation (stacked islands: two quads 5 units apart
/// sharing one UV square) are told apart by where they are in 3-D, whatever the order.
#[test]
fn identical_charts_are_matched_by_position() {
    let mut m = mirrored_strip();
    let quad = |x0: f32| {
        [
            Vec3::new(x0, 0.0, 0.0),
            Vec3::new(x0 + 1.0, 0.0, 0.0),
            Vec3::new(x0 + 1.0, 1.0, 0.0),
            Vec3::new(x0, 1.0, 0.0),
        ]
    };
    m.positions = [quad(0.0), quad(5.0)].concat();
    m.uvs = [[Vec2::ZERO, Vec2::X, Vec2::ONE, Vec2::Y]; 2].concat();
    m.normals = vec![Vec3::Z; 8];
    m.tangents = vec![Vec3::X; 8];
    m.triangles = vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]];
    m.primitives[0].vertex_count = 8;
    let l = UvLayout::analyse(&m, 64);
    assert_eq!(l.charts.len(), 2);
    let sig = signatures(&l);
    let mut r = m.clone();
    r.triangles = vec![[4, 5, 6], [4, 6, 7], [0, 1, 2], [0, 2, 3]];
    let lr = UvLayout::analyse(&r, 64);
    let map = match_charts(&sig, &lr).unwrap();
    for (t, tri) in r.triangles.iter().enumerate() {
        let orig = m.triangles.iter().position(|x| x == tri).unwrap();
        assert_eq!(
            map[lr.tri_chart[t] as usize], l.tri_chart[orig],
            "triangle {t}"
        );
    }
}

#[test]
fn topology_hash_ignores_positions_but_not_uvs_or_numbering() {
    let m = mirrored_strip();
    let mut moved = m.clone();
    moved
        .positions
        .iter_mut()
        .for_each(|p| *p = *p * 3.0 + Vec3::ONE);
    assert_eq!(topology_hash(&m), topology_hash(&moved));
    let mut other = m.clone();
    other.uvs[2].x += 1e-6;
    assert_ne!(topology_hash(&m), topology_hash(&other));
    // The same triangles with their corners listed from another vertex: same uvs per corner
    // set, other indices order.
    let mut renumbered = m.clone();
    renumbered.triangles[0].rotate_left(1);
    assert_ne!(topology_hash(&m), topology_hash(&renumbered));
}

#[test]
fn texel_raster_covers_a_triangle_once() {
    let uv = [Vec2::ZERO, Vec2::new(1.0, 0.0), Vec2::new(0.0, 1.0)];
    let mut n = 0_i32;
    for_each_texel_in_triangle(uv, Vec2::ZERO, Vec2::ONE, 100, |_, _, b| {
        assert!((b.element_sum() - 1.0).abs() < 1e-5);
        n += 1;
    });
    // Half the 100 x 100 grid, give or take the diagonal.
    assert!((n - 5050_i32).abs() <= 100, "{n}");
}
