//! Deterministic parallel scatter by colouring cell layers (see the crate
//! docs): bit-for-bit the same sums for any number of threads.

use std::marker::PhantomData;
use std::ops::Range;

use mppic_grid::Axis;
use rayon::prelude::*;

use crate::scatter::{for_each_node, for_each_row, for_each_weighted_flux_node, FluxWeights};
use crate::stencil::{Interpolator, OperatorSet, ParcelStencil};

/// One array the scatter adds into, with its z-layer stride (nodes per
/// z-layer of its location: `nx·ny` for cells and x/y-faces, likewise for
/// z-faces, whose layers are face layers).
pub struct Target<'a> {
    /// The values.
    pub values: &'a mut [f64],
    /// Nodes per z-layer.
    pub layer_stride: usize,
    /// Whether the scatter sets the values to zero first ([`Target::zeroed`]).
    zero_first: bool,
}

impl<'a> Target<'a> {
    /// A target for `set` on `interp`'s grid.
    pub fn new(values: &'a mut [f64], interp: &Interpolator, set: OperatorSet) -> Self {
        let d = interp.dims(set);
        assert_eq!(
            values.len(),
            d[0] * d[1] * d[2],
            "target has the wrong length for {set:?}"
        );
        Self {
            values,
            layer_stride: d[0] * d[1],
            zero_first: false,
        }
    }

    /// The same target, set to zero by the scatter before any parcel adds
    /// to it: the sums start from zero whatever the values held. Each
    /// first-colour layer zeroes its own window just before its parcels
    /// add into it, on that layer's thread and while that part is in
    /// cache, rather than in one pass over the whole array first on the
    /// calling thread (on problem B's coupling sums, 22 MB each step); the
    /// node layers no such window covers are zeroed before the colours
    /// run. The sums are the same bits as from a target filled with zeros
    /// beforehand.
    pub fn zeroed(mut self) -> Self {
        self.zero_first = true;
        self
    }
}

impl<'a> Target<'a> {
    /// An interleaved target for `set`: `width` values per node, node `n`'s
    /// value `q` at `n · width + q` (one cache line per node for the
    /// face-node sums of the coupling).
    pub fn interleaved(
        values: &'a mut [f64],
        interp: &Interpolator,
        set: OperatorSet,
        width: usize,
    ) -> Self {
        let d = interp.dims(set);
        assert_eq!(
            values.len(),
            width * d[0] * d[1] * d[2],
            "interleaved target has the wrong length for {set:?}"
        );
        Self {
            values,
            layer_stride: width * d[0] * d[1],
            zero_first: false,
        }
    }
}

#[derive(Clone, Copy)]
struct RawTarget {
    ptr: *mut f64,
    len: usize,
    layer_stride: usize,
    zero_first: bool,
}

// SAFETY: the pointers are only written through the `LayerSink` of a layer,
// which checks that the node lies in the z-window of its layer, and by a
// first-colour layer zeroing its own window before its parcels add into it;
// windows of layers of one colour are disjoint, and colours run one after
// another.
unsafe impl Send for RawTarget {}
unsafe impl Sync for RawTarget {}

/// The parcel slots of [`ColouredScatter::run_with_slots`], shared by the
/// layers of a colour.
struct RawSlots<T>(*mut T);

impl<T> RawSlots<T> {
    /// The slot at `index` (a method, so that closures capture the whole
    /// wrapper and with it its `Sync`). Only a pointer: computing it is
    /// safe for any index, using it is the caller's to justify.
    #[inline(always)]
    fn at(&self, index: usize) -> *mut T {
        self.0.wrapping_add(index)
    }
}

// SAFETY: each layer is handed only its own parcels' slots, and the layers'
// parcel ranges do not overlap (see `run_with_slots`).
unsafe impl<T: Send> Send for RawSlots<T> {}
unsafe impl<T: Send> Sync for RawSlots<T> {}

/// Writes of the parcels of one cell layer `k`: allowed only to node layers
/// `k − 1 ..= k + 1` of each target.
pub struct LayerSink<'a, const N: usize> {
    targets: [RawTarget; N],
    window: [Range<usize>; N],
    _borrow: PhantomData<&'a mut [f64]>,
}

impl<const N: usize> LayerSink<'_, N> {
    /// Add `value` to node `index` of target `target`.
    ///
    /// # Panics
    /// When the node is outside the layer's window: the parcel was handed to
    /// the wrong layer (parcels must be grouped by their cell's z-layer).
    #[inline]
    pub fn add(&mut self, target: usize, index: usize, value: f64) {
        let t = self.targets[target];
        assert!(
            self.window[target].contains(&index) && index < t.len,
            "scatter outside the layer window: parcels are not grouped by cell layer"
        );
        // SAFETY: in bounds (checked), and no other thread writes this
        // window while this colour runs (see `RawTarget`).
        unsafe { *t.ptr.add(index) += value }
    }

    /// Whether nodes `first..=last` of `target`, of `width` values each,
    /// lie in the layer window of `target` (`k − 1 ..= k + 1`) and inside
    /// the target.
    #[inline(always)]
    fn nodes_in_window(&self, target: usize, width: usize, first: usize, last: usize) -> bool {
        let t = self.targets[target];
        let w = &self.window[target];
        let (first, end) = (first * width, (last + 1) * width);
        first >= w.start && end <= w.end && end <= t.len
    }

    /// Add `value · S_ζ` to the support of the parcel in `set` (Eq. 17/47).
    ///
    /// # Panics
    /// When the parcel's stencil leaves the layer's window (the parcel was
    /// handed to the wrong layer). The check is made once per parcel.
    #[inline(always)]
    pub fn scatter(
        &mut self,
        target: usize,
        interp: &Interpolator,
        set: OperatorSet,
        st: &ParcelStencil,
        value: f64,
    ) {
        let ptr = self.targets[target].ptr;
        let window = self.window[target].clone();
        // SAFETY: `for_each_row` checks that every node of the stencil lies
        // in this layer's window, which is inside the target; no other
        // thread writes the window while this colour runs (see `RawTarget`).
        let paired = for_each_row(interp, set, st, window, |n, w| unsafe {
            w.add_scaled(ptr.add(n), value)
        });
        if !paired {
            let (first, last) = interp.support(set, st);
            assert!(
                self.nodes_in_window(target, 1, first, last),
                "scatter outside the layer window: parcels are not grouped by cell layer"
            );
            // SAFETY: every node of the stencil lies in this layer's window
            // (checked above) and inside the target, as above.
            for_each_node(interp, set, st, |n, w| unsafe { *ptr.add(n) += w * value });
        }
    }

    /// Add `values[q] · S_ζ` to value `q` of every node of the parcel's
    /// support in `set`, on an interleaved target of width `W`
    /// ([`Target::interleaved`]).
    #[inline(always)]
    pub fn scatter_many<const W: usize>(
        &mut self,
        target: usize,
        interp: &Interpolator,
        set: OperatorSet,
        st: &ParcelStencil,
        values: [f64; W],
    ) {
        let (first, last) = interp.support(set, st);
        assert!(
            self.nodes_in_window(target, W, first, last),
            "scatter outside the layer window: parcels are not grouped by cell layer"
        );
        let ptr = self.targets[target].ptr;
        // SAFETY: as in `scatter`; the interleaved layer stride covers the
        // W values of every node of the window.
        for_each_node(interp, set, st, |n, w| {
            let base = n * W;
            for (q, v) in values.iter().enumerate() {
                unsafe { *ptr.add(base + q) += w * v }
            }
        });
    }

    /// Add `values[q] · W_ζ` (top hat times the boundary multiplier) to value
    /// `q` of the parcel's flux nodes on an interleaved target of width `W`.
    #[inline(always)]
    pub fn scatter_flux_many<const W: usize>(
        &mut self,
        target: usize,
        interp: &Interpolator,
        axis: Axis,
        st: &ParcelStencil,
        weights: &FluxWeights,
        values: [f64; W],
    ) {
        let (first, last) = interp.flux_support(axis, st);
        assert!(
            self.nodes_in_window(target, W, first, last),
            "scatter outside the layer window: parcels are not grouped by cell layer"
        );
        let ptr = self.targets[target].ptr;
        // SAFETY: as in `scatter_many`.
        for_each_weighted_flux_node(interp, axis, st, weights, |n, f| {
            let base = n * W;
            for (q, v) in values.iter().enumerate() {
                unsafe { *ptr.add(base + q) += f * v }
            }
        });
    }

    /// Add `value · W_ζ` to the flux nodes of the parcel (see
    /// [`crate::scatter_flux`]). Checked once per parcel like
    /// [`LayerSink::scatter`].
    #[inline]
    pub fn scatter_flux(
        &mut self,
        target: usize,
        interp: &Interpolator,
        axis: Axis,
        st: &ParcelStencil,
        weights: &FluxWeights,
        value: f64,
    ) {
        let (first, last) = interp.flux_support(axis, st);
        assert!(
            self.nodes_in_window(target, 1, first, last),
            "scatter outside the layer window: parcels are not grouped by cell layer"
        );
        let ptr = self.targets[target].ptr;
        // SAFETY: as in `scatter`.
        for_each_weighted_flux_node(interp, axis, st, weights, |n, w| unsafe {
            *ptr.add(n) += w * value
        });
    }
}

/// Runs a scatter over parcels grouped by cell z-layer, three colours in
/// turn, the layers of a colour in parallel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ColouredScatter;

impl ColouredScatter {
    /// Call `per_layer(k, parcels_of_layer_k, sink)` for every z-layer `k`;
    /// `layer_offsets[k]..layer_offsets[k + 1]` are the parcels in layer `k`
    /// (`layer_offsets.len()` = layers + 1). The closure adds into `targets`
    /// only through the sink.
    pub fn run<const N: usize, F>(layer_offsets: &[usize], targets: [Target<'_>; N], per_layer: F)
    where
        F: Fn(usize, Range<usize>, &mut LayerSink<'_, N>) + Sync,
    {
        Self::in_colours(layer_offsets, targets, |k, sink| {
            per_layer(k, layer_offsets[k]..layer_offsets[k + 1], sink)
        });
    }

    /// [`ColouredScatter::run`] that also hands layer `k` the slots
    /// `per_parcel[layer_offsets[k]..layer_offsets[k + 1]]` of its own
    /// parcels to write (a value worked out on the way, such as each
    /// parcel's drag coefficient): `per_layer(k, range, slots, sink)`, with
    /// `slots[i]` the slot of parcel `range.start + i`.
    ///
    /// # Panics
    /// If the offsets decrease or reach past the end of `per_parcel`.
    pub fn run_with_slots<const N: usize, T, F>(
        layer_offsets: &[usize],
        targets: [Target<'_>; N],
        per_parcel: &mut [T],
        per_layer: F,
    ) where
        T: Send,
        F: Fn(usize, Range<usize>, &mut [T], &mut LayerSink<'_, N>) + Sync,
    {
        assert!(
            layer_offsets.windows(2).all(|w| w[0] <= w[1])
                && layer_offsets
                    .last()
                    .is_none_or(|&end| end <= per_parcel.len()),
            "layer offsets must not decrease nor pass the end of the parcel slots"
        );
        let slots = RawSlots(per_parcel.as_mut_ptr());
        Self::in_colours(layer_offsets, targets, |k, sink| {
            let range = layer_offsets[k]..layer_offsets[k + 1];
            // SAFETY: the range lies inside `per_parcel` (checked above), the
            // ranges of different layers do not overlap (the offsets do not
            // decrease), and each layer runs once, so no two calls hold the
            // same slot; `per_parcel` stays borrowed for the whole run.
            let mine =
                unsafe { std::slice::from_raw_parts_mut(slots.at(range.start), range.len()) };
            per_layer(k, range, mine, sink)
        });
    }

    /// Call `per_layer(k, sink)` for every z-layer `k`, three colours in
    /// turn, the layers of a colour in parallel.
    fn in_colours<const N: usize, F>(
        layer_offsets: &[usize],
        mut targets: [Target<'_>; N],
        per_layer: F,
    ) where
        F: Fn(usize, &mut LayerSink<'_, N>) + Sync,
    {
        let layers = layer_offsets.len().saturating_sub(1);
        // Node range of layer `k`'s window on a target of `len` values.
        let window_of = |layer_stride: usize, len: usize, k: usize| {
            let lo = (k.saturating_sub(1) * layer_stride).min(len);
            let hi = ((k + 2) * layer_stride).min(len);
            lo..hi
        };
        // The first colour's layers are 0, 3, 6, …: their windows follow
        // one another from node 0 to the end of the last one's. What lies
        // past it (the top one or two node layers, or everything when there
        // are no layers) is zeroed here; the windows, by their layers.
        let first_colour = layers.div_ceil(3);
        for t in targets.iter_mut().filter(|t| t.zero_first) {
            let covered = match first_colour {
                0 => 0,
                c => window_of(t.layer_stride, t.values.len(), 3 * (c - 1)).end,
            };
            t.values[covered..].fill(0.0);
        }
        let raw = targets.map(|t| RawTarget {
            ptr: t.values.as_mut_ptr(),
            len: t.values.len(),
            layer_stride: t.layer_stride,
            zero_first: t.zero_first,
        });
        let run_layer = |k: usize| {
            let window = raw.map(|t| window_of(t.layer_stride, t.len, k));
            if k.is_multiple_of(3) {
                for (t, w) in raw.iter().zip(&window) {
                    if t.zero_first {
                        // SAFETY: the window lies inside the target, and no
                        // other layer of this colour touches it (see
                        // `RawTarget`); nothing else holds the values while
                        // the scatter runs.
                        unsafe { std::slice::from_raw_parts_mut(t.ptr.add(w.start), w.len()) }
                            .fill(0.0);
                    }
                }
            }
            let mut sink = LayerSink {
                targets: raw,
                window,
                _borrow: PhantomData,
            };
            per_layer(k, &mut sink);
        };
        for colour in 0..3 {
            let count = (layers + 2 - colour) / 3;
            if layers <= colour {
                continue;
            }
            (0..count)
                .into_par_iter()
                .map(|m| colour + 3 * m)
                .filter(|&k| k < layers)
                .for_each(run_layer);
        }
    }
}
