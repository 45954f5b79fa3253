//! Two neighbouring nodes along x as one unit of work.
//!
//! Every operator set's support is four rows of two nodes that sit next to
//! each other in memory (x is the fastest index), whenever the x-direction
//! stencil spans two nodes (`hi = lo + 1`: every face set along x, and the
//! centre set on an axis of two or more cells). A scatter then reads, adds
//! and writes each pair with one 128-bit load and store instead of two, and a
//! gather loads each pair once and works on two rows per operation. On
//! x86_64 this uses SSE2, which every x86_64 processor has; elsewhere it is
//! the same arithmetic on scalars.
//!
//! The arithmetic is exactly that of the scalar loops it replaces (the same
//! products in the same order, `lo` before `hi` in every sum), so results
//! are bit-for-bit those of [`crate::for_each_node`] and of the scalar
//! gather formula; `tests/properties.rs` checks both.

/// The x-direction weights `(w_lo, w_hi)` of one stencil row, scaled.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RowWeights {
    #[cfg(target_arch = "x86_64")]
    lanes: std::arch::x86_64::__m128d,
    #[cfg(not(target_arch = "x86_64"))]
    lanes: [f64; 2],
}

impl RowWeights {
    /// The pair `(lo, hi)`.
    #[inline(always)]
    pub(crate) fn new(lo: f64, hi: f64) -> Self {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: SSE2 is part of the x86_64 baseline.
        let lanes = unsafe { std::arch::x86_64::_mm_set_pd(hi, lo) };
        #[cfg(not(target_arch = "x86_64"))]
        let lanes = [lo, hi];
        Self { lanes }
    }

    /// Both weights times `factor` (`w_lo · factor`, `w_hi · factor`).
    #[inline(always)]
    pub(crate) fn scaled(self, factor: f64) -> Self {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: SSE2 is part of the x86_64 baseline.
        let lanes = unsafe {
            use std::arch::x86_64::*;
            _mm_mul_pd(self.lanes, _mm_set1_pd(factor))
        };
        #[cfg(not(target_arch = "x86_64"))]
        let lanes = [self.lanes[0] * factor, self.lanes[1] * factor];
        Self { lanes }
    }

    /// `node[0] += w_lo · value; node[1] += w_hi · value`.
    ///
    /// # Safety
    /// `node` and `node + 1` must be valid for reads and writes, and nothing
    /// else may access them during the call.
    #[inline(always)]
    pub(crate) unsafe fn add_scaled(self, node: *mut f64, value: f64) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the caller guarantees both nodes; SSE2 is baseline.
        unsafe {
            use std::arch::x86_64::*;
            let add = _mm_mul_pd(self.lanes, _mm_set1_pd(value));
            _mm_storeu_pd(node, _mm_add_pd(_mm_loadu_pd(node), add));
        }
        #[cfg(not(target_arch = "x86_64"))]
        // SAFETY: the caller guarantees both nodes.
        unsafe {
            *node += self.lanes[0] * value;
            *node.add(1) += self.lanes[1] * value;
        }
    }

    /// The trilinear sum over four rows of two nodes each (Eq. 20):
    /// `wz_lo (wy_lo r0 + wy_hi r1) + wz_hi (wy_lo r2 + wy_hi r3)` with
    /// `r_k = w_lo · row_k[0] + w_hi · row_k[1]`, rows in the order
    /// (y lo, z lo), (y hi, z lo), (y lo, z hi), (y hi, z hi). Two rows share
    /// each 128-bit operation; every product and sum is the one the scalar
    /// formula makes, in the same order.
    ///
    /// # Safety
    /// Each `rows[k]` and `rows[k] + 1` must be valid for reads.
    #[inline(always)]
    pub(crate) unsafe fn trilinear(
        self,
        rows: [*const f64; 4],
        wy: (f64, f64),
        wz: (f64, f64),
    ) -> f64 {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the caller guarantees the rows; SSE2 is baseline.
        unsafe {
            use std::arch::x86_64::*;
            let p = rows.map(|r| _mm_mul_pd(self.lanes, _mm_loadu_pd(r)));
            // (r0, r2) and (r1, r3): lo + hi of each product.
            let even = _mm_add_pd(_mm_unpacklo_pd(p[0], p[2]), _mm_unpackhi_pd(p[0], p[2]));
            let odd = _mm_add_pd(_mm_unpacklo_pd(p[1], p[3]), _mm_unpackhi_pd(p[1], p[3]));
            // (t0, t1) = wy_lo (r0, r2) + wy_hi (r1, r3).
            let t = _mm_add_pd(
                _mm_mul_pd(_mm_set1_pd(wy.0), even),
                _mm_mul_pd(_mm_set1_pd(wy.1), odd),
            );
            let z = _mm_mul_pd(_mm_set_pd(wz.1, wz.0), t);
            _mm_cvtsd_f64(_mm_add_sd(z, _mm_unpackhi_pd(z, z)))
        }
        #[cfg(not(target_arch = "x86_64"))]
        // SAFETY: the caller guarantees the rows.
        unsafe {
            let r = rows.map(|row| self.lanes[0] * *row + self.lanes[1] * *row.add(1));
            wz.0 * (wy.0 * r[0] + wy.1 * r[1]) + wz.1 * (wy.0 * r[2] + wy.1 * r[3])
        }
    }
}
