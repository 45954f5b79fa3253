//! The 7-point symmetric positive definite pressure(-correction) operator and
//! its solvers: conjugate gradients with a Jacobi or a geometric multigrid
//! preconditioner, and faer's sparse Cholesky (LLᵀ) with a reused symbolic
//! factorisation.
//!
//! The operator is stored by cell: `cx[c]` is the coupling (m⁴ s/kg for the
//! pressure equation) between cell `c` and its +x neighbour (0 on the last
//! layer), likewise `cy`, `cz`; `diag[c]` is the sum of the cell's couplings
//! plus its boundary (Dirichlet) terms. Applying it:
//! `(A x)_c = diag_c x_c − Σ_nb K_{c,nb} x_nb` (see `docs/pressure-equation.md`).

use std::cell::Cell;

use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use rayon::prelude::*;

use crate::team::{with_team, Team};
use crate::{PressureSolver, SolverControl};

/// Cells per chunk of every reduction: partial sums are taken over fixed
/// chunks and added in chunk order, so a result does not depend on how the
/// work is split between threads.
const CHUNK: usize = 4096;

/// Operators and vectors at least this long are processed in parallel
/// (results do not depend on it: every cell and every reduction chunk is
/// computed the same way on any thread).
pub(crate) const PAR_MIN: usize = 1 << 15;

/// Shorter operators and vectors than [`PAR_MIN`], but at least this long,
/// are split in two between the threads of a [`Team`] when a solve has one
/// (see [`PressureSystem::solve`]); shorter ones, whose passes take a
/// microsecond or less, run on the calling thread. (From 4,096 instead, the
/// 15 × 15 × 40 solve took 1.48–1.54 ms on two threads against 1.40–1.48,
/// `examples/pressure_solvers.rs`.)
const TEAM_MIN: usize = 1000;

/// The fewest cells of a solve that takes a team. On smaller grids the
/// hand-overs cost more than the second thread gives: problem A's 1,250
/// cells took 2.84–2.88 ms of fluid solve per step on a team against
/// 2.12–2.26 without.
const TEAM_SOLVE_MIN: usize = 4096;

/// Whether a solve on `n` cells takes a team, when there are two threads:
/// from [`TEAM_SOLVE_MIN`] cells to below [`PAR_MIN`].
pub(crate) fn team_serves_solve(n: usize) -> bool {
    (TEAM_SOLVE_MIN..PAR_MIN).contains(&n)
}

/// The team, if `team` is one and a pass of `n` cells is in its range.
pub(crate) fn team_for(team: Option<&Team>, n: usize) -> Option<&Team> {
    team.filter(|_| (TEAM_MIN..PAR_MIN).contains(&n))
}

/// The chunk at which a team splits an `n`-long chunked pass: the chunk
/// boundary nearest `n / 2` (whole chunks on each side, so each chunk's
/// partial sum is the one-thread pass's).
fn chunk_split(n: usize) -> usize {
    ((n / 2 + CHUNK / 2) / CHUNK).min(n / CHUNK)
}

/// `f(k, plane)` on the consecutive `plane_len`-long planes of `v`: in
/// parallel on rayon's threads when the pass covers `work` ≥ [`PAR_MIN`]
/// cells, split in two halves of planes on `team` when it serves `work`
/// cells, else in order on this thread. Every plane is computed the same
/// way on any path.
fn for_planes(
    team: Option<&Team>,
    work: usize,
    v: &mut [f64],
    plane_len: usize,
    f: impl Fn(usize, &mut [f64]) + Sync,
) {
    if work >= PAR_MIN {
        v.par_chunks_mut(plane_len)
            .enumerate()
            .for_each(|(k, p)| f(k, p));
    } else if let Some(team) = team_for(team, work) {
        let mid = v.len().div_ceil(plane_len) / 2;
        let (lo, hi) = v.split_at_mut(mid * plane_len);
        let f = &f;
        team.join(
            || {
                lo.chunks_mut(plane_len)
                    .enumerate()
                    .for_each(|(k, p)| f(k, p))
            },
            || {
                hi.chunks_mut(plane_len)
                    .enumerate()
                    .for_each(|(k, p)| f(mid + k, p))
            },
        );
    } else {
        v.chunks_mut(plane_len)
            .enumerate()
            .for_each(|(k, p)| f(k, p));
    }
}

/// A raw pointer shared by the rows of a red–black half sweep, which write
/// disjoint cells and read only cells nobody writes during the sweep, or by
/// the disjoint chunks of [`reduce_chunks_mut`].
#[derive(Clone, Copy)]
struct SyncPtr(*mut f64);
// SAFETY: used only under the disjointness contracts of `Stencil::gs_row`
// and `reduce_chunks_mut`.
unsafe impl Send for SyncPtr {}
// SAFETY: as above.
unsafe impl Sync for SyncPtr {}

impl SyncPtr {
    #[inline]
    fn get(self) -> *mut f64 {
        self.0
    }
}

/// `diag[c] += Σ` of the couplings `[cx, cy, cz]` of each cell `c` of
/// cell plane `k` to its neighbours ([`Stencil::add_couplings_to_diagonal`]),
/// `diag` holding that plane's values.
fn couplings_into_plane(dims: [usize; 3], [cx, cy, cz]: [&[f64]; 3], k: usize, diag: &mut [f64]) {
    let [nx, ny, _] = dims;
    for j in 0..ny {
        for i in 0..nx {
            let c = i + nx * (j + ny * k);
            let mut s = cx[c] + cy[c] + cz[c];
            if i > 0 {
                s += cx[c - 1];
            }
            if j > 0 {
                s += cy[c - nx];
            }
            if k > 0 {
                s += cz[c - nx * ny];
            }
            diag[i + nx * j] += s;
        }
    }
}

/// A 7-point symmetric operator on a block of cells.
#[derive(Debug, Clone)]
pub struct Stencil {
    /// Cell counts.
    pub dims: [usize; 3],
    /// Coupling to the +x neighbour (0 on the last x layer).
    pub cx: Vec<f64>,
    /// Coupling to the +y neighbour.
    pub cy: Vec<f64>,
    /// Coupling to the +z neighbour.
    pub cz: Vec<f64>,
    /// Diagonal: Σ couplings + boundary terms.
    pub diag: Vec<f64>,
}

impl Stencil {
    /// A zero operator on `dims` cells.
    pub fn zeros(dims: [usize; 3]) -> Self {
        let n = dims[0] * dims[1] * dims[2];
        Self {
            dims,
            cx: vec![0.0; n],
            cy: vec![0.0; n],
            cz: vec![0.0; n],
            diag: vec![0.0; n],
        }
    }

    /// `diag[c] += Σ` of cell `c`'s couplings to its (up to six)
    /// neighbours, summed as (+x + +y + +z) + −x + −y + −z: with the boundary
    /// terms already in `diag`, the operator's diagonal.
    pub fn add_couplings_to_diagonal(&mut self) {
        self.add_couplings_to_diagonal_on(false);
    }

    /// [`Stencil::add_couplings_to_diagonal`], its cell planes as rayon's
    /// jobs when `parallel`: each plane's sums are the same either way.
    pub(crate) fn add_couplings_to_diagonal_on(&mut self, parallel: bool) {
        let [nx, ny, _] = self.dims;
        let plane = nx * ny;
        if plane == 0 {
            return;
        }
        let Self {
            dims,
            cx,
            cy,
            cz,
            diag,
            ..
        } = self;
        let (dims, cx, cy, cz) = (*dims, &*cx, &*cy, &*cz);
        let add = |k: usize, diag: &mut [f64]| couplings_into_plane(dims, [cx, cy, cz], k, diag);
        if parallel {
            diag.par_chunks_mut(plane)
                .enumerate()
                .for_each(|(k, d)| add(k, d));
        } else {
            diag.chunks_mut(plane)
                .enumerate()
                .for_each(|(k, d)| add(k, d));
        }
    }

    /// Number of cells.
    #[inline]
    pub fn len(&self) -> usize {
        self.diag.len()
    }

    /// Whether the operator has no cells.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.diag.is_empty()
    }

    /// `y = A x`. Branch-free inner loops; planes run in parallel on large
    /// operators (each cell is computed the same way whatever the split).
    pub fn apply(&self, x: &[f64], y: &mut [f64]) {
        self.apply_on(None, x, y);
    }

    /// [`Stencil::apply`], split on `team` when it serves this operator.
    fn apply_on(&self, team: Option<&Team>, x: &[f64], y: &mut [f64]) {
        assert!(
            x.len() == self.len() && y.len() == self.len(),
            "stencil apply: length mismatch"
        );
        self.for_rows(team, y, |yr, j, k| self.apply_row(x, yr, j, k));
    }

    /// `r = b − A x`, row by row (each row's `A x` then `b −` it while the
    /// row is in cache): the bits of [`Stencil::apply`] followed by the
    /// subtraction.
    pub fn residual(&self, x: &[f64], b: &[f64], r: &mut [f64]) {
        self.residual_on(None, x, b, r);
    }

    /// [`Stencil::residual`], split on `team` when it serves this operator.
    fn residual_on(&self, team: Option<&Team>, x: &[f64], b: &[f64], r: &mut [f64]) {
        let n = self.len();
        assert!(
            x.len() == n && b.len() == n && r.len() == n,
            "stencil residual: length mismatch"
        );
        self.for_rows(team, r, |rr, j, k| self.residual_row(x, b, rr, j, k));
    }

    /// Row (j, k) of `b − A x` into `r` (one x row long).
    #[inline(always)]
    fn residual_row(&self, x: &[f64], b: &[f64], r: &mut [f64], j: usize, k: usize) {
        let [nx, ny, _] = self.dims;
        self.apply_row(x, r, j, k);
        for (ri, bi) in r.iter_mut().zip(&b[nx * (j + ny * k)..]) {
            *ri = bi - *ri;
        }
    }

    /// `row(y_row, j, k)` on every x row of a cell vector `y`, the planes
    /// shared as [`for_planes`] says.
    fn for_rows(
        &self,
        team: Option<&Team>,
        y: &mut [f64],
        row: impl Fn(&mut [f64], usize, usize) + Sync,
    ) {
        if y.is_empty() {
            return;
        }
        let [nx, ny, _] = self.dims;
        for_planes(team, y.len(), y, nx * ny, |k, yp| {
            for (j, yr) in yp.chunks_exact_mut(nx).enumerate() {
                row(yr, j, k);
            }
        });
    }

    /// Row (`j`, `k`) of `y = A x` into `y` (length nx).
    #[inline]
    fn apply_row(&self, x: &[f64], y: &mut [f64], j: usize, k: usize) {
        let [nx, ny, nz] = self.dims;
        let sy = nx;
        let sz = nx * ny;
        let r = sy * j + sz * k;
        let n = nx;
        let d = &self.diag[r..r + n];
        let cx = &self.cx[r..r + n];
        let xr = &x[r..r + n];
        let y = &mut y[..n];
        // Diagonal and the couplings along the row.
        if n == 1 {
            y[0] = d[0] * xr[0];
        } else {
            y[0] = d[0] * xr[0] - cx[0] * xr[1];
            y[n - 1] = d[n - 1] * xr[n - 1] - cx[n - 2] * xr[n - 2];
            let m = n - 2;
            let (yc, dc) = (&mut y[1..n - 1], &d[1..n - 1]);
            let (xl, xc, xh) = (&xr[..m], &xr[1..n - 1], &xr[2..]);
            let (cl, cc) = (&cx[..m], &cx[1..n - 1]);
            for i in 0..m {
                yc[i] = dc[i] * xc[i] - cc[i] * xh[i] - cl[i] * xl[i];
            }
        }
        // The y and z neighbours: one fused pass on interior rows, one pass
        // per existing neighbour otherwise (same operations, same order).
        let sub = |y: &mut [f64], c: &[f64], xn: &[f64]| {
            let (c, xn) = (&c[..y.len()], &xn[..y.len()]);
            for i in 0..y.len() {
                y[i] -= c[i] * xn[i];
            }
        };
        let has = [j + 1 < ny, j > 0, k + 1 < nz, k > 0];
        if has == [true; 4] {
            let (c1, x1) = (&self.cy[r..r + n], &x[r + sy..r + sy + n]);
            let (c2, x2) = (&self.cy[r - sy..r - sy + n], &x[r - sy..r - sy + n]);
            let (c3, x3) = (&self.cz[r..r + n], &x[r + sz..r + sz + n]);
            let (c4, x4) = (&self.cz[r - sz..r - sz + n], &x[r - sz..r - sz + n]);
            for i in 0..n {
                y[i] = y[i] - c1[i] * x1[i] - c2[i] * x2[i] - c3[i] * x3[i] - c4[i] * x4[i];
            }
        } else {
            if has[0] {
                sub(y, &self.cy[r..], &x[r + sy..]);
            }
            if has[1] {
                sub(y, &self.cy[r - sy..], &x[r - sy..]);
            }
            if has[2] {
                sub(y, &self.cz[r..], &x[r + sz..]);
            }
            if has[3] {
                sub(y, &self.cz[r - sz..], &x[r - sz..]);
            }
        }
    }

    /// One Gauss–Seidel half sweep over the cells of one colour
    /// (`(i + j + k) % 2 == colour`): red–black ordering, so the result does
    /// not depend on the order inside the colour (nor on the thread count:
    /// a cell of one colour reads only cells of the other).
    fn gauss_seidel_colour(
        &self,
        team: Option<&Team>,
        b: &[f64],
        inv_diag: &[f64],
        x: &mut [f64],
        colour: usize,
    ) {
        let n = self.len();
        assert!(b.len() == n && inv_diag.len() == n && x.len() == n);
        if n == 0 {
            return;
        }
        let [_, ny, nz] = self.dims;
        let ptr = SyncPtr(x.as_mut_ptr());
        let plane = |k: usize| {
            for j in 0..ny {
                // SAFETY: `ptr` points to `n` cells; this row writes only its
                // own cells of `colour` and reads cells of the other colour,
                // which no concurrent row writes.
                unsafe { self.gs_row(b, inv_diag, ptr, j, k, colour) };
            }
        };
        if n >= PAR_MIN {
            (0..nz).into_par_iter().for_each(plane);
        } else if let Some(team) = team_for(team, n) {
            let plane = &plane;
            team.join(
                || (0..nz / 2).for_each(plane),
                || (nz / 2..nz).for_each(plane),
            );
        } else {
            (0..nz).for_each(plane);
        }
    }

    /// [`Stencil::gauss_seidel_colour`] of `first`, then of the other
    /// colour, with the same bits, in one pass over the planes when the
    /// sweep runs on one thread: the second colour's plane k − 1 is swept
    /// right after the first colour's plane k. Its cells read first-colour
    /// cells of planes k − 2 ..= k only, all swept by then; the first
    /// colour's plane k reads second-colour cells of planes k − 1 ..= k + 1,
    /// none swept yet. Every cell thus reads what it reads in two passes,
    /// while each plane is read from memory about once instead of twice.
    /// `from_zero`: the first colour's half sweep is [`first_red`]'s (x = 0
    /// before it; `first` must be 0). With a `team` that serves the
    /// operator, the two half sweeps, each split on the team.
    fn gauss_seidel_pair(
        &self,
        team: Option<&Team>,
        b: &[f64],
        inv_diag: &[f64],
        x: &mut [f64],
        first: usize,
        from_zero: bool,
    ) {
        let n = self.len();
        let second = 1 - first;
        if (n >= PAR_MIN && rayon::current_num_threads() > 1) || team_for(team, n).is_some() {
            // Planes of one colour in parallel (or in two halves on the
            // team), one colour after the other.
            if from_zero {
                first_red(team, self.dims, b, inv_diag, x);
            } else {
                self.gauss_seidel_colour(team, b, inv_diag, x, first);
            }
            self.gauss_seidel_colour(team, b, inv_diag, x, second);
            return;
        }
        assert!(b.len() == n && inv_diag.len() == n && x.len() == n);
        assert!(!from_zero || first == 0, "the sweep from zero is red");
        if n == 0 {
            return;
        }
        let [nx, ny, nz] = self.dims;
        let sz = nx * ny;
        let ptr = SyncPtr(x.as_mut_ptr());
        let rows = |k: usize, colour: usize| {
            for j in 0..ny {
                // SAFETY: `ptr` points to the `n` cells of `x`, borrowed
                // mutably for this call and used by this thread only.
                unsafe { self.gs_row(b, inv_diag, ptr, j, k, colour) };
            }
        };
        for k in 0..=nz {
            if k < nz {
                if from_zero {
                    // SAFETY: as above; plane k's cells, no other reference
                    // to them alive.
                    let xp = unsafe { std::slice::from_raw_parts_mut(ptr.get().add(k * sz), sz) };
                    first_red_plane(self.dims, b, inv_diag, k, xp);
                } else {
                    rows(k, first);
                }
            }
            if k > 0 {
                rows(k - 1, second);
            }
        }
    }

    /// Gauss–Seidel update of the cells of `colour` on row (`j`, `k`).
    ///
    /// # Safety
    /// `x` must point to `self.len()` cells, and no other thread may write
    /// the cells this row reads (those of the other colour) meanwhile.
    #[inline(always)]
    unsafe fn gs_row(
        &self,
        b: &[f64],
        inv_diag: &[f64],
        x: SyncPtr,
        j: usize,
        k: usize,
        colour: usize,
    ) {
        let x = x.get();
        let [nx, ny, nz] = self.dims;
        let sy = nx;
        let sz = nx * ny;
        let r = sy * j + sz * k;
        let n = nx;
        let cx = &self.cx[r..r + n];
        let bb = &b[r..r + n];
        let id = &inv_diag[r..r + n];
        let start = (colour + j + k) % 2;
        let has = [j + 1 < ny, j > 0, k + 1 < nz, k > 0];
        let (cyp, cym, czp, czm) = (
            if has[0] { &self.cy[r..r + n] } else { &[][..] },
            if has[1] {
                &self.cy[r - sy..r - sy + n]
            } else {
                &[][..]
            },
            if has[2] { &self.cz[r..r + n] } else { &[][..] },
            if has[3] {
                &self.cz[r - sz..r - sz + n]
            } else {
                &[][..]
            },
        );
        let rd = |c: usize| unsafe { *x.add(c) };
        // The first or last cell of the row: its couplings along the row
        // that exist, then those across rows summed from 0. A macro rather
        // than a closure, so that both uses are inlined (as a closure it was
        // called out of line for every row, on 15- and 24-cell rows a third
        // of the sweep's time).
        macro_rules! edge {
            ($i:expr) => {{
                let i: usize = $i;
                let c = r + i;
                let mut v = bb[i];
                if i + 1 < n {
                    v += cx[i] * rd(c + 1);
                }
                if i > 0 {
                    v += cx[i - 1] * rd(c - 1);
                }
                let mut w = 0.0;
                if has[0] {
                    w += cyp[i] * rd(c + sy);
                }
                if has[1] {
                    w += cym[i] * rd(c - sy);
                }
                if has[2] {
                    w += czp[i] * rd(c + sz);
                }
                if has[3] {
                    w += czm[i] * rd(c - sz);
                }
                unsafe { *x.add(c) = (v + w) * id[i] };
            }};
        }
        if start == 0 {
            edge!(0);
        }
        let first = if start == 0 { 2 } else { 1 };
        let mut i = first;
        if has == [true; 4] && i + 1 < n {
            // SAFETY: `i` runs over `first ..= n − 2` with `first ≥ 1`, so
            // `i − 1` and `i + 1` lie in the row's slices (each `n` long);
            // an interior row's cells have all six neighbours in the block,
            // so `c ± 1`, `c ± sy` and `c ± sz` lie inside `x`'s cells.
            unsafe {
                let xr = x.add(r);
                let (xyp, xym) = (xr.add(sy), xr.sub(sy));
                let (xzp, xzm) = (xr.add(sz), xr.sub(sz));
                let (bp, cxp, idp) = (bb.as_ptr(), cx.as_ptr(), id.as_ptr());
                let (cyp, cym) = (cyp.as_ptr(), cym.as_ptr());
                let (czp, czm) = (czp.as_ptr(), czm.as_ptr());
                while i + 1 < n {
                    let v = *bp.add(i)
                        + *cxp.add(i) * *xr.add(i + 1)
                        + *cxp.add(i - 1) * *xr.add(i - 1)
                        + (*cyp.add(i) * *xyp.add(i) + *cym.add(i) * *xym.add(i))
                        + (*czp.add(i) * *xzp.add(i) + *czm.add(i) * *xzm.add(i));
                    *xr.add(i) = v * *idp.add(i);
                    i += 2;
                }
            }
        } else if i + 1 < n {
            // A row on the block's boundary: the rows across that exist, in
            // the order `cross` adds them, each as (coupling, x) at the row.
            let mut across = [(std::ptr::null::<f64>(), std::ptr::null::<f64>()); 4];
            let mut m = 0;
            let offsets = [sy as isize, -(sy as isize), sz as isize, -(sz as isize)];
            for (q, c) in [cyp, cym, czp, czm].into_iter().enumerate() {
                if has[q] {
                    // SAFETY: the row across exists (`has[q]`), so its cells
                    // lie inside `x`'s.
                    across[m] = (c.as_ptr(), unsafe { x.add(r).offset(offsets[q]) });
                    m += 1;
                }
            }
            // SAFETY: `i` runs over `first ..= n − 2` with `first ≥ 1`, so
            // `i − 1` and `i + 1` lie in the row's slices, and the rows
            // across in `across` have the row's length.
            unsafe {
                let xr = x.add(r);
                let (bp, cxp, idp) = (bb.as_ptr(), cx.as_ptr(), id.as_ptr());
                // The couplings across rows summed from 0 in the same
                // order, then the row's own terms, as `edge!` sums them:
                // the same bits.
                macro_rules! sweep {
                    ($($q:literal),*) => {
                        while i + 1 < n {
                            #[allow(unused_mut)]
                            let mut w = 0.0;
                            $( w += *across[$q].0.add(i) * *across[$q].1.add(i); )*
                            let v = *bp.add(i)
                                + *cxp.add(i) * *xr.add(i + 1)
                                + *cxp.add(i - 1) * *xr.add(i - 1);
                            *xr.add(i) = (v + w) * *idp.add(i);
                            i += 2;
                        }
                    };
                }
                match m {
                    0 => sweep!(),
                    1 => sweep!(0),
                    2 => sweep!(0, 1),
                    _ => sweep!(0, 1, 2),
                }
            }
        }
        if i + 1 == n && i > 0 {
            edge!(i);
        }
    }

    /// Number of stored off-diagonal couplings plus the diagonal (lower
    /// triangle incl. diagonal), for the sparse matrix.
    fn lower_pattern(&self) -> (Vec<usize>, Vec<usize>) {
        // Column-major lower triangle: column c holds c, c+1, c+sy, c+sz
        // (those that exist), sorted by row.
        let [nx, ny, nz] = self.dims;
        let sy = nx;
        let sz = nx * ny;
        let n = self.len();
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::with_capacity(4 * n);
        col_ptr.push(0);
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let c = i + sy * j + sz * k;
                    row_idx.push(c);
                    if i + 1 < nx {
                        row_idx.push(c + 1);
                    }
                    if j + 1 < ny {
                        row_idx.push(c + sy);
                    }
                    if k + 1 < nz {
                        row_idx.push(c + sz);
                    }
                    col_ptr.push(row_idx.len());
                }
            }
        }
        (col_ptr, row_idx)
    }

    /// Values in the order of [`Stencil::lower_pattern`].
    fn lower_values(&self, out: &mut Vec<f64>) {
        let [nx, ny, nz] = self.dims;
        let sy = nx;
        let sz = nx * ny;
        out.clear();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let c = i + sy * j + sz * k;
                    out.push(self.diag[c]);
                    if i + 1 < nx {
                        out.push(-self.cx[c]);
                    }
                    if j + 1 < ny {
                        out.push(-self.cy[c]);
                    }
                    if k + 1 < nz {
                        out.push(-self.cz[c]);
                    }
                }
            }
        }
    }
}

/// Dot product of one reduction chunk (four interleaved partial sums).
#[inline]
pub(crate) fn dot_chunk(ca: &[f64], cb: &[f64]) -> f64 {
    let mut s = [0.0f64; 4];
    let mut ia = ca.chunks_exact(4);
    let mut ib = cb.chunks_exact(4);
    for (x, y) in (&mut ia).zip(&mut ib) {
        s[0] += x[0] * y[0];
        s[1] += x[1] * y[1];
        s[2] += x[2] * y[2];
        s[3] += x[3] * y[3];
    }
    let mut tail = 0.0;
    for (x, y) in ia.remainder().iter().zip(ib.remainder()) {
        tail += x * y;
    }
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}

thread_local! {
    /// Scratch for the per-chunk partials of [`chunked_sum`] and
    /// [`update_and_norm`], reused between calls on a thread.
    static PARTIALS: Cell<Vec<f64>> = const { Cell::new(Vec::new()) };
}

/// `f` on this thread's [`PARTIALS`], `len` long. The vector is taken out
/// of the thread-local for the call and put back after it: while a
/// parallel loop inside `f` waits for its chunks, rayon may run another
/// job on this thread, which may sum too (a momentum solve stolen from
/// `each_component` while another solve's `dot` waits), and which then
/// finds the slot empty and uses a vector of its own. A `RefCell` held
/// across the loop would panic there instead.
fn with_partials<R>(len: usize, f: impl FnOnce(&mut [f64]) -> R) -> R {
    let mut partials = PARTIALS.take();
    partials.resize(len, 0.0);
    let out = f(&mut partials);
    PARTIALS.set(partials);
    out
}

/// Sum of per-chunk partials computed by `f(chunk index)` (in parallel on
/// long vectors, in two halves on `team` when it serves `n` cells), added
/// in chunk order: the same bits on any number of threads.
pub(crate) fn chunked_sum<F>(team: Option<&Team>, n: usize, f: F) -> f64
where
    F: Fn(usize) -> f64 + Sync,
{
    let chunks = n.div_ceil(CHUNK);
    if n >= PAR_MIN {
        return with_partials(chunks, |p| {
            p.par_iter_mut().enumerate().for_each(|(c, v)| *v = f(c));
            p.iter().fold(0.0, |t, v| t + v)
        });
    }
    if let Some(team) = team_for(team, n) {
        return with_partials(chunks, |p| {
            let mid = chunk_split(n);
            let (lo, hi) = p.split_at_mut(mid);
            let f = &f;
            team.halves(
                mid * CHUNK,
                n - mid * CHUNK,
                || lo.iter_mut().enumerate().for_each(|(c, v)| *v = f(c)),
                || hi.iter_mut().enumerate().for_each(|(c, v)| *v = f(mid + c)),
            );
            p.iter().fold(0.0, |t, v| t + v)
        });
    }
    (0..chunks).fold(0.0, |t, c| t + f(c))
}

/// Deterministic dot product: fixed chunks, summed in order (shared as
/// [`chunked_sum`] says).
pub(crate) fn dot(team: Option<&Team>, a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    chunked_sum(team, n, |c| {
        let r = c * CHUNK..((c + 1) * CHUNK).min(n);
        dot_chunk(&a[r.clone()], &b[r])
    })
}

/// One level of the multigrid hierarchy.
#[derive(Debug, Clone)]
struct Level {
    /// Cell counts of the level.
    dims: [usize; 3],
    /// The level's operator; empty on the finest level, whose operator is
    /// the caller's (passed to [`Multigrid::setup`] and
    /// [`Multigrid::apply`]) rather than a copy of it.
    op: Stencil,
    inv_diag: Vec<f64>,
    /// log₂ of the agglomerate size along each axis from the finer level
    /// (0: not coarsened along that axis; [0; 3] on the finest level).
    shift: [u32; 3],
    x: Vec<f64>,
    b: Vec<f64>,
    r: Vec<f64>,
}

impl Level {
    /// Cells of the level.
    fn len(&self) -> usize {
        self.dims.iter().product()
    }

    /// A level of `dims` cells; the finest (`shift` [0; 3]) holds no
    /// operator and no right-hand side or solution, which are the
    /// caller's (see [`Multigrid::apply`]).
    fn new(dims: [usize; 3], shift: [u32; 3]) -> Self {
        let n = dims[0] * dims[1] * dims[2];
        let finest = shift == [0; 3];
        let coarse_only = |len: usize| if finest { Vec::new() } else { vec![0.0; len] };
        Self {
            dims,
            op: Stencil::zeros(if finest { [0; 3] } else { dims }),
            inv_diag: vec![0.0; n],
            shift,
            x: coarse_only(n),
            b: coarse_only(n),
            r: vec![0.0; n],
        }
    }
}

/// Geometric multigrid V-cycle on cell agglomerates.
///
/// Coarsening merges 2 cells along each coarsened axis (the last
/// agglomerate along an odd axis holds one layer; an axis of one cell stays
/// one cell). An axis is coarsened when its mean face coupling is at least
/// half the strongest axis' (semi-coarsening of strongly anisotropic
/// operators, e.g. stretched cells), so the hierarchy is chosen in
/// [`Multigrid::setup`] from the operator. The coarse operator is the
/// Galerkin product Pᵀ A P with piecewise-constant P — the sums of the fine
/// face couplings across each coarse face and of the fine boundary terms —
/// with the couplings along each coarsened axis and the boundary terms
/// scaled by `coarse_scale` (½ matches re-discretisation on the coarse grid:
/// the agglomerated operator is twice too stiff along a coarsened axis,
/// exact along the others). The smoother is red–black Gauss–Seidel (pre:
/// red, black; post: black, red), so the cycle is a symmetric positive
/// definite preconditioner and its result is independent of the order
/// inside a colour and of the thread count. The coarsest level
/// (≤ `COARSEST` cells) is solved by a dense Cholesky factorisation.
#[derive(Debug, Clone)]
pub struct Multigrid {
    levels: Vec<Level>,
    coarse_factor: Vec<f64>,
    coarse_ok: bool,
    /// Gauss–Seidel (red + black) sweeps before and after the coarse
    /// correction.
    pub sweeps: usize,
    /// Factor applied to each Galerkin coarse operator along the coarsened
    /// axes and to its boundary terms.
    pub coarse_scale: f64,
}

const COARSEST: usize = 64;

/// Relative strength below which an axis is not coarsened.
const SEMI_THRESHOLD: f64 = 0.5;

fn shifted_dims(d: [usize; 3], s: [u32; 3]) -> [usize; 3] {
    [
        d[0].div_ceil(1 << s[0]),
        d[1].div_ceil(1 << s[1]),
        d[2].div_ceil(1 << s[2]),
    ]
}

/// Which axes to coarsen after an operator: those with more than one cell
/// whose mean coupling is at least `SEMI_THRESHOLD` of the strongest.
fn coarsening_of(op: &Stencil) -> [u32; 3] {
    let d = op.dims;
    let mut strength = [0.0f64; 3];
    for (a, c) in [&op.cx, &op.cy, &op.cz].into_iter().enumerate() {
        if d[a] > 1 {
            let faces = (d[a] - 1) * (op.len() / d[a]);
            strength[a] = c.iter().sum::<f64>().abs() / faces as f64;
        }
    }
    let max = strength.iter().cloned().fold(0.0, f64::max);
    let mut s = [0u32; 3];
    for a in 0..3 {
        if d[a] > 1 && (strength[a] >= SEMI_THRESHOLD * max || max.is_nan() || max == 0.0) {
            s[a] = 1;
        }
    }
    s
}

impl Multigrid {
    /// A hierarchy for operators on `dims` cells (allocates all levels for
    /// full 2 × 2 × 2 coarsening; [`Multigrid::setup`] re-plans the
    /// hierarchy, allocating only when the plan changes).
    pub fn new(dims: [usize; 3]) -> Self {
        let mut levels = vec![Level::new(dims, [0; 3])];
        let mut d = dims;
        loop {
            let n = d[0] * d[1] * d[2];
            let s = d.map(|n| u32::from(n > 1));
            if n <= COARSEST || s == [0; 3] {
                break;
            }
            d = shifted_dims(d, s);
            levels.push(Level::new(d, s));
        }
        let nc = levels.last().map_or(0, |l| l.len());
        Self {
            levels,
            coarse_factor: vec![0.0; nc * nc],
            coarse_ok: false,
            sweeps: 2,
            coarse_scale: 0.5,
        }
    }

    /// Number of levels, finest included.
    pub fn depth(&self) -> usize {
        self.levels.len()
    }

    /// Cell counts of every level, finest first.
    pub fn level_dims(&self) -> Vec<[usize; 3]> {
        self.levels.iter().map(|l| l.dims).collect()
    }

    /// Build the coarse operators from the fine one (no allocation unless
    /// the coarsening plan changed). The fine operator is not copied:
    /// [`Multigrid::apply`] must be given the same one, unchanged.
    pub fn setup(&mut self, fine: &Stencil) {
        assert_eq!(fine.dims, self.levels[0].dims, "multigrid: dims");
        let mut l = 0;
        loop {
            let op = if l == 0 { fine } else { &self.levels[l].op };
            let s = coarsening_of(op);
            if op.len() <= COARSEST || s == [0; 3] {
                self.levels.truncate(l + 1);
                break;
            }
            let cd = shifted_dims(op.dims, s);
            let reuse = self
                .levels
                .get(l + 1)
                .is_some_and(|c| c.shift == s && c.dims == cd);
            if !reuse {
                self.levels.truncate(l + 1);
                self.levels.push(Level::new(cd, s));
            }
            let (head, tail) = self.levels.split_at_mut(l + 1);
            let op = if l == 0 { fine } else { &head[l].op };
            restrict_operator(op, &mut tail[0].op, s, self.coarse_scale);
            l += 1;
        }
        for (l, lv) in self.levels.iter_mut().enumerate() {
            let diag = if l == 0 { &fine.diag } else { &lv.op.diag };
            for (inv, &d) in lv.inv_diag.iter_mut().zip(diag) {
                *inv = 1.0 / d;
            }
        }
        // Dense Cholesky of the coarsest operator.
        let last = self.levels.len() - 1;
        let op = if last == 0 {
            fine
        } else {
            &self.levels[last].op
        };
        let n = op.len();
        self.coarse_factor.resize(n * n, 0.0);
        let a = &mut self.coarse_factor;
        a.fill(0.0);
        let [nx, ny, _] = op.dims;
        for c in 0..n {
            a[c * n + c] = op.diag[c];
            let i = c % nx;
            let j = (c / nx) % ny;
            let k = c / (nx * ny);
            if i + 1 < nx {
                a[c * n + c + 1] = -op.cx[c];
                a[(c + 1) * n + c] = -op.cx[c];
            }
            if j + 1 < ny {
                a[c * n + c + nx] = -op.cy[c];
                a[(c + nx) * n + c] = -op.cy[c];
            }
            if k + 1 < op.dims[2] {
                let s = nx * ny;
                a[c * n + c + s] = -op.cz[c];
                a[(c + s) * n + c] = -op.cz[c];
            }
        }
        self.coarse_ok = dense_cholesky(a, n);
    }

    /// Whether the coarsest operator was positive definite.
    pub fn is_ready(&self) -> bool {
        self.coarse_ok
    }

    /// z = M⁻¹ r: one V-cycle from a zero guess, on the operator `fine`
    /// that [`Multigrid::setup`] was given. Allocates two vectors of the
    /// fine size per call; [`Multigrid::apply_in_place`], which the
    /// pressure system uses, does not.
    pub fn apply(&mut self, fine: &Stencil, r: &[f64], z: &mut [f64]) {
        let n = self.levels[0].len();
        let mut b = r.to_vec();
        let mut x = vec![0.0; n];
        self.apply_in_place(fine, &mut b, &mut x);
        z.copy_from_slice(&x);
    }

    /// [`Multigrid::apply`] on the caller's vectors: `r` is lent to the
    /// finest level as its right-hand side and `z` as its solution (they
    /// are swapped in and back out, so no copy is made and the finest
    /// level keeps no vectors of its own); `r` is unchanged on return.
    pub fn apply_in_place(&mut self, fine: &Stencil, r: &mut Vec<f64>, z: &mut Vec<f64>) {
        self.apply_in_place_on(None, fine, r, z);
    }

    /// [`Multigrid::apply_in_place`], each level's passes split on `team`
    /// when it serves the level.
    fn apply_in_place_on(
        &mut self,
        team: Option<&Team>,
        fine: &Stencil,
        r: &mut Vec<f64>,
        z: &mut Vec<f64>,
    ) {
        assert_eq!(fine.dims, self.levels[0].dims, "multigrid: dims");
        let n = self.levels[0].len();
        assert!(r.len() == n && z.len() == n, "multigrid: vector lengths");
        std::mem::swap(&mut self.levels[0].b, r);
        std::mem::swap(&mut self.levels[0].x, z);
        self.cycle(team, 0, fine);
        std::mem::swap(&mut self.levels[0].b, r);
        std::mem::swap(&mut self.levels[0].x, z);
    }

    fn cycle(&mut self, team: Option<&Team>, l: usize, finest: &Stencil) {
        let last = self.levels.len() - 1;
        if l == last {
            let lv = &mut self.levels[l];
            lv.x.copy_from_slice(&lv.b);
            dense_solve(&self.coarse_factor, lv.len(), &mut lv.x);
            return;
        }
        {
            let Level {
                op, inv_diag, x, b, ..
            } = &mut self.levels[l];
            let op = if l == 0 { finest } else { &*op };
            for s in 0..self.sweeps {
                // The first red half sweep from x = 0 reads only zeros.
                op.gauss_seidel_pair(team, b, inv_diag, x, 0, s == 0);
            }
            if self.sweeps == 0 {
                x.fill(0.0);
            }
        }
        {
            let (head, tail) = self.levels.split_at_mut(l + 1);
            let fine = &mut head[l];
            let coarse = &mut tail[0];
            let op = if l == 0 { finest } else { &fine.op };
            restrict_residual(
                team,
                op,
                &fine.x,
                &fine.b,
                &mut fine.r,
                coarse.shift,
                coarse.dims,
                &mut coarse.b,
            );
        }
        self.cycle(team, l + 1, finest);
        {
            let (head, tail) = self.levels.split_at_mut(l + 1);
            let fine = &mut head[l];
            let coarse = &tail[0];
            let (fd, cd) = (fine.dims, coarse.dims);
            prolong_add(team, fd, &mut fine.x, coarse.shift, cd, &coarse.x);
            let op = if l == 0 { finest } else { &fine.op };
            for _ in 0..self.sweeps {
                op.gauss_seidel_pair(team, &fine.b, &fine.inv_diag, &mut fine.x, 1, false);
            }
        }
    }
}

/// `f(offset, a_chunk, b_chunk)` over fixed chunks of two equally long
/// vectors, in parallel on long vectors, in two halves of chunks on `team`
/// when it serves their length.
pub(crate) fn for_chunks_mut2<F>(team: Option<&Team>, a: &mut [f64], b: &mut [f64], f: F)
where
    F: Fn(usize, &mut [f64], &mut [f64]) + Sync,
{
    assert_eq!(a.len(), b.len());
    let n = a.len();
    if n < PAR_MIN {
        let run = |off: usize, a: &mut [f64], b: &mut [f64]| {
            for (c, (ca, cb)) in a.chunks_mut(CHUNK).zip(b.chunks_mut(CHUNK)).enumerate() {
                f(off + c * CHUNK, ca, cb);
            }
        };
        match team_for(team, n) {
            Some(team) => {
                let at = chunk_split(n) * CHUNK;
                let ((a0, a1), (b0, b1)) = (a.split_at_mut(at), b.split_at_mut(at));
                let run = &run;
                team.halves(at, n - at, || run(0, a0, b0), || run(at, a1, b1));
            }
            None => run(0, a, b),
        }
    } else {
        a.par_chunks_mut(CHUNK)
            .zip(b.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, (ca, cb))| f(c * CHUNK, ca, cb));
    }
}

/// The conjugate-gradient direction and its product: p = z + β p (p = z
/// for `beta` `None`), q = A p, and returns p·q, the chunked [`dot`].
///
/// On one thread (or below [`PAR_MIN`]) in one pass over the planes: plane
/// k + 1 of p is updated before the rows of plane k of q, which read p on
/// planes k − 1 to k + 1, and each chunk's p·q is taken as soon as its q is
/// complete, while both are in cache. Otherwise the three passes, the
/// planes and chunks in parallel. Each value is the same either way, and
/// the chunks are summed in order, so the bits do not depend on the path.
/// With a `team` that serves the operator, the three passes, each split on
/// the team.
fn direction_and_product(
    team: Option<&Team>,
    op: &Stencil,
    z: &[f64],
    beta: Option<f64>,
    p: &mut [f64],
    q: &mut [f64],
) -> f64 {
    let n = op.len();
    assert!(
        z.len() == n && p.len() == n && q.len() == n,
        "direction and product: length mismatch"
    );
    let update = |off: usize, pc: &mut [f64]| match beta {
        Some(beta) => {
            for (pi, zi) in pc.iter_mut().zip(&z[off..]) {
                *pi = zi + beta * *pi;
            }
        }
        None => pc.copy_from_slice(&z[off..off + pc.len()]),
    };
    let [nx, ny, nz] = op.dims;
    let sz = nx * ny;
    if (n >= PAR_MIN && rayon::current_num_threads() > 1) || team_for(team, n).is_some() {
        for_planes(team, n, p, sz, |k, pk| update(k * sz, pk));
        op.apply_on(team, p, q);
        return dot(team, p, q);
    }
    let mut sum = 0.0;
    let mut next_chunk = 0;
    update(0, &mut p[..sz.min(n)]);
    for k in 0..nz {
        if k + 1 < nz {
            update((k + 1) * sz, &mut p[(k + 1) * sz..(k + 2) * sz]);
        }
        for (j, qr) in q[k * sz..(k + 1) * sz].chunks_exact_mut(nx).enumerate() {
            op.apply_row(p, qr, j, k);
        }
        // Every chunk whose q is complete.
        let done = (k + 1) * sz;
        while next_chunk * CHUNK < n && ((next_chunk + 1) * CHUNK).min(n) <= done {
            let r = next_chunk * CHUNK..((next_chunk + 1) * CHUNK).min(n);
            sum += dot_chunk(&p[r.clone()], &q[r]);
            next_chunk += 1;
        }
    }
    sum
}

/// x += α p, r −= α q; returns r·r (the chunked [`dot`] of the new r),
/// shared as [`chunked_sum`] says.
fn update_and_norm(
    team: Option<&Team>,
    x: &mut [f64],
    r: &mut [f64],
    p: &[f64],
    q: &[f64],
    alpha: f64,
) -> f64 {
    let n = r.len();
    let body = |xc: &mut [f64], rc: &mut [f64], pc: &[f64], qc: &[f64]| {
        for (((xi, ri), pi), qi) in xc.iter_mut().zip(rc.iter_mut()).zip(pc).zip(qc) {
            *xi += alpha * pi;
            *ri -= alpha * qi;
        }
        dot_chunk(rc, rc)
    };
    // Each chunk's r·r, in order, into `out`.
    let chunks = |x: &mut [f64], r: &mut [f64], p: &[f64], q: &[f64], out: &mut [f64]| {
        for ((((xc, rc), pc), qc), v) in x
            .chunks_mut(CHUNK)
            .zip(r.chunks_mut(CHUNK))
            .zip(p.chunks(CHUNK))
            .zip(q.chunks(CHUNK))
            .zip(out)
        {
            *v = body(xc, rc, pc, qc);
        }
    };
    if n < PAR_MIN {
        if let Some(team) = team_for(team, n) {
            return with_partials(n.div_ceil(CHUNK), |part| {
                let mid = chunk_split(n);
                let at = mid * CHUNK;
                let (x0, x1) = x.split_at_mut(at);
                let (r0, r1) = r.split_at_mut(at);
                let (v0, v1) = part.split_at_mut(mid);
                let chunks = &chunks;
                team.halves(
                    at,
                    n - at,
                    || chunks(x0, r0, &p[..at], &q[..at], v0),
                    || chunks(x1, r1, &p[at..], &q[at..], v1),
                );
                part.iter().fold(0.0, |t, v| t + v)
            });
        }
        let mut t = 0.0;
        for (((xc, rc), pc), qc) in x
            .chunks_mut(CHUNK)
            .zip(r.chunks_mut(CHUNK))
            .zip(p.chunks(CHUNK))
            .zip(q.chunks(CHUNK))
        {
            t += body(xc, rc, pc, qc);
        }
        return t;
    }
    with_partials(n.div_ceil(CHUNK), |part| {
        x.par_chunks_mut(CHUNK)
            .zip(r.par_chunks_mut(CHUNK))
            .zip(p.par_chunks(CHUNK))
            .zip(q.par_chunks(CHUNK))
            .zip(part.par_iter_mut())
            .for_each(|((((xc, rc), pc), qc), v)| *v = body(xc, rc, pc, qc));
        part.iter().fold(0.0, |t, v| t + v)
    })
}

/// The red half sweep from x = 0: x = b / diag on red cells, 0 on black.
fn first_red(team: Option<&Team>, dims: [usize; 3], b: &[f64], inv_diag: &[f64], x: &mut [f64]) {
    let sz = dims[0] * dims[1];
    for_planes(team, x.len(), x, sz, |k, xp| {
        first_red_plane(dims, b, inv_diag, k, xp)
    });
}

/// [`first_red`] on plane `k` (`xp`, the plane's cells).
#[inline]
fn first_red_plane(dims: [usize; 3], b: &[f64], inv_diag: &[f64], k: usize, xp: &mut [f64]) {
    let [nx, ny, _] = dims;
    let off = k * nx * ny;
    for j in 0..ny {
        let r = nx * j;
        let start = (j + k) % 2;
        let xr = &mut xp[r..r + nx];
        let br = &b[off + r..off + r + nx];
        let ir = &inv_diag[off + r..off + r + nx];
        for i in 0..nx {
            xr[i] = if (i + start).is_multiple_of(2) {
                br[i] * ir[i]
            } else {
                0.0
            };
        }
    }
}

/// A per-chunk reduction of [`reduce_chunks_mut`]: the identity and the
/// combining operation of one value.
#[derive(Clone, Copy)]
pub(crate) enum Reduce {
    /// A sum from 0, in chunk order: with [`dot_chunk`] on each chunk, the
    /// same bits as [`dot`].
    Sum,
    /// A max from 0 (exact in any order): as [`chunked_max`].
    Max,
}

impl Reduce {
    #[inline]
    fn combine(self, acc: f64, value: f64) -> f64 {
        match self {
            Reduce::Sum => acc + value,
            Reduce::Max => acc.max(value),
        }
    }
}

/// `body(offset, chunks)` on the fixed chunks of `M` equally long vectors,
/// in parallel on long vectors (in two halves of chunks on `team` when it
/// serves their length), each chunk returning `N` values that are reduced
/// as `reduce` says, in chunk order. A loop that writes a vector and a dot
/// product or max of what it wrote thus read each chunk once, while it is
/// in cache, with the bits of the separate [`dot`] and of a separate max.
/// `partials` is scratch for the parallel cases (no thread-local state, so
/// a reduction may run inside another).
pub(crate) fn reduce_chunks_mut<const M: usize, const N: usize>(
    team: Option<&Team>,
    vectors: [&mut [f64]; M],
    partials: &mut Vec<f64>,
    reduce: [Reduce; N],
    body: impl Fn(usize, [&mut [f64]; M]) -> [f64; N] + Sync,
) -> [f64; N] {
    let n = vectors[0].len();
    assert!(vectors.iter().all(|v| v.len() == n));
    let chunks = n.div_ceil(CHUNK);
    let ptrs = vectors.map(|v| SyncPtr(v.as_mut_ptr()));
    let chunk = |c: usize| -> [&mut [f64]; M] {
        let (lo, hi) = (c * CHUNK, ((c + 1) * CHUNK).min(n));
        // SAFETY: the vectors are distinct (each came as its own `&mut`),
        // chunk `c`'s range lies inside each and no other chunk's overlaps
        // it, and every chunk index is handed out once below.
        ptrs.map(|p| unsafe { std::slice::from_raw_parts_mut(p.get().add(lo), hi - lo) })
    };
    let fold = |acc: [f64; N], v: &[f64]| -> [f64; N] {
        std::array::from_fn(|k| reduce[k].combine(acc[k], v[k]))
    };
    if let Some(team) = team_for(team, n) {
        partials.resize(chunks * N, 0.0);
        let mid = chunk_split(n);
        let (lo, hi) = partials.split_at_mut(mid * N);
        let each = |first: usize, out: &mut [f64]| {
            for (c, out) in out.chunks_mut(N).enumerate() {
                let c = first + c;
                out.copy_from_slice(&body(c * CHUNK, chunk(c)));
            }
        };
        let at = mid * CHUNK;
        team.halves(at, n - at, || each(0, lo), || each(mid, hi));
        partials.chunks(N).fold([0.0; N], fold)
    } else if n < PAR_MIN {
        (0..chunks).fold([0.0; N], |acc, c| fold(acc, &body(c * CHUNK, chunk(c))))
    } else {
        partials.resize(chunks * N, 0.0);
        partials
            .par_chunks_mut(N)
            .enumerate()
            .for_each(|(c, out)| out.copy_from_slice(&body(c * CHUNK, chunk(c))));
        partials.chunks(N).fold([0.0; N], fold)
    }
}

/// `f(offset, chunk)` over fixed chunks of `v`, in parallel on long
/// vectors, in two halves of chunks on `team` when it serves their length.
pub(crate) fn for_chunks_mut<F>(team: Option<&Team>, v: &mut [f64], f: F)
where
    F: Fn(usize, &mut [f64]) + Sync,
{
    let n = v.len();
    if n < PAR_MIN {
        let run = |off: usize, v: &mut [f64]| {
            for (c, ch) in v.chunks_mut(CHUNK).enumerate() {
                f(off + c * CHUNK, ch);
            }
        };
        match team_for(team, n) {
            Some(team) => {
                let at = chunk_split(n) * CHUNK;
                let (v0, v1) = v.split_at_mut(at);
                let run = &run;
                team.halves(at, n - at, || run(0, v0), || run(at, v1));
            }
            None => run(0, v),
        }
    } else {
        v.par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, ch)| f(c * CHUNK, ch));
    }
}

fn restrict_operator(fine: &Stencil, coarse: &mut Stencil, s: [u32; 3], scale: f64) {
    let [nx, ny, nz] = fine.dims;
    let cd = coarse.dims;
    coarse.cx.fill(0.0);
    coarse.cy.fill(0.0);
    coarse.cz.fill(0.0);
    coarse.diag.fill(0.0);
    // A fine face is a coarse face when its two cells lie in different
    // agglomerates.
    let crosses = |i: usize, sh: u32| (i >> sh) != ((i + 1) >> sh);
    for k in 0..nz {
        for j in 0..ny {
            let crow = cd[0] * ((j >> s[1]) + cd[1] * (k >> s[2]));
            let frow = nx * (j + ny * k);
            for i in 0..nx {
                let c = frow + i;
                let cc = crow + (i >> s[0]);
                // Boundary part of the diagonal: diag minus all couplings.
                let mut coupling = 0.0;
                if i + 1 < nx {
                    coupling += fine.cx[c];
                    if crosses(i, s[0]) {
                        coarse.cx[cc] += fine.cx[c];
                    }
                }
                if i > 0 {
                    coupling += fine.cx[c - 1];
                }
                if j + 1 < ny {
                    coupling += fine.cy[c];
                    if crosses(j, s[1]) {
                        coarse.cy[cc] += fine.cy[c];
                    }
                }
                if j > 0 {
                    coupling += fine.cy[c - nx];
                }
                if k + 1 < nz {
                    coupling += fine.cz[c];
                    if crosses(k, s[2]) {
                        coarse.cz[cc] += fine.cz[c];
                    }
                }
                if k > 0 {
                    coupling += fine.cz[c - nx * ny];
                }
                coarse.diag[cc] += fine.diag[c] - coupling;
            }
        }
    }
    // Scale: couplings along coarsened axes and the boundary terms.
    let axis_scale = s.map(|sh| if sh > 0 { scale } else { 1.0 });
    for (c, f) in [&mut coarse.cx, &mut coarse.cy, &mut coarse.cz]
        .into_iter()
        .zip(axis_scale)
    {
        if f != 1.0 {
            c.iter_mut().for_each(|v| *v *= f);
        }
    }
    // diag so far holds the boundary terms: scale them, add the couplings.
    coarse.diag.iter_mut().for_each(|d| *d *= scale);
    coarse.add_couplings_to_diagonal();
}

/// The longest x row whose residual [`restrict_residual`] keeps on the
/// stack (4 KB); longer rows go through the level's residual vector.
const STACK_ROW: usize = 512;

/// The row buffer [`restrict_residual`] zeroes for rows of at most this
/// many cells (512 B): zeroing [`STACK_ROW`] cells for every fine plane
/// cost more than the short rows of C or B need.
const SHORT_ROW: usize = 64;

/// coarse = R (b − A x), R the sum over each agglomerate: each fine x row's
/// residual is formed in a row buffer on the stack and added to its coarse
/// row at once, so the fine residual is neither stored nor read back. The
/// bits of [`Stencil::residual`] into `r` followed by [`aggregate_sum`],
/// which this falls back to (using `r`) for rows longer than
/// [`STACK_ROW`].
// The fine level's operator and vectors and the coarse level's plan and
// vector: the finest operator is the caller's, so no one `Level` holds them.
#[allow(clippy::too_many_arguments)]
fn restrict_residual(
    team: Option<&Team>,
    op: &Stencil,
    x: &[f64],
    b: &[f64],
    r: &mut [f64],
    s: [u32; 3],
    cd: [usize; 3],
    coarse: &mut [f64],
) {
    let nx = op.dims[0];
    if nx > STACK_ROW {
        op.residual_on(team, x, b, r);
        aggregate_sum(team, op.dims, r, s, cd, coarse);
        return;
    }
    if nx <= SHORT_ROW {
        restrict_rows::<SHORT_ROW>(team, op, x, b, s, cd, coarse);
    } else {
        restrict_rows::<STACK_ROW>(team, op, x, b, s, cd, coarse);
    }
}

/// [`restrict_residual`] of rows of at most `N` cells, each row's residual
/// in a buffer of `N` on the stack.
fn restrict_rows<const N: usize>(
    team: Option<&Team>,
    op: &Stencil,
    x: &[f64],
    b: &[f64],
    s: [u32; 3],
    cd: [usize; 3],
    coarse: &mut [f64],
) {
    let [nx, ny, _] = op.dims;
    for_coarse_planes(team, op.dims, s, cd, coarse, x.len(), |cp, k| {
        let mut row = [0.0f64; N];
        let row = &mut row[..nx];
        for j in 0..ny {
            op.residual_row(x, b, row, j, k);
            add_to_coarse_row(&mut cp[cd[0] * (j >> s[1])..][..cd[0]], row, s[0]);
        }
    });
}

/// coarse = Σ over each agglomerate of `fine` (overwrites `coarse`).
fn aggregate_sum(
    team: Option<&Team>,
    fd: [usize; 3],
    fine: &[f64],
    s: [u32; 3],
    cd: [usize; 3],
    coarse: &mut [f64],
) {
    let [nx, ny, _] = fd;
    for_coarse_planes(team, fd, s, cd, coarse, fine.len(), |cp, k| {
        for j in 0..ny {
            let frow = &fine[nx * (j + ny * k)..][..nx];
            add_to_coarse_row(&mut cp[cd[0] * (j >> s[1])..][..cd[0]], frow, s[0]);
        }
    });
}

/// `fine_plane(coarse_plane, k)` for every fine plane k of every coarse
/// plane, the coarse plane zeroed first and its fine planes in order; the
/// coarse planes shared as [`for_planes`] says for the fine level's
/// `fine_len` cells.
fn for_coarse_planes(
    team: Option<&Team>,
    fd: [usize; 3],
    s: [u32; 3],
    cd: [usize; 3],
    coarse: &mut [f64],
    fine_len: usize,
    fine_plane: impl Fn(&mut [f64], usize) + Sync,
) {
    let nz = fd[2];
    let csz = cd[0] * cd[1];
    for_planes(team, fine_len, coarse, csz, |kc, cp| {
        cp.fill(0.0);
        let k0 = kc << s[2];
        let k1 = ((kc + 1) << s[2]).min(nz);
        for k in k0..k1 {
            fine_plane(cp, k);
        }
    });
}

/// Adds a fine x row to its coarse row: pairs when the level halves x
/// (`shift_x` = 1; an odd last cell alone), else cell by cell.
#[inline(always)]
fn add_to_coarse_row(crow: &mut [f64], frow: &[f64], shift_x: u32) {
    if shift_x == 1 {
        let mut pairs = frow.chunks_exact(2);
        for (c, f) in crow.iter_mut().zip(&mut pairs) {
            *c += f[0] + f[1];
        }
        if let [last] = pairs.remainder() {
            let n = crow.len();
            crow[n - 1] += last;
        }
    } else {
        for (c, f) in crow.iter_mut().zip(frow) {
            *c += f;
        }
    }
}

/// fine += P coarse (piecewise constant).
fn prolong_add(
    team: Option<&Team>,
    fd: [usize; 3],
    fine: &mut [f64],
    s: [u32; 3],
    cd: [usize; 3],
    coarse: &[f64],
) {
    let [nx, ny, _] = fd;
    let sz = nx * ny;
    for_planes(team, fine.len(), fine, sz, |k, fp| {
        for j in 0..ny {
            let crow = &coarse[cd[0] * ((j >> s[1]) + cd[1] * (k >> s[2]))..][..cd[0]];
            let frow = &mut fp[nx * j..][..nx];
            if s[0] == 1 {
                let mut pairs = frow.chunks_exact_mut(2);
                for (f, c) in (&mut pairs).zip(crow) {
                    f[0] += c;
                    f[1] += c;
                }
                if let [last] = pairs.into_remainder() {
                    *last += crow[cd[0] - 1];
                }
            } else {
                for (f, c) in frow.iter_mut().zip(crow) {
                    *f += c;
                }
            }
        }
    });
}

/// In-place dense Cholesky (lower, row-major `n × n`). False when not
/// positive definite.
fn dense_cholesky(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    true
}

fn dense_solve(l: &[f64], n: usize, x: &mut [f64]) {
    for i in 0..n {
        let mut s = x[i];
        for k in 0..i {
            s -= l[i * n + k] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = x[i];
        for k in i + 1..n {
            s -= l[k * n + i] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
}

/// The outcome of one linear solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOutcome {
    /// Iterations used (1 for a direct solve).
    pub iterations: usize,
    /// Final residual 2-norm (units of the right-hand side).
    pub residual: f64,
    /// Initial residual 2-norm.
    pub initial_residual: f64,
    /// Whether the tolerance was met.
    pub converged: bool,
}

/// A pressure solver with all its scratch, sized once.
#[derive(Debug)]
pub struct PressureSystem {
    /// The operator (values refreshed every step).
    pub op: Stencil,
    kind: PressureSolver,
    /// 1/diagonal for the Jacobi preconditioner (empty for the others).
    inv_diag: Vec<f64>,
    mg: Option<Multigrid>,
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    chol: Option<CholeskyState>,
}

struct CholeskyState {
    symbolic: SymbolicLlt<usize>,
    pattern: SymbolicSparseColMat<usize>,
    values: Vec<f64>,
    factor: Option<Llt<usize, f64>>,
}

impl std::fmt::Debug for CholeskyState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CholeskyState")
            .field("nnz", &self.values.len())
            .finish()
    }
}

/// Why a pressure system could not be prepared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PressureSetupError {
    /// faer could not build the symbolic factorisation.
    #[error("symbolic Cholesky factorisation failed: {0}")]
    Symbolic(String),
}

impl PressureSystem {
    /// Allocate a solver of `kind` for `dims` cells.
    pub fn new(dims: [usize; 3], kind: PressureSolver) -> Result<Self, PressureSetupError> {
        let op = Stencil::zeros(dims);
        let n = op.len();
        let mg = matches!(kind, PressureSolver::MultigridCg).then(|| Multigrid::new(dims));
        let chol = if matches!(kind, PressureSolver::SparseCholesky) {
            let (col_ptr, row_idx) = op.lower_pattern();
            let pattern = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
            let symbolic = SymbolicLlt::try_new(pattern.as_ref(), faer::Side::Lower)
                .map_err(|e| PressureSetupError::Symbolic(format!("{e:?}")))?;
            let nnz = pattern.row_idx().len();
            Some(CholeskyState {
                symbolic,
                pattern,
                values: Vec::with_capacity(nnz),
                factor: None,
            })
        } else {
            None
        };
        Ok(Self {
            op,
            kind,
            // Only the Jacobi preconditioner reads it (the multigrid keeps
            // its own per level).
            inv_diag: if matches!(kind, PressureSolver::JacobiCg) {
                vec![0.0; n]
            } else {
                Vec::new()
            },
            mg,
            r: vec![0.0; n],
            z: vec![0.0; n],
            p: vec![0.0; n],
            q: vec![0.0; n],
            chol,
        })
    }

    /// The selected method.
    pub fn kind(&self) -> PressureSolver {
        self.kind
    }

    /// Multigrid levels (0 when multigrid is not selected).
    pub fn multigrid_depth(&self) -> usize {
        self.mg.as_ref().map_or(0, |m| m.depth())
    }

    /// The multigrid preconditioner (`None` unless `MultigridCg`), e.g. to
    /// tune its sweeps or coarse-operator scale before [`Self::prepare`].
    pub fn multigrid_mut(&mut self) -> Option<&mut Multigrid> {
        self.mg.as_mut()
    }

    /// Refresh the preconditioner or factorisation after `op` changed.
    /// Returns false when the operator is not positive definite.
    pub fn prepare(&mut self) -> bool {
        let mut ok = self.op.diag.iter().all(|&d| d > 0.0 && d.is_finite());
        for (inv, &d) in self.inv_diag.iter_mut().zip(&self.op.diag) {
            *inv = if d > 0.0 && d.is_finite() {
                1.0 / d
            } else {
                0.0
            };
        }
        if let Some(mg) = &mut self.mg {
            mg.setup(&self.op);
            ok &= mg.is_ready();
        }
        if let Some(ch) = &mut self.chol {
            self.op.lower_values(&mut ch.values);
            let mat = SparseColMat::new(ch.pattern.clone(), ch.values.clone());
            match Llt::try_new_with_symbolic(ch.symbolic.clone(), mat.as_ref(), faer::Side::Lower) {
                Ok(f) => ch.factor = Some(f),
                Err(_) => {
                    ch.factor = None;
                    ok = false;
                }
            }
        }
        ok
    }

    /// Solve `A x = b`, `x` holding the initial guess on entry.
    ///
    /// On two or more threads, a conjugate-gradient solve on 4,096 to
    /// 32,767 cells (too few for rayon's parallel passes) runs on a team:
    /// this thread and one spinning rayon worker, sharing each pass of the
    /// levels of 1,000 cells or more in two fixed halves. The result is the
    /// same bits as on one thread.
    pub fn solve(&mut self, b: &[f64], x: &mut [f64], control: &SolverControl) -> SolveOutcome {
        let n = self.op.len();
        if self.chol.is_none() && rayon::current_num_threads() > 1 && team_serves_solve(n) {
            return with_team(|team| self.solve_on(Some(team), b, x, control));
        }
        self.solve_on(None, b, x, control)
    }

    /// [`PressureSystem::solve`] on the caller's `team` (for a caller that
    /// runs a whole loop of solves on one); passes are split as its
    /// sizes say, and the bits are those of [`PressureSystem::solve`].
    pub(crate) fn solve_on(
        &mut self,
        team: Option<&Team>,
        b: &[f64],
        x: &mut [f64],
        control: &SolverControl,
    ) -> SolveOutcome {
        let bnorm = dot(team, b, b).sqrt();
        if let Some(ch) = &self.chol {
            let Some(f) = &ch.factor else {
                return SolveOutcome {
                    iterations: 0,
                    residual: f64::NAN,
                    initial_residual: bnorm,
                    converged: false,
                };
            };
            use faer::linalg::solvers::Solve;
            x.copy_from_slice(b);
            let n = x.len();
            f.solve_in_place(faer::MatMut::from_column_major_slice_mut(x, n, 1));
            self.op.apply(x, &mut self.r);
            for (r, bb) in self.r.iter_mut().zip(b) {
                *r = bb - *r;
            }
            let res = dot(None, &self.r, &self.r).sqrt();
            return SolveOutcome {
                iterations: 1,
                residual: res,
                initial_residual: bnorm,
                converged: res.is_finite()
                    && res <= (control.relative_tolerance * bnorm).max(control.absolute_tolerance),
            };
        }
        self.pcg(team, b, x, control, bnorm)
    }

    fn precondition(&mut self, team: Option<&Team>) {
        match &mut self.mg {
            Some(mg) => mg.apply_in_place_on(team, &self.op, &mut self.r, &mut self.z),
            None => {
                for ((z, r), d) in self.z.iter_mut().zip(&self.r).zip(&self.inv_diag) {
                    *z = r * d;
                }
            }
        }
    }

    fn pcg(
        &mut self,
        team: Option<&Team>,
        b: &[f64],
        x: &mut [f64],
        control: &SolverControl,
        bnorm: f64,
    ) -> SolveOutcome {
        self.op.residual_on(team, x, b, &mut self.r);
        let r0 = dot(team, &self.r, &self.r).sqrt();
        let target = (control.relative_tolerance * bnorm).max(control.absolute_tolerance);
        let mut res = r0;
        if !res.is_finite() {
            return SolveOutcome {
                iterations: 0,
                residual: res,
                initial_residual: r0,
                converged: false,
            };
        }
        if res <= target {
            return SolveOutcome {
                iterations: 0,
                residual: res,
                initial_residual: r0,
                converged: true,
            };
        }
        self.precondition(team);
        let mut rz = dot(team, &self.r, &self.z);
        // The first direction is z itself.
        let mut beta = None;
        let mut it = 0;
        while it < control.max_iterations {
            it += 1;
            // p = z + β p, q = A p and p·q.
            let pq = direction_and_product(team, &self.op, &self.z, beta, &mut self.p, &mut self.q);
            if !(pq > 0.0 && pq.is_finite()) {
                break;
            }
            let alpha = rz / pq;
            res = update_and_norm(team, x, &mut self.r, &self.p, &self.q, alpha).sqrt();
            if res <= target || !res.is_finite() {
                break;
            }
            self.precondition(team);
            let rz_new = dot(team, &self.r, &self.z);
            beta = Some(rz_new / rz);
            rz = rz_new;
        }
        SolveOutcome {
            iterations: it,
            residual: res,
            initial_residual: r0,
            converged: res.is_finite() && res <= target,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{PressureSolver, SolverControl};

    /// A deterministic spread of values in [lo, lo + 1).
    fn spread(i: usize, salt: usize, lo: f64) -> f64 {
        lo + ((i * 2654435761 + salt * 40503) % 10007) as f64 / 10007.0
    }

    /// A 7-point operator on `dims` whose couplings differ in every
    /// direction and cell (each in [0.5, 1.5), none across the boundary),
    /// its diagonal their sum plus [0.1, 1.1): a coupling read from the
    /// wrong side changes the result.
    fn varied_operator(dims: [usize; 3]) -> Stencil {
        let [nx, ny, nz] = dims;
        let mut op = Stencil::zeros(dims);
        for c in 0..nx * ny * nz {
            let (i, j, k) = (c % nx, (c / nx) % ny, c / (nx * ny));
            op.cx[c] = if i + 1 < nx { spread(c, 1, 0.5) } else { 0.0 };
            op.cy[c] = if j + 1 < ny { spread(c, 2, 0.5) } else { 0.0 };
            op.cz[c] = if k + 1 < nz { spread(c, 3, 0.5) } else { 0.0 };
            op.diag[c] = spread(c, 4, 0.1);
        }
        op.add_couplings_to_diagonal();
        op
    }

    /// A sum may run inside another sum's parallel loop on the same thread
    /// (what rayon does when a waiting thread takes another job that also
    /// sums): the inner sum gets partials of its own and both results are
    /// those of the sums run apart, bit for bit, on one and on two threads.
    #[test]
    fn a_sum_inside_a_sum_on_the_same_thread_is_exact() {
        let n = PAR_MIN + 2 * CHUNK + 3;
        let a: Vec<f64> = (0..n).map(|i| ((i * 31) % 101) as f64 * 1e-2).collect();
        let b: Vec<f64> = (0..n)
            .map(|i| ((i * 17) % 89) as f64 * 2e-2 - 0.5)
            .collect();
        let inner = dot(None, &a, &b);
        let outer_alone = dot(None, &a, &a);
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let (outer, inners) = pool.install(|| {
                let inners = std::sync::Mutex::new(Vec::new());
                let outer = chunked_sum(None, n, |c| {
                    // One chunk sums a whole long vector: on one thread this
                    // runs inside the outer sum's loop, on its thread.
                    if c == 1 {
                        inners.lock().unwrap().push(dot(None, &a, &b));
                    }
                    let r = c * CHUNK..((c + 1) * CHUNK).min(n);
                    dot_chunk(&a[r.clone()], &a[r])
                });
                (outer, inners.into_inner().unwrap())
            });
            assert_eq!(outer.to_bits(), outer_alone.to_bits(), "{threads} threads");
            assert_eq!(inners.len(), 1);
            assert_eq!(inners[0].to_bits(), inner.to_bits(), "{threads} threads");
        }
    }

    /// A loop's write fused with its reductions gives the bits of the
    /// separate passes (`dot`, a fold of max |y|), below and above the length
    /// where the chunks run in parallel, on one and on two threads.
    #[test]
    fn fused_reductions_are_the_separate_passes_bit_for_bit() {
        // Lengths in the team's range have three to seven chunks: a sum
        // of their partials in any other grouping than chunk order shows.
        let teamed = [
            3 * CHUNK + 7,
            4 * CHUNK + 1000,
            5 * CHUNK + 13,
            7 * CHUNK + 99,
        ];
        for n in [1, 5, 2000, CHUNK, PAR_MIN + 3 * CHUNK + 5]
            .into_iter()
            .chain(teamed)
        {
            // b grows along the vector and changes sign from chunk to
            // chunk, so the chunks' partials differ in size and sign, and
            // their sum rounds differently in another order or grouping
            // (checked by hand for the halves' grouping and for the reverse
            // order at these lengths).
            let a: Vec<f64> = (0..n)
                .map(|i| ((i * 7919) % 1013) as f64 * 1e-3 - 0.4)
                .collect();
            let b: Vec<f64> = (0..n)
                .map(|i| {
                    let sign = if (i / CHUNK).is_multiple_of(2) {
                        1.0
                    } else {
                        -1.3
                    };
                    (((i * 104729) % 997) as f64 * 3e-3 - 1.1) * (1.0 + i as f64 * 1e-3) * sign
                })
                .collect();
            // Separate passes: y = a − 0.3 b, then y·b and max |y|.
            let y: Vec<f64> = a.iter().zip(&b).map(|(a, b)| a - 0.3 * b).collect();
            let want_dot = dot(None, &y, &b);
            let want_max = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            // One and two threads, and two on a team (which splits the
            // lengths from TEAM_MIN to PAR_MIN).
            for (threads, teamed) in [(1, false), (2, false), (2, true)] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let (mut x, mut partials) = (a.clone(), Vec::new());
                let mut fused = |team: Option<&Team>| {
                    reduce_chunks_mut(
                        team,
                        [&mut x],
                        &mut partials,
                        [Reduce::Sum, Reduce::Max],
                        |o, [xc]| {
                            let mut m = 0.0f64;
                            for (t, v) in xc.iter_mut().enumerate() {
                                *v -= 0.3 * b[o + t];
                                m = m.max(v.abs());
                            }
                            [dot_chunk(xc, &b[o..o + xc.len()]), m]
                        },
                    )
                };
                let [got_dot, got_max] = pool.install(|| match teamed {
                    true => with_team(|team| fused(Some(team))),
                    false => fused(None),
                });
                assert_eq!(x, y, "n {n}");
                assert_eq!(
                    got_dot.to_bits(),
                    want_dot.to_bits(),
                    "n {n}, {threads} threads"
                );
                assert_eq!(
                    got_max.to_bits(),
                    want_max.to_bits(),
                    "n {n}, {threads} threads"
                );
            }
        }
    }

    /// A red–black half-sweep pair equals the textbook update, cell by
    /// cell, on an operator whose couplings differ in every direction (so
    /// that a coupling read from the wrong side shows): from a guess and
    /// from zero, red first and black first, on one thread (the fused
    /// pass over the planes) and on two (the colours' planes in parallel,
    /// on a grid long enough for it).
    #[test]
    fn gauss_seidel_pair_is_the_textbook_sweep() {
        // (cells, threads, on a team): the team's halves, with their
        // planes at the split, on an even and an odd plane count and on
        // three planes (one plane below the split).
        for (dims, threads, on_team) in [
            ([7, 6, 5], 1, false),
            ([33, 34, 30], 1, false),
            ([33, 34, 30], 2, false),
            ([15, 12, 9], 2, true),
            ([14, 9, 8], 2, true),
            ([20, 17, 3], 2, true),
        ] {
            let [nx, ny, nz] = dims;
            let n = nx * ny * nz;
            // The couplings of the shared operator, its diagonal summed here
            // from the textbook neighbour list below.
            let mut op = varied_operator(dims);
            // Neighbours of cell c with their couplings.
            let neighbours = |c: usize| {
                let (i, j, k) = (c % nx, (c / nx) % ny, c / (nx * ny));
                let (sy, sz) = (nx, nx * ny);
                let mut v = Vec::new();
                if i + 1 < nx {
                    v.push((c + 1, op.cx[c]));
                }
                if i > 0 {
                    v.push((c - 1, op.cx[c - 1]));
                }
                if j + 1 < ny {
                    v.push((c + sy, op.cy[c]));
                }
                if j > 0 {
                    v.push((c - sy, op.cy[c - sy]));
                }
                if k + 1 < nz {
                    v.push((c + sz, op.cz[c]));
                }
                if k > 0 {
                    v.push((c - sz, op.cz[c - sz]));
                }
                v
            };
            let diag: Vec<f64> = (0..n)
                .map(|c| neighbours(c).iter().map(|(_, k)| k).sum::<f64>() + spread(c, 4, 0.1))
                .collect();
            op.diag.copy_from_slice(&diag);
            let inv_diag: Vec<f64> = diag.iter().map(|d| 1.0 / d).collect();
            let b: Vec<f64> = (0..n).map(|c| spread(c, 5, -0.5)).collect();
            let guess: Vec<f64> = (0..n).map(|c| spread(c, 6, -0.5)).collect();
            let half_sweep = |x: &mut Vec<f64>, colour: usize| {
                for c in 0..n {
                    let (i, j, k) = (c % nx, (c / nx) % ny, c / (nx * ny));
                    if (i + j + k) % 2 == colour {
                        let pull: f64 = neighbours(c).iter().map(|&(m, k)| k * x[m]).sum();
                        x[c] = (b[c] + pull) * inv_diag[c];
                    }
                }
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            for (first, from_zero) in [(0, false), (1, false), (0, true)] {
                let start = if from_zero {
                    vec![0.0; n]
                } else {
                    guess.clone()
                };
                let mut want = start.clone();
                half_sweep(&mut want, first);
                half_sweep(&mut want, 1 - first);
                let mut got = start.clone();
                pool.install(|| {
                    if on_team {
                        with_team(|team| {
                            assert!(team_for(Some(team), n).is_some(), "{dims:?}: a team pass");
                            op.gauss_seidel_pair(
                                Some(team),
                                &b,
                                &inv_diag,
                                &mut got,
                                first,
                                from_zero,
                            )
                        })
                    } else {
                        op.gauss_seidel_pair(None, &b, &inv_diag, &mut got, first, from_zero)
                    }
                });
                if on_team {
                    // The one-thread pass's bits.
                    let mut alone = start;
                    op.gauss_seidel_pair(None, &b, &inv_diag, &mut alone, first, from_zero);
                    assert!(
                        got.iter().zip(&alone).all(|(g, a)| g.to_bits() == a.to_bits()),
                        "{dims:?} on a team, first {first}, from zero {from_zero}: not the one-thread bits"
                    );
                }
                let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                for c in 0..n {
                    assert!(
                        (got[c] - want[c]).abs() <= 1e-12 * scale,
                        "{dims:?} on {threads} threads, first {first}, from zero {from_zero}: \
                         cell {c} {} against {}",
                        got[c],
                        want[c]
                    );
                }
            }
        }
    }

    /// The fused restriction of the residual gives the bits of the residual
    /// followed by the agglomerate sum, for full and semi-coarsening, odd and
    /// even counts, rows on the stack and rows too long for it, on one and
    /// two threads (the last grid is long enough for its planes to run in
    /// parallel); and both are the plain sums of b − A x over each
    /// agglomerate.
    #[test]
    fn restricted_residual_is_the_residual_then_the_sum() {
        let cases = [
            ([7, 6, 5], [1, 1, 1], 1),
            ([8, 5, 6], [0, 1, 1], 1),
            ([STACK_ROW + 3, 3, 4], [1, 0, 1], 1),
            ([SHORT_ROW, 3, 4], [1, 1, 0], 1),
            ([SHORT_ROW + 7, 4, 3], [1, 1, 1], 1),
            ([33, 34, 30], [1, 1, 1], 2),
        ];
        for (dims, shift, threads) in cases {
            let [nx, ny, nz] = dims;
            let n = nx * ny * nz;
            let op = varied_operator(dims);
            let x: Vec<f64> = (0..n).map(|c| spread(c, 5, -0.5)).collect();
            let b: Vec<f64> = (0..n).map(|c| spread(c, 6, -0.5)).collect();
            let cd: [usize; 3] = std::array::from_fn(|a| dims[a].div_ceil(1 << shift[a]));
            let nc = cd.iter().product::<usize>();
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let (mut r, mut want) = (vec![0.0; n], vec![0.0; nc]);
            pool.install(|| {
                op.residual(&x, &b, &mut r);
                aggregate_sum(None, dims, &r, shift, cd, &mut want);
            });
            let (mut scratch, mut got) = (vec![0.0; n], vec![f64::NAN; nc]);
            pool.install(|| {
                restrict_residual(None, &op, &x, &b, &mut scratch, shift, cd, &mut got)
            });
            for c in 0..nc {
                assert_eq!(
                    got[c].to_bits(),
                    want[c].to_bits(),
                    "{dims:?} shift {shift:?} on {threads} threads: coarse cell {c}"
                );
            }
            // The plain sums, cell by cell.
            let mut ax = vec![0.0; n];
            op.apply(&x, &mut ax);
            let mut plain = vec![0.0; nc];
            for c in 0..n {
                let (i, j, k) = (c % nx, (c / nx) % ny, c / (nx * ny));
                let coarse = (i >> shift[0]) + cd[0] * ((j >> shift[1]) + cd[1] * (k >> shift[2]));
                plain[coarse] += b[c] - ax[c];
            }
            for c in 0..nc {
                assert!(
                    (got[c] - plain[c]).abs() <= 1e-12 * (1.0 + plain[c].abs()),
                    "{dims:?} shift {shift:?}: coarse cell {c} {} against {}",
                    got[c],
                    plain[c]
                );
            }
        }
    }

    /// The fused conjugate-gradient direction and product gives the bits of
    /// the three passes (p = z + β p, q = A p, the chunked p·q), for the first
    /// direction and a later one, below and above the length where the
    /// chunks run in parallel (chunks that end inside a plane included), on
    /// one thread (the fused pass) and two.
    #[test]
    fn direction_and_product_is_the_three_passes_bit_for_bit() {
        for dims in [[7, 6, 5], [33, 34, 30]] {
            let [nx, ny, nz] = dims;
            let n = nx * ny * nz;
            let op = varied_operator(dims);
            let z: Vec<f64> = (0..n).map(|c| spread(c, 5, -0.5)).collect();
            let old_p: Vec<f64> = (0..n).map(|c| spread(c, 6, -0.5)).collect();
            for beta in [None, Some(0.37)] {
                let mut want_p = old_p.clone();
                for (p, z) in want_p.iter_mut().zip(&z) {
                    *p = match beta {
                        Some(beta) => z + beta * *p,
                        None => *z,
                    };
                }
                let mut want_q = vec![0.0; n];
                op.apply(&want_p, &mut want_q);
                let want_pq = dot(None, &want_p, &want_q);
                for threads in [1, 2] {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .build()
                        .unwrap();
                    let (mut p, mut q) = (old_p.clone(), vec![f64::NAN; n]);
                    let pq =
                        pool.install(|| direction_and_product(None, &op, &z, beta, &mut p, &mut q));
                    let what = format!("{dims:?}, β {beta:?}, {threads} threads");
                    assert_eq!(pq.to_bits(), want_pq.to_bits(), "{what}: p·q");
                    for c in 0..n {
                        assert_eq!(p[c].to_bits(), want_p[c].to_bits(), "{what}: p[{c}]");
                        assert_eq!(q[c].to_bits(), want_q[c].to_bits(), "{what}: q[{c}]");
                    }
                }
            }
        }
    }

    /// A pinned 7-point operator with cell sizes `h` and a factor-3 jump.
    fn operator(sys: &mut PressureSystem, h: [f64; 3]) {
        let op = &mut sys.op;
        let [nx, ny, nz] = op.dims;
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let c = i + nx * (j + ny * k);
                    let s = if k >= nz / 2 { 3.0 } else { 1.0 };
                    op.cx[c] = if i + 1 < nx {
                        s * h[1] * h[2] / h[0]
                    } else {
                        0.0
                    };
                    op.cy[c] = if j + 1 < ny {
                        s * h[0] * h[2] / h[1]
                    } else {
                        0.0
                    };
                    op.cz[c] = if k + 1 < nz {
                        s * h[0] * h[1] / h[2]
                    } else {
                        0.0
                    };
                }
            }
        }
        // No boundary terms but the tie below: diag from zero.
        op.diag.fill(0.0);
        op.add_couplings_to_diagonal();
        op.diag[0] *= 2.0;
    }

    fn rhs(n: usize) -> Vec<f64> {
        let mut b: Vec<f64> = (0..n).map(|c| ((c as f64) * 0.37).sin()).collect();
        let mean = b.iter().sum::<f64>() / n as f64;
        b.iter_mut().for_each(|v| *v -= mean);
        b
    }

    const CONTROL: SolverControl = SolverControl {
        relative_tolerance: 1e-8,
        absolute_tolerance: 0.0,
        max_iterations: 500,
    };

    /// The V-cycle on lent vectors is the V-cycle on copies, bit for bit,
    /// and leaves the right-hand side as it was.
    #[test]
    fn multigrid_in_place_is_the_copying_cycle() {
        let dims = [12, 10, 9];
        let mut sys = PressureSystem::new(dims, PressureSolver::MultigridCg).unwrap();
        operator(&mut sys, [0.01; 3]);
        assert!(sys.prepare());
        let b = rhs(sys.op.len());
        let op = sys.op.clone();
        let mg = sys.mg.as_mut().unwrap();
        let mut copied = vec![0.0; b.len()];
        mg.apply(&op, &b, &mut copied);
        let mut lent_b = b.clone();
        let mut lent_z = vec![f64::NAN; b.len()];
        mg.apply_in_place(&op, &mut lent_b, &mut lent_z);
        assert_eq!(lent_b, b);
        assert_eq!(lent_z, copied);
        assert!(copied.iter().any(|&v| v != 0.0));
    }

    #[test]
    fn stretched_cells_semi_coarsen_and_converge_fast() {
        let dims = [24, 24, 14];
        let mut sys = PressureSystem::new(dims, PressureSolver::MultigridCg).unwrap();
        operator(&mut sys, [0.1 / 24.0, 0.1 / 24.0, 0.2 / 14.0]);
        assert!(sys.prepare());
        let dims_of = sys.mg.as_ref().unwrap().level_dims();
        assert_eq!(dims_of[1], [12, 12, 14], "x-y semi-coarsening first");
        let b = rhs(sys.op.len());
        let mut x = vec![0.0; b.len()];
        let out = sys.solve(&b, &mut x, &CONTROL);
        assert!(out.converged && out.iterations <= 15, "{out:?}");
        // Same answer as Jacobi-CG to the tolerance.
        let mut jac = PressureSystem::new(dims, PressureSolver::JacobiCg).unwrap();
        operator(&mut jac, [0.1 / 24.0, 0.1 / 24.0, 0.2 / 14.0]);
        assert!(jac.prepare());
        let mut xj = vec![0.0; b.len()];
        let strict = SolverControl {
            relative_tolerance: 1e-11,
            max_iterations: 5000,
            ..CONTROL
        };
        assert!(jac.solve(&b, &mut xj, &strict).converged);
        let scale = xj.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = x
            .iter()
            .zip(&xj)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(err <= 1e-5 * scale, "err {err} scale {scale}");
    }

    /// The same bits on any thread count: on rayon's parallel passes (a
    /// grid of at least `PAR_MIN` cells) and on a two-thread team (problem
    /// C's and the bubbling bed's grids, below it).
    #[test]
    fn multigrid_cg_is_independent_of_the_thread_count() {
        let large = [40, 40, 24];
        assert!(large.iter().product::<usize>() >= PAR_MIN);
        for (dims, many) in [(large, 3), ([15, 15, 40], 2), ([24, 24, 14], 3)] {
            let n: usize = dims.iter().product();
            assert!(n >= PAR_MIN || (TEAM_SOLVE_MIN..PAR_MIN).contains(&n));
            let (i1, x1) = solve_on_threads(dims, 1);
            let (im, xm) = solve_on_threads(dims, many);
            assert_eq!(i1, im, "{dims:?}");
            assert!(
                x1.iter().zip(&xm).all(|(a, b)| a.to_bits() == b.to_bits()),
                "{dims:?}"
            );
        }
    }

    /// Iterations and solution of the multigrid CG solve of [`operator`]
    /// and [`rhs`] on `dims` cells, on a pool of `threads`.
    fn solve_on_threads(dims: [usize; 3], threads: usize) -> (usize, Vec<f64>) {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sys = PressureSystem::new(dims, PressureSolver::MultigridCg).unwrap();
            operator(&mut sys, [2.5e-3; 3]);
            assert!(sys.prepare());
            let b = rhs(sys.op.len());
            let mut x = vec![0.0; b.len()];
            let out = sys.solve(&b, &mut x, &CONTROL);
            assert!(out.converged, "{out:?}");
            (out.iterations, x)
        })
    }
}
