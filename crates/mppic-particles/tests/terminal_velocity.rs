//! Terminal velocities from iterating the velocity update (Eq. 38) with the
//! fluid at rest, against hand-solved terminal-velocity equations.

use glam::DVec3;
use mppic_particles::drag::{
    hindrance, reynolds_number, DragInputs, DragLaw, HinderedStokesLaw, Snider2001Law,
};
use mppic_particles::update::{update_velocity, Gathered, ParcelProperties, StepConstants};

/// Iterate Eq. (38) with D from the law at the old slip until steady.
fn iterate<L: DragLaw>(
    law: L,
    parcel: ParcelProperties,
    fluid_fraction: f64,
    step: &StepConstants,
    steps: usize,
) -> DVec3 {
    let gathered = Gathered {
        volume_fraction: 1.0 - fluid_fraction,
        ..Default::default()
    };
    let mut u = DVec3::ZERO;
    for _ in 0..steps {
        let d = law.coefficient(&DragInputs {
            particle_density: parcel.density,
            radius: parcel.radius,
            fluid_fraction,
            slip_speed: u.length(),
        });
        u = update_velocity(u, parcel, d, &gathered, step, None);
    }
    u
}

/// Solve D(w)·w = g for the terminal speed w by bisection.
fn terminal_speed<L: DragLaw>(law: L, parcel: ParcelProperties, g: f64) -> f64 {
    let f = |w: f64| {
        law.coefficient(&DragInputs {
            particle_density: parcel.density,
            radius: parcel.radius,
            fluid_fraction: 1.0,
            slip_speed: w,
        }) * w
            - g
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    while f(hi) < 0.0 {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if f(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn stokes_terminal_velocity_is_g_over_d() {
    // Problem A's particle: D = 9 μf/(2 ρp r²) = 90 1/s, g = 9 m/s².
    let law = HinderedStokesLaw {
        fluid_viscosity: 0.02,
    };
    let parcel = ParcelProperties {
        density: 1000.0,
        radius: 1e-3,
    };
    let step = StepConstants {
        dt: 1e-3,
        gravity: DVec3::new(-9.0, 0.0, 0.0),
    };
    let u = iterate(law, parcel, 1.0, &step, 2000);
    assert!((u.x + 0.1).abs() < 1e-12, "{u}");
    assert_eq!((u.y, u.z), (0.0, 0.0));
    // Hindered: θf = 0.8 slows it by θf^2.65.
    let u = iterate(law, parcel, 0.8, &step, 5000);
    assert!((u.x + 0.1 / hindrance(0.8)).abs() < 1e-12, "{u}");
}

#[test]
fn schiller_naumann_terminal_velocity_at_re_10_and_500() {
    let law = Snider2001Law {
        fluid_density: 1.2,
        fluid_viscosity: 1.8e-5,
    };
    let g = 9.8;
    let step = StepConstants {
        dt: 0.01,
        gravity: DVec3::new(0.0, 0.0, -g),
    };
    for (radius, re_range) in [(70e-6, 5.0..20.0), (0.5e-3, 250.0..900.0)] {
        let parcel = ParcelProperties {
            density: 2500.0,
            radius,
        };
        let w = terminal_speed(law, parcel, g);
        let re = reynolds_number(1.2, 1.8e-5, radius, w);
        assert!(re_range.contains(&re), "r {radius}: Re {re}");
        let u = iterate(law, parcel, 1.0, &step, 20_000);
        assert!(
            (u.z + w).abs() < 1e-9 * w,
            "r {radius}: {} vs {w} (Re {re})",
            -u.z
        );
    }
}
