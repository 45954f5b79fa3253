//! The parcel move with its boundaries: Eq. (27) traced through the box.
//!
//! The displacement Δt u^{n+1} is followed as a ray. At each crossing of a
//! side, in time order, the crossing point decides ([`crate::openings`]):
//! in the open part of a pressure opening or inlet the parcel leaves;
//! anywhere else (walls, velocity inlets, the wall part of a partly open
//! face) it reflects: the normal velocity becomes −e·u_n (normal
//! restitution e), the tangential velocity is multiplied by the tangential
//! retention, and so is the rest of the step's displacement (the parcel
//! travels the rest of the step at its post-bounce velocity). A parcel that
//! moves many box lengths in one step is folded back like this bounce by
//! bounce; after [`MAX_CROSSINGS`] crossings the remainder is folded in
//! closed form per axis (a triangle wave, exact for e = 1, ignoring
//! openings), so the cost is bounded. The final position is always inside
//! the closed box.

use glam::DVec3;
use mppic_grid::{BoundaryLayout, Grid, PatchId, Side};
use serde::{Deserialize, Serialize};

use crate::drag::DRAG_LANES;
use crate::error::{in_range, ParticleError};
use crate::lanes::{Real, V3};
use crate::ledger::MassLedger;
use crate::openings::exit_patch;
use crate::parcels::{Parcels, Species};
use crate::simd::{Lanes, Portable};

/// Crossings traced exactly in one move before the closed-form fold.
pub const MAX_CROSSINGS: usize = 32;

fn one() -> f64 {
    1.0
}

/// How parcels bounce off walls.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallReflection {
    /// Normal restitution coefficient e ∈ [0, 1]: u_n ← −e u_n (default 1).
    #[serde(default = "one")]
    pub normal_restitution: f64,
    /// Tangential retention ∈ [0, 1]: u_t ← retention · u_t (default 1).
    #[serde(default = "one")]
    pub tangential_retention: f64,
}

impl Default for WallReflection {
    /// Elastic and frictionless: e = 1, retention = 1.
    fn default() -> Self {
        Self {
            normal_restitution: 1.0,
            tangential_retention: 1.0,
        }
    }
}

impl WallReflection {
    /// Check both coefficients lie in [0, 1].
    pub fn validate(&self) -> Result<(), ParticleError> {
        in_range(
            "walls.normal_restitution",
            self.normal_restitution,
            0.0,
            1.0,
            "0 ≤ e ≤ 1",
        )?;
        in_range(
            "walls.tangential_retention",
            self.tangential_retention,
            0.0,
            1.0,
            "0 ≤ retention ≤ 1",
        )?;
        Ok(())
    }
}

/// Where a parcel ended after its move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MoveOutcome {
    /// Still in the box.
    Inside,
    /// Left through an open face of this patch.
    Left {
        /// The patch it left through.
        patch: PatchId,
    },
}

/// The side an axis crossing belongs to.
#[inline]
fn side_of(axis: usize, upper: bool) -> Side {
    match (axis, upper) {
        (0, false) => Side::XMin,
        (0, true) => Side::XMax,
        (1, false) => Side::YMin,
        (1, true) => Side::YMax,
        (2, false) => Side::ZMin,
        _ => Side::ZMax,
    }
}

/// Fold `s` into `[lo, hi]` by reflections; returns the coordinate and
/// whether an odd number of reflections happened.
#[inline]
fn fold(s: f64, lo: f64, hi: f64) -> (f64, bool) {
    let l = hi - lo;
    let q = ((s - lo) / l).floor();
    let t = (s - lo).rem_euclid(2.0 * l);
    let t = if t > l { 2.0 * l - t } else { t };
    let odd = q.rem_euclid(2.0) == 1.0;
    ((lo + t).clamp(lo, hi), odd)
}

/// Move one parcel by Δt·u (Eq. 27) through the box: returns the new
/// position, the new velocity and whether it left. Finite inputs give a
/// finite position in the closed box (unless it left, when the position is
/// the crossing point).
#[inline]
pub fn move_parcel(
    grid: &Grid,
    layout: &BoundaryLayout,
    reflection: &WallReflection,
    position: DVec3,
    velocity: DVec3,
    dt: f64,
) -> (DVec3, DVec3, MoveOutcome) {
    let lo = DVec3::from_array(grid.origin());
    let hi = DVec3::from_array(grid.upper());
    let start = start_move(position.into(), velocity.into(), lo, hi, dt);
    // Most parcels end the step strictly inside the box: no crossing to
    // look for (the loop below would return this same `x + rem`).
    if start.inside {
        return (start.end.into(), velocity, MoveOutcome::Inside);
    }
    cross_boundaries(
        grid,
        layout,
        reflection,
        start.position.into(),
        velocity,
        start.displacement.into(),
    )
}

/// [`move_parcel`] for up to [`DRAG_LANES`] parcels, in place: `position`
/// moves by Δt·`velocity`, `velocity` becomes the velocity after the walls
/// and `outcome` says where each parcel ended. The start of the move runs in
/// SIMD lanes (the [`Portable`] ones, as `update_block`); the parcels whose
/// step ends on or past a boundary go on from their lane's start through
/// [`move_parcel`]'s crossings. Each parcel's result is the same bits as its
/// own [`move_parcel`] call. The three slices have one length, 1 to
/// [`DRAG_LANES`].
#[inline(always)]
pub fn move_block(
    grid: &Grid,
    layout: &BoundaryLayout,
    reflection: &WallReflection,
    position: &mut [DVec3],
    velocity: &mut [DVec3],
    outcome: &mut [MoveOutcome],
    dt: f64,
) {
    move_block_on::<Portable>(grid, layout, reflection, position, velocity, outcome, dt)
}

/// [`move_block`] on lanes `L`.
#[inline(always)]
fn move_block_on<L: Lanes>(
    grid: &Grid,
    layout: &BoundaryLayout,
    reflection: &WallReflection,
    position: &mut [DVec3],
    velocity: &mut [DVec3],
    outcome: &mut [MoveOutcome],
    dt: f64,
) {
    let n = position.len();
    assert!(
        (1..=DRAG_LANES).contains(&n) && velocity.len() == n && outcome.len() == n,
        "move_block takes 1 to {DRAG_LANES} parcels, one velocity and outcome each"
    );
    let lo = DVec3::from_array(grid.origin());
    let hi = DVec3::from_array(grid.upper());
    // A short block repeats its last parcel in the spare lanes.
    let start = start_move(
        V3::<L>::lanes_of(|l| position[l.min(n - 1)]),
        V3::lanes_of(|l| velocity[l.min(n - 1)]),
        lo,
        hi,
        dt,
    );
    let inside = L::bitmask(start.inside);
    let end = start.end.to_lanes();
    let lane_of =
        |v: &V3<L>, k: usize| DVec3::new(v.x.to_array()[k], v.y.to_array()[k], v.z.to_array()[k]);
    for k in 0..n {
        if inside & (1 << k) != 0 {
            position[k] = end[k];
            outcome[k] = MoveOutcome::Inside;
        } else {
            (position[k], velocity[k], outcome[k]) = cross_boundaries(
                grid,
                layout,
                reflection,
                lane_of(&start.position, k),
                velocity[k],
                lane_of(&start.displacement, k),
            );
        }
    }
}

/// The start of a move, for one parcel or a block in lanes.
struct MoveStart<T: Real> {
    /// The position clamped into the closed box (m).
    position: V3<T>,
    /// Δt·u clamped to finite values (m).
    displacement: V3<T>,
    /// position + displacement (m).
    end: V3<T>,
    /// Where `end` is strictly inside the box.
    inside: T::Mask,
}

#[inline(always)]
fn start_move<T: Real>(
    position: V3<T>,
    velocity: V3<T>,
    lo: DVec3,
    hi: DVec3,
    dt: f64,
) -> MoveStart<T> {
    let (lo, hi) = (V3::splat(lo), V3::splat(hi));
    let position = position.zip3(lo, hi, |x, lo, hi| x.max(lo).min(hi));
    let (low, high) = (T::splat(-f64::MAX), T::splat(f64::MAX));
    let displacement = velocity.scale(T::splat(dt)).map(|r| r.max(low).min(high));
    let end = position + displacement;
    let inside = end.x.gt(lo.x)
        & end.y.gt(lo.y)
        & end.z.gt(lo.z)
        & end.x.lt(hi.x)
        & end.y.lt(hi.y)
        & end.z.lt(hi.z);
    MoveStart {
        position,
        displacement,
        end,
        inside,
    }
}

/// The rest of [`move_parcel`] for a step that ends on or past a boundary:
/// the crossings, reflections and exits from `x` (in the box) along `rem`.
#[inline(never)]
fn cross_boundaries(
    grid: &Grid,
    layout: &BoundaryLayout,
    reflection: &WallReflection,
    x: DVec3,
    velocity: DVec3,
    rem: DVec3,
) -> (DVec3, DVec3, MoveOutcome) {
    let lo = DVec3::from_array(grid.origin());
    let hi = DVec3::from_array(grid.upper());
    let (e, keep) = (
        reflection.normal_restitution,
        reflection.tangential_retention,
    );
    let (mut x, mut v, mut rem) = (x, velocity, rem);
    let (lo_a, hi_a) = (lo.to_array(), hi.to_array());
    for _ in 0..MAX_CROSSINGS {
        let end = (x + rem).to_array();
        let (xa, ra) = (x.to_array(), rem.to_array());
        // The earliest crossing along the remaining displacement.
        let mut first: Option<(f64, usize, bool)> = None;
        for a in 0..3 {
            let hit = if end[a] > hi_a[a] {
                Some(((hi_a[a] - xa[a]) / ra[a], true))
            } else if end[a] < lo_a[a] {
                Some(((lo_a[a] - xa[a]) / ra[a], false))
            } else {
                None
            };
            if let Some((t, upper)) = hit {
                let t = if t.is_finite() {
                    t.clamp(0.0, 1.0)
                } else {
                    0.0
                };
                if first.is_none_or(|(tf, _, _)| t < tf) {
                    first = Some((t, a, upper));
                }
            }
        }
        let Some((t, a, upper)) = first else {
            return ((x + rem).clamp(lo, hi), v, MoveOutcome::Inside);
        };
        let mut crossing = (x + rem * t).to_array();
        crossing[a] = if upper { hi_a[a] } else { lo_a[a] };
        let crossing = DVec3::from_array(crossing);
        let side = side_of(a, upper);
        if let Some(patch) = exit_patch(grid, layout, side, crossing) {
            return (crossing, v, MoveOutcome::Left { patch });
        }
        x = crossing.clamp(lo, hi);
        let mut r = (rem * (1.0 - t)).to_array();
        let mut va = v.to_array();
        for b in 0..3 {
            if b == a {
                r[b] *= -e;
                va[b] *= -e;
            } else {
                r[b] *= keep;
                va[b] *= keep;
            }
        }
        rem = DVec3::from_array(r);
        v = DVec3::from_array(va);
    }
    // Pathological step: fold the rest in closed form, openings ignored.
    let end = (x + rem).to_array();
    let mut out = [0.0; 3];
    let mut va = v.to_array();
    for a in 0..3 {
        let (s, odd) = fold(end[a], lo_a[a], hi_a[a]);
        out[a] = s;
        if odd {
            va[a] = -va[a];
        }
    }
    (
        DVec3::from_array(out).clamp(lo, hi),
        DVec3::from_array(va),
        MoveOutcome::Inside,
    )
}

/// Move every parcel by Δt times its (already updated) velocity, remove the
/// ones that leave (order changes: sort afterwards) and count their mass as
/// outflow in `ledger`. Returns the number removed. Allocation-free.
pub fn move_parcels(
    grid: &Grid,
    layout: &BoundaryLayout,
    reflection: &WallReflection,
    parcels: &mut Parcels,
    species: &[Species],
    dt: f64,
    ledger: &mut MassLedger,
) -> usize {
    let mut removed = 0;
    let mut i = 0;
    while i < parcels.len() {
        let (x, v, outcome) = move_parcel(
            grid,
            layout,
            reflection,
            parcels.position[i],
            parcels.velocity[i],
            dt,
        );
        match outcome {
            MoveOutcome::Inside => {
                parcels.position[i] = x;
                parcels.velocity[i] = v;
                i += 1;
            }
            MoveOutcome::Left { .. } => {
                ledger.outflow += parcels.parcel_mass(i, species);
                parcels.swap_remove(i);
                removed += 1;
            }
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box() -> (Grid, BoundaryLayout) {
        let grid = Grid::new([4, 4, 4], [0.25; 3], [0.0; 3]).unwrap();
        let layout = BoundaryLayout::walls(&grid);
        (grid, layout)
    }

    #[test]
    fn elastic_bounce_off_one_wall() {
        let (grid, layout) = unit_box();
        let r = WallReflection::default();
        let (x, v, o) = move_parcel(
            &grid,
            &layout,
            &r,
            DVec3::new(0.9, 0.5, 0.5),
            DVec3::new(2.0, 0.0, 0.0),
            0.1,
        );
        assert_eq!(o, MoveOutcome::Inside);
        assert!((x.x - 0.9).abs() < 1e-15, "{x}");
        assert_eq!(v, DVec3::new(-2.0, 0.0, 0.0));
    }

    #[test]
    fn restitution_shortens_the_rebound() {
        let (grid, layout) = unit_box();
        let r = WallReflection {
            normal_restitution: 0.5,
            tangential_retention: 0.8,
        };
        let (x, v, _) = move_parcel(
            &grid,
            &layout,
            &r,
            DVec3::new(0.5, 0.5, 0.1),
            DVec3::new(1.0, 0.0, -3.0),
            0.1,
        );
        // Hits z = 0 after 1/3 of the step; the rest (0.2 down) returns 0.1 up.
        assert!((x.z - 0.1).abs() < 1e-15, "{x}");
        assert!(
            (x.x - (0.5 + 0.1 / 3.0 + 0.8 * 0.2 / 3.0)).abs() < 1e-15,
            "{x}"
        );
        assert!((v - DVec3::new(0.8, 0.0, 1.5)).length() < 1e-15);
    }

    #[test]
    fn many_box_lengths_fold_inside() {
        let (grid, layout) = unit_box();
        let r = WallReflection::default();
        // 10.3 box lengths along x: ends at 0.5 + 10.3 → folded 0.8 with an
        // odd number of bounces... (0.5 + 10.3 = 10.8: 10 crossings, even).
        let (x, v, _) = move_parcel(
            &grid,
            &layout,
            &r,
            DVec3::new(0.5, 0.5, 0.5),
            DVec3::new(103.0, 0.0, 0.0),
            0.1,
        );
        assert!((x.x - 0.8).abs() < 1e-9, "{x}");
        assert!(v.x > 0.0);
        // Beyond the exact budget: still inside.
        let (x, v, _) = move_parcel(
            &grid,
            &layout,
            &r,
            DVec3::new(0.5, 0.5, 0.5),
            DVec3::new(1e12, -3e11, 7e10),
            1.0,
        );
        assert!(grid.contains(x) && v.is_finite());
    }

    /// `move_block_on` on lanes `L`, on copies of the block's first `n`.
    fn moved<L: Lanes>(
        grid: &Grid,
        layout: &BoundaryLayout,
        position: [DVec3; DRAG_LANES],
        velocity: [DVec3; DRAG_LANES],
        n: usize,
        dt: f64,
    ) -> [[u64; 7]; DRAG_LANES] {
        let (mut x, mut v) = (position, velocity);
        let mut out = [MoveOutcome::Inside; DRAG_LANES];
        let r = WallReflection {
            normal_restitution: 0.5,
            tangential_retention: 0.9,
        };
        move_block_on::<L>(
            grid,
            layout,
            &r,
            &mut x[..n],
            &mut v[..n],
            &mut out[..n],
            dt,
        );
        std::array::from_fn(|l| {
            let (a, b) = (x[l].to_array(), v[l].to_array());
            let o = matches!(out[l], MoveOutcome::Inside) as u64;
            [a[0], a[1], a[2], b[0], b[1], b[2]]
                .map(f64::to_bits)
                .into_iter()
                .chain([o])
                .collect::<Vec<_>>()
                .try_into()
                .unwrap()
        })
    }

    proptest::proptest! {
        /// Moves in lanes give the same bits on every kind of lanes (plain
        /// arrays, SSE2, AVX2 and AVX-512 where the CPU has them), inside the box and
        /// through its walls, for full and short blocks.
        #[test]
        fn every_kind_of_lanes_gives_the_same_bits(
            at in proptest::array::uniform8((0.0f64..=1.0, 0.0f64..=1.0, 0.0f64..=1.0)),
            speed in proptest::array::uniform8((-30.0f64..30.0, -30.0f64..30.0, -30.0f64..30.0)),
            n in 1usize..=DRAG_LANES,
        ) {
            let (grid, layout) = unit_box();
            let position = at.map(|(x, y, z)| DVec3::new(x, y, z));
            let velocity = speed.map(|(x, y, z)| DVec3::new(x, y, z));
            let all = crate::simd::on_every_lanes!(moved(&grid, &layout, position, velocity, n, 0.01));
            for other in &all[1..] {
                proptest::prop_assert_eq!(other, &all[0]);
            }
        }
    }
}
