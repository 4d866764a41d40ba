//! Error measures of a frame against a converged reference (the report's yardstick).
//!
//! - relative RMSE: the root mean square of the difference over all points and channels, divided
//!   by the reference's mean over the same (so 0.01 is "1% of a typical value");
//! - p99 relative error: the 99th percentile over points of `|x - ref|_1 / (|ref|_1 + 0.05 mean)`,
//!   the floor keeping points with almost no light from dominating;
//! - temporal: the mean absolute difference between two consecutive frames' values.

use glam::Vec3;

pub fn rel_rmse(x: &[Vec3], reference: &[Vec3]) -> f64 {
    assert_eq!(x.len(), reference.len());
    if x.is_empty() {
        return 0.0;
    }
    let (mut se, mut sum) = (0.0f64, 0.0f64);
    for (a, r) in x.iter().zip(reference) {
        let d = (*a - *r).as_dvec3();
        se += d.length_squared();
        sum += r.as_dvec3().element_sum();
    }
    let n = (x.len() * 3) as f64;
    let mean = sum / n;
    if mean.abs() < 1e-30 {
        return 0.0;
    }
    (se / n).sqrt() / mean.abs()
}

pub fn p99_rel(x: &[Vec3], reference: &[Vec3]) -> f64 {
    assert_eq!(x.len(), reference.len());
    if x.is_empty() {
        return 0.0;
    }
    let mean = reference
        .iter()
        .map(|r| r.as_dvec3().element_sum())
        .sum::<f64>()
        / x.len() as f64;
    let mut e: Vec<f64> = x
        .iter()
        .zip(reference)
        .map(|(a, r)| {
            (*a - *r).as_dvec3().abs().element_sum()
                / (r.as_dvec3().abs().element_sum() + 0.05 * mean.abs() + 1e-30)
        })
        .collect();
    e.sort_by(|a, b| a.total_cmp(b));
    e[((e.len() as f64 * 0.99) as usize).min(e.len() - 1)]
}

pub fn mean_abs_diff(a: &[Vec3], b: &[Vec3]) -> f64 {
    assert_eq!(a.len(), b.len());
    if a.is_empty() {
        return 0.0;
    }
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).as_dvec3().abs().element_sum() / 3.0)
        .sum::<f64>()
        / a.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_are_zero_on_equal_input_and_scale_free() {
        let r = vec![Vec3::ONE, Vec3::splat(2.0)];
        assert_eq!(rel_rmse(&r, &r), 0.0);
        assert_eq!(p99_rel(&r, &r), 0.0);
        let x: Vec<Vec3> = r.iter().map(|v| *v * 1.1).collect();
        let e = rel_rmse(&x, &r);
        // RMSE of (0.1, 0.2) over mean 1.5.
        assert!((e - (0.025f64).sqrt() / 1.5).abs() < 1e-6, "{e}");
        let x10: Vec<Vec3> = x.iter().map(|v| *v * 10.0).collect();
        let r10: Vec<Vec3> = r.iter().map(|v| *v * 10.0).collect();
        // f32 inputs: scale-free to f32 rounding.
        assert!((rel_rmse(&x10, &r10) - e).abs() < 1e-6);
        assert!((mean_abs_diff(&x, &r) - 0.15).abs() < 1e-6);
    }
}
