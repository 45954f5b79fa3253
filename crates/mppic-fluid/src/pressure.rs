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

use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, SymbolicSparseColMat};

use crate::{PressureSolver, SolverControl};

/// Cells per chunk of every reduction: partial sums are taken over fixed
/// chunks and added in chunk order, so a result does not depend on how the
/// work is split between threads.
const CHUNK: usize = 4096;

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

    /// `y = A x`.
    pub fn apply(&self, x: &[f64], y: &mut [f64]) {
        let [nx, ny, nz] = self.dims;
        let sy = nx;
        let sz = nx * ny;
        for k in 0..nz {
            for j in 0..ny {
                let row = sy * j + sz * k;
                for i in 0..nx {
                    let c = row + i;
                    let mut v = self.diag[c] * x[c];
                    if i + 1 < nx {
                        v -= self.cx[c] * x[c + 1];
                    }
                    if i > 0 {
                        v -= self.cx[c - 1] * x[c - 1];
                    }
                    if j + 1 < ny {
                        v -= self.cy[c] * x[c + sy];
                    }
                    if j > 0 {
                        v -= self.cy[c - sy] * x[c - sy];
                    }
                    if k + 1 < nz {
                        v -= self.cz[c] * x[c + sz];
                    }
                    if k > 0 {
                        v -= self.cz[c - sz] * x[c - sz];
                    }
                    y[c] = v;
                }
            }
        }
    }

    /// One Gauss–Seidel half sweep over the cells of one colour
    /// (`(i + j + k) % 2 == colour`): red–black ordering, so the result does
    /// not depend on the order inside the colour.
    fn gauss_seidel_colour(&self, b: &[f64], x: &mut [f64], colour: usize) {
        let [nx, ny, nz] = self.dims;
        let sy = nx;
        let sz = nx * ny;
        for k in 0..nz {
            for j in 0..ny {
                let row = sy * j + sz * k;
                let start = (colour + j + k) % 2;
                let mut i = start;
                while i < nx {
                    let c = row + i;
                    let mut v = b[c];
                    if i + 1 < nx {
                        v += self.cx[c] * x[c + 1];
                    }
                    if i > 0 {
                        v += self.cx[c - 1] * x[c - 1];
                    }
                    if j + 1 < ny {
                        v += self.cy[c] * x[c + sy];
                    }
                    if j > 0 {
                        v += self.cy[c - sy] * x[c - sy];
                    }
                    if k + 1 < nz {
                        v += self.cz[c] * x[c + sz];
                    }
                    if k > 0 {
                        v += self.cz[c - sz] * x[c - sz];
                    }
                    x[c] = v / self.diag[c];
                    i += 2;
                }
            }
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

/// Deterministic dot product: fixed chunks, summed in order.
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut total = 0.0;
    for (ca, cb) in a.chunks(CHUNK).zip(b.chunks(CHUNK)) {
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
        total += (s[0] + s[1]) + (s[2] + s[3]) + tail;
    }
    total
}

/// One level of the multigrid hierarchy.
#[derive(Debug, Clone)]
struct Level {
    op: Stencil,
    x: Vec<f64>,
    b: Vec<f64>,
    r: Vec<f64>,
}

/// Geometric multigrid V-cycle on cell agglomerates.
///
/// Coarsening merges 2 × 2 × 2 cells (the last agglomerate along an odd
/// axis holds one layer; an axis of one cell stays one cell). The coarse
/// operator is the Galerkin product Pᵀ A P with piecewise-constant P — the
/// sums of the fine face couplings across each coarse face and of the fine
/// boundary terms — scaled by `coarse_scale` (½ matches re-discretisation
/// on the coarse grid: the agglomerated operator is twice too stiff). The
/// smoother is red–black Gauss–Seidel (pre: red, black; post: black, red),
/// so the cycle is a symmetric positive definite preconditioner and its
/// result is independent of the order inside a colour. The coarsest level
/// (≤ `COARSEST` cells) is solved by a dense Cholesky factorisation.
#[derive(Debug, Clone)]
pub struct Multigrid {
    levels: Vec<Level>,
    coarse_factor: Vec<f64>,
    coarse_ok: bool,
    /// Gauss–Seidel (red + black) sweeps before and after the coarse
    /// correction.
    pub sweeps: usize,
    /// Factor applied to each Galerkin coarse operator.
    pub coarse_scale: f64,
}

const COARSEST: usize = 64;

fn coarse_dims(d: [usize; 3]) -> [usize; 3] {
    d.map(|n| n.div_ceil(2))
}

impl Multigrid {
    /// A hierarchy for operators on `dims` cells (allocates all levels).
    pub fn new(dims: [usize; 3]) -> Self {
        let mut levels = Vec::new();
        let mut d = dims;
        loop {
            let n = d[0] * d[1] * d[2];
            levels.push(Level {
                op: Stencil::zeros(d),
                x: vec![0.0; n],
                b: vec![0.0; n],
                r: vec![0.0; n],
            });
            let c = coarse_dims(d);
            if n <= COARSEST || c == d {
                break;
            }
            d = c;
        }
        let nc = levels.last().map_or(0, |l| l.op.len());
        Self {
            levels,
            coarse_factor: vec![0.0; nc * nc],
            coarse_ok: false,
            sweeps: 1,
            coarse_scale: 0.5,
        }
    }

    /// Number of levels, finest included.
    pub fn depth(&self) -> usize {
        self.levels.len()
    }

    /// Build the coarse operators from the fine one (no allocation).
    pub fn setup(&mut self, fine: &Stencil) {
        let l0 = &mut self.levels[0].op;
        l0.cx.copy_from_slice(&fine.cx);
        l0.cy.copy_from_slice(&fine.cy);
        l0.cz.copy_from_slice(&fine.cz);
        l0.diag.copy_from_slice(&fine.diag);
        for l in 1..self.levels.len() {
            let (head, tail) = self.levels.split_at_mut(l);
            restrict_operator(&head[l - 1].op, &mut tail[0].op, self.coarse_scale);
        }
        // Dense Cholesky of the coarsest operator.
        let op = &self.levels.last().expect("at least one level").op;
        let n = op.len();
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

    /// z = M⁻¹ r: one V-cycle from a zero guess.
    pub fn apply(&mut self, r: &[f64], z: &mut [f64]) {
        self.levels[0].b.copy_from_slice(r);
        self.cycle(0);
        z.copy_from_slice(&self.levels[0].x);
    }

    fn cycle(&mut self, l: usize) {
        let last = self.levels.len() - 1;
        if l == last {
            let lv = &mut self.levels[l];
            lv.x.copy_from_slice(&lv.b);
            dense_solve(&self.coarse_factor, lv.op.len(), &mut lv.x);
            return;
        }
        {
            let lv = &mut self.levels[l];
            lv.x.fill(0.0);
            for _ in 0..self.sweeps {
                lv.op.gauss_seidel_colour(&lv.b, &mut lv.x, 0);
                lv.op.gauss_seidel_colour(&lv.b, &mut lv.x, 1);
            }
            lv.op.apply(&lv.x, &mut lv.r);
            for (r, b) in lv.r.iter_mut().zip(&lv.b) {
                *r = b - *r;
            }
        }
        {
            let (head, tail) = self.levels.split_at_mut(l + 1);
            let fine = &head[l];
            let coarse = &mut tail[0];
            coarse.b.fill(0.0);
            aggregate_sum(fine.op.dims, &fine.r, coarse.op.dims, &mut coarse.b);
        }
        self.cycle(l + 1);
        {
            let (head, tail) = self.levels.split_at_mut(l + 1);
            let fine = &mut head[l];
            let coarse = &tail[0];
            prolong_add(fine.op.dims, &mut fine.x, coarse.op.dims, &coarse.x);
            for _ in 0..self.sweeps {
                fine.op.gauss_seidel_colour(&fine.b, &mut fine.x, 1);
                fine.op.gauss_seidel_colour(&fine.b, &mut fine.x, 0);
            }
        }
    }
}

fn restrict_operator(fine: &Stencil, coarse: &mut Stencil, scale: f64) {
    let [nx, ny, nz] = fine.dims;
    let cd = coarse.dims;
    coarse.cx.fill(0.0);
    coarse.cy.fill(0.0);
    coarse.cz.fill(0.0);
    coarse.diag.fill(0.0);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let c = i + nx * (j + ny * k);
                let (ci, cj, ck) = (i / 2, j / 2, k / 2);
                let cc = ci + cd[0] * (cj + cd[1] * ck);
                // Boundary part of the diagonal: diag minus all couplings.
                let mut coupling = 0.0;
                if i + 1 < nx {
                    coupling += fine.cx[c];
                    if i.div_ceil(2) != ci {
                        coarse.cx[cc] += fine.cx[c];
                    }
                }
                if i > 0 {
                    coupling += fine.cx[c - 1];
                }
                if j + 1 < ny {
                    coupling += fine.cy[c];
                    if j.div_ceil(2) != cj {
                        coarse.cy[cc] += fine.cy[c];
                    }
                }
                if j > 0 {
                    coupling += fine.cy[c - nx];
                }
                if k + 1 < nz {
                    coupling += fine.cz[c];
                    if k.div_ceil(2) != ck {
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
    // diag so far holds the boundary terms; add the coarse couplings.
    let [cx, cy, cz] = cd;
    for k in 0..cz {
        for j in 0..cy {
            for i in 0..cx {
                let c = i + cx * (j + cy * k);
                let mut s = coarse.cx[c] + coarse.cy[c] + coarse.cz[c];
                if i > 0 {
                    s += coarse.cx[c - 1];
                }
                if j > 0 {
                    s += coarse.cy[c - cx];
                }
                if k > 0 {
                    s += coarse.cz[c - cx * cy];
                }
                coarse.diag[c] += s;
            }
        }
    }
    for v in coarse
        .cx
        .iter_mut()
        .chain(coarse.cy.iter_mut())
        .chain(coarse.cz.iter_mut())
        .chain(coarse.diag.iter_mut())
    {
        *v *= scale;
    }
}

fn aggregate_sum(fd: [usize; 3], fine: &[f64], cd: [usize; 3], coarse: &mut [f64]) {
    let [nx, ny, nz] = fd;
    for k in 0..nz {
        for j in 0..ny {
            let crow = cd[0] * (j / 2 + cd[1] * (k / 2));
            let frow = nx * (j + ny * k);
            for i in 0..nx {
                coarse[crow + i / 2] += fine[frow + i];
            }
        }
    }
}

fn prolong_add(fd: [usize; 3], fine: &mut [f64], cd: [usize; 3], coarse: &[f64]) {
    let [nx, ny, nz] = fd;
    for k in 0..nz {
        for j in 0..ny {
            let crow = cd[0] * (j / 2 + cd[1] * (k / 2));
            let frow = nx * (j + ny * k);
            for i in 0..nx {
                fine[frow + i] += coarse[crow + i / 2];
            }
        }
    }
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
            inv_diag: vec![0.0; n],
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

    /// Refresh the preconditioner or factorisation after `op` changed.
    /// Returns false when the operator is not positive definite.
    pub fn prepare(&mut self) -> bool {
        let mut ok = true;
        for (inv, &d) in self.inv_diag.iter_mut().zip(&self.op.diag) {
            if d > 0.0 && d.is_finite() {
                *inv = 1.0 / d;
            } else {
                *inv = 0.0;
                ok = false;
            }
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
    pub fn solve(&mut self, b: &[f64], x: &mut [f64], control: &SolverControl) -> SolveOutcome {
        let bnorm = dot(b, b).sqrt();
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
            let res = dot(&self.r, &self.r).sqrt();
            return SolveOutcome {
                iterations: 1,
                residual: res,
                initial_residual: bnorm,
                converged: res.is_finite()
                    && res <= (control.relative_tolerance * bnorm).max(control.absolute_tolerance),
            };
        }
        self.pcg(b, x, control, bnorm)
    }

    fn precondition(&mut self) {
        match &mut self.mg {
            Some(mg) => mg.apply(&self.r, &mut self.z),
            None => {
                for ((z, r), d) in self.z.iter_mut().zip(&self.r).zip(&self.inv_diag) {
                    *z = r * d;
                }
            }
        }
    }

    fn pcg(
        &mut self,
        b: &[f64],
        x: &mut [f64],
        control: &SolverControl,
        bnorm: f64,
    ) -> SolveOutcome {
        self.op.apply(x, &mut self.r);
        for (r, bb) in self.r.iter_mut().zip(b) {
            *r = bb - *r;
        }
        let r0 = dot(&self.r, &self.r).sqrt();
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
        self.precondition();
        self.p.copy_from_slice(&self.z);
        let mut rz = dot(&self.r, &self.z);
        let mut it = 0;
        while it < control.max_iterations {
            it += 1;
            self.op.apply(&self.p, &mut self.q);
            let pq = dot(&self.p, &self.q);
            if !(pq > 0.0 && pq.is_finite()) {
                break;
            }
            let alpha = rz / pq;
            for ((xi, pi), (ri, qi)) in x
                .iter_mut()
                .zip(&self.p)
                .zip(self.r.iter_mut().zip(&self.q))
            {
                *xi += alpha * pi;
                *ri -= alpha * qi;
            }
            res = dot(&self.r, &self.r).sqrt();
            if res <= target || !res.is_finite() {
                break;
            }
            self.precondition();
            let rz_new = dot(&self.r, &self.z);
            let beta = rz_new / rz;
            rz = rz_new;
            for (pi, zi) in self.p.iter_mut().zip(&self.z) {
                *pi = zi + beta * *pi;
            }
        }
        SolveOutcome {
            iterations: it,
            residual: res,
            initial_residual: r0,
            converged: res.is_finite() && res <= target,
        }
    }
}
