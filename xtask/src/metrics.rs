//! The metrics of BENCHMARKS.md, computed exactly as it defines them, on
//! plain profiles so they can be tested on synthetic data.

/// Plane average of a cell field over the two axes other than `axis`
/// (x fastest storage, dims `[nx, ny, nz]`): one value per layer along `axis`.
pub fn plane_average(values: &[f64], dims: [usize; 3], axis: usize) -> Vec<f64> {
    let n = dims[axis];
    let mut sum = vec![0.0; n];
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let layer = [i, j, k][axis];
                sum[layer] += values[i + dims[0] * (j + dims[1] * k)];
            }
        }
    }
    let per = (dims[0] * dims[1] * dims[2] / n) as f64;
    sum.iter().map(|s| s / per).collect()
}

/// The highest position where `profile` (sampled at `positions`, increasing)
/// crosses `level` going down from above: scanning from the top, the first
/// pair with the upper value below `level` and the lower at or above it,
/// linearly interpolated. `None` when the profile never reaches `level`;
/// the top position when even the top layer is at or above it.
pub fn crossing_from_above(profile: &[f64], positions: &[f64], level: f64) -> Option<f64> {
    let n = profile.len();
    if n == 0 {
        return None;
    }
    if profile[n - 1] >= level {
        return Some(positions[n - 1]);
    }
    for i in (0..n - 1).rev() {
        if profile[i] >= level && profile[i + 1] < level {
            let t = (level - profile[i]) / (profile[i + 1] - profile[i]);
            return Some(positions[i] + t * (positions[i + 1] - positions[i]));
        }
    }
    None
}

/// Cell-centre positions of `n` cells of size `h` from `origin`.
pub fn centres(n: usize, h: f64, origin: f64) -> Vec<f64> {
    (0..n).map(|i| origin + (i as f64 + 0.5) * h).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_profile_returns_its_interface_height() {
        // θ = 0.6 below 0.15 m, 0 above, on 40 cells of 7.5 mm.
        let z = centres(40, 0.0075, 0.0);
        let p: Vec<f64> = z
            .iter()
            .map(|&z| if z < 0.15 { 0.6 } else { 0.0 })
            .collect();
        // The crossing of 0.3 lies halfway between the last full centre
        // (0.14625) and the first empty one (0.15375).
        let c = crossing_from_above(&p, &z, 0.3).unwrap();
        assert!((c - 0.15).abs() < 1e-12, "{c}");
    }

    #[test]
    fn plane_average_of_a_layered_field() {
        let dims = [3, 2, 4];
        let v: Vec<f64> = (0..24).map(|n| (n / 6) as f64).collect();
        assert_eq!(plane_average(&v, dims, 2), vec![0.0, 1.0, 2.0, 3.0]);
    }
}
