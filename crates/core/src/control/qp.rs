//! The steady-state QP of Eq. 5.8 on clarabel, built once and updated in place.
//!
//! `min ‖W^½ (kp Gr u + d̂)‖²` subject to box, move, mean and bending constraints. Gr is dense
//! (every column has its mean removed, Eq. 4.4), so the residual is kept sparse by writing
//! `Gr u = G u − 1 μᵀu` with the banded G and one scalar `s = μᵀu`:
//!
//! variables `x = [u (N), s, r (M)]`, objective `½ Σ w_m r_m² + ½ ρ ‖u − u_ref‖²`,
//! equalities `r − kp G u + kp s = d̂` (M rows), `s − μᵀu = 0`, `(1/Nₐ) Σ_auto u = mean`,
//! inequalities `lo ≤ u ≤ hi` (2N rows) and optionally `|u(i−1) − 2u(i) + u(i+1)| ≤ b`.
//!
//! The sparsity pattern is that of the largest active set and never changes: held zones get a
//! ±[`HELD_BAND_PCT`] box around their value and a zero coefficient in the mean row, relaxed
//! bending rows get [`RELAXED_PCT`] on their right-hand side. Only P, q, b and the values of the
//! mean row change between solves (clarabel's `update_P/q/b/A`, no reallocation), so presolve and
//! zero-dropping are disabled.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use super::ZoneState;
use super::config::ControlModel;

/// Half-width of the box that pins a held zone to its value, %. Gives the interior-point method
/// a strict interior; the controller outputs the exact held value, not the solver's.
pub(crate) const HELD_BAND_PCT: f64 = 1e-4;
/// Right-hand side of a relaxed inequality row, %: far beyond any reachable value.
pub(crate) const RELAXED_PCT: f64 = 1e4;
/// Weight ρ of the pull towards `u_ref`: makes the solution unique when lanes are excluded and
/// is negligible against kp²·GrᵀGr (≈ 0.05 per zone at kp 0.15).
pub(crate) const RHO: f64 = 1e-6;
/// Gaussian entries below this fraction of the peak are left out of the banded G.
const G_BAND_TOL: f64 = 1e-12;

/// Why a QP solve gave no usable setpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SolverFailure {
    /// The constraints cannot all hold (e.g. manual zones contradict the mean).
    #[error("constraints are infeasible")]
    Infeasible,
    /// Iteration limit reached.
    #[error("iteration limit reached")]
    MaxIterations,
    /// Time limit reached.
    #[error("time limit reached")]
    TimeLimit,
    /// Numerical trouble or no progress.
    #[error("numerical error")]
    Numerical,
    /// The solver rejected the data update.
    #[error("data update rejected")]
    DataUpdate,
    /// The solution contained a non-finite value.
    #[error("solution is not finite")]
    NonFinite,
}

/// Error building the QP.
#[derive(Debug, thiserror::Error)]
#[error("building the QP: {0}")]
pub struct QpBuildError(String);

/// Per-solve data, all in %.
pub(crate) struct QpData<'a> {
    /// Lane weights w (M).
    pub weights: &'a [f64],
    /// Disturbance estimate d̂ (M).
    pub dhat: &'a [f64],
    /// Lower / upper bound per zone (N).
    pub lo: &'a [f64],
    pub hi: &'a [f64],
    /// Reference for the ρ pull (N).
    pub u_ref: &'a [f64],
    /// Mean of the automatic zones.
    pub mean: f64,
}

pub(crate) struct CdQp {
    solver: DefaultSolver<f64>,
    zones: usize,
    lanes: usize,
    bending: Option<f64>,
    p_nz: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    mean_idx: Vec<usize>,
    mean_val: Vec<f64>,
}

impl CdQp {
    pub fn new(
        model: &ControlModel,
        bending: Option<f64>,
        max_iter: u32,
        time_limit_s: f64,
    ) -> Result<Self, QpBuildError> {
        let (n, m) = (model.zones, model.lanes);
        let nx = n + 1 + m;
        let g = model.g();
        let col_mean: Vec<f64> = (0..n).map(|j| g.column(j).mean()).collect();
        let n_bend = if bending.is_some() {
            n.saturating_sub(2)
        } else {
            0
        };
        let row_mean = m + 1;
        let row_box = m + 2;
        let row_bend = row_box + 2 * n;
        let rows = row_bend + 2 * n_bend;

        // A, column by column with rows ascending, recording where the mean-row values live.
        let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
        let mut mean_idx = Vec::with_capacity(n);
        for j in 0..n {
            for lane in 0..m {
                let v = g[(lane, j)];
                if v >= G_BAND_TOL {
                    rowval.push(lane);
                    nzval.push(-model.kp * v);
                }
            }
            rowval.push(m);
            nzval.push(-col_mean[j]);
            mean_idx.push(nzval.len());
            rowval.push(row_mean);
            nzval.push(0.0);
            rowval.extend([row_box + 2 * j, row_box + 2 * j + 1]);
            nzval.extend([1.0, -1.0]);
            // Bending row i (centre zone i, i in 1..n-1) touches zones i-1, i, i+1.
            for i in j.saturating_sub(1).max(1)..=(j + 1).min(n.saturating_sub(2)) {
                if n_bend == 0 {
                    break;
                }
                let coef = if i == j { -2.0 } else { 1.0 };
                rowval.extend([row_bend + 2 * (i - 1), row_bend + 2 * (i - 1) + 1]);
                nzval.extend([coef, -coef]);
            }
            colptr.push(rowval.len());
        }
        rowval.extend(0..m); // s
        nzval.extend(std::iter::repeat_n(model.kp, m));
        rowval.push(m);
        nzval.push(1.0);
        colptr.push(rowval.len());
        for lane in 0..m {
            rowval.push(lane); // r_lane
            nzval.push(1.0);
            colptr.push(rowval.len());
        }
        let a = CscMatrix::new(rows, nx, colptr, rowval, nzval);

        // P: diagonal on u (ρ) and r (w); none on s.
        let mut pcol = vec![0usize];
        let mut prow = Vec::with_capacity(n + m);
        for j in 0..nx {
            if j != n {
                prow.push(j);
            }
            pcol.push(prow.len());
        }
        let p_nz = vec![RHO; prow.len()];
        let p = CscMatrix::new(nx, nx, pcol, prow, p_nz.clone());
        a.check_format()
            .map_err(|e| QpBuildError(format!("A: {e}")))?;
        p.check_format()
            .map_err(|e| QpBuildError(format!("P: {e}")))?;

        let q = vec![0.0; nx];
        let mut b = vec![0.0; rows];
        for j in 0..n {
            b[row_box + 2 * j] = 100.0;
        }
        for v in &mut b[row_bend..] {
            *v = RELAXED_PCT;
        }
        let cones = [
            SupportedConeT::ZeroConeT(m + 2),
            SupportedConeT::NonnegativeConeT(rows - row_box),
        ];
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(max_iter)
            .time_limit(time_limit_s)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .build()
            .map_err(|e| QpBuildError(format!("settings: {e}")))?;
        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|e| QpBuildError(format!("solver: {e}")))?;
        Ok(Self {
            solver,
            zones: n,
            lanes: m,
            bending,
            p_nz,
            q,
            b,
            mean_idx,
            mean_val: vec![0.0; n],
        })
    }

    /// Sets the mean row (1/Nₐ on automatic zones) and the bending rows for new zone roles.
    /// A bending row is active when any of its three zones is automatic.
    pub fn set_roles(&mut self, roles: &[ZoneState]) -> Result<(), SolverFailure> {
        let n_auto = roles.iter().filter(|r| !r.is_held()).count().max(1) as f64;
        for (v, r) in self.mean_val.iter_mut().zip(roles) {
            *v = if r.is_held() { 0.0 } else { 1.0 / n_auto };
        }
        let update = core::iter::zip(self.mean_idx.iter(), self.mean_val.iter());
        self.solver
            .update_A(&update)
            .map_err(|_| SolverFailure::DataUpdate)?;
        if let Some(limit) = self.bending {
            let row_bend = self.lanes + 2 + 2 * self.zones;
            for i in 1..self.zones - 1 {
                let active = roles[i - 1..=i + 1].iter().any(|r| !r.is_held());
                let rhs = if active { limit } else { RELAXED_PCT };
                self.b[row_bend + 2 * (i - 1)] = rhs;
                self.b[row_bend + 2 * (i - 1) + 1] = rhs;
            }
        }
        Ok(())
    }

    /// Solves for the given data; on success returns u (N) from the solver's solution.
    pub fn solve(&mut self, d: &QpData) -> Result<&[f64], SolverFailure> {
        let (n, m) = (self.zones, self.lanes);
        self.p_nz[n..].copy_from_slice(d.weights);
        for j in 0..n {
            self.q[j] = -RHO * d.u_ref[j];
        }
        self.b[..m].copy_from_slice(d.dhat);
        self.b[m] = 0.0;
        self.b[m + 1] = d.mean;
        let row_box = m + 2;
        for j in 0..n {
            self.b[row_box + 2 * j] = d.hi[j];
            self.b[row_box + 2 * j + 1] = -d.lo[j];
        }
        let s = &mut self.solver;
        s.update_P(&self.p_nz)
            .map_err(|_| SolverFailure::DataUpdate)?;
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
