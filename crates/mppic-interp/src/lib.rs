//! # mppic-interp
//!
//! The interpolation operators of Snider (2001), Sec. III: trilinear
//! operators built as products of directional operators (Eq. 11), one set
//! for cell centres and one for each face set of the staggered grid, their
//! gradients (the top-hat derivative of Sec. III.D), the scatter of parcel
//! properties to the grid (Eq. 17 and the momentum sums of Eq. 47), the
//! gather of grid properties to parcels (Eqs. 20, 22), and the product rule
//! of Eq. (19) by which implicit coefficients are accumulated.
//!
//! ## Directional operators
//! Along an axis with `n` cells of size `h` there are two kinds of node:
//! - **centre nodes** at `(i + ½)h`, `i = 0..n` ([`AxisMap::centre`]);
//! - **face nodes** at `i h`, `i = 0..=n` ([`AxisMap::face`]).
//!
//! Each directional operator is the linear hat of Eq. (16) between the two
//! nodes that bracket the parcel, so Σ S = 1 (Eqs. 13, 15) and S ≥ 0.
//!
//! ## The half cell next to a wall
//! Face nodes reach the walls, so a face operator always has two real
//! nodes. Centre nodes stop half a cell short of the boundary: a parcel in
//! the half cell between a boundary and the first centre has no node beyond
//! it. There the centre operator gives the whole weight to the first centre
//! (the hat is clamped flat). Σ S = 1 holds over real nodes, nothing sits in
//! a ghost node, and the integral of each cell's operator over the box is
//! exactly the cell volume, so a uniform distribution of parcels maps to a
//! uniform θp right up to the walls and Σ θp Ω = Σ n V to round-off. The
//! derivative of the clamped operator is zero in the half cell: moving a
//! parcel there does not change the mapped volume, and so the particle
//! volume flux consistent with the mapping (the top hat of
//! [`AxisMap::nearest_face`]) carries nothing through a wall.
//!
//! ## Operator sets (Eq. 11)
//! | set | along x | along y | along z |
//! | --- | --- | --- | --- |
//! | cell centre `S_ijk` | centre | centre | centre |
//! | x-face `S_i/2,j,k` | face | centre | centre |
//! | y-face `S_i,j/2,k` | centre | face | centre |
//! | z-face `S_i,j,k/2` | centre | centre | face |
//!
//! ## The product rule (Eq. 19)
//! A grid value mapped to a parcel and back, `S_ζ Σ_ξ S_ξ Q_ξ`, would couple
//! every node to its 26 neighbours. The product rule keeps only ξ = ζ, so a
//! parcel's implicit coefficient `c_κ` enters node ζ as `S_ζκ c_κ` and
//! multiplies that node's own unknown (Eq. 50). Accumulating implicit
//! coefficients is therefore an ordinary scatter ([`ParcelStencil`] +
//! [`scatter()`]), and the totals it gives equal those of the full expansion
//! (Appendix A; tested in `tests/conservation.rs`).
//!
//! ## Deterministic parallel scatter
//! [`ColouredScatter`] accumulates parcels sorted by cell: a parcel in cell
//! layer `k` (along z) touches node layers `k − 1 ..= k + 1` only, so layers
//! of equal `k mod 3` never touch the same node. The three colours run one
//! after another, the layers of a colour in parallel, the parcels of a layer
//! in order: every node receives its contributions in the same order for any
//! thread count, and the sums are bit-for-bit independent of it.

pub mod axis;
pub mod coloured;
pub mod gradient;
mod row;
pub mod scatter;
pub mod stencil;

pub use axis::{AxisLanes, AxisMap, AxisStencil, STENCIL_LANES};
pub use coloured::{ColouredScatter, LayerSink};
pub use gradient::centre_gradient_weights;
pub use scatter::{
    for_each_flux_node, for_each_node, for_each_weighted_flux_node, gather, gather_many, scatter,
    scatter_flux, FluxWeights,
};
pub use stencil::{Interpolator, OperatorSet, ParcelStencil, StencilBlock};
