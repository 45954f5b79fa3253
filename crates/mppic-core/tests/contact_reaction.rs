//! The limiter's contact reaction (`ContactReaction`): a moving packed slab
//! runs into a slab at rest in a closed box without gravity or drag. With
//! the paper's limiter (`Discarded`) the stopped parcels' momentum goes to
//! no one: both slabs end at rest (3.9e−6 of the striker's 2.2e−2 kg m/s
//! left after 80 steps). Handed to the denser neighbour, a fifth of it
//! stays with the particles (4.9e−3). Of the rest, 8.9e−3 is held back by
//! the strikers' speed bound — mostly dense spots *inside* the moving slab,
//! which the walls'-frame limiter (Ūp = 0) stops although their neighbours
//! move with them, so no neighbour can take the push — and 8.2e−3 is the
//! stress book's remainder (the raw stress of Eq. 39, which that limiter
//! applies on one side of a contact only). No parcel ends up faster than
//! the striking slab was. With force chains and returns (`ForceChain`) a
//! third stays (7.0e−3): what a struck cell cannot take goes back to the
//! cells behind it instead of being lost.

mod common;

use mppic_core::{CaseFile, Simulation};

fn case(reaction: &str) -> CaseFile {
    let text = format!(
        r#"Case(
    name: "slabs",
    description: "a moving slab strikes a slab at rest",
    domain: Domain(cells: (4, 4, 20), size: (0.04, 0.04, 0.20)),
    gravity: (0.0, 0.0, 0.0),
    fluid: Fluid(density: 1.2, viscosity: 1.8e-5),
    species: [Species(name: "sand", density: 2500.0, radius: Single(radius: 1.0e-4))],
    initial: [
        Region(species: "sand", min: (0, 0, 0.06), max: (0.04, 0.04, 0.10), volume_fraction: 0.55,
               parcels: 4000, placement: UniformRandom(seed: 1)),
        Region(species: "sand", min: (0, 0, 0.12), max: (0.04, 0.04, 0.14), volume_fraction: 0.55,
               parcels: 2000, placement: UniformRandom(seed: 2), velocity: (0.0, 0.0, -0.5)),
    ],
    drag: Constant(coefficient: 0.0),
    {stress}
    walls: WallReflection(normal_restitution: 0.0, tangential_retention: 1.0),
    time: Time(step: 0.001, end: 0.1),
)"#,
        stress = common::stress(reaction)
    );
    common::parse(&text, "slabs.ron")
}

/// (particle z-momentum after 80 steps (kg m/s), largest parcel speed seen (m/s)).
fn run(reaction: &str) -> (f64, f64) {
    let mut sim = Simulation::new(case(reaction)).expect("sets up");
    let mut fastest = 0.0f64;
    for _ in 0..80 {
        let d = sim.step().expect("steps");
        fastest = fastest.max(d.max_parcel_velocity);
    }
    let p = sim.parcels();
    let momentum = (0..p.len())
        .map(|n| p.parcel_mass(n, sim.species()) * p.velocity[n].z)
        .sum();
    (momentum, fastest)
}

#[test]
fn the_struck_slab_takes_the_momentum_the_striker_loses() {
    // The striking slab: θp 0.55 in 0.04 × 0.04 × 0.02 m³ of sand at
    // −0.5 m/s carries −0.0088 kg m/s.
    let striker: f64 = -0.55 * 0.04 * 0.04 * 0.02 * 2500.0 * 0.5;
    let (discarded, _) = run("Discarded");
    let (handed_on, fastest) = run("DenserNeighbour");
    let (chained, fastest_chained) = run("ForceChain");
    assert!(
        discarded.abs() < 0.01 * striker.abs(),
        "the paper's limiter throws the striker's momentum away: {discarded:.2e} of {striker:.2e}"
    );
    assert!(
        handed_on / striker > 0.1 && handed_on / striker <= 1.0 + 1e-9,
        "handed on, the particles keep {handed_on:.2e} of {striker:.2e}"
    );
    assert!(
        chained / striker > handed_on / striker && chained / striker <= 1.0 + 1e-9,
        "returned along the chain, the particles keep more: {chained:.2e} of {striker:.2e}"
    );
    for speed in [fastest, fastest_chained] {
        assert!(
            speed <= 0.5 * (1.0 + 1e-9) + 1e-6,
            "no parcel outruns the striker: {speed}"
        );
    }
}
