//! The reaction to the limiter's contact impulses
//! ([`ContactReaction`](mppic_particles::update::ContactReaction)).
//!
//! The limiter of Eqs. (40)–(41) stops a parcel that runs toward rising
//! particle stress and says nothing of what it ran into. The parcel update
//! books, for every axis where the limiter replaced δu_τ, a [`Reaction`]:
//! the opposite impulse, aimed at the neighbouring cell on the dense side.
//! At the end of the step (after the sort) [`ReactionBook::apply`] shares
//! those impulses among the parcels now in the target cells.
//!
//! With `chain` (`ContactReaction::ForceChain`) two more things happen:
//! - **Force chains.** A cell whose own parcels were stopped toward the
//!   same neighbour this step passes that share of what reaches it on down
//!   the line; what a chain carries past the box is the boundary's. So the
//!   weight of a bed at rest reaches its floor in the step it is felt,
//!   instead of being stored cell by cell as velocity that the next step's
//!   limiter stops again.
//! - **Returns.** What the struck cell cannot take without moving faster
//!   than the strikers were goes back toward the cell it came from, and on
//!   back along the chain while each cell is already at the strikers'
//!   speed: a cell that cannot be pushed did not stop the striker. A packed
//!   column moving as a whole, whose dense spots the walls'-frame limiter
//!   (Ūp = 0) stops although their neighbours move with them, so keeps its
//!   momentum.
//!
//! Without `chain` (`DenserNeighbour`) a reaction goes one cell and what
//! that cell cannot take is lost.

use glam::DVec3;
use mppic_grid::{Axis, Grid};
use mppic_particles::{CellSort, Parcels, Species};

/// The `Reaction::cell` of a parcel stopped against the boundary: its
/// reaction is booked with the walls at once; it only marks its cell as
/// pressing (chains end there).
pub const PAST_THE_BOX: u32 = u32::MAX;

/// A contact reaction waiting for the end of the step: `impulse` (kg m/s)
/// along `axis` for the parcels of `cell`, from a parcel of mass
/// `donor_mass` (kg) in cell `home` that had velocity `donor_velocity`
/// (m/s) along the axis before the limiter. `upper`: the impulse travels
/// toward the upper side of the axis (`cell` is `home`'s upper neighbour).
#[derive(Debug, Clone, Copy)]
pub struct Reaction {
    /// Target cell, or [`PAST_THE_BOX`].
    pub cell: u32,
    /// The donor's cell.
    pub home: u32,
    /// 0, 1, 2 for x, y, z.
    pub axis: u8,
    /// Travels toward the upper side along `axis`.
    pub upper: bool,
    /// Impulse (kg m/s), zero past the box.
    pub impulse: f64,
    /// Donor parcel mass (kg).
    pub donor_mass: f64,
    /// Donor velocity along the axis before the limiter (m/s).
    pub donor_velocity: f64,
}

impl Reaction {
    /// Slot `2 axis + upper` of a cell's six directions.
    #[inline]
    fn slot(&self) -> usize {
        2 * self.axis as usize + self.upper as usize
    }
}

/// The parcels a reaction lands on, and where they are: the grid, the
/// parcels after the move and the sort by cell.
struct Landing<'a> {
    grid: &'a Grid,
    sorter: &'a CellSort,
    parcels: &'a mut Parcels,
    species: &'a [Species],
}

impl Landing<'_> {
    /// [`share_impulse`] over the parcels of `cell`.
    fn share(&mut self, cell: usize, mass: f64, impulse: DVec3, limit: DVec3) -> DVec3 {
        share_impulse(
            self.parcels,
            self.species,
            self.sorter.cell_range(cell),
            mass,
            impulse,
            limit,
        )
    }
}

/// Six per-direction sums for every cell: slot `2 a + 1` is what travels
/// toward the upper side along axis `a`, slot `2 a` toward the lower side.
type Slots = Vec<[f64; 6]>;

/// Scratch of [`ReactionBook::apply`], kept between steps.
#[derive(Debug, Clone, Default)]
pub struct ReactionBook {
    /// Σ impulse arriving (kg m/s).
    impulse: Slots,
    /// Σ donor mass behind it (kg).
    donor_mass: Slots,
    /// Σ donor mass × pre-contact velocity behind it (kg m/s).
    donor_momentum: Slots,
    /// Mass of the cell's own parcels stopped toward the next cell in the
    /// slot's direction this step (kg); force chains only.
    pressing: Slots,
    /// Impulse on its way back toward the donors, in the slot it first
    /// travelled in (kg m/s), and the donors behind it.
    returned: Slots,
    returned_mass: Slots,
    returned_momentum: Slots,
    /// Parcel mass per cell after the sort (kg); filled for force chains
    /// only, which weigh the cells they pass through.
    cell_mass: Vec<f64>,
}

/// What [`ReactionBook::apply`] did (kg m/s).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ReactionOutcome {
    /// Impulse given to parcels.
    pub given: DVec3,
    /// Impulse no parcel took: carried past the box by a chain, landed in
    /// an empty cell, or held back by the strikers' speed bound.
    pub held: DVec3,
}

impl ReactionBook {
    /// Share `reactions` among the parcels now in their target cells
    /// (`sorter` must be the sort of `parcels` after the move).
    ///
    /// What a cell keeps is shared as Δu = J / M_cell, so Σ m Δu = J — but
    /// neither the cell's mean velocity nor any parcel is pushed past the
    /// donors' own pre-contact speed along the axis (a perfectly inelastic
    /// contact cannot make the struck side faster than the striker; a light
    /// cell struck by a heavy stream would otherwise fly off and make
    /// energy). With `chain`, force chains and returns as in the module
    /// docs; without, what the bound holds back is held.
    pub fn apply<'a>(
        &mut self,
        grid: &Grid,
        sorter: &CellSort,
        parcels: &mut Parcels,
        species: &[Species],
        reactions: impl Iterator<Item = &'a Reaction>,
        chain: bool,
    ) -> ReactionOutcome {
        let cells = grid.cell_count();
        self.resize(cells);
        for x in reactions {
            let slot = x.slot();
            if chain {
                self.pressing[x.home as usize][slot] += x.donor_mass;
            }
            if x.cell == PAST_THE_BOX {
                continue;
            }
            let c = x.cell as usize;
            self.impulse[c][slot] += x.impulse;
            self.donor_mass[c][slot] += x.donor_mass;
            self.donor_momentum[c][slot] += x.donor_mass * x.donor_velocity;
        }
        let mut out = ReactionOutcome::default();
        if chain {
            // Passing on and unwinding weigh every cell on the way.
            for (cell, mass) in self.cell_mass.iter_mut().enumerate() {
                *mass = sorter
                    .cell_range(cell)
                    .map(|n| parcels.parcel_mass(n, species))
                    .sum();
            }
            // Toward the upper side in rising cell index (an upper
            // neighbour always has the larger index), toward the lower side
            // in falling index: each cell has all it receives before it
            // passes any on.
            for cell in 0..cells {
                self.pass_on(grid, cell, true, &mut out);
            }
            for cell in (0..cells).rev() {
                self.pass_on(grid, cell, false, &mut out);
            }
            for slots in &mut self.pressing {
                *slots = [0.0; 6];
            }
        }
        let mut at = Landing {
            grid,
            sorter,
            parcels,
            species,
        };
        for cell in 0..cells {
            self.absorb(&mut at, cell, chain, &mut out);
        }
        if chain {
            // Returns of what travelled upward go back down: falling index.
            for cell in (0..cells).rev() {
                self.unwind(&mut at, cell, true, &mut out);
            }
            for cell in 0..cells {
                self.unwind(&mut at, cell, false, &mut out);
            }
        }
        out
    }

    fn resize(&mut self, cells: usize) {
        if self.cell_mass.len() == cells {
            return;
        }
        for slots in [
            &mut self.impulse,
            &mut self.donor_mass,
            &mut self.donor_momentum,
            &mut self.pressing,
            &mut self.returned,
            &mut self.returned_mass,
            &mut self.returned_momentum,
        ] {
            *slots = vec![[0.0; 6]; cells];
        }
        self.cell_mass = vec![0.0; cells];
    }

    /// Move what reaches `cell` in the `upper` direction on to the next
    /// cell, in the share of the cell's mass that presses on it.
    fn pass_on(&mut self, grid: &Grid, cell: usize, upper: bool, out: &mut ReactionOutcome) {
        let mass = self.cell_mass[cell];
        for a in 0..3 {
            let slot = 2 * a + upper as usize;
            let (j, pressing) = (self.impulse[cell][slot], self.pressing[cell][slot]);
            if j == 0.0 || pressing <= 0.0 || mass <= 0.0 {
                continue;
            }
            let share = (pressing / mass).min(1.0);
            let (dj, dm, dp) = (
                share * j,
                share * self.donor_mass[cell][slot],
                share * self.donor_momentum[cell][slot],
            );
            self.impulse[cell][slot] -= dj;
            self.donor_mass[cell][slot] -= dm;
            self.donor_momentum[cell][slot] -= dp;
            match grid.neighbour(grid.cell_ijk(cell), Axis::ALL[a], upper) {
                Some(next) => {
                    self.impulse[next][slot] += dj;
                    self.donor_mass[next][slot] += dm;
                    self.donor_momentum[next][slot] += dp;
                }
                None => out.held[a] += dj,
            }
        }
    }

    /// Give `cell` what reached it, within the strikers' speed bound; with
    /// `chain`, send the rest back toward where it came from.
    fn absorb(&mut self, at: &mut Landing, cell: usize, chain: bool, out: &mut ReactionOutcome) {
        let slots = self.impulse[cell];
        if slots == [0.0; 6] {
            return;
        }
        let j = per_axis(&slots);
        let donor_mass = per_axis(&self.donor_mass[cell]);
        let donor_momentum = per_axis(&self.donor_momentum[cell]);
        let (mut mass, mut momentum) = (0.0, DVec3::ZERO);
        for n in at.sorter.cell_range(cell) {
            let m = at.parcels.parcel_mass(n, at.species);
            mass += m;
            momentum += m * at.parcels.velocity[n];
        }
        let mut taken = DVec3::ZERO;
        if mass > 0.0 {
            for a in 0..3 {
                if j[a] == 0.0 || donor_mass[a] <= 0.0 {
                    continue;
                }
                let room = (donor_momentum[a] / donor_mass[a] - momentum[a] / mass) * mass;
                taken[a] = if j[a] > 0.0 {
                    j[a].min(room.max(0.0))
                } else {
                    j[a].max(room.min(0.0))
                };
            }
        }
        let limit = donor_momentum / donor_mass.max(DVec3::splat(f64::MIN_POSITIVE));
        let pushed = at.share(cell, mass, taken, limit);
        out.given += pushed;
        let left = j - pushed;
        let ijk = at.grid.cell_ijk(cell);
        for a in 0..3 {
            if left[a] == 0.0 {
                continue;
            }
            // Back to the slots that pushed this way, in proportion.
            let same = |i: f64| if i * left[a] > 0.0 { i } else { 0.0 };
            let total = same(slots[2 * a]) + same(slots[2 * a + 1]);
            if !chain || total == 0.0 {
                out.held[a] += left[a];
                continue;
            }
            for upper in [false, true] {
                let slot = 2 * a + upper as usize;
                let share = same(slots[slot]) / total;
                if share == 0.0 {
                    continue;
                }
                match at.grid.neighbour(ijk, Axis::ALL[a], !upper) {
                    Some(home) => {
                        self.returned[home][slot] += share * left[a];
                        self.returned_mass[home][slot] += self.donor_mass[cell][slot];
                        self.returned_momentum[home][slot] += self.donor_momentum[cell][slot];
                    }
                    None => out.held[a] += share * left[a],
                }
            }
        }
        self.impulse[cell] = [0.0; 6];
        self.donor_mass[cell] = [0.0; 6];
        self.donor_momentum[cell] = [0.0; 6];
    }

    /// Give `cell` the returns that reached it (travelling against the
    /// `upper` slot's direction), within the strikers' speed; pass the rest
    /// on back.
    fn unwind(&mut self, at: &mut Landing, cell: usize, upper: bool, out: &mut ReactionOutcome) {
        for a in 0..3 {
            let slot = 2 * a + upper as usize;
            let back = self.returned[cell][slot];
            if back == 0.0 {
                continue;
            }
            let (dm, dp) = (
                self.returned_mass[cell][slot],
                self.returned_momentum[cell][slot],
            );
            self.returned[cell][slot] = 0.0;
            self.returned_mass[cell][slot] = 0.0;
            self.returned_momentum[cell][slot] = 0.0;
            let mut impulse = DVec3::ZERO;
            impulse[a] = back;
            let mut limit = DVec3::ZERO;
            limit[a] = dp / dm.max(f64::MIN_POSITIVE);
            let pushed = at.share(cell, self.cell_mass[cell], impulse, limit)[a];
            out.given[a] += pushed;
            let rest = back - pushed;
            if rest == 0.0 {
                continue;
            }
            match at
                .grid
                .neighbour(at.grid.cell_ijk(cell), Axis::ALL[a], !upper)
            {
                Some(next) => {
                    self.returned[next][slot] += rest;
                    self.returned_mass[next][slot] += dm;
                    self.returned_momentum[next][slot] += dp;
                }
                None => out.held[a] += rest,
            }
        }
    }
}

/// The three axes' totals of six slots.
#[inline]
fn per_axis(v: &[f64; 6]) -> DVec3 {
    DVec3::new(v[0] + v[1], v[2] + v[3], v[4] + v[5])
}

/// Share `impulse` (kg m/s) evenly by mass among the parcels `range` of
/// total mass `mass` (Δu = J / M), never pushing a parcel past `limit` (m/s)
/// along an axis; returns what was given (kg m/s).
fn share_impulse(
    parcels: &mut Parcels,
    species: &[Species],
    range: std::ops::Range<usize>,
    mass: f64,
    impulse: DVec3,
    limit: DVec3,
) -> DVec3 {
    if mass <= 0.0 || impulse == DVec3::ZERO {
        return DVec3::ZERO;
    }
    let du = impulse / mass;
    let mut pushed = DVec3::ZERO;
    for n in range {
        let m = parcels.parcel_mass(n, species);
        let u = &mut parcels.velocity[n];
        for a in 0..3 {
            let step = if du[a] > 0.0 {
                du[a].min((limit[a] - u[a]).max(0.0))
            } else if du[a] < 0.0 {
                du[a].max((limit[a] - u[a]).min(0.0))
            } else {
                0.0
            };
            u[a] += step;
            pushed[a] += m * step;
        }
    }
    pushed
}
