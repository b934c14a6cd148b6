//! The steady-state QP of Eq. 5.8 on clarabel, built once and updated in place.
//!
//! `min ½‖W^½ (kp Gr u + d̂)‖² + ½ρ‖u − u_ref‖²` subject to box, move, mean and bending
//! constraints. Gr = G − 1μᵀ (every column's mean μ removed, Eq. 4.4) is dense, but G is banded,
//! so the problem is condensed onto the zones and one scalar `s = μᵀu` instead of carrying the M
//! lane residuals as variables: with `c = GᵀW1` and `x = [u (N), s]`,
//!
//! `½ xᵀPx + qᵀx`, `P = kp² [[GᵀWG + ρ/kp² I, −c], [−cᵀ, 1ᵀW1]]`, `q = [kp GᵀWd̂ − ρu_ref, −kp 1ᵀWd̂]`
//!
//! equal to the objective above for `s = μᵀu` up to a constant (expanding
//! `‖W^½(kp(Gu − 1s) + d̂)‖²`). P is banded plus one dense column (an arrow), so the KKT system
//! stays sparse at any size where the dense `kp² GrᵀWGr` would not be (measured in
//! BENCHMARKS.md). Constraints: `s − μᵀu = 0`, `(1/Nₐ) Σ_auto u = mean` (zero cone), `lo ≤ u ≤ hi`
//! (2N rows) and optionally `|u(i−1) − 2u(i) + u(i+1)| ≤ b` (2(N−2) rows).
//!
//! The sparsity pattern is that of the largest active set and never changes: held zones get a
//! ±[`HELD_BAND_PCT`] box around their value and a zero coefficient in the mean row, relaxed
//! bending rows get [`RELAXED_PCT`] on their right-hand side, and P keeps every pair of zones
//! whose responses overlap whatever the lane weights. Only P, q, b and the values of the mean
//! row change between solves (clarabel's `update_P/q/b/A`, no reallocation), so presolve and
//! zero-dropping are disabled. Clarabel equilibrates once, on the data given at construction, so
//! that data is a representative problem (all lanes weighted, all zones automatic).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use super::ZoneState;
use super::config::ControlModel;

#[cfg(test)]
mod tests;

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
pub struct QpBuildError(pub(crate) String);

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

/// G of Eq. 4.2 by columns, each kept from its first to its last lane above [`G_BAND_TOL`].
struct BandedG {
    /// First lane of each column (N).
    first: Vec<usize>,
    /// Start of each column in `val` (N + 1).
    start: Vec<usize>,
    val: Vec<f64>,
}

impl BandedG {
    fn new(model: &ControlModel) -> Self {
        let g = model.g();
        let (mut first, mut start, mut val) = (Vec::new(), vec![0], Vec::new());
        for col in g.column_iter() {
            let lo = col.iter().position(|&v| v >= G_BAND_TOL).unwrap_or(0);
            let hi = col
                .iter()
                .rposition(|&v| v >= G_BAND_TOL)
                .map_or(lo, |i| i + 1);
            first.push(lo);
            val.extend(col.iter().skip(lo).take(hi - lo));
            start.push(val.len());
        }
        Self { first, start, val }
    }

    /// Lanes and values of column `j`.
    fn col(&self, j: usize) -> (usize, &[f64]) {
        (self.first[j], &self.val[self.start[j]..self.start[j + 1]])
    }

    /// `Σ_l f_l G[l, j]` over the column's lanes.
    fn dot(&self, j: usize, f: &[f64]) -> f64 {
        let (lo, g) = self.col(j);
        g.iter().zip(&f[lo..]).map(|(a, b)| a * b).sum()
    }

    /// `Σ_l w_l G[l, i] G[l, j]`.
    fn weighted_overlap(&self, i: usize, j: usize, w: &[f64]) -> f64 {
        let ((li, gi), (lj, gj)) = (self.col(i), self.col(j));
        let lo = li.max(lj);
        let hi = (li + gi.len()).min(lj + gj.len()).max(lo);
        let (gi, gj) = (&gi[lo - li..hi - li], &gj[lo - lj..hi - lj]);
        gi.iter()
            .zip(gj)
            .zip(&w[lo..hi])
            .map(|((a, b), c)| a * b * c)
            .sum()
    }

    fn overlaps(&self, i: usize, j: usize) -> bool {
        let ((li, gi), (lj, gj)) = (self.col(i), self.col(j));
        li.max(lj) < (li + gi.len()).min(lj + gj.len())
    }
}

/// P and q of the condensed objective (module docs) from the lane weights and d̂.
struct Objective {
    g: BandedG,
    kp: f64,
    /// Zone pairs (i ≤ j) of P's banded block, in P's CSC order.
    pairs: Vec<(usize, usize)>,
}

impl Objective {
    /// P's values for lane weights `w`, in the order of its pattern (the pairs, then the
    /// column of s).
    fn fill_p(&self, w: &[f64], p_nz: &mut [f64]) {
        let kp2 = self.kp * self.kp;
        let (band, dense) = p_nz.split_at_mut(self.pairs.len());
        for (v, &(i, j)) in band.iter_mut().zip(&self.pairs) {
            *v = kp2 * self.g.weighted_overlap(i, j, w) + if i == j { RHO } else { 0.0 };
        }
        let (col, ss) = dense.split_at_mut(dense.len() - 1);
        for (j, v) in col.iter_mut().enumerate() {
            *v = -kp2 * self.g.dot(j, w);
        }
        ss[0] = kp2 * w.iter().sum::<f64>();
    }

    /// q for the solve's data; `wd` (M) is scratch for W d̂.
    fn fill_q(&self, d: &QpData, wd: &mut [f64], q: &mut [f64]) {
        for ((v, w), x) in wd.iter_mut().zip(d.weights).zip(d.dhat) {
            *v = w * x;
        }
        let (qu, qs) = q.split_at_mut(q.len() - 1);
        for (j, v) in qu.iter_mut().enumerate() {
            *v = self.kp * self.g.dot(j, wd) - RHO * d.u_ref[j];
        }
        qs[0] = -self.kp * wd.iter().sum::<f64>();
    }
}

pub(crate) struct CdQp {
    solver: DefaultSolver<f64>,
    zones: usize,
    bending: Option<f64>,
    objective: Objective,
    p_nz: Vec<f64>,
    /// W d̂ (M), scratch.
    wd: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    mean_idx: Vec<usize>,
    mean_val: Vec<f64>,
}

/// Rows of A: `s − μᵀu = 0`, the mean, then the box, then the bending rows.
const ROW_MEAN: usize = 1;
const ROW_BOX: usize = 2;

impl CdQp {
    pub fn new(
        model: &ControlModel,
        bending: Option<f64>,
        max_iter: u32,
        time_limit_s: f64,
    ) -> Result<Self, QpBuildError> {
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(max_iter)
            .time_limit(time_limit_s)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            // Refinement of each KKT solve took a third of the time; without it u stays within
            // 1e-7 % of a 1e-11-tolerance solve (the residuals that stop the iterations are
            // computed on the unregularised data either way). qp/tests.rs checks the answers
            // against dense solves; BENCHMARKS.md has the measurements.
            .iterative_refinement_enable(false)
            .build()
            .map_err(|e| QpBuildError(format!("settings: {e}")))?;
        Self::with_settings(model, bending, settings)
    }

    fn with_settings(
        model: &ControlModel,
        bending: Option<f64>,
        settings: DefaultSettings<f64>,
    ) -> Result<Self, QpBuildError> {
        let (n, m) = (model.zones, model.lanes);
        let g = BandedG::new(model);
        let mu: Vec<f64> = (0..n)
            .map(|j| g.col(j).1.iter().sum::<f64>() / m as f64)
            .collect();
        let n_bend = if bending.is_some() {
            n.saturating_sub(2)
        } else {
            0
        };
        let row_bend = ROW_BOX + 2 * n;
        let rows = row_bend + 2 * n_bend;

        // A, column by column with rows ascending, recording where the mean-row values live.
        let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
        let mut mean_idx = Vec::with_capacity(n);
        for (j, mu_j) in mu.iter().enumerate() {
            rowval.extend([0, ROW_MEAN]);
            nzval.extend([-mu_j, 1.0 / n as f64]);
            mean_idx.push(nzval.len() - 1);
            rowval.extend([ROW_BOX + 2 * j, ROW_BOX + 2 * j + 1]);
            nzval.extend([1.0, -1.0]);
            // Bending row i (centre zone i, i in 1..n-1) touches zones i-1, i, i+1.
            if n_bend > 0 {
                for i in j.saturating_sub(1).max(1)..=(j + 1).min(n - 2) {
                    let coef = if i == j { -2.0 } else { 1.0 };
                    rowval.extend([row_bend + 2 * (i - 1), row_bend + 2 * (i - 1) + 1]);
                    nzval.extend([coef, -coef]);
                }
            }
            colptr.push(rowval.len());
        }
        rowval.push(0); // s
        nzval.push(1.0);
        colptr.push(rowval.len());
        let a = CscMatrix::new(rows, n + 1, colptr, rowval, nzval);

        // P's upper triangle: the overlapping zone pairs, then the dense column of s.
        let (mut pcol, mut prow, mut pairs) = (vec![0usize], Vec::new(), Vec::new());
        for j in 0..n {
            // The diagonal always, for ρ, even for a zone whose response misses every lane.
            for i in (0..=j).filter(|&i| i == j || g.overlaps(i, j)) {
                prow.push(i);
                pairs.push((i, j));
            }
            pcol.push(prow.len());
        }
        prow.extend(0..=n);
        pcol.push(prow.len());
        let objective = Objective {
            g,
            kp: model.kp,
            pairs,
        };
        // Representative data for the equilibration: every lane weighted.
        let mut p_nz = vec![0.0; prow.len()];
        objective.fill_p(&vec![1.0; m], &mut p_nz);
        let p = CscMatrix::new(n + 1, n + 1, pcol, prow, p_nz.clone());
        a.check_format()
            .map_err(|e| QpBuildError(format!("A: {e}")))?;
        p.check_format()
            .map_err(|e| QpBuildError(format!("P: {e}")))?;
        let q = vec![0.0; n + 1];
        let mut b = vec![0.0; rows];
        b[ROW_MEAN] = 50.0;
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
        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|e| QpBuildError(format!("solver: {e}")))?;
        Ok(Self {
            solver,
            zones: n,
            bending,
            objective,
            p_nz,
            wd: vec![0.0; m],
            q,
            b,
            mean_idx,
            mean_val: vec![1.0 / n as f64; n],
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
            let row_bend = ROW_BOX + 2 * self.zones;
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
        let n = self.zones;
        self.objective.fill_p(d.weights, &mut self.p_nz);
        self.objective.fill_q(d, &mut self.wd, &mut self.q);
        self.b[0] = 0.0;
        self.b[ROW_MEAN] = d.mean;
        for j in 0..n {
            self.b[ROW_BOX + 2 * j] = d.hi[j];
            self.b[ROW_BOX + 2 * j + 1] = -d.lo[j];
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
