//! Both directions of the Appendix A conservation argument, and the product
//! rule of Eq. (19) against the full expansion of Eq. (18).

use glam::DVec3;
use mppic_grid::Grid;
use mppic_interp::{for_each_node, gather, scatter, Interpolator, OperatorSet};
use proptest::prelude::*;

fn setup(cells: [usize; 3], points: &[[f64; 3]]) -> (Grid, Interpolator, Vec<DVec3>) {
    let grid = Grid::new(cells, [0.5, 0.25, 1.0], [0.0; 3]).unwrap();
    let ext = grid.extent();
    let interp = Interpolator::new(&grid);
    let p = points
        .iter()
        .map(|u| DVec3::new(u[0] * ext[0], u[1] * ext[1], u[2] * ext[2]))
        .collect();
    (grid, interp, p)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// (a1)–(a4): a parcel property mapped to the grid and back with the
    /// product rule returns each parcel's own property, and the grid holds
    /// the total.
    #[test]
    fn particle_to_grid_to_particle(cells in prop::array::uniform3(1usize..6),
        pts in prop::collection::vec((prop::array::uniform3(0.0f64..=1.0), 0.1f64..10.0), 1..40)) {
        let points: Vec<[f64; 3]> = pts.iter().map(|p| p.0).collect();
        let (grid, interp, pos) = setup(cells, &points);
        for set in OperatorSet::ALL {
            let d = set.dims(&grid);
            let mut grid_mass = vec![0.0; d[0] * d[1] * d[2]];
            for (p, (_, m)) in pos.iter().zip(&pts) {
                scatter(&interp, set, &interp.stencil(*p), &mut grid_mass, *m);
            }
            let total: f64 = pts.iter().map(|p| p.1).sum();
            prop_assert!((grid_mass.iter().sum::<f64>() - total).abs() < 1e-12 * total);
            // Back to parcel κ with the product rule: only ι = κ survives, so
            // parcel κ collects m_κ Σ_ξ S_ξκ = m_κ (Eq. a4).
            for (p, (_, m)) in pos.iter().zip(&pts) {
                let mut back = 0.0;
                for_each_node(&interp, set, &interp.stencil(*p), |_, w| back += w * m);
                prop_assert!((back - m).abs() < 1e-13 * m);
            }
        }
    }

    /// (a5)–(a7): a grid property mapped to the parcels and back with the
    /// product rule gives Ψ_ζ = M_ζ Σ_κ S_ζκ, and its total equals the total
    /// of the full (27-point) expansion of Eq. (18).
    #[test]
    fn grid_to_particle_to_grid(cells in prop::array::uniform3(1usize..6),
        pts in prop::collection::vec(prop::array::uniform3(0.0f64..=1.0), 1..40), seed in 0u64..1000) {
        let (grid, interp, pos) = setup(cells, &pts);
        for set in OperatorSet::ALL {
            let d = set.dims(&grid);
            let len = d[0] * d[1] * d[2];
            let m: Vec<f64> = (0..len).map(|i| 1.0 + ((i as u64 * 2654435761 + seed) % 97) as f64 / 10.0).collect();
            // Product rule: parcel κ adds S_ζκ M_ζ to node ζ only.
            let mut psi = vec![0.0; len];
            let mut weight_sum = vec![0.0; len];
            // Full expansion: parcel κ adds S_ζκ Σ_ξ S_ξκ M_ξ to node ζ.
            let mut full = vec![0.0; len];
            for p in &pos {
                let st = interp.stencil(*p);
                let mp = gather(&interp, set, &st, &m);
                for_each_node(&interp, set, &st, |n, w| {
                    psi[n] += w * m[n];
                    weight_sum[n] += w;
                    full[n] += w * mp;
                });
            }
            for n in 0..len {
                prop_assert!((psi[n] - m[n] * weight_sum[n]).abs() < 1e-12 * (1.0 + psi[n].abs()));
            }
            let (a, b) = (psi.iter().sum::<f64>(), full.iter().sum::<f64>());
            prop_assert!((a - b).abs() < 1e-11 * (1.0 + a.abs()), "product rule {} vs full {}", a, b);
        }
    }
}
