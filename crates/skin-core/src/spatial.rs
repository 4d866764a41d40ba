//! Orders of points along a space-filling curve, for memory locality: work taken in this order
//! (the pre-pass's shading points) or data laid out in it (the frame's vertices) keeps
//! neighbours in space near each other in time or in memory.

use glam::Vec3;

/// The indices of `points` sorted along a Morton (Z-order) curve: 10 bits an axis over the
/// points' bounding box, ties by index. Non-finite coordinates are placed at the box's low
/// corner (they order somewhere, and nothing else reads them here).
pub fn morton_order(points: &[Vec3]) -> Vec<u32> {
    let finite = points.iter().filter(|p| p.is_finite());
    let (lo, hi) = finite.fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(lo, hi), &p| (lo.min(p), hi.max(p)),
    );
    let extent = (hi - lo).max_element();
    let scale = if extent > 0.0 && extent.is_finite() {
        1023.0 / extent
    } else {
        0.0
    };
    let mut keyed: Vec<(u32, u32)> = points
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let q = if p.is_finite() {
                ((p - lo) * scale).clamp(Vec3::ZERO, Vec3::splat(1023.0))
            } else {
                Vec3::ZERO
            };
            let key = spread(q.x as u32) | spread(q.y as u32) << 1 | spread(q.z as u32) << 2;
            (key, i as u32)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// The low 10 bits of `v` spread to every third bit (bits 0, 3, ..., 27).
fn spread(v: u32) -> u32 {
    let mut x = v & 0x3ff;
    x = (x | (x << 16)) & 0x0300_00ff;
    x = (x | (x << 8)) & 0x0300_f00f;
    x = (x | (x << 4)) & 0x030c_30c3;
    (x | (x << 2)) & 0x0924_9249
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every index once; along the curve, the eight corners of a cube come in Z order (x the
    /// fastest bit, then y, then z), and a NaN point is kept, not dropped.
    #[test]
    fn morton_order_is_a_permutation_in_z_order() {
        let mut pts: Vec<Vec3> = (0..8)
            .rev()
            .map(|i| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32))
            .collect();
        let order = morton_order(&pts);
        let corners: Vec<u32> = order.iter().map(|&i| 7 - i).collect();
        assert_eq!(corners, (0..8).collect::<Vec<u32>>());
        pts.push(Vec3::NAN);
        let mut order = morton_order(&pts);
        order.sort_unstable();
        assert_eq!(order, (0..9).collect::<Vec<u32>>());
        assert!(morton_order(&[]).is_empty());
    }

    #[test]
    fn spread_puts_each_bit_three_apart() {
        assert_eq!(spread(0b1011), 0b1_000_001_001);
        assert_eq!(spread(0x3ff), 0x0924_9249);
    }
}
