//! Physics checks of the fluid step (issue 4).

use mppic_fluid::*;
use mppic_grid::{
    BoundaryKind, BoundaryLayout, Field, Grid, Location, Patch, PatchRegion, Side, XFace, YFace,
    ZFace,
};

const G: f64 = 9.8;

/// The solver (multigrid pressure, [`settings`]) for `grid` and `boundary`
/// with fluid density `density` (kg/m³), and the fluid at rest.
fn at_rest(grid: &Grid, boundary: &BoundaryLayout, density: f64) -> (FluidSolver, FluidState) {
    let fluid = FluidSolver::new(
        grid,
        boundary,
        FluidProperties { density },
        settings(PressureSolver::MultigridCg),
    )
    .unwrap();
    (fluid, FluidState::at_rest(grid))
}

fn settings(solver: PressureSolver) -> FluidSettings {
    FluidSettings {
        pressure: SolverControl {
            relative_tolerance: 1e-12,
            absolute_tolerance: 1e-300,
            max_iterations: 2000,
        },
        momentum: SolverControl {
            relative_tolerance: 1e-13,
            absolute_tolerance: 1e-300,
            max_iterations: 500,
        },
        outer_tolerance: 1e-10,
        outer_iterations: 50,
        pressure_solver: solver,
        ..FluidSettings::default()
    }
}

const SOLVERS: [PressureSolver; 3] = [
    PressureSolver::MultigridCg,
    PressureSolver::JacobiCg,
    PressureSolver::SparseCholesky,
];

/// Control volume of a face node: half a cell on the boundary.
fn omega<L: Location>(grid: &Grid, ijk: [usize; 3]) -> f64 {
    let a = L::FACE_AXIS.unwrap().index();
    let n = grid.cells()[a];
    if ijk[a] == 0 || ijk[a] == n {
        0.5 * grid.cell_volume()
    } else {
        grid.cell_volume()
    }
}

/// Face sums of a uniform suspension (volume fraction θp, density ρp, drag
/// D, old parcel velocity `up` along the axis) as `mppic-interp` would make
/// them; `wall(ijk)` says whether a boundary face is a wall (no flux sums).
#[allow(clippy::too_many_arguments)]
fn uniform_sums<L: Location>(
    grid: &Grid,
    theta_p: f64,
    rho_p: f64,
    drag: f64,
    up: f64,
    g: f64,
    dt: f64,
    wall: impl Fn([usize; 3]) -> bool,
) -> FaceCoupling<L> {
    let f = |w: &dyn Fn(f64, [usize; 3]) -> f64| {
        Field::<L>::from_fn(grid, |i, j, k| w(omega::<L>(grid, [i, j, k]), [i, j, k]))
    };
    let r = 1.0 + drag * dt;
    let wall = &wall;
    let flux = |x: f64| {
        move |_om: f64, ijk: [usize; 3]| {
            if wall(ijk) {
                0.0
            } else {
                x * theta_p * grid.cell_volume()
            }
        }
    };
    FaceCoupling {
        drag: f(&|om, _| rho_p * theta_p * om * drag / r),
        pressure_volume: f(&|om, _| theta_p * om / r),
        source: f(&|om, _| rho_p * theta_p * om * drag * (up + dt * g) / r),
        particle_volume: f(&|om, _| theta_p * om),
        flux_drag: f(&flux(drag * dt / r)),
        flux_pressure: f(&flux(dt / (rho_p * r))),
        flux_explicit: f(&flux((up + dt * g) / r)),
    }
}

fn boundary_face<L: Location>(grid: &Grid, ijk: [usize; 3]) -> bool {
    let a = L::FACE_AXIS.unwrap().index();
    ijk[a] == 0 || ijk[a] == grid.cells()[a]
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

fn opening(side: Side, pressure: f64) -> Patch {
    Patch {
        name: side.name().to_string(),
        side,
        region: PatchRegion::Whole,
        kind: BoundaryKind::PressureOpening { pressure },
    }
}

#[test]
fn closed_box_at_rest_is_hydrostatic() {
    let grid = Grid::from_extent([5, 4, 7], [0.1, 0.08, 0.2], [0.0; 3]).unwrap();
    let boundary = BoundaryLayout::walls(&grid);
    let gravity = [1.0, -2.0, -G];
    let rho = 1.2;
    for solver in SOLVERS {
        let mut fluid = FluidSolver::new(
            &grid,
            &boundary,
            FluidProperties { density: rho },
            settings(solver),
        )
        .unwrap();
        let mut state = FluidState::at_rest(&grid);
        let coupling = Coupling::zeros(&grid);
        for _ in 0..3 {
            let report = fluid.step(&mut state, &coupling, gravity, 1e-3).unwrap();
            assert!(report.converged, "{solver:?}: {report:?}");
        }
        for a in [0, 1, 2] {
            let (u, _) = state.velocity.component(mppic_grid::Axis::ALL[a]);
            assert!(max_abs(u) < 1e-13, "{solver:?} axis {a}: {}", max_abs(u));
            let (g, _) = state.pressure_gradient.component(mppic_grid::Axis::ALL[a]);
            for v in g {
                assert!((v - rho * gravity[a]).abs() < 1e-9, "{solver:?}: {v}");
            }
        }
        let p0 = state.pressure.at(0, 0, 0);
        let c0 = grid.cell_centre(0, 0, 0);
        for k in 0..7 {
            for j in 0..4 {
                for i in 0..5 {
                    let x = grid.cell_centre(i, j, k) - c0;
                    let expect =
                        p0 + rho * (gravity[0] * x.x + gravity[1] * x.y + gravity[2] * x.z);
                    assert!((state.pressure.at(i, j, k) - expect).abs() < 1e-10);
                }
            }
        }
        // Pinned at cell 0: the level stays where it started.
        assert!(p0.abs() < 1e-12, "{p0}");
    }
}

/// A uniform suspension whose parcels rest (uⁿp = 0) while the fluid flows
/// up through it at the slip velocity that carries their weight: with the
/// pressure openings at the mixture-hydrostatic pressures the step keeps
/// the state, and ∇p = ρ_mix g exactly, for any D.
#[test]
fn fluidised_suspension_carries_the_mixture_weight() {
    let grid = Grid::from_extent([3, 3, 10], [0.03, 0.03, 0.1], [0.0; 3]).unwrap();
    let (rho_f, rho_p, theta_p, dt) = (1.0, 10.0, 0.2, 2e-3);
    let theta_f = 1.0 - theta_p;
    let rho_mix = theta_f * rho_f + theta_p * rho_p;
    let height = 0.1;
    let boundary = BoundaryLayout::new(
        &grid,
        vec![
            opening(Side::ZMin, rho_mix * G * height),
            opening(Side::ZMax, 0.0),
        ],
    )
    .unwrap();
    for drag in [10.0, 1e3, 1e5] {
        let slip = G * theta_f * (rho_p - rho_f) / (rho_p * drag);
        let coupling = Coupling {
            x: uniform_sums::<XFace>(&grid, theta_p, rho_p, drag, 0.0, 0.0, dt, |ijk| {
                boundary_face::<XFace>(&grid, ijk)
            }),
            y: uniform_sums::<YFace>(&grid, theta_p, rho_p, drag, 0.0, 0.0, dt, |ijk| {
                boundary_face::<YFace>(&grid, ijk)
            }),
            z: uniform_sums::<ZFace>(&grid, theta_p, rho_p, drag, 0.0, -G, dt, |_| false),
        };
        let (mut fluid, mut state) = at_rest(&grid, &boundary, rho_f);
        state.velocity.z.fill(slip);
        let report = fluid
            .step(&mut state, &coupling, [0.0, 0.0, -G], dt)
            .unwrap();
        assert!(report.converged, "{report:?}");
        for v in state.velocity.z.as_slice() {
            assert!((v - slip).abs() < 1e-9 * slip, "D = {drag}: {v} vs {slip}");
        }
        for v in state.pressure_gradient.z.as_slice() {
            assert!(
                (v + rho_mix * G).abs() < 1e-9 * rho_mix * G,
                "D = {drag}: {v}"
            );
        }
    }
}

/// D → ∞ (DΔt = 1e12) in a closed box: parcels and fluid are locked and
/// move as one mixture of density θf ρf + θp ρp: at rest, ∇p = ρ_mix g.
#[test]
fn locked_limit_moves_as_a_mixture() {
    let grid = Grid::from_extent([3, 3, 8], [0.03, 0.03, 0.08], [0.0; 3]).unwrap();
    let boundary = BoundaryLayout::walls(&grid);
    let (rho_f, rho_p, theta_p, dt) = (1.0, 10.0, 0.2, 2e-3);
    let rho_mix = (1.0 - theta_p) * rho_f + theta_p * rho_p;
    let drag = 1e12 / dt;
    let wall_x = |ijk| boundary_face::<XFace>(&grid, ijk);
    let wall_y = |ijk| boundary_face::<YFace>(&grid, ijk);
    let wall_z = |ijk| boundary_face::<ZFace>(&grid, ijk);
    let coupling = Coupling {
        x: uniform_sums::<XFace>(&grid, theta_p, rho_p, drag, 0.0, 0.0, dt, wall_x),
        y: uniform_sums::<YFace>(&grid, theta_p, rho_p, drag, 0.0, 0.0, dt, wall_y),
        z: uniform_sums::<ZFace>(&grid, theta_p, rho_p, drag, 0.0, -G, dt, wall_z),
    };
    let (mut fluid, mut state) = at_rest(&grid, &boundary, rho_f);
    let report = fluid
        .step(&mut state, &coupling, [0.0, 0.0, -G], dt)
        .unwrap();
    assert!(report.converged, "{report:?}");
    for v in state.pressure_gradient.z.as_slice() {
        assert!((v + rho_mix * G).abs() < 1e-6 * rho_mix * G, "{v}");
    }
    assert!(max_abs(state.velocity.z.as_slice()) < 1e-9);
}

/// D = 0: the fluid feels −θf ∇p (Eq. 48 with G = P): in a column open at
/// both ends at the fluid-hydrostatic pressures, the fluid stays at rest
/// while the free parcels fall through it.
#[test]
fn drag_free_limit_fluid_feels_theta_f_grad_p() {
    let grid = Grid::from_extent([2, 2, 8], [0.02, 0.02, 0.08], [0.0; 3]).unwrap();
    let (rho_f, rho_p, theta_p, dt) = (1.0, 10.0, 0.3, 2e-3);
    let boundary = BoundaryLayout::new(
        &grid,
        vec![
            opening(Side::ZMin, rho_f * G * 0.08),
            opening(Side::ZMax, 0.0),
        ],
    )
    .unwrap();
    let coupling = Coupling {
        x: uniform_sums::<XFace>(&grid, theta_p, rho_p, 0.0, 0.0, 0.0, dt, |ijk| {
            boundary_face::<XFace>(&grid, ijk)
        }),
        y: uniform_sums::<YFace>(&grid, theta_p, rho_p, 0.0, 0.0, 0.0, dt, |ijk| {
            boundary_face::<YFace>(&grid, ijk)
        }),
        z: uniform_sums::<ZFace>(&grid, theta_p, rho_p, 0.0, 0.0, -G, dt, |_| false),
    };
    let (mut fluid, mut state) = at_rest(&grid, &boundary, rho_f);
    let report = fluid
        .step(&mut state, &coupling, [0.0, 0.0, -G], dt)
        .unwrap();
    assert!(report.converged, "{report:?}");
    assert!(max_abs(state.velocity.z.as_slice()) < 1e-12);
    for v in state.pressure_gradient.z.as_slice() {
        assert!((v + rho_f * G).abs() < 1e-9, "{v}");
    }
}

/// A fixed bed (parcels held: no particle flux, full pressure force on the
/// fluid, drag B = β Ω) between two openings: at steady state the pressure
/// drop times the area equals the total drag force on the bed.
#[test]
fn fixed_bed_pressure_drop_equals_drag() {
    let grid = Grid::from_extent([2, 2, 10], [0.02, 0.02, 0.1], [0.0; 3]).unwrap();
    let dp = 50.0;
    let boundary = BoundaryLayout::new(
        &grid,
        vec![opening(Side::ZMin, dp), opening(Side::ZMax, 0.0)],
    )
    .unwrap();
    let theta_p = 0.4;
    let mut coupling = Coupling::zeros(&grid);
    let z = &mut coupling.z;
    z.particle_volume = Field::from_fn(&grid, |i, j, k| theta_p * omega::<ZFace>(&grid, [i, j, k]));
    // Drag coefficient varying along the bed (kg/(m³ s)).
    z.drag = Field::from_fn(&grid, |i, j, k| {
        (2e3 + 1e3 * (k as f64 * 0.7).sin()) * omega::<ZFace>(&grid, [i, j, k])
    });
    coupling.x.particle_volume =
        Field::from_fn(&grid, |i, j, k| theta_p * omega::<XFace>(&grid, [i, j, k]));
    coupling.y.particle_volume =
        Field::from_fn(&grid, |i, j, k| theta_p * omega::<YFace>(&grid, [i, j, k]));
    let (mut fluid, mut state) = at_rest(&grid, &boundary, 1.0);
    for _ in 0..100 {
        let report = fluid.step(&mut state, &coupling, [0.0; 3], 0.05).unwrap();
        assert!(report.converged, "{report:?}");
    }
    let area = 0.01 * 0.01; // one column of cells
    for j in 0..2 {
        for i in 0..2 {
            let force: f64 = (0..=10)
                .map(|k| coupling.z.drag.at(i, j, k) * state.velocity.z.at(i, j, k))
                .sum();
            assert!(
                (force - dp * area).abs() < 1e-9 * dp * area,
                "{force} vs {}",
                dp * area
            );
        }
    }
}

#[test]
fn uniform_flow_between_openings_is_preserved() {
    let grid = Grid::from_extent([3, 4, 6], [0.03, 0.04, 0.06], [0.0; 3]).unwrap();
    let boundary = BoundaryLayout::new(
        &grid,
        vec![opening(Side::XMin, 0.0), opening(Side::XMax, 0.0)],
    )
    .unwrap();
    for blend in [0.0, 1.0] {
        let mut fluid = FluidSolver::new(
            &grid,
            &boundary,
            FluidProperties { density: 1.2 },
            FluidSettings {
                convection_blend: blend,
                ..settings(PressureSolver::MultigridCg)
            },
        )
        .unwrap();
        let mut state = FluidState::at_rest(&grid);
        state.velocity.x.fill(2.5);
        let coupling = Coupling::zeros(&grid);
        for _ in 0..5 {
            let report = fluid.step(&mut state, &coupling, [0.0; 3], 1e-3).unwrap();
            assert!(report.converged, "{report:?}");
        }
        for v in state.velocity.x.as_slice() {
            assert!((v - 2.5).abs() < 1e-12, "{v}");
        }
        assert!(max_abs(state.velocity.y.as_slice()) < 1e-12);
        assert!(max_abs(state.velocity.z.as_slice()) < 1e-12);
        assert!(max_abs(state.pressure.as_slice()) < 1e-9);
    }
}

#[test]
fn velocity_inlet_outflow_equals_inflow() {
    let grid = Grid::from_extent([4, 4, 6], [0.04, 0.04, 0.06], [0.0; 3]).unwrap();
    let u_in = 0.3;
    let boundary = BoundaryLayout::new(
        &grid,
        vec![
            Patch {
                name: "distributor".into(),
                side: Side::ZMin,
                region: PatchRegion::Rectangle {
                    min: [0.005, 0.01],
                    max: [0.03, 0.035],
                },
                kind: BoundaryKind::VelocityInlet {
                    superficial_velocity: u_in,
                },
            },
            opening(Side::ZMax, 0.0),
        ],
    )
    .unwrap();
    let (mut fluid, mut state) = at_rest(&grid, &boundary, 1.2);
    let coupling = Coupling::zeros(&grid);
    for _ in 0..5 {
        let report = fluid
            .step(&mut state, &coupling, [0.0, 0.0, -G], 1e-3)
            .unwrap();
        assert!(report.converged, "{report:?}");
        assert!(report.continuity_residual < 1e-12, "{report:?}");
        let area = 0.01 * 0.01;
        let out: f64 = (0..4)
            .flat_map(|j| (0..4).map(move |i| (i, j)))
            .map(|(i, j)| state.velocity.z.at(i, j, 6) * area)
            .sum();
        let inflow = u_in * 0.025 * 0.025;
        assert!((out - inflow).abs() < 1e-10 * inflow, "{out} vs {inflow}");
    }
}

/// Mixture volume flow out of every cell, computed here from the outputs.
#[allow(clippy::too_many_arguments)]
fn mixture_divergence(
    grid: &Grid,
    boundary: &BoundaryLayout,
    state: &FluidState,
    coupling: &Coupling,
) -> Vec<f64> {
    let [nx, ny, nz] = grid.cells();
    let mut div = vec![0.0; nx * ny * nz];
    let sides = [
        (Side::XMin, Side::XMax),
        (Side::YMin, Side::YMax),
        (Side::ZMin, Side::ZMax),
    ];
    for a in 0..3 {
        let ax = mppic_grid::Axis::ALL[a];
        let (u, dims) = state.velocity.component(ax);
        let (gp, _) = state.pressure_gradient.component(ax);
        let (fe, fd, fp, pv) = match a {
            0 => (
                coupling.x.flux_explicit.as_slice(),
                coupling.x.flux_drag.as_slice(),
                coupling.x.flux_pressure.as_slice(),
                coupling.x.particle_volume.as_slice(),
            ),
            1 => (
                coupling.y.flux_explicit.as_slice(),
                coupling.y.flux_drag.as_slice(),
                coupling.y.flux_pressure.as_slice(),
                coupling.y.particle_volume.as_slice(),
            ),
            _ => (
                coupling.z.flux_explicit.as_slice(),
                coupling.z.flux_drag.as_slice(),
                coupling.z.flux_pressure.as_slice(),
                coupling.z.particle_volume.as_slice(),
            ),
        };
        let h = grid.h(ax);
        let area = grid.face_area(ax);
        let [pa, pb] = ax.others();
        for n in 0..u.len() {
            let ijk = [
                n % dims[0],
                (n / dims[0]) % dims[1],
                n / (dims[0] * dims[1]),
            ];
            let ia = ijk[a];
            let boundary_node = ia == 0 || ia == grid.cells()[a];
            let om = if boundary_node {
                0.5 * grid.cell_volume()
            } else {
                grid.cell_volume()
            };
            let theta = 1.0 - pv[n] / om;
            let q = if boundary_node {
                let side = if ia == 0 { sides[a].0 } else { sides[a].1 };
                let face = boundary.face(side, ijk[pa.index()], ijk[pb.index()]);
                match boundary.kind_of(face) {
                    BoundaryKind::Wall => 0.0,
                    BoundaryKind::VelocityInlet { .. } => area * face.open_fraction * theta * u[n],
                    _ => {
                        area * face.open_fraction * theta * u[n]
                            + (fe[n] + fd[n] * u[n] - fp[n] * gp[n]) / h
                    }
                }
            } else {
                area * theta * u[n] + (fe[n] + fd[n] * u[n] - fp[n] * gp[n]) / h
            };
            let cell = |ci: usize| {
                let mut c = ijk;
                c[a] = ci;
                c[0] + nx * (c[1] + ny * c[2])
            };
            if ia > 0 {
                div[cell(ia - 1)] += q;
            }
            if ia < grid.cells()[a] {
                div[cell(ia)] -= q;
            }
        }
    }
    div
}

/// A pseudo-random field in [lo, hi], deterministic.
fn noise<L: Location>(grid: &Grid, seed: u64, lo: f64, hi: f64) -> Field<L> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    Field::from_fn(grid, |_, _, _| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((s >> 11) as f64 / (1u64 << 53) as f64)
    })
}

fn random_sums<L: Location>(grid: &Grid, seed: u64, dt: f64) -> FaceCoupling<L> {
    let om = grid.cell_volume();
    let pv = noise::<L>(grid, seed, 0.0, 0.25 * om);
    let drag = noise::<L>(grid, seed + 1, 10.0, 1e4);
    let mut c = FaceCoupling::<L>::zeros(grid);
    for n in 0..pv.len() {
        let v = pv[n];
        let d = drag[n];
        let r = 1.0 + d * dt;
        c.particle_volume[n] = v;
        c.pressure_volume[n] = v / r;
        c.drag[n] = 2000.0 * v * d / r;
        c.source[n] = 2000.0 * v * d * (-0.05 - dt * G) / r;
        c.flux_drag[n] = v * d * dt / r;
        c.flux_pressure[n] = v * dt / (2000.0 * r);
        c.flux_explicit[n] = v * (0.02 - dt * G) / r;
    }
    c
}

#[test]
fn mixture_divergence_meets_the_tolerance_in_every_cell() {
    let grid = Grid::from_extent([6, 5, 7], [0.06, 0.05, 0.07], [0.0; 3]).unwrap();
    let boundary = BoundaryLayout::new(
        &grid,
        vec![
            Patch {
                name: "partial".into(),
                side: Side::ZMax,
                region: PatchRegion::Circle {
                    centre: [0.03, 0.025],
                    radius: 0.017,
                },
                kind: BoundaryKind::PressureOpening { pressure: 0.0 },
            },
            Patch {
                name: "side".into(),
                side: Side::XMin,
                region: PatchRegion::Rectangle {
                    min: [0.0, 0.0],
                    max: [0.035, 0.035],
                },
                kind: BoundaryKind::PressureInlet { pressure: 20.0 },
            },
            Patch {
                name: "feed".into(),
                side: Side::ZMin,
                region: PatchRegion::Rectangle {
                    min: [0.005, 0.005],
                    max: [0.025, 0.025],
                },
                kind: BoundaryKind::VelocityInlet {
                    superficial_velocity: 0.2,
                },
            },
        ],
    )
    .unwrap();
    let dt = 1e-3;
    let mut coupling = Coupling {
        x: random_sums::<XFace>(&grid, 1, dt),
        y: random_sums::<YFace>(&grid, 2, dt),
        z: random_sums::<ZFace>(&grid, 3, dt),
    };
    // No particle flux through walls and the velocity inlet (the interp
    // crate's W gives 0 there): zero the flux sums on those boundary faces.
    fn clear_walls<L: Location>(grid: &Grid, boundary: &BoundaryLayout, c: &mut FaceCoupling<L>) {
        let a = L::FACE_AXIS.unwrap();
        let (lo, hi) = match a {
            mppic_grid::Axis::X => (Side::XMin, Side::XMax),
            mppic_grid::Axis::Y => (Side::YMin, Side::YMax),
            mppic_grid::Axis::Z => (Side::ZMin, Side::ZMax),
        };
        let dims = c.drag.dims();
        let [pa, pb] = a.others();
        for n in 0..c.drag.len() {
            let ijk = c.drag.ijk_of(n);
            let ia = ijk[a.index()];
            if ia != 0 && ia != dims[a.index()] - 1 {
                continue;
            }
            let side = if ia == 0 { lo } else { hi };
            let face = boundary.face(side, ijk[pa.index()], ijk[pb.index()]);
            if boundary.kind_of(face).pressure().is_none() {
                c.flux_drag[n] = 0.0;
                c.flux_pressure[n] = 0.0;
                c.flux_explicit[n] = 0.0;
            }
        }
        let _ = grid;
    }
    clear_walls(&grid, &boundary, &mut coupling.x);
    clear_walls(&grid, &boundary, &mut coupling.y);
    clear_walls(&grid, &boundary, &mut coupling.z);
    for solver in SOLVERS {
        for blend in [0.0, 0.5] {
            let mut fluid = FluidSolver::new(
                &grid,
                &boundary,
                FluidProperties { density: 1.2 },
                FluidSettings {
                    convection_blend: blend,
                    ..settings(solver)
                },
            )
            .unwrap();
            let mut state = FluidState::at_rest(&grid);
            state.velocity.x = noise(&grid, 7, -0.5, 0.5);
            state.velocity.y = noise(&grid, 8, -0.5, 0.5);
            state.velocity.z = noise(&grid, 9, -0.5, 0.5);
            for _ in 0..3 {
                let report = fluid
                    .step(&mut state, &coupling, [0.0, 0.0, -G], dt)
                    .unwrap();
                assert!(report.converged, "{solver:?} {blend}: {report:?}");
                assert!(report.continuity_residual < 1e-12, "{report:?}");
                let div = mixture_divergence(&grid, &boundary, &state, &coupling);
                let worst = max_abs(&div) * dt / grid.cell_volume();
                assert!(worst < 1e-12, "{solver:?} {blend}: {worst}");
            }
        }
    }
}

#[test]
fn same_input_same_bits() {
    let grid = Grid::from_extent([8, 7, 9], [0.08, 0.07, 0.09], [0.0; 3]).unwrap();
    let boundary = BoundaryLayout::new(&grid, vec![opening(Side::ZMax, 0.0)]).unwrap();
    let dt = 1e-3;
    let coupling = Coupling {
        x: random_sums::<XFace>(&grid, 11, dt),
        y: random_sums::<YFace>(&grid, 12, dt),
        z: random_sums::<ZFace>(&grid, 13, dt),
    };
    let run = || {
        let mut fluid = FluidSolver::new(
            &grid,
            &boundary,
            FluidProperties { density: 1.2 },
            FluidSettings::default(),
        )
        .unwrap();
        let mut state = FluidState::at_rest(&grid);
        for _ in 0..3 {
            fluid
                .step(&mut state, &coupling, [0.0, 0.0, -G], dt)
                .unwrap();
        }
        state
    };
    let a = run();
    let b = run();
    assert_eq!(a, b);
}

/// The node-by-node layout is read to the same bits as one field per sum,
/// and packing and unpacking give back the same sums.
#[test]
fn packed_sums_step_the_same_bits() {
    let grid = Grid::from_extent([8, 7, 9], [0.08, 0.07, 0.09], [0.0; 3]).unwrap();
    let boundary = BoundaryLayout::new(&grid, vec![opening(Side::ZMax, 0.0)]).unwrap();
    let dt = 1e-3;
    let coupling = Coupling {
        x: random_sums::<XFace>(&grid, 21, dt),
        y: random_sums::<YFace>(&grid, 22, dt),
        z: random_sums::<ZFace>(&grid, 23, dt),
    };
    let packed = PackedCoupling::from(&coupling);
    assert_eq!(packed.unpack(&grid), coupling);
    assert_eq!(packed.dims(mppic_grid::Axis::Y), [8, 8, 9]);
    let run = |packed_layout: bool| {
        let (mut fluid, mut state) = at_rest(&grid, &boundary, 1.2);
        for _ in 0..3 {
            let report = if packed_layout {
                fluid.step_packed(&mut state, &packed, [0.0, 0.0, -G], dt)
            } else {
                fluid.step(&mut state, &coupling, [0.0, 0.0, -G], dt)
            };
            assert!(report.unwrap().converged);
        }
        state
    };
    let fields = run(false);
    assert!(max_abs(fields.velocity.z.as_slice()) > 0.0);
    assert_eq!(run(true), fields);
}

/// A non-finite packed sum is refused with the sum's name and its node.
#[test]
fn packed_sums_name_a_bad_value() {
    let grid = Grid::from_extent([3, 3, 3], [0.03; 3], [0.0; 3]).unwrap();
    let boundary = BoundaryLayout::walls(&grid);
    let (mut fluid, mut state) = at_rest(&grid, &boundary, 1.0);
    let mut packed = PackedCoupling::zeros(&grid);
    // z-face node (1, 2, 3) = 1 + 3·(2 + 3·3) = 34; its pressure flux sum.
    let (_, [_, _, flux_z]) = packed.rows_mut();
    flux_z[PackedCoupling::FLUX * 34 + 1] = f64::NAN;
    let err = fluid
        .step_packed(&mut state, &packed, [0.0; 3], 1e-3)
        .unwrap_err();
    match err {
        FluidError::NonFinite { what, field, at } => {
            assert_eq!(
                (what, field, at),
                ("coupling.z", "flux_pressure", [1, 2, 3])
            );
        }
        other => panic!("{other}"),
    }
    packed.clear();
    assert!(fluid
        .step_packed(&mut state, &packed, [0.0; 3], 1e-3)
        .is_ok());
    let other = PackedCoupling::zeros(&Grid::from_extent([3, 3, 4], [0.03; 3], [0.0; 3]).unwrap());
    assert!(matches!(
        fluid.step_packed(&mut state, &other, [0.0; 3], 1e-3),
        Err(FluidError::Shape { .. })
    ));
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let grid = Grid::from_extent([3, 3, 3], [0.03; 3], [0.0; 3]).unwrap();
    let boundary = BoundaryLayout::walls(&grid);
    let mut fluid = FluidSolver::new(
        &grid,
        &boundary,
        FluidProperties { density: 1.0 },
        FluidSettings::default(),
    )
    .unwrap();
    let mut state = FluidState::at_rest(&grid);
    let mut coupling = Coupling::zeros(&grid);
    assert!(fluid.step(&mut state, &coupling, [0.0; 3], -1.0).is_err());
    assert!(fluid
        .step(&mut state, &coupling, [f64::NAN, 0.0, 0.0], 1e-3)
        .is_err());
    coupling.z.drag[4] = f64::INFINITY;
    let err = fluid
        .step(&mut state, &coupling, [0.0; 3], 1e-3)
        .unwrap_err();
    assert!(matches!(err, FluidError::NonFinite { .. }), "{err}");
    let other = Grid::from_extent([3, 3, 4], [0.03; 3], [0.0; 3]).unwrap();
    let coupling = Coupling::zeros(&other);
    assert!(fluid.step(&mut state, &coupling, [0.0; 3], 1e-3).is_err());
    assert!(FluidSolver::new(
        &grid,
        &boundary,
        FluidProperties { density: -1.0 },
        FluidSettings::default()
    )
    .is_err());
}

/// A channel fed by a pressure inlet (a reservoir at rest) and open at the
/// far end: the fluid entering brings no momentum, so the steady speed is
/// that of a sudden expansion from the reservoir, Δp = ρ u², and never runs
/// away (regression: without the reservoir term the inviscid inflow through
/// problem D's blow tube reached 1700 m/s).
#[test]
fn pressure_inlet_speed_is_bounded_by_the_reservoir() {
    let grid = Grid::from_extent([8, 1, 1], [0.08, 0.01, 0.01], [0.0; 3]).unwrap();
    let inlet = Patch {
        name: "inlet".into(),
        side: Side::XMin,
        region: PatchRegion::Whole,
        kind: BoundaryKind::PressureInlet { pressure: 100.0 },
    };
    let boundary = BoundaryLayout::new(&grid, vec![inlet, opening(Side::XMax, 0.0)]).unwrap();
    let rho = 1.0;
    let (mut fluid, mut state) = at_rest(&grid, &boundary, rho);
    let coupling = Coupling::zeros(&grid);
    for _ in 0..4000 {
        fluid.step(&mut state, &coupling, [0.0; 3], 1e-3).unwrap();
    }
    let expected = (100.0f64 / rho).sqrt();
    for v in state.velocity.x.as_slice() {
        assert!((v - expected).abs() < 1e-3 * expected, "{v} vs {expected}");
    }
}

/// The momentum matrix a caller can inspect (`FluidSolver::momentum_matrix`)
/// is the one the step solved with: after a step with flow through the box,
/// every row's columns are its own node and face-set neighbours one stride
/// away (the columns are derived from each entry's direction, not stored),
/// interior rows have all seven, fixed nodes are identity rows, and the
/// upwind rows are diagonally dominant (a_P ≥ Σ |a_nb|).
#[test]
fn momentum_matrix_has_the_seven_point_structure() {
    let grid = Grid::from_extent([3, 4, 5], [0.03, 0.04, 0.05], [0.0; 3]).unwrap();
    let boundary = BoundaryLayout::new(
        &grid,
        vec![opening(Side::ZMin, 5.0), opening(Side::ZMax, 0.0)],
    )
    .unwrap();
    let (mut fluid, mut state) = at_rest(&grid, &boundary, 1.0);
    let coupling = Coupling::zeros(&grid);
    for _ in 0..3 {
        fluid
            .step(&mut state, &coupling, [0.0, 0.0, -G], 0.01)
            .unwrap();
    }
    assert!(
        max_abs(state.velocity.z.as_slice()) > 1e-3,
        "no flow to assemble"
    );
    for axis in 0..3 {
        let mut dims = grid.cells();
        dims[axis] += 1;
        let strides = [1, dims[0], dims[0] * dims[1]];
        let matrix = fluid.momentum_matrix(axis);
        let n = dims.iter().product::<usize>();
        assert_eq!(matrix.nrows(), n);
        let (row_ptr, columns, values) = (
            matrix.symbolic().row_ptr(),
            matrix.symbolic().col_idx(),
            matrix.val(),
        );
        let mut interior_rows = 0;
        for row in 0..n {
            let (s, e) = (row_ptr[row] as usize, row_ptr[row + 1] as usize);
            let ijk = [
                row % dims[0],
                (row / dims[0]) % dims[1],
                row / (dims[0] * dims[1]),
            ];
            let mut diagonal = None;
            let mut off_diagonal = 0.0;
            for (&c, &v) in columns[s..e].iter().zip(&values[s..e]) {
                let c = c as usize;
                if c == row {
                    diagonal = Some(v);
                    continue;
                }
                let neighbour = (0..3).any(|b| {
                    (ijk[b] > 0 && c == row - strides[b])
                        || (ijk[b] + 1 < dims[b] && c == row + strides[b])
                });
                assert!(
                    neighbour,
                    "axis {axis}, row {row}: column {c} is not a neighbour"
                );
                off_diagonal += v.abs();
            }
            let diagonal = diagonal.expect("every row has its diagonal");
            if e - s == 1 {
                assert_eq!(
                    diagonal, 1.0,
                    "axis {axis}, row {row}: a fixed row is identity"
                );
            } else {
                assert!(
                    diagonal >= off_diagonal * (1.0 - 1e-12),
                    "axis {axis}, row {row}"
                );
            }
            let inside = (0..3).all(|b| ijk[b] > 0 && ijk[b] + 1 < dims[b]);
            if inside {
                assert_eq!(
                    e - s,
                    7,
                    "axis {axis}, row {row}: an interior row has 7 entries"
                );
                interior_rows += 1;
            }
        }
        assert!(interior_rows > 0);
    }
}

/// PISO's neighbour corrector reaches the same solution as SIMPLEC alone in
/// far fewer outer iterations where convection couples neighbours strongly
/// (gas at up to 5 m/s, a Courant number up to 0.5, through a column whose
/// lower half holds particles: SIMPLEC takes 27 outer iterations, the
/// corrector 8).
#[test]
fn neighbour_corrector_converges_to_the_simplec_solution_in_fewer_iterations() {
    let grid = Grid::from_extent([6, 5, 10], [0.06, 0.05, 0.10], [0.0; 3]).unwrap();
    let boundary = BoundaryLayout::new(
        &grid,
        vec![
            Patch {
                name: "distributor".into(),
                side: Side::ZMin,
                region: PatchRegion::Whole,
                kind: BoundaryKind::VelocityInlet {
                    superficial_velocity: 0.6,
                },
            },
            opening(Side::ZMax, 0.0),
        ],
    )
    .unwrap();
    let dt = 1e-3;
    const AMP: f64 = 5.0;
    // Particles in the lower half (a bed), gas alone above (the freeboard).
    fn lower_half<L: Location>(mut c: FaceCoupling<L>) -> FaceCoupling<L> {
        let top = c.drag.dims()[2] / 2;
        for n in 0..c.drag.len() {
            if c.drag.ijk_of(n)[2] >= top {
                for f in [
                    &mut c.drag,
                    &mut c.pressure_volume,
                    &mut c.source,
                    &mut c.particle_volume,
                    &mut c.flux_drag,
                    &mut c.flux_pressure,
                    &mut c.flux_explicit,
                ] {
                    f[n] = 0.0;
                }
            }
        }
        c
    }
    let coupling = Coupling {
        x: lower_half(random_sums::<XFace>(&grid, 11, dt)),
        y: lower_half(random_sums::<YFace>(&grid, 12, dt)),
        z: lower_half(random_sums::<ZFace>(&grid, 13, dt)),
    };
    let mut start = FluidState::at_rest(&grid);
    start.velocity.x = noise(&grid, 17, -AMP, AMP);
    start.velocity.y = noise(&grid, 18, -AMP, AMP);
    start.velocity.z = noise(&grid, 19, -AMP, AMP);
    // One step from `start`; continuity must hold after every step, at
    // convergence or not.
    let run = |correction, outer_iterations| {
        let mut fluid = FluidSolver::new(
            &grid,
            &boundary,
            FluidProperties { density: 1.2 },
            FluidSettings {
                velocity_correction: correction,
                outer_iterations,
                ..settings(PressureSolver::MultigridCg)
            },
        )
        .unwrap();
        let mut state = start.clone();
        let report = fluid
            .step(&mut state, &coupling, [0.0, 0.0, -G], dt)
            .unwrap();
        assert!(
            report.continuity_residual < 1e-12,
            "{correction:?}: {report:?}"
        );
        let div = mixture_divergence(&grid, &boundary, &state, &coupling);
        assert!(max_abs(&div) * dt / grid.cell_volume() < 1e-12);
        (state, report)
    };
    let (simplec, slow) = run(VelocityCorrection::Simplec, 300);
    let (piso, fast) = run(VelocityCorrection::NeighbourCorrector, 300);
    assert!(slow.converged && fast.converged, "{slow:?} {fast:?}");
    assert!(
        slow.outer_iterations >= 8,
        "the test needs a case SIMPLEC finds hard: {slow:?}"
    );
    assert!(
        2 * fast.outer_iterations <= slow.outer_iterations,
        "{} against {} outer iterations",
        fast.outer_iterations,
        slow.outer_iterations
    );
    let differ = |a: &[f64], b: &[f64]| {
        let worst = a
            .iter()
            .zip(b)
            .fold(0.0f64, |m, (u, v)| m.max((u - v).abs()));
        worst / max_abs(a)
    };
    for (a, b) in [
        (simplec.velocity.x.as_slice(), piso.velocity.x.as_slice()),
        (simplec.velocity.y.as_slice(), piso.velocity.y.as_slice()),
        (simplec.velocity.z.as_slice(), piso.velocity.z.as_slice()),
        (simplec.pressure.as_slice(), piso.pressure.as_slice()),
    ] {
        let d = differ(a, b);
        assert!(
            d <= 1e-8,
            "the corrections differ by {d} of the field's largest value"
        );
    }
    // One outer iteration, far from converged, still leaves the mixture
    // divergence-free (`run` checks it): the second correction's particle
    // flows must see the pressure the first one corrected.
    let (_, once) = run(VelocityCorrection::NeighbourCorrector, 1);
    assert!(!once.converged);
}
