//! The metrics of BENCHMARKS.md, computed exactly as it defines them, on
//! plain profiles so they can be tested on synthetic data.

/// The index and value of the largest entry of a cell field (the first of
/// equal ones; (0, 0.0) for an empty or all-zero field).
pub fn largest_cell(values: &[f64]) -> (usize, f64) {
    values.iter().enumerate().fold(
        (0, 0.0),
        |best, (c, &v)| if v > best.1 { (c, v) } else { best },
    )
}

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
    fn largest_cell_finds_the_first_maximum() {
        assert_eq!(largest_cell(&[0.1, 0.7, 0.7, 0.2]), (1, 0.7));
        assert_eq!(largest_cell(&[0.3]), (0, 0.3));
        assert_eq!(largest_cell(&[]), (0, 0.0));
    }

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

/// Problem A's analytic drift-flux solution (BENCHMARKS.md, problem A).
#[derive(Debug, Clone, Copy)]
pub struct DriftFlux {
    /// Stokes settling speed V = (1 − ρf/ρp) g / D_Stokes (m/s).
    pub speed: f64,
    /// Hindrance exponent n.
    pub exponent: f64,
    /// Initial slab volume fraction.
    pub theta0: f64,
    /// Initial lower and upper edges of the slab (m).
    pub slab: (f64, f64),
}

impl DriftFlux {
    /// Problem A's values: V = 0.0999 m/s, n = 3.65, θ = 0.2 in [0.5, 1].
    pub fn problem_a() -> Self {
        Self {
            speed: (1.0 - 1.0 / 1000.0) * 9.0 / 90.0,
            exponent: 3.65,
            theta0: 0.2,
            slab: (0.5, 1.0),
        }
    }

    /// Downward particle flux f(θ) = V θ (1 − θ)^(n+1).
    pub fn flux(&self, theta: f64) -> f64 {
        self.speed * theta * (1.0 - theta).powf(self.exponent + 1.0)
    }

    /// Characteristic speed c(θ) = V (1 − θ)^n [1 − (2 + n) θ] (downward +).
    pub fn characteristic(&self, theta: f64) -> f64 {
        self.speed * (1.0 - theta).powf(self.exponent) * (1.0 - (2.0 + self.exponent) * theta)
    }

    /// Position of the top shock at time t (m).
    pub fn shock(&self, t: f64) -> f64 {
        self.slab.1 - self.flux(self.theta0) / self.theta0 * t
    }

    /// θ(x, t), valid until the fan foot reaches the bottom.
    pub fn theta(&self, x: f64, t: f64) -> f64 {
        let x0 = self.slab.0;
        if t <= 0.0 {
            return if x >= x0 && x <= self.slab.1 {
                self.theta0
            } else {
                0.0
            };
        }
        if x > self.shock(t) {
            return 0.0;
        }
        let foot = x0 - self.characteristic(0.0) * t;
        let fan_top = x0 - self.characteristic(self.theta0) * t;
        if x < foot {
            0.0
        } else if x >= fan_top {
            self.theta0
        } else {
            // c is decreasing on [0, θ0]: bisect c(θ) = (x0 − x)/t.
            let target = (x0 - x) / t;
            let (mut lo, mut hi) = (0.0, self.theta0);
            for _ in 0..80 {
                let mid = 0.5 * (lo + hi);
                if self.characteristic(mid) > target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            0.5 * (lo + hi)
        }
    }
}

/// Relative L1 error E = ∫|θ − θref| dx / ∫θref dx over [a, b], by the
/// midpoint rule on `samples` points (θ and θref given as functions).
pub fn relative_l1(
    theta: impl Fn(f64) -> f64,
    reference: impl Fn(f64) -> f64,
    a: f64,
    b: f64,
    samples: usize,
) -> f64 {
    let dx = (b - a) / samples as f64;
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..samples {
        let x = a + (i as f64 + 0.5) * dx;
        let r = reference(x);
        num += (theta(x) - r).abs() * dx;
        den += r * dx;
    }
    num / den
}

/// A profile sampled at cell centres as a function of position: linear
/// between centres, constant in the half cells at the ends.
pub fn piecewise_linear<'a>(values: &'a [f64], positions: &'a [f64]) -> impl Fn(f64) -> f64 + 'a {
    move |x| {
        let n = values.len();
        if x <= positions[0] {
            return values[0];
        }
        if x >= positions[n - 1] {
            return values[n - 1];
        }
        let h = positions[1] - positions[0];
        let i = (((x - positions[0]) / h) as usize).min(n - 2);
        let t = (x - positions[i]) / h;
        values[i] * (1.0 - t) + values[i + 1] * t
    }
}

/// Problem B's mixing-zone half width h (m) from c(z) = θp(z)/θ0: from the
/// lowest z with c ≥ 0.05 to the highest z with c ≤ 0.95.
pub fn mixing_half_width(profile: &[f64], positions: &[f64], theta0: f64) -> Option<f64> {
    let c: Vec<f64> = profile.iter().map(|p| p / theta0).collect();
    let lo = c.iter().position(|&v| v >= 0.05)?;
    let hi = c.iter().rposition(|&v| v <= 0.95)?;
    if hi < lo {
        return Some(0.0);
    }
    Some(0.5 * (positions[hi] - positions[lo]))
}

/// The same half width over the mixing zone connected to the interface
/// only: from the first z with c ≥ 0.5, down while c ≥ 0.05 and up while
/// c ≤ 0.95. On a profile that rises monotonically this is
/// [`mixing_half_width`]; where a layer apart from the zone (the one under
/// the lid) dips below 0.95 it is not taken for the zone's edge. Reported
/// beside problem B's check, not a check.
pub fn connected_half_width(profile: &[f64], positions: &[f64], theta0: f64) -> Option<f64> {
    let c: Vec<f64> = profile.iter().map(|p| p / theta0).collect();
    let mid = c.iter().position(|&v| v >= 0.5)?;
    let mut lo = mid;
    while lo > 0 && c[lo - 1] >= 0.05 {
        lo -= 1;
    }
    let mut hi = mid;
    while hi + 1 < c.len() && c[hi + 1] <= 0.95 {
        hi += 1;
    }
    if c[mid] > 0.95 && (mid == 0 || c[mid - 1] < 0.05) {
        // A sharp step: no cell inside the zone.
        return Some(0.0);
    }
    Some(0.5 * (positions[hi] - positions[lo]))
}

/// Least-squares line y = a + b t: (a, b, R²).
pub fn fit_line(t: &[f64], y: &[f64]) -> Option<(f64, f64, f64)> {
    let n = t.len();
    if n < 3 {
        return None;
    }
    let nf = n as f64;
    let (mt, my) = (t.iter().sum::<f64>() / nf, y.iter().sum::<f64>() / nf);
    let stt: f64 = t.iter().map(|v| (v - mt).powi(2)).sum();
    let sty: f64 = t.iter().zip(y).map(|(a, b)| (a - mt) * (b - my)).sum();
    let syy: f64 = y.iter().map(|v| (v - my).powi(2)).sum();
    if stt <= 0.0 {
        return None;
    }
    let b = sty / stt;
    let r2 = if syy > 0.0 {
        sty * sty / (stt * syy)
    } else {
        1.0
    };
    Some((my - b * mt, b, r2))
}

/// The top of α's fit window, as a share of the box half height
/// (BENCHMARKS.md, problem B: 60 %, before the layer feels the walls).
pub const FIT_WINDOW_TOP: f64 = 0.6;

/// Whether a run of problem B is past both fit windows: each half width
/// measured at this step (the mixing zone's and the zone connected to the
/// interface; `None` where there is none) lies above [`FIT_WINDOW_TOP`] of
/// the box half height `half_height` (m), so that the step's samples enter
/// neither fit.
pub fn past_fit_windows(widths: [Option<f64>; 2], half_height: f64) -> bool {
    let top = FIT_WINDOW_TOP * half_height;
    widths.iter().all(|h| h.is_none_or(|h| h > top))
}

/// α of h = α A g t²: the slope of √h against t over the window where
/// 3 cells ≤ h ≤ [`FIT_WINDOW_TOP`] of the box half height, squared, over
/// A g; with R².
pub fn fit_alpha(
    times: &[f64],
    h: &[f64],
    atwood: f64,
    gravity: f64,
    cell: f64,
    half_height: f64,
) -> Option<(f64, f64, usize)> {
    let (mut t, mut y) = (Vec::new(), Vec::new());
    for (&ti, &hi) in times.iter().zip(h) {
        if hi >= 3.0 * cell && hi <= FIT_WINDOW_TOP * half_height {
            t.push(ti);
            y.push(hi.sqrt());
        }
    }
    let (_, slope, r2) = fit_line(&t, &y)?;
    Some((slope * slope / (atwood * gravity), r2, t.len()))
}

#[cfg(test)]
mod reference_tests {
    use super::*;

    #[test]
    fn drift_flux_matches_the_table() {
        let a = DriftFlux::problem_a();
        let table = [
            (1.0, 0.4001, 0.5058, 0.9646),
            (2.0, 0.3002, 0.5115, 0.9292),
            (3.0, 0.2003, 0.5173, 0.8938),
            (4.0, 0.1004, 0.5230, 0.8584),
        ];
        for (t, foot, fan, shock) in table {
            assert!((0.5 - a.characteristic(0.0) * t - foot).abs() < 1e-4);
            assert!((0.5 - a.characteristic(0.2) * t - fan).abs() < 1e-4);
            assert!((a.shock(t) - shock).abs() < 1e-4);
        }
    }

    #[test]
    fn analytic_profile_scores_zero() {
        let a = DriftFlux::problem_a();
        for t in [1.0, 2.0, 3.0, 4.0] {
            let e = relative_l1(|x| a.theta(x, t), |x| a.theta(x, t), 0.0, 1.0, 10_000);
            assert_eq!(e, 0.0);
        }
    }

    #[test]
    fn slab_shifted_by_one_cell_scores_two_cells_over_its_width() {
        // θ = 0.2 on [0.3, 0.7]; shifted by h = 0.02 the symmetric
        // difference is 2h wide: E = 2h·0.2 / (0.4·0.2) = 0.1.
        let slab = |x: f64| if (0.3..0.7).contains(&x) { 0.2 } else { 0.0 };
        let e = relative_l1(|x| slab(x - 0.02), slab, 0.0, 1.0, 100_000);
        assert!((e - 0.1).abs() < 1e-3, "{e}");
    }

    #[test]
    fn connected_zone_ignores_a_thin_layer_under_the_lid() {
        let z: Vec<f64> = (0..10).map(|i| i as f64 + 0.5).collect();
        // A monotone ramp: both metrics agree.
        let ramp = [0.0, 0.0, 0.02, 0.06, 0.1, 0.19, 0.2, 0.2, 0.2, 0.2];
        let (a, b) = (
            mixing_half_width(&ramp, &z, 0.2).unwrap(),
            connected_half_width(&ramp, &z, 0.2).unwrap(),
        );
        assert_eq!(a, b);
        // c = 0.1 at z = 2.5 up to c = 0.95 at z = 5.5.
        assert_eq!(b, 0.5 * (5.5 - 2.5));
        // The same with the top layer thinned to c = 0.9: the literal metric
        // jumps to the lid (z = 9.5), the connected zone does not.
        let mut lid = ramp;
        lid[9] = 0.18;
        assert_eq!(mixing_half_width(&lid, &z, 0.2).unwrap(), 0.5 * (9.5 - 2.5));
        assert_eq!(connected_half_width(&lid, &z, 0.2).unwrap(), b);
    }

    #[test]
    fn synthetic_mixing_layer_returns_its_alpha() {
        let (alpha, atwood, g) = (0.06, 0.4737, 9.8);
        let times: Vec<f64> = (0..60).map(|i| 0.02 * i as f64).collect();
        let h: Vec<f64> = times.iter().map(|t| alpha * atwood * g * t * t).collect();
        let (fitted, r2, n) = fit_alpha(&times, &h, atwood, g, 0.0025, 0.1).unwrap();
        assert!(
            n > 5 && (fitted - alpha).abs() < 1e-12 && r2 > 0.999999,
            "{fitted} {r2}"
        );
    }

    /// A run stops once both half widths lie above the fit window's top;
    /// a width on the top is still in the window, and a zone not found at
    /// this step holds nothing back.
    #[test]
    fn a_run_is_past_the_fit_windows_when_both_widths_are() {
        let half = 0.1;
        let top = FIT_WINDOW_TOP * half;
        let above = top * (1.0 + 1e-9);
        assert!(past_fit_windows([Some(above), Some(above)], half));
        assert!(!past_fit_windows([Some(above), Some(top)], half));
        assert!(!past_fit_windows([Some(0.5 * top), Some(above)], half));
        assert!(past_fit_windows([None, Some(above)], half));
        assert!(!past_fit_windows([Some(top), None], half));
        // A width past the window is outside the fit, one on its top inside.
        let fit = |h: f64| {
            fit_alpha(
                &[0.1, 0.2, 0.3, 0.4],
                &[0.01, 0.02, 0.04, h],
                0.5,
                2.0,
                0.001,
                half,
            )
        };
        assert_eq!(fit(above).unwrap().2, 3);
        assert_eq!(fit(top).unwrap().2, 4);
    }

    #[test]
    fn mixing_width_of_a_linear_ramp() {
        // c rises linearly from 0 at z = 0.05 to 1 at z = 0.15.
        let z = centres(200, 0.001, 0.0);
        let p: Vec<f64> = z
            .iter()
            .map(|&z| (0.2 * (z - 0.05) / 0.1).clamp(0.0, 0.2))
            .collect();
        let h = mixing_half_width(&p, &z, 0.2).unwrap();
        assert!((h - 0.045).abs() < 0.0011, "{h}");
    }
}
