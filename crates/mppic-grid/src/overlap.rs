//! Exact overlap areas of patch regions with rectangular boundary faces.
//!
//! A blow tube of 1.5 cm diameter on a grid of 1.125 cm cells (BENCHMARKS.md,
//! problem D) touches several faces, each partly. The open fraction of a
//! face is the exact area of its intersection with the patch, divided by the
//! face area, so the open area summed over faces is the tube's area, πr².

use std::f64::consts::PI;

/// Area of the intersection of the rectangle `[x0, x1] × [y0, y1]` with the
/// disc of radius `r` centred at `(cx, cy)`. Exact (closed form), m².
pub fn disc_rectangle_overlap(cx: f64, cy: f64, r: f64, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
    if r <= 0.0 || x1 <= x0 || y1 <= y0 {
        return 0.0;
    }
    let (x0, x1, y0, y1) = (x0 - cx, x1 - cx, y0 - cy, y1 - cy);
    let a = corner_area(x1, y1, r) - corner_area(x0, y1, r) - corner_area(x1, y0, r)
        + corner_area(x0, y0, r);
    a.clamp(0.0, (PI * r * r).min((x1 - x0) * (y1 - y0)))
}

/// Area of the intersection of a rectangle with a rectangle.
pub fn rectangle_overlap(a: [f64; 4], b: [f64; 4]) -> f64 {
    let w = (a[1].min(b[1]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[2].max(b[2])).max(0.0);
    w * h
}

/// ∫_{−r}^{s} √(r² − t²) dt's antiderivative, G(s) = ½(s√(r²−s²) + r² asin(s/r)).
fn antiderivative(s: f64, r: f64) -> f64 {
    let s = s.clamp(-r, r);
    0.5 * (s * (r * r - s * s).max(0.0).sqrt() + r * r * (s / r).clamp(-1.0, 1.0).asin())
}

/// Area of the disc of radius `r` at the origin with X ≤ x and Y ≤ y.
fn corner_area(x: f64, y: f64, r: f64) -> f64 {
    let x = x.clamp(-r, r);
    if y <= -r {
        return 0.0;
    }
    let g = |s: f64| antiderivative(s, r);
    // ∫ 2h over [a, b] and ∫ (y + h) over [a, b], with h(t) = √(r² − t²).
    let full = |a: f64, b: f64| if b > a { 2.0 * (g(b) - g(a)) } else { 0.0 };
    let part = |a: f64, b: f64| {
        if b > a {
            y * (b - a) + g(b) - g(a)
        } else {
            0.0
        }
    };
    if y >= r {
        return full(-r, x);
    }
    let c = (r * r - y * y).sqrt();
    if y >= 0.0 {
        // |t| > c: the whole chord lies below y; |t| ≤ c: the chord is cut at y.
        full(-r, x.min(-c)) + part(-c, x.min(c)) + full(c, x)
    } else {
        // |t| > c: the chord lies wholly above y; |t| ≤ c: cut at y.
        part(-c, x.min(c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn numeric(cx: f64, cy: f64, r: f64, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
        // Midpoint rule in x with the exact chord length in y.
        let n = 20_000;
        let dx = (x1 - x0) / n as f64;
        (0..n)
            .map(|i| {
                let x = x0 + (i as f64 + 0.5) * dx - cx;
                if x.abs() >= r {
                    return 0.0;
                }
                let h = (r * r - x * x).sqrt();
                ((y1 - cy).min(h) - (y0 - cy).max(-h)).max(0.0) * dx
            })
            .sum()
    }

    #[test]
    fn whole_disc_inside() {
        let a = disc_rectangle_overlap(0.0, 0.0, 1.0, -2.0, 2.0, -2.0, 2.0);
        assert!((a - PI).abs() < 1e-14);
    }

    #[test]
    fn half_and_quarter_disc() {
        assert!(
            (disc_rectangle_overlap(0.0, 0.0, 1.0, 0.0, 2.0, -2.0, 2.0) - PI / 2.0).abs() < 1e-14
        );
        assert!(
            (disc_rectangle_overlap(0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 2.0) - PI / 4.0).abs() < 1e-14
        );
        assert!(
            (disc_rectangle_overlap(0.0, 0.0, 1.0, -2.0, 0.0, -2.0, 0.0) - PI / 4.0).abs() < 1e-14
        );
    }

    #[test]
    fn far_away_is_zero() {
        assert_eq!(
            disc_rectangle_overlap(0.0, 0.0, 1.0, 3.0, 4.0, 3.0, 4.0),
            0.0
        );
    }

    #[test]
    fn blow_tube_on_its_grid_sums_to_its_area() {
        // Problem D: a 1.5 cm tube centred on a 24-cell, 27 cm wide face.
        let h = 0.27 / 24.0;
        let (c, r) = (0.135, 0.0075);
        let mut total = 0.0;
        for i in 0..24 {
            for j in 0..24 {
                let (x0, y0) = (i as f64 * h, j as f64 * h);
                total += disc_rectangle_overlap(c, c, r, x0, x0 + h, y0, y0 + h);
            }
        }
        assert!(
            (total - PI * r * r).abs() < 1e-16,
            "{total} vs {}",
            PI * r * r
        );
    }

    proptest! {
        #[test]
        fn matches_quadrature(cx in -1.0f64..1.0, cy in -1.0f64..1.0, r in 0.05f64..1.5,
                              x0 in -1.0f64..1.0, w in 0.01f64..1.0, y0 in -1.0f64..1.0, hgt in 0.01f64..1.0) {
            let exact = disc_rectangle_overlap(cx, cy, r, x0, x0 + w, y0, y0 + hgt);
            let approx = numeric(cx, cy, r, x0, x0 + w, y0, y0 + hgt);
            prop_assert!((exact - approx).abs() < 1e-6, "exact {exact} quad {approx}");
            prop_assert!(exact >= 0.0 && exact <= w * hgt + 1e-15);
        }
    }
}
