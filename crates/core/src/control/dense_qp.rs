//! A steady-state QP on a dense gain matrix, on clarabel: the same objective and constraints as
//! the IMC's banded QP ([`super::qp`]) for responses that are not the Gaussian of Eq. 4.2 — the
//! plant's measured response (the optimum on the first-principles line) and the observer's
//! steady-state gain C(I − A)⁻¹B (Eq. 5.39).
//!
//! `min ½‖W^½ (G u + c)‖² + ½ρ‖u − u_ref‖²` subject to `(1/Nₐ) Σ_auto u = mean`, `lo ≤ u ≤ hi`
//! and optionally `|u(i−1) − 2u(i) + u(i+1)| ≤ b`; with G (M × N) dense, P = GᵀWG + ρI is
//! dense (N × N), which a QP of a few hundred zones solves in milliseconds. P is refilled only
//! when the lane weights change. Held zones and relaxed bending rows are treated as in
//! [`super::qp`], so the sparsity pattern never changes.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

use super::ZoneState;
use super::qp::{QpBuildError, RELAXED_PCT, RHO, SolverFailure};

/// Per-solve data, all in %.
pub(crate) struct DenseQpData<'a> {
    /// Lane weights w (M).
    pub weights: &'a [f64],
    /// The constant part c of the residual G u + c (M).
    pub offset: &'a [f64],
    /// Lower / upper bound per zone (N).
    pub lo: &'a [f64],
    pub hi: &'a [f64],
    /// Reference for the ρ pull (N).
    pub u_ref: &'a [f64],
    /// Mean of the automatic zones.
    pub mean: f64,
}

pub(crate) struct DenseQp {
    solver: DefaultSolver<f64>,
    gain: DMatrix<f64>,
    bending: Option<f64>,
    /// Weights P was last filled for; NaN before the first solve.
    p_weights: Vec<f64>,
    p_nz: Vec<f64>,
    /// Scratch for refilling P without allocating: W G (M × N) and GᵀWG (N × N).
    wg: DMatrix<f64>,
    p_full: DMatrix<f64>,
    wc: DVector<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    mean_idx: Vec<usize>,
    mean_val: Vec<f64>,
}

/// Rows of A: the mean, then the box, then the bending rows.
const ROW_BOX: usize = 1;

impl DenseQp {
    pub fn new(
        gain: DMatrix<f64>,
        bending: Option<f64>,
        max_iter: u32,
        time_limit_s: f64,
    ) -> Result<Self, QpBuildError> {
        let (m, n) = gain.shape();
        if n == 0 || m == 0 || gain.iter().any(|v| !v.is_finite()) {
            return Err(QpBuildError(format!(
                "the gain matrix ({m} × {n}) must be non-empty and finite"
            )));
        }
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(max_iter)
            .time_limit(time_limit_s)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .build()
            .map_err(|e| QpBuildError(format!("settings: {e}")))?;
        let n_bend = if bending.is_some() {
            n.saturating_sub(2)
        } else {
            0
        };
        let row_bend = ROW_BOX + 2 * n;
        let rows = row_bend + 2 * n_bend;
        let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
        let mut mean_idx = Vec::with_capacity(n);
        for j in 0..n {
            rowval.push(0);
            nzval.push(1.0 / n as f64);
            mean_idx.push(nzval.len() - 1);
            rowval.extend([ROW_BOX + 2 * j, ROW_BOX + 2 * j + 1]);
            nzval.extend([1.0, -1.0]);
            if n_bend > 0 {
                for i in j.saturating_sub(1).max(1)..=(j + 1).min(n - 2) {
                    let coef = if i == j { -2.0 } else { 1.0 };
                    rowval.extend([row_bend + 2 * (i - 1), row_bend + 2 * (i - 1) + 1]);
                    nzval.extend([coef, -coef]);
                }
            }
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(rows, n, colptr, rowval, nzval);
        // P's full upper triangle, column by column.
        let (mut pcol, mut prow) = (vec![0usize], Vec::new());
        for j in 0..n {
            prow.extend(0..=j);
            pcol.push(prow.len());
        }
        let mut me_p = vec![0.0; prow.len()];
        let (mut wg, mut p_full) = (DMatrix::zeros(m, n), DMatrix::zeros(n, n));
        fill_p(&gain, &vec![1.0; m], &mut wg, &mut p_full, &mut me_p);
        let p = CscMatrix::new(n, n, pcol, prow, me_p.clone());
        a.check_format()
            .map_err(|e| QpBuildError(format!("A: {e}")))?;
        p.check_format()
            .map_err(|e| QpBuildError(format!("P: {e}")))?;
        let mut b = vec![0.0; rows];
        b[0] = 50.0;
        for j in 0..n {
            b[ROW_BOX + 2 * j] = 100.0;
        }
        for v in &mut b[row_bend..] {
            *v = RELAXED_PCT;
        }
        let cones = [
            SupportedConeT::ZeroConeT(ROW_BOX),
            SupportedConeT::NonnegativeConeT(rows - ROW_BOX),
        ];
        let q = vec![0.0; n];
        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|e| QpBuildError(format!("solver: {e}")))?;
        Ok(Self {
            solver,
            gain,
            bending,
            p_weights: vec![f64::NAN; m],
            p_nz: me_p,
            wg,
            p_full,
            wc: DVector::zeros(m),
            q,
            b,
            mean_idx,
            mean_val: vec![1.0 / n as f64; n],
        })
    }

    pub fn zones(&self) -> usize {
        self.gain.ncols()
    }

    /// The mean row (1/Nₐ on automatic zones) and the bending rows for new zone roles.
    pub fn set_roles(&mut self, roles: &[ZoneState]) -> Result<(), SolverFailure> {
        let n = self.zones();
        let n_auto = roles.iter().filter(|r| !r.is_held()).count().max(1) as f64;
        for (v, r) in self.mean_val.iter_mut().zip(roles) {
            *v = if r.is_held() { 0.0 } else { 1.0 / n_auto };
        }
        let update = core::iter::zip(self.mean_idx.iter(), self.mean_val.iter());
        self.solver
            .update_A(&update)
            .map_err(|_| SolverFailure::DataUpdate)?;
        if let Some(limit) = self.bending {
            let row_bend = ROW_BOX + 2 * n;
            for i in 1..n.saturating_sub(1) {
                let active = roles[i - 1..=i + 1].iter().any(|r| !r.is_held());
                let rhs = if active { limit } else { RELAXED_PCT };
                self.b[row_bend + 2 * (i - 1)] = rhs;
                self.b[row_bend + 2 * (i - 1) + 1] = rhs;
            }
        }
        Ok(())
    }

    /// Solves for the given data; on success returns u (N).
    pub fn solve(&mut self, d: &DenseQpData) -> Result<&[f64], SolverFailure> {
        let n = self.zones();
        let s = &mut self.solver;
        if self.p_weights.as_slice() != d.weights {
            fill_p(
                &self.gain,
                d.weights,
                &mut self.wg,
                &mut self.p_full,
                &mut self.p_nz,
            );
            self.p_weights.copy_from_slice(d.weights);
            s.update_P(&self.p_nz)
                .map_err(|_| SolverFailure::DataUpdate)?;
        }
        // q = GᵀW c − ρ u_ref
        for (l, v) in self.wc.iter_mut().enumerate() {
            *v = d.weights[l] * d.offset[l];
        }
        for (j, q) in self.q.iter_mut().enumerate() {
            *q = self.gain.column(j).dot(&self.wc) - RHO * d.u_ref[j];
        }
        self.b[0] = d.mean;
        for j in 0..n {
            self.b[ROW_BOX + 2 * j] = d.hi[j];
            self.b[ROW_BOX + 2 * j + 1] = -d.lo[j];
        }
        s.update_q(&self.q).map_err(|_| SolverFailure::DataUpdate)?;
        s.update_b(&self.b).map_err(|_| SolverFailure::DataUpdate)?;
        s.solve();
        match s.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            SolverStatus::PrimalInfeasible
            | SolverStatus::DualInfeasible
            | SolverStatus::AlmostPrimalInfeasible
            | SolverStatus::AlmostDualInfeasible => return Err(SolverFailure::Infeasible),
            SolverStatus::MaxIterations => return Err(SolverFailure::MaxIterations),
            SolverStatus::MaxTime => return Err(SolverFailure::TimeLimit),
            _ => return Err(SolverFailure::Numerical),
        }
        let u = &s.solution.x[..n];
        if u.iter().any(|v| !v.is_finite()) {
            return Err(SolverFailure::NonFinite);
        }
        Ok(u)
    }
}

/// P = GᵀWG + ρI, its upper triangle by columns, through the scratch `wg` (M × N) and `p`
/// (N × N): no allocation.
fn fill_p(
    gain: &DMatrix<f64>,
    weights: &[f64],
    wg: &mut DMatrix<f64>,
    p: &mut DMatrix<f64>,
    p_nz: &mut [f64],
) {
    let n = gain.ncols();
    for j in 0..n {
        for (l, w) in weights.iter().enumerate() {
            wg[(l, j)] = w * gain[(l, j)];
        }
    }
    p.gemm_tr(1.0, gain, wg, 0.0);
    let mut k = 0;
    for j in 0..n {
        for i in 0..=j {
            p_nz[k] = p[(i, j)] + if i == j { RHO } else { 0.0 };
            k += 1;
        }
    }
}
