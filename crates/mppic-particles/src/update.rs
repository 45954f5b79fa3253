//! The split parcel velocity update, Eqs. (37)–(43) (Sec. IV.C).
//!
//! Per parcel, from values the coupling loop has gathered at the parcel
//! ([`Gathered`]), the new velocity is the sum (Eq. 37)
//!
//! u^{n+1} = ũ + u_τ,
//!
//! 1. ũ, Eq. (38) ([`drag_velocity`]): every force but the particle stress,
//!    with the drag implicit — a convex blend of the old velocity pushed by
//!    pressure and gravity and the fluid velocity, weights 1/(1 + DΔt) and
//!    DΔt/(1 + DΔt), so it relaxes to the fluid velocity without overshoot
//!    for any D Δt ≥ 0 (unconditionally stable).
//! 2. δu_τ, Eq. (39) ([`stress_velocity_estimate`]): the velocity the
//!    stress gradient alone would give, −Δt ∇τ / (ρp θp (1 + Δt D)).
//! 3. u_τ, Eqs. (40)–(41) ([`limit_stress_velocity`]), per axis κ:
//!    where ∇τ_κ ≤ 0 (the stress pushes toward +κ)
//!    u_τκ = max(min(δu_τκ, (1 + γ)(Ū − ũ)_κ), 0); where ∇τ_κ > 0
//!    u_τκ = min(max(δu_τκ, (1 + γ)(Ū − ũ)_κ), 0). The stress can only
//!    push a parcel back toward the base flow Ū (and past it by the
//!    restitution factor γ), never accelerate it beyond.
//! 4. The mean-free-path cap, Eqs. (42)–(43) ([`cap_mean_free_path`]),
//!    for parcels in a packed region.
//!
//! With [`Friction`] (not in the paper), ũ is first reduced by Coulomb
//! friction where the bed rests on a boundary ([`crate::friction`]), and
//! steps 2–4 work on the result.
//!
//! ## Fig. 1's three particles (stress force −∇τ pointing up out of a bed)
//!
//! - **A**, at the bottom of a bed at rest (Ū = 0): gravity gives ũ < 0,
//!   the huge stress gives δu_τ ≫ 0, so u_τ = (1 + γ)(0 − ũ) and
//!   u = γ|ũ|: zero, or a small rebound with γ > 0. The parcel stays put.
//! - **B**, approaching a packed cell fast: far from it δu_τ is smaller than
//!   (1 + γ)(Ū − ũ), so u_τ = δu_τ and the parcel slows but keeps coming;
//!   at the bed δu_τ exceeds it and u = Ū + γ(Ū − ũ): stopped, and bounced
//!   back by γ.
//! - **C**, leaving the bed faster than the base flow ((Ū − ũ) has the
//!   sign opposite to the stress force): the min/max pick a value of the
//!   wrong sign, which the outer max/min turn into u_τ = 0: u = ũ, unhindered.
//! - **A + C**, moving with the stress force but inside the packed bed
//!   (θp ≥ θcp): the motion relative to Ū along the force is capped to a
//!   collision mean free path per step.
//!
//! The base flow Ū is the caller's gathered mass-averaged parcel velocity,
//! read through [`MeanVelocity`]; which reading holds close pack is the
//! lead's measurement (see `FORMULATION.md`).

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::drag::DRAG_LANES;
use crate::error::{in_range, ParticleError};
use crate::friction::{apply_friction_of, friction_capacity_of, Friction};
use crate::lanes::{lanes_of, Real, V3};
use crate::simd::{lane_kind, LaneKind, Lanes, Portable};

/// The smallest θp used in Eq. (39)'s denominator, so that a stress gradient
/// reaching a parcel in a nearly empty cell gives a large but finite δu_τ
/// (which the limiter then bounds).
pub const MIN_VOLUME_FRACTION: f64 = 1e-10;

/// Gidaspow's mean-free-path factor 1/(3√2) of Eq. (43).
pub const GIDASPOW_MEAN_FREE_PATH_FACTOR: f64 = 0.235_702_260_395_515_8;

/// Values gathered at the parcel by the coupling loop (the lead's
/// `mppic-interp`); new-time fluid values, old-time stress.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gathered {
    /// Interpolated fluid velocity u_f,p^{n+1} (m/s).
    pub fluid_velocity: DVec3,
    /// Interpolated pressure gradient ∇p_p^{n+1} (Pa/m).
    pub pressure_gradient: DVec3,
    /// Interpolated particle stress gradient ∇τ_p (Pa/m).
    pub stress_gradient: DVec3,
    /// Particle volume fraction at the parcel θp (dimensionless).
    pub volume_fraction: f64,
    /// The local mass-averaged parcel velocity, the raw Ūp (m/s).
    pub mean_velocity: DVec3,
    /// The contact pressure σ of the parcel's cell (Pa), read only with
    /// [`Friction`] ([`crate::friction::ContactLoad`]).
    pub contact_load: f64,
}

/// How Eqs. (40)–(41) read the base-flow velocity Ūp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum MeanVelocity {
    /// Ūp = 0: the frame of the walls (a bed at rest).
    Zero,
    /// Ūp = the gathered local mass-averaged parcel velocity (literal
    /// Snider; overpacks problem C in the calibration of FORMULATION.md).
    LocalMean,
    /// The local mean, except that its component along gravity is taken as
    /// 0 (the wall frame) when the parcel moves with gravity (ũ·g > 0) into
    /// a stress pushing against gravity (−∇τ·g < 0): MFiX's PIC rule for
    /// sedimenting solids, which leaves upward (fluidizing) motion to the
    /// local mean.
    GravityAware,
}

/// The mean-free-path cap of Eqs. (42)–(43): ℓ = f r̄p / θp.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeanFreePath {
    /// The factor f (dimensionless); Gidaspow's Eq. (43) gives 1/(3√2).
    #[serde(default = "default_factor")]
    pub factor: f64,
}

fn default_factor() -> f64 {
    GIDASPOW_MEAN_FREE_PATH_FACTOR
}

impl Default for MeanFreePath {
    /// f = 1/(3√2) (Gidaspow, Eq. 43).
    fn default() -> Self {
        Self {
            factor: GIDASPOW_MEAN_FREE_PATH_FACTOR,
        }
    }
}

/// Where the momentum goes that the limiter of Eqs. (40)–(41) gives or
/// takes when it replaces the stress estimate (a *contact* impulse).
///
/// The paper's limiter sets a parcel's velocity relative to Ūp and says
/// nothing of the other side: with Ūp = 0 a stream stopped at a packed plug
/// gives its momentum to nobody, so a plug with nothing under it hangs in
/// mid-air (problem D) and a bubbling bed is braked against the walls' frame
/// (the gas carries ≈ 20 % more than the bed's weight, issue 9). A real
/// contact pushes back on what it hits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ContactReaction {
    /// The paper as written: the contact impulse is not handed on
    /// (particle momentum is not conserved by the limiter).
    #[default]
    Discarded,
    /// Newton's third law: along each axis where the limiter acted, the
    /// opposite impulse goes to the neighbouring cell on the dense side
    /// (the side the stress pushes away from), shared by its parcels at
    /// the end of the step; past a wall or opening, the boundary takes it.
    /// Particle momentum is then conserved by the stress up to the raw
    /// stress of Eq. (39) and the boundaries — except what the struck
    /// cell cannot take without outrunning the strikers, which is lost.
    DenserNeighbour,
    /// `DenserNeighbour`, plus force chains and returns: a reaction passes
    /// on through cells whose own parcels press the same way this step (to
    /// the boundary, for a bed at rest on its floor), and what a struck
    /// cell cannot take goes back along the chain to the cells it came
    /// from, so a packed region moving as a whole keeps its momentum
    /// (`mppic_core::reaction` has the details). For gas-supported beds.
    ForceChain,
}

/// Settings of the stress part of the update, Eqs. (39)–(43).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StressLimiter {
    /// The restitution factor γ of Eqs. (40)–(41) (dimensionless, in [0, 1];
    /// the paper never sets it; default 0).
    #[serde(default)]
    pub restitution: f64,
    /// How Ūp is read.
    pub mean_velocity: MeanVelocity,
    /// The mean-free-path cap for packed parcels; `None` turns it off.
    #[serde(default)]
    pub mean_free_path: Option<MeanFreePath>,
    /// Where the limiter's contact impulses go (default: `Discarded`, the
    /// paper as written).
    #[serde(default)]
    pub reaction: ContactReaction,
}

impl StressLimiter {
    /// Check 0 ≤ γ ≤ 1 and f > 0.
    pub fn validate(&self) -> Result<(), ParticleError> {
        in_range(
            "limiter.restitution",
            self.restitution,
            0.0,
            1.0,
            "0 ≤ γ ≤ 1",
        )?;
        if let Some(m) = self.mean_free_path {
            in_range(
                "limiter.mean_free_path.factor",
                m.factor,
                1e-12,
                1e12,
                "f > 0",
            )?;
        }
        Ok(())
    }
}

/// Per-step constants of the update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepConstants {
    /// Time step Δt (s).
    pub dt: f64,
    /// Gravitational acceleration g (m/s²).
    pub gravity: DVec3,
}

/// The stress stage of the update: the limiter, the close-pack volume
/// fraction θcp of the stress model (for the mean-free-path cap) and the
/// optional friction of a resting bed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StressStage {
    /// Limiter settings.
    pub limiter: StressLimiter,
    /// Close pack θcp of the stress model (dimensionless).
    pub close_pack: f64,
    /// Coulomb friction where a bed rests on a boundary, applied to ũp
    /// before the limiter; `None` is the paper as written.
    pub friction: Option<Friction>,
}

/// The implicit-drag weights (1/(1 + DΔt), DΔt/(1 + DΔt)), finite for any
/// finite D ≥ 0 and Δt ≥ 0 (D Δt is capped at 1e300 before the division).
#[inline(always)]
fn implicit_weights<T: Real>(drag: T, dt: T) -> (T, T) {
    let ddt = (drag * dt).clamp(T::splat(0.0), T::splat(1e300));
    let old = T::splat(1.0) / (T::splat(1.0) + ddt);
    (old, ddt * old)
}

/// ũp, Eq. (38) (m/s): every force but the particle stress, drag implicit,
///
/// ũ = (uⁿ + Δt D u_f − (Δt/ρp) ∇p + Δt g) / (1 + Δt D),
///
/// evaluated as (uⁿ + Δt(g − ∇p/ρp))/(1 + DΔt) + u_f DΔt/(1 + DΔt) so that
/// DΔt → ∞ gives u_f exactly. Eq. (28) is this with the stress term added.
#[inline]
pub fn drag_velocity(
    velocity: DVec3,
    density: f64,
    drag: f64,
    fluid_velocity: DVec3,
    pressure_gradient: DVec3,
    step: &StepConstants,
) -> DVec3 {
    drag_velocity_of(
        velocity.into(),
        density,
        drag,
        fluid_velocity.into(),
        pressure_gradient.into(),
        step,
    )
    .into()
}

/// [`drag_velocity`] for one parcel or a block in lanes.
#[inline(always)]
fn drag_velocity_of<T: Real>(
    velocity: V3<T>,
    density: T,
    drag: T,
    fluid_velocity: V3<T>,
    pressure_gradient: V3<T>,
    step: &StepConstants,
) -> V3<T> {
    let dt = T::splat(step.dt);
    let (w_old, w_fluid) = implicit_weights(drag, dt);
    let inverse_density = T::splat(1.0) / density;
    let pushed = velocity.zip3(pressure_gradient, V3::splat(step.gravity), |u, p, g| {
        u + dt * (g - p * inverse_density)
    });
    pushed.zip(fluid_velocity, |u, f| u * w_old + f * w_fluid)
}

/// δup_τ, Eq. (39) (m/s): −Δt ∇τ / (ρp θp (1 + Δt D)), with θp floored at
/// [`MIN_VOLUME_FRACTION`] and the result clamped to finite values.
#[inline]
pub fn stress_velocity_estimate(
    stress_gradient: DVec3,
    density: f64,
    volume_fraction: f64,
    drag: f64,
    dt: f64,
) -> DVec3 {
    stress_velocity_estimate_of(stress_gradient.into(), density, volume_fraction, drag, dt).into()
}

/// [`stress_velocity_estimate`] for one parcel or a block in lanes.
#[inline(always)]
fn stress_velocity_estimate_of<T: Real>(
    stress_gradient: V3<T>,
    density: T,
    volume_fraction: T,
    drag: T,
    dt: f64,
) -> V3<T> {
    let dt = T::splat(dt);
    let (w_old, _) = implicit_weights(drag, dt);
    let scale = dt * w_old / (density * volume_fraction.max(T::splat(MIN_VOLUME_FRACTION)));
    (-stress_gradient)
        .scale(scale)
        .map(|v| v.max(T::splat(-f64::MAX)).min(T::splat(f64::MAX)))
}

/// The Ūp that Eqs. (40)–(41) use (m/s), from the gathered local mean
/// `local_mean`, the drag velocity ũ and the stress gradient.
#[inline]
pub fn reference_velocity(
    mode: MeanVelocity,
    local_mean: DVec3,
    drag_velocity: DVec3,
    stress_gradient: DVec3,
    gravity: DVec3,
) -> DVec3 {
    reference_velocity_of(
        mode,
        local_mean.into(),
        drag_velocity.into(),
        stress_gradient.into(),
        gravity,
    )
    .into()
}

/// [`reference_velocity`] for one parcel or a block in lanes.
#[inline(always)]
fn reference_velocity_of<T: Real>(
    mode: MeanVelocity,
    local_mean: V3<T>,
    drag_velocity: V3<T>,
    stress_gradient: V3<T>,
    gravity: DVec3,
) -> V3<T> {
    match mode {
        MeanVelocity::Zero => V3::zero(),
        MeanVelocity::LocalMean => local_mean,
        MeanVelocity::GravityAware => {
            let g2 = gravity.length_squared();
            let has_gravity = g2 > 0.0;
            if !has_gravity {
                return local_mean;
            }
            let g = V3::splat(gravity);
            let zero = T::splat(0.0);
            // −∇τ·g < 0: the stress pushes against gravity. Drop Ū's
            // gravity-aligned component (wall frame along g).
            let settling = drag_velocity.dot(g).gt(zero) & stress_gradient.dot(g).gt(zero);
            let along = local_mean.dot(g) / T::splat(g2);
            V3::select(settling, local_mean - g.scale(along), local_mean)
        }
    }
}

/// u_τ, Eqs. (40)–(41) (m/s), per axis κ with gap (1 + γ)(Ū − ũ)_κ:
/// ∇τ_κ ≤ 0: max(min(δu_τκ, gap), 0); ∇τ_κ > 0: min(max(δu_τκ, gap), 0).
#[inline]
pub fn limit_stress_velocity(
    estimate: DVec3,
    drag_velocity: DVec3,
    stress_gradient: DVec3,
    reference: DVec3,
    restitution: f64,
) -> DVec3 {
    limit_stress_velocity_of(
        estimate.into(),
        drag_velocity.into(),
        stress_gradient.into(),
        reference.into(),
        restitution,
    )
    .into()
}

/// [`limit_stress_velocity`] for one parcel or a block in lanes.
#[inline(always)]
fn limit_stress_velocity_of<T: Real>(
    estimate: V3<T>,
    drag_velocity: V3<T>,
    stress_gradient: V3<T>,
    reference: V3<T>,
    restitution: f64,
) -> V3<T> {
    let gap = (reference - drag_velocity).scale(T::splat(1.0 + restitution));
    // Component by component through a named function: the same closure
    // given to `V3::zip3` was not inlined into AVX2 code.
    V3::new(
        limit_component(estimate.x, gap.x, stress_gradient.x),
        limit_component(estimate.y, gap.y, stress_gradient.y),
        limit_component(estimate.z, gap.z, stress_gradient.z),
    )
}

/// One component of [`limit_stress_velocity_of`]: the estimate held
/// between 0 and the gap, on the side the stress force points to.
#[inline(always)]
fn limit_component<T: Real>(estimate: T, gap: T, gradient: T) -> T {
    let zero = T::splat(0.0);
    T::select(
        gradient.le(zero),
        estimate.min(gap).max(zero),
        estimate.max(gap).min(zero),
    )
}

/// The collision mean free path ℓ = f r̄p / θp (m), Eqs. (42)–(43), with
/// θp floored at [`MIN_VOLUME_FRACTION`].
#[inline]
pub fn mean_free_path(factor: f64, radius: f64, volume_fraction: f64) -> f64 {
    mean_free_path_of(factor, radius, volume_fraction)
}

/// [`mean_free_path`] for one parcel or a block in lanes.
#[inline(always)]
fn mean_free_path_of<T: Real>(factor: f64, radius: T, volume_fraction: T) -> T {
    T::splat(factor) * radius / volume_fraction.max(T::splat(MIN_VOLUME_FRACTION))
}

/// The collision mean-free-path cap, Eqs. (42)–(43) (m/s).
///
/// For a parcel in a packed region (θp ≥ θcp), along each axis where the
/// stress force −∇τ_κ is non-zero, the parcel's motion relative to the base
/// flow in the direction of that force is limited to one mean free path
/// `path` = ℓ per step ([`mean_free_path`]): (u − Ū)_κ·s_κ ≤ ℓ/Δt with
/// s_κ = −sign ∇τ_κ. [`update_velocity`] takes r̄p as the parcel's own
/// particle radius and measures the displacement relative to the same Ū
/// the limiter used, so a bed moving as a whole is not held back. Motion
/// against the force, and parcels below close pack, are untouched.
#[inline]
pub fn cap_mean_free_path(
    velocity: DVec3,
    reference: DVec3,
    stress_gradient: DVec3,
    volume_fraction: f64,
    close_pack: f64,
    path: f64,
    dt: f64,
) -> DVec3 {
    cap_mean_free_path_of(
        velocity.into(),
        reference.into(),
        stress_gradient.into(),
        volume_fraction,
        close_pack,
        path,
        dt,
    )
    .into()
}

/// [`cap_mean_free_path`] for one parcel or a block in lanes.
#[inline(always)]
fn cap_mean_free_path_of<T: Real>(
    velocity: V3<T>,
    reference: V3<T>,
    stress_gradient: V3<T>,
    volume_fraction: T,
    close_pack: f64,
    path: T,
    dt: f64,
) -> V3<T> {
    let moves = dt > 0.0;
    if !moves {
        return velocity;
    }
    let packed = volume_fraction.ge(T::splat(close_pack));
    let max_speed = path / T::splat(dt);
    // Component by component, as in `limit_stress_velocity_of`.
    let capped = V3::new(
        cap_component(velocity.x, reference.x, stress_gradient.x, max_speed),
        cap_component(velocity.y, reference.y, stress_gradient.y, max_speed),
        cap_component(velocity.z, reference.z, stress_gradient.z, max_speed),
    );
    V3::select(packed, capped, velocity)
}

/// One component of [`cap_mean_free_path_of`]: `u` at most `max_speed`
/// from `base` in the direction of the stress force.
#[inline(always)]
fn cap_component<T: Real>(u: T, base: T, gradient: T, max_speed: T) -> T {
    let zero = T::splat(0.0);
    T::select(
        gradient.lt(zero),
        u.min(base + max_speed),
        T::select(gradient.gt(zero), u.max(base - max_speed), u),
    )
}

/// The parcel properties the update reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParcelProperties {
    /// Particle material density ρp (kg/m³).
    pub density: f64,
    /// Particle radius r (m).
    pub radius: f64,
}

/// The new parcel velocity u^{n+1} (m/s), Eq. (37) = Eq. (38) + limited
/// Eq. (39) [+ Eqs. (42)–(43)]. With `stress = None` (no stress model) this
/// is Eq. (38) alone. `drag` is D (1/s) from the case's drag law, evaluated
/// with the old-time slip.
#[inline]
pub fn update_velocity(
    velocity: DVec3,
    parcel: ParcelProperties,
    drag: f64,
    gathered: &Gathered,
    step: &StepConstants,
    stress: Option<&StressStage>,
) -> DVec3 {
    update_velocity_split(velocity, parcel, drag, gathered, step, stress).velocity
}

/// The two parts of Eq. (37) that [`update_velocity`] adds up.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SplitVelocity {
    /// ũp, Eq. (38): every force but the particle stress (m/s).
    pub drag_velocity: DVec3,
    /// u^{n+1} = ũp + u_τ (Eqs. 37, 40–43) (m/s).
    pub velocity: DVec3,
    /// The part of u^{n+1} − ũp along the axes where the limiter (or the
    /// mean-free-path cap) replaced the stress estimate δu_τ of Eq. (39):
    /// a contact impulse per unit mass (m/s), whose reaction belongs to the
    /// dense side (see [`ContactReaction`]). Zero on axes where the stress
    /// acted as estimated.
    pub contact: DVec3,
    /// The change friction made to ũp (m/s): an impulse per unit mass from
    /// the boundary the bed rests on (zero without [`Friction`]).
    pub friction: DVec3,
}

/// [`update_velocity`], also returning ũp, so that a caller can book the
/// stress impulse m (u^{n+1} − ũp) apart from the fluid's (m (ũp − uⁿ)).
#[inline]
pub fn update_velocity_split(
    velocity: DVec3,
    parcel: ParcelProperties,
    drag: f64,
    gathered: &Gathered,
    step: &StepConstants,
    stress: Option<&StressStage>,
) -> SplitVelocity {
    let u_tilde = drag_velocity(
        velocity,
        parcel.density,
        drag,
        gathered.fluid_velocity,
        gathered.pressure_gradient,
        step,
    );
    split_from_drag_velocity(u_tilde, parcel, drag, gathered, step, stress)
}

/// The second half of [`update_velocity_split`]: the stress split of
/// Eqs. (39)–(43) on a ũp (Eq. 38) the caller already has, for instance
/// from the θp predictor, which moves every parcel with ũp first. Reads
/// only the stress gradient, θp and Ūp of `gathered`; the result is the
/// same bits as [`update_velocity_split`] given the same ũp.
#[inline]
pub fn split_from_drag_velocity(
    u_tilde: DVec3,
    parcel: ParcelProperties,
    drag: f64,
    gathered: &Gathered,
    step: &StepConstants,
    stress: Option<&StressStage>,
) -> SplitVelocity {
    let Some(stage) = stress else {
        return SplitVelocity {
            drag_velocity: u_tilde,
            velocity: u_tilde,
            contact: DVec3::ZERO,
            friction: DVec3::ZERO,
        };
    };
    let inputs = StressInputs {
        stress_gradient: gathered.stress_gradient.into(),
        volume_fraction: gathered.volume_fraction,
        mean_velocity: gathered.mean_velocity.into(),
        contact_load: gathered.contact_load,
    };
    let s = split_of(
        u_tilde.into(),
        parcel.density,
        parcel.radius,
        drag,
        &inputs,
        step,
        stage,
    );
    SplitVelocity {
        drag_velocity: s.drag_velocity.into(),
        velocity: s.velocity.into(),
        contact: s.contact.into(),
        friction: s.friction.into(),
    }
}

/// [`update_velocity_split`] for [`DRAG_LANES`] parcels at once, in SIMD
/// lanes: each parcel's result is the same bits as its own
/// [`update_velocity_split`] call, whatever the other lanes hold (a caller
/// with fewer parcels repeats one). On the lanes `lanes` names
/// ([`BlockLanes`]).
#[inline(always)]
pub fn update_block(
    lanes: BlockLanes,
    velocity: &[DVec3; DRAG_LANES],
    parcels: &[ParcelProperties; DRAG_LANES],
    drag: &[f64; DRAG_LANES],
    gathered: &[Gathered; DRAG_LANES],
    step: &StepConstants,
    stress: Option<&StressStage>,
) -> [SplitVelocity; DRAG_LANES] {
    if lanes.wide_for(stress) {
        #[cfg(target_arch = "x86_64")]
        return update_block_on::<crate::simd_avx2::Avx2>(
            velocity, parcels, drag, gathered, step, stress,
        );
    }
    update_block_on::<Portable>(velocity, parcels, drag, gathered, step, stress)
}

/// The lanes of [`update_block`] and [`split_block`], picked once for the
/// instructions the calling code is compiled for: AVX2's wherever that
/// code has x86-64-v3 (AVX-512 code too), else [`Portable`]. Only
/// [`BlockLanes::for_code`], which checks that the CPU runs what it picks,
/// and its unchecked twin make one.
///
/// Whether wider lanes pay depends on how much a block computes per value
/// it moves into lanes and out. With the stress split they do: in problem
/// C's update pass on a Zen 3, AVX2's lanes took 8.6–8.8 ms per step
/// against SSE2's 9.6–9.8 (session 27). Without a stress stage they do not
/// (below), and AVX-512's lanes took 9.4–9.8 against SSE2's 7.8–8.0 on
/// session 14's host (`docs/performance.md`). Lanes wider than the code's
/// instructions would not be inlined into it, so code compiled for less
/// than v3 stays on [`Portable`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlockLanes(LaneKind);

impl BlockLanes {
    /// The lanes for code compiled for `instructions` (the copy of a
    /// `widest_instructions!` method it sits in, [`LaneKind::Portable`]
    /// elsewhere).
    #[inline]
    pub fn for_code(instructions: LaneKind) -> Self {
        // `lane_kind` is not `Portable` only where the CPU runs x86-64-v3.
        if lane_kind() == LaneKind::Portable {
            return Self(LaneKind::Portable);
        }
        // SAFETY: the CPU runs x86-64-v3, all that the lanes need.
        unsafe { Self::for_code_unchecked(instructions) }
    }

    /// [`BlockLanes::for_code`] without asking the CPU: where
    /// `instructions` is a constant (a `widest_instructions!` copy's), the
    /// choice is one too, and only the chosen lanes' code is compiled into
    /// the caller (a run-time choice inlined both and made the update pass
    /// of problem C slower).
    ///
    /// # Safety
    /// The CPU must run `instructions` (as it does inside the copy of a
    /// `widest_instructions!` method compiled for them).
    #[inline(always)]
    pub const unsafe fn for_code_unchecked(instructions: LaneKind) -> Self {
        match instructions {
            LaneKind::Portable => Self(LaneKind::Portable),
            LaneKind::Avx2 | LaneKind::Avx512 => Self(LaneKind::Avx2),
        }
    }

    /// Whether a block with this stress stage runs on AVX2's lanes: only
    /// where there is a stress split to compute. Without one the block is
    /// Eq. (38) alone, too short for the wider lanes to pay for the moves
    /// (problem B's update pass 28.6–29.1 ms per step on SSE2 against
    /// 29.3–29.8 on AVX2, session 27).
    #[inline(always)]
    fn wide_for(self, stress: Option<&StressStage>) -> bool {
        self.0 == LaneKind::Avx2 && stress.is_some()
    }
}

/// [`update_block`] on lanes `L`.
#[inline(always)]
fn update_block_on<L: Lanes>(
    velocity: &[DVec3; DRAG_LANES],
    parcels: &[ParcelProperties; DRAG_LANES],
    drag: &[f64; DRAG_LANES],
    gathered: &[Gathered; DRAG_LANES],
    step: &StepConstants,
    stress: Option<&StressStage>,
) -> [SplitVelocity; DRAG_LANES] {
    let block = BlockParcels::<L>::of(parcels, drag);
    let u_tilde = drag_velocity_of(
        V3::from_lanes(velocity),
        block.density,
        block.drag,
        V3::lanes_of(|l| gathered[l].fluid_velocity),
        V3::lanes_of(|l| gathered[l].pressure_gradient),
        step,
    );
    split_lanes(u_tilde, &block, gathered, step, stress)
}

/// [`split_from_drag_velocity`] for [`DRAG_LANES`] parcels at once, in SIMD
/// lanes, each the same bits as its own call (on `lanes`, as
/// [`update_block`]).
#[inline(always)]
pub fn split_block(
    lanes: BlockLanes,
    u_tilde: &[DVec3; DRAG_LANES],
    parcels: &[ParcelProperties; DRAG_LANES],
    drag: &[f64; DRAG_LANES],
    gathered: &[Gathered; DRAG_LANES],
    step: &StepConstants,
    stress: Option<&StressStage>,
) -> [SplitVelocity; DRAG_LANES] {
    if lanes.wide_for(stress) {
        #[cfg(target_arch = "x86_64")]
        return split_block_on::<crate::simd_avx2::Avx2>(
            u_tilde, parcels, drag, gathered, step, stress,
        );
    }
    split_block_on::<Portable>(u_tilde, parcels, drag, gathered, step, stress)
}

/// [`split_block`] on lanes `L`.
#[inline(always)]
fn split_block_on<L: Lanes>(
    u_tilde: &[DVec3; DRAG_LANES],
    parcels: &[ParcelProperties; DRAG_LANES],
    drag: &[f64; DRAG_LANES],
    gathered: &[Gathered; DRAG_LANES],
    step: &StepConstants,
    stress: Option<&StressStage>,
) -> [SplitVelocity; DRAG_LANES] {
    split_lanes(
        V3::<L>::from_lanes(u_tilde),
        &BlockParcels::of(parcels, drag),
        gathered,
        step,
        stress,
    )
}

/// A block's parcel properties and D in lanes, moved in once.
struct BlockParcels<L> {
    density: L,
    radius: L,
    drag: L,
}

impl<L: Lanes> BlockParcels<L> {
    #[inline(always)]
    fn of(parcels: &[ParcelProperties; DRAG_LANES], drag: &[f64; DRAG_LANES]) -> Self {
        Self {
            density: lanes_of(|l| parcels[l].density),
            radius: lanes_of(|l| parcels[l].radius),
            drag: L::from_array(*drag),
        }
    }
}

#[inline(always)]
fn split_lanes<L: Lanes>(
    u_tilde: V3<L>,
    block: &BlockParcels<L>,
    gathered: &[Gathered; DRAG_LANES],
    step: &StepConstants,
    stress: Option<&StressStage>,
) -> [SplitVelocity; DRAG_LANES] {
    let Some(stage) = stress else {
        let mut out = [SplitVelocity::default(); DRAG_LANES];
        for (o, u) in out.iter_mut().zip(u_tilde.to_lanes()) {
            (o.drag_velocity, o.velocity) = (u, u);
        }
        return out;
    };
    // Only what the stage reads is moved into lanes.
    let mean_velocity = match stage.limiter.mean_velocity {
        MeanVelocity::Zero => V3::zero(),
        _ => V3::lanes_of(|l| gathered[l].mean_velocity),
    };
    let contact_load = match stage.friction {
        Some(_) => lanes_of(|l| gathered[l].contact_load),
        None => L::splat(0.0),
    };
    let inputs = StressInputs {
        stress_gradient: V3::lanes_of(|l| gathered[l].stress_gradient),
        volume_fraction: lanes_of(|l| gathered[l].volume_fraction),
        mean_velocity,
        contact_load,
    };
    let s = split_of(
        u_tilde,
        block.density,
        block.radius,
        block.drag,
        &inputs,
        step,
        stage,
    );
    let (drag_velocity, velocity) = (s.drag_velocity.to_lanes(), s.velocity.to_lanes());
    let (contact, friction) = (s.contact.to_lanes(), s.friction.to_lanes());
    let mut out = [SplitVelocity::default(); DRAG_LANES];
    for (l, o) in out.iter_mut().enumerate() {
        *o = SplitVelocity {
            drag_velocity: drag_velocity[l],
            velocity: velocity[l],
            contact: contact[l],
            friction: friction[l],
        };
    }
    out
}

/// What the stress split reads of [`Gathered`], for one parcel or a block.
struct StressInputs<T> {
    stress_gradient: V3<T>,
    volume_fraction: T,
    mean_velocity: V3<T>,
    contact_load: T,
}

/// [`SplitVelocity`] for one parcel or a block.
struct SplitOf<T> {
    drag_velocity: V3<T>,
    velocity: V3<T>,
    contact: V3<T>,
    friction: V3<T>,
}

/// Eqs. (39)–(43) on ũp: the one implementation behind
/// [`split_from_drag_velocity`] and [`split_block`].
#[inline(always)]
fn split_of<T: Real>(
    u_tilde: V3<T>,
    density: T,
    radius: T,
    drag: T,
    gathered: &StressInputs<T>,
    step: &StepConstants,
    stage: &StressStage,
) -> SplitOf<T> {
    // Friction first, so that the limiter still stops what runs into a
    // denser region.
    let drag_only = u_tilde;
    let u_tilde = match stage.friction {
        Some(f) => apply_friction_of(
            u_tilde,
            friction_capacity_of(
                f.coefficient,
                gathered.contact_load,
                density,
                radius,
                drag,
                step.dt,
            ),
        ),
        None => u_tilde,
    };
    let grad = gathered.stress_gradient;
    let estimate =
        stress_velocity_estimate_of(grad, density, gathered.volume_fraction, drag, step.dt);
    let reference = reference_velocity_of(
        stage.limiter.mean_velocity,
        gathered.mean_velocity,
        u_tilde,
        grad,
        step.gravity,
    );
    let stress_part = limit_stress_velocity_of(
        estimate,
        u_tilde,
        grad,
        reference,
        stage.limiter.restitution,
    );
    let u = u_tilde + stress_part;
    let velocity = match stage.limiter.mean_free_path {
        Some(mfp) => cap_mean_free_path_of(
            u,
            reference,
            grad,
            gathered.volume_fraction,
            stage.close_pack,
            mean_free_path_of(mfp.factor, radius, gathered.volume_fraction),
            step.dt,
        ),
        None => u,
    };
    // Limited where u_τ is not δu_τ; the cap's change (exactly zero where it
    // did nothing) is contact too.
    let zero = T::splat(0.0);
    let limited = stress_part.zip(estimate, |t, e| T::select(t.ne(e), t, zero));
    SplitOf {
        drag_velocity: drag_only,
        velocity,
        contact: limited + (velocity - u),
        friction: u_tilde - drag_only,
    }
}

/// The new position, Eq. (27): x^{n+1} = xⁿ + Δt u^{n+1} (m), without the
/// walls; `walls::ParticleBoundaries::advance` is this with the boundaries.
#[inline]
pub fn advance_position(position: DVec3, velocity: DVec3, dt: f64) -> DVec3 {
    position + dt * velocity
}

#[cfg(test)]
mod tests {
    use super::*;

    const STEP: StepConstants = StepConstants {
        dt: 0.002,
        gravity: DVec3::new(0.0, 0.0, -9.8),
    };
    const SAND: ParcelProperties = ParcelProperties {
        density: 2500.0,
        radius: 3e-4,
    };

    fn stage(mode: MeanVelocity, restitution: f64) -> StressStage {
        StressStage {
            limiter: StressLimiter {
                restitution,
                mean_velocity: mode,
                mean_free_path: None,
                reaction: ContactReaction::Discarded,
            },
            close_pack: 0.6,
            friction: None,
        }
    }

    #[test]
    fn friction_holds_a_resting_parcel_that_the_limiter_lets_fall() {
        // Fig. 1's particle C case: ∇τ_z > 0 (the stress pushes down), so the
        // limiter lets a parcel at rest fall with gravity, ũ = gΔt/(1 + DΔt).
        let step = StepConstants {
            dt: 1e-3,
            gravity: DVec3::new(0.0, 0.0, -9.81),
        };
        let loose = Gathered {
            contact_load: 0.0,
            ..bed(0.58, 1e4)
        };
        let mut with = stage(MeanVelocity::Zero, 0.0);
        with.friction = Some(Friction {
            coefficient: 0.5,
            onset: 0.4,
            min_load_share: 0.1,
        });
        let falls = update_velocity_split(DVec3::ZERO, SAND, 10.0, &loose, &step, Some(&with));
        let fall = -9.81e-3 / (1.0 + 10.0 * 1e-3);
        assert!(
            (falls.velocity.z - fall).abs() < 1e-15,
            "{}",
            falls.velocity
        );
        assert_eq!(falls.friction, DVec3::ZERO);
        // Resting under 10 Pa of contact pressure: (3/4) μ σ/(ρp r) = 5 m/s²
        // is short of g: the parcel slides, slowed by 5 m/s² × Δt/(1 + DΔt).
        let light = Gathered {
            contact_load: 10.0,
            ..loose
        };
        let slides = update_velocity_split(DVec3::ZERO, SAND, 10.0, &light, &step, Some(&with));
        let slowed = fall + 5e-3 / (1.0 + 10.0 * 1e-3);
        assert!(
            (slides.velocity.z - slowed).abs() < 1e-15,
            "{}",
            slides.velocity
        );
        // Under 100 Pa (50 m/s² > g) it stays put, and the friction impulse
        // is the whole of what gravity gave it.
        let held = Gathered {
            contact_load: 100.0,
            ..loose
        };
        let rests = update_velocity_split(DVec3::ZERO, SAND, 10.0, &held, &step, Some(&with));
        assert_eq!(rests.velocity, DVec3::ZERO);
        assert!(
            (rests.friction.z + fall).abs() < 1e-15,
            "{}",
            rests.friction
        );
        assert!((rests.drag_velocity.z - fall).abs() < 1e-15);
    }

    /// A packed bed below: τ falls upward, so ∇τ_z < 0 and the force is +z.
    fn bed(theta: f64, grad_z: f64) -> Gathered {
        Gathered {
            stress_gradient: DVec3::new(0.0, 0.0, grad_z),
            volume_fraction: theta,
            ..Default::default()
        }
    }

    #[test]
    fn implicit_drag_relaxes_without_overshoot() {
        let step = StepConstants {
            dt: 1.0,
            gravity: DVec3::ZERO,
        };
        let uf = DVec3::new(1.0, -2.0, 0.5);
        for ddt in [0.0, 1e-3, 0.5, 1.0, 10.0, 1e3, 1e6] {
            let mut u = DVec3::new(-3.0, 4.0, 0.0);
            let mut last = (u - uf).length();
            for _ in 0..50 {
                u = drag_velocity(u, 1000.0, ddt, uf, DVec3::ZERO, &step);
                let err = (u - uf).length();
                assert!(err <= last * (1.0 + 1e-12), "DΔt {ddt}");
                // Never past the fluid velocity along any axis.
                assert!(u.x <= uf.x + 1e-15 && u.y >= uf.y - 1e-15);
                last = err;
            }
            if ddt >= 1e3 {
                assert!((u - uf).length() < 1e-12);
            }
        }
    }

    #[test]
    fn particle_a_at_rest_in_the_bed() {
        let g = bed(0.6, -1e6);
        for gamma in [0.0, 0.5] {
            let u = update_velocity(
                DVec3::ZERO,
                SAND,
                10.0,
                &g,
                &STEP,
                Some(&stage(MeanVelocity::Zero, gamma)),
            );
            let u_tilde = drag_velocity(DVec3::ZERO, 2500.0, 10.0, DVec3::ZERO, DVec3::ZERO, &STEP);
            assert!(u_tilde.z < 0.0);
            if gamma == 0.0 {
                assert_eq!(u.z, 0.0, "stays at rest");
            } else {
                assert!(
                    (u.z - gamma * -u_tilde.z).abs() < 1e-15,
                    "small rebound γ|ũ|"
                );
            }
            assert_eq!((u.x, u.y), (0.0, 0.0));
        }
    }

    /// The contact part is u_τ where the limiter replaced δu_τ and zero
    /// where the stress acted as estimated (what `ContactReaction` hands on).
    #[test]
    fn contact_is_the_limited_part_only() {
        let u0 = DVec3::new(0.0, 0.0, -1.0);
        let s = stage(MeanVelocity::Zero, 0.0);
        let u_tilde = drag_velocity(u0, 2500.0, 10.0, DVec3::ZERO, DVec3::ZERO, &STEP);
        let far = update_velocity_split(u0, SAND, 10.0, &bed(0.3, -500.0), &STEP, Some(&s));
        assert_eq!(far.contact, DVec3::ZERO, "raw stress is not contact");
        assert_eq!(far.drag_velocity, u_tilde);
        let near = update_velocity_split(u0, SAND, 10.0, &bed(0.6, -1e8), &STEP, Some(&s));
        assert_eq!(near.velocity.z, 0.0, "stopped at the bed");
        assert_eq!(near.contact.z, -u_tilde.z, "the whole stop is contact");
        assert_eq!((near.contact.x, near.contact.y), (0.0, 0.0));
        let none = update_velocity_split(u0, SAND, 10.0, &bed(0.6, -1e8), &STEP, None);
        assert_eq!(none.contact, DVec3::ZERO);
        assert_eq!(none.velocity, none.drag_velocity);
    }

    #[test]
    fn particle_b_slows_then_stops_and_bounces() {
        let u0 = DVec3::new(0.0, 0.0, -1.0);
        let s = stage(MeanVelocity::Zero, 0.3);
        let u_tilde = drag_velocity(u0, 2500.0, 10.0, DVec3::ZERO, DVec3::ZERO, &STEP);
        // Far from the bed: a small stress slows it but it keeps coming.
        let far = update_velocity(u0, SAND, 10.0, &bed(0.3, -500.0), &STEP, Some(&s));
        let est = stress_velocity_estimate(DVec3::new(0.0, 0.0, -500.0), 2500.0, 0.3, 10.0, 0.002);
        assert!(est.z > 0.0 && est.z < -u_tilde.z);
        assert!((far.z - (u_tilde.z + est.z)).abs() < 1e-15);
        assert!(far.z < 0.0 && far.z > u_tilde.z);
        // At the bed: stopped and bounced back by γ: u = Ū + γ(Ū − ũ).
        let near = update_velocity(u0, SAND, 10.0, &bed(0.6, -1e8), &STEP, Some(&s));
        assert!((near.z - 0.3 * -u_tilde.z).abs() < 1e-14);
        assert!(near.z > 0.0);
    }

    #[test]
    fn particle_c_leaves_unhindered() {
        let u0 = DVec3::new(0.0, 0.0, 0.5);
        let s = stage(MeanVelocity::Zero, 0.5);
        let u_tilde = drag_velocity(u0, 2500.0, 10.0, DVec3::ZERO, DVec3::ZERO, &STEP);
        assert!(u_tilde.z > 0.0);
        let u = update_velocity(u0, SAND, 10.0, &bed(0.2, -1e7), &STEP, Some(&s));
        assert_eq!(u, u_tilde);
    }

    #[test]
    fn packed_parcel_moving_with_the_force_is_capped() {
        let u0 = DVec3::new(0.0, 0.0, 0.5);
        let mut s = stage(MeanVelocity::Zero, 0.0);
        s.limiter.mean_free_path = Some(MeanFreePath::default());
        let u = update_velocity(u0, SAND, 10.0, &bed(0.62, -1e7), &STEP, Some(&s));
        let ell = GIDASPOW_MEAN_FREE_PATH_FACTOR * 3e-4 / 0.62;
        assert!(
            (u.z * STEP.dt - ell).abs() < 1e-15,
            "{} vs {ell}",
            u.z * STEP.dt
        );
        // Below close pack the same parcel is particle C: not capped.
        let c = update_velocity(u0, SAND, 10.0, &bed(0.55, -1e7), &STEP, Some(&s));
        assert!(c.z * STEP.dt > ell);
        // Against the force: not capped.
        let down = update_velocity(-u0, SAND, 10.0, &bed(0.62, 0.0), &STEP, Some(&s));
        assert!(down.z < -0.4);
    }

    #[test]
    fn no_stress_model_is_eq_38() {
        let g = bed(0.6, -1e6);
        let u = update_velocity(DVec3::X, SAND, 3.0, &g, &STEP, None);
        assert_eq!(
            u,
            drag_velocity(DVec3::X, 2500.0, 3.0, DVec3::ZERO, DVec3::ZERO, &STEP)
        );
    }

    #[test]
    fn gravity_aware_drops_the_gravity_component_only_when_settling_into_a_bed() {
        let g = DVec3::new(0.0, 0.0, -9.8);
        let mean = DVec3::new(0.1, 0.0, -0.4);
        let into_bed = DVec3::new(0.0, 0.0, -9.0); // ∇τ·g > 0: force up
        let settling = DVec3::new(0.0, 0.0, -0.5);
        let r = reference_velocity(MeanVelocity::GravityAware, mean, settling, into_bed, g);
        assert_eq!(r, DVec3::new(0.1, 0.0, 0.0));
        // Rising (fluidized) parcels keep the local mean.
        let rising = DVec3::new(0.0, 0.0, 0.5);
        assert_eq!(
            reference_velocity(MeanVelocity::GravityAware, mean, rising, into_bed, g),
            mean
        );
        assert_eq!(
            reference_velocity(MeanVelocity::LocalMean, mean, settling, into_bed, g),
            mean
        );
        assert_eq!(
            reference_velocity(MeanVelocity::Zero, mean, settling, into_bed, g),
            DVec3::ZERO
        );
        // With the local mean, a stream settling at the mean is not held at
        // all (the overpacking mechanism); gravity-aware stops it.
        let stream = Gathered {
            mean_velocity: DVec3::new(0.0, 0.0, -1.0),
            ..bed(0.6, -1e8)
        };
        let u0 = DVec3::new(0.0, 0.0, -1.0);
        let local = update_velocity(
            u0,
            SAND,
            10.0,
            &stream,
            &STEP,
            Some(&stage(MeanVelocity::LocalMean, 0.0)),
        );
        let aware = update_velocity(
            u0,
            SAND,
            10.0,
            &stream,
            &STEP,
            Some(&stage(MeanVelocity::GravityAware, 0.0)),
        );
        let u_tilde = drag_velocity(u0, 2500.0, 10.0, DVec3::ZERO, DVec3::ZERO, &STEP);
        assert_eq!(local, u_tilde);
        assert_eq!(aware.z, 0.0);
    }

    /// A value in (−r, r), or often one where branches meet: ±0, or ±1 (so
    /// that equal values meet in a min or max).
    fn edgy(rng: &mut rand_chacha::ChaCha8Rng, r: f64) -> f64 {
        use rand::Rng;
        match rng.random_range(0..7) {
            0 => 0.0,
            1 => -0.0,
            2 => 1.0,
            3 => -1.0,
            _ => rng.random_range(-r..r),
        }
    }

    proptest::proptest! {
        /// The block update and split give the same bits on every kind of
        /// lanes (plain arrays, SSE2, AVX2 and AVX-512 where the CPU has them), with
        /// every stage option and at the values where branches meet.
        #[test]
        fn every_kind_of_lanes_gives_the_same_bits(seed in proptest::prelude::any::<u64>()) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let rng = &mut rng;
            let v3 = |rng: &mut rand_chacha::ChaCha8Rng, r: f64| {
                DVec3::new(edgy(rng, r), edgy(rng, r), edgy(rng, r))
            };
            let either = |rng: &mut rand_chacha::ChaCha8Rng, edge: f64, lo: f64, hi: f64| {
                if rng.random_bool(0.3) { edge } else { rng.random_range(lo..hi) }
            };
            let velocity: [DVec3; DRAG_LANES] = std::array::from_fn(|_| v3(rng, 10.0));
            let gathered: [Gathered; DRAG_LANES] = std::array::from_fn(|_| Gathered {
                fluid_velocity: v3(rng, 10.0),
                pressure_gradient: v3(rng, 1e4),
                stress_gradient: v3(rng, 1e6),
                volume_fraction: either(rng, 0.6, 0.0, 0.7),
                mean_velocity: v3(rng, 10.0),
                contact_load: either(rng, 0.0, -10.0, 1e3),
            });
            let parcels: [ParcelProperties; DRAG_LANES] = std::array::from_fn(|_| ParcelProperties {
                density: rng.random_range(1.0..2e4),
                radius: rng.random_range(1e-6..1e-3),
            });
            let drag: [f64; DRAG_LANES] = std::array::from_fn(|_| either(rng, 0.0, 0.0, 1e6));
            let restitution = either(rng, 0.0, 0.0, 1.0);
            let step = StepConstants { dt: 2e-3, gravity: v3(rng, 20.0) };
            for mode in [MeanVelocity::Zero, MeanVelocity::LocalMean, MeanVelocity::GravityAware] {
                for (mfp, friction) in [(false, false), (true, false), (false, true), (true, true)] {
                    let mut stage = stage(mode, restitution);
                    stage.limiter.mean_free_path = mfp.then(MeanFreePath::default);
                    stage.friction = friction.then_some(Friction { coefficient: 0.5, onset: 0.0, min_load_share: 0.0 });
                    for stress in [None, Some(&stage)] {
                        let args = (&velocity, &parcels, &drag, &gathered, &step, stress);
                        let full = crate::simd::on_every_lanes!(update_block_on(
                            args.0, args.1, args.2, args.3, args.4, args.5
                        ));
                        let tilde = full[0].map(|s| s.drag_velocity);
                        let split = crate::simd::on_every_lanes!(split_block_on(
                            &tilde, args.1, args.2, args.3, args.4, args.5
                        ));
                        let bits = |s: &[SplitVelocity; DRAG_LANES]| s.map(|s| {
                            [s.drag_velocity, s.velocity, s.contact, s.friction]
                                .map(|v| v.to_array().map(f64::to_bits))
                        });
                        for f in &full[1..] {
                            proptest::prop_assert_eq!(bits(f), bits(&full[0]));
                        }
                        for s in &split[1..] {
                            proptest::prop_assert_eq!(bits(s), bits(&split[0]));
                        }
                    }
                }
            }
        }
    }
}
