//! The full-width design: the thesis' parity relations with p restricted to the model's
//! spatial modes, p = (I ⊗ Φ) p̃. A modal model is block-diagonal (one SISO block per mode), so
//! W, L, H and Z are block-diagonal by mode, and
//!
//! - J₁² = Σ_k ‖p̃_kᵀ Z_k‖² (Eq. 6.17, exactly the full model's, as Φ is orthonormal);
//! - a fault on bolt i enters mode k as v_k[i] times that mode's input, so M = [v_k[i] H_k]_k
//!   and Ĵ₂ = ‖Σ_k v_k[i] H_kᵀ p̃_k‖ (Eq. 6.18 with R₁ = b_i, R₂ = d_i);
//! - the gauge (R₂ = I) has Ĵ₂ = ‖p‖ = 1.
//!
//! Each p̃_k lies in the left null space N_k of its mode's W_k (pᵀW = 0). With Q_k = N_kᵀZ_kZ_kᵀN_k
//! = E_k Λ_k E_kᵀ and G_k = E_kᵀN_kᵀH_k, every Pareto-optimal unit p of (J₁, Ĵ₂) has the form
//! w_k = v_k[i] (Λ_k + ρ)⁻¹ G_k z for some time signature z ∈ R^(s+1) and ρ (stationarity of
//! pᵀ(ZZᵀ − λMMᵀ)p on the sphere: (Q + ρ)p = λ M Mᵀp), so the genetic search for a bolt runs
//! over (z, log ρ) — s + 2 genes whatever the width — instead of lanes × (s + 1).

use nalgebra::{DMatrix, DVector, SymmetricEigen};

use super::design::{
    Coordinates, DesignError, DesignSettings, FddDesign, Generator, Target, check_bounds,
    generator_seed, modal_hash,
};
use super::moi::{BoundRule, Bounds, DECOUPLED, TradeOff};
use super::parity::{Indices, ParitySpace};
use crate::model::ModalModel;
use crate::optim::{GaSettings, minimise};

/// ρ = ρ₀ e^(RHO_SPAN·gene): the initial range [−1, 1] covers ρ₀/150 … 150 ρ₀.
const RHO_SPAN: f64 = 5.0;

/// One mode's parity pieces in the eigenbasis of its Q_k.
#[derive(Debug, Clone)]
struct ModeParity {
    /// N_k E_k: (s+1) × κ_k, maps rotated weights to the mode's p̃_k.
    to_p: DMatrix<f64>,
    /// Λ_k (≥ 0).
    lambda: Vec<f64>,
    /// G_k = E_kᵀ N_kᵀ H_k: κ_k × (s+1).
    g: DMatrix<f64>,
    z: DMatrix<f64>,
    h: DMatrix<f64>,
}

/// The per-mode parity relations of a modal model for one window.
#[derive(Debug, Clone)]
pub struct ModalParity {
    window: usize,
    modes: Vec<ModeParity>,
    input_modes: DMatrix<f64>,
}

impl ModalParity {
    /// `window` = s; `None`: the largest mode order, the shortest window in which every mode
    /// has a parity relation.
    pub fn new(modal: &ModalModel, window: Option<usize>) -> Result<Self, DesignError> {
        let s = window.unwrap_or_else(|| {
            modal
                .modes()
                .iter()
                .map(|m| m.states())
                .max()
                .unwrap_or(1)
                .max(1)
        });
        let mut modes = Vec::with_capacity(modal.modes().len());
        for mode in modal.modes() {
            let space = ParitySpace::new(mode, s)?;
            let basis = space.parity_basis()?;
            let z = space.z();
            let nz = basis.transpose() * &z;
            let q = &nz * nz.transpose();
            let eig = SymmetricEigen::new((&q + q.transpose()) * 0.5);
            let to_p = &basis * &eig.eigenvectors;
            let g = to_p.transpose() * space.h();
            modes.push(ModeParity {
                to_p,
                lambda: eig.eigenvalues.iter().map(|v| v.max(0.0)).collect(),
                g,
                z,
                h: space.h().clone(),
            });
        }
        Ok(Self {
            window: s,
            modes,
            input_modes: modal.input_modes().clone(),
        })
    }

    pub fn window(&self) -> usize {
        self.window
    }

    /// Search coordinates: Σ_k κ_k rotated weights.
    pub fn dim(&self) -> usize {
        self.modes.iter().map(|m| m.lambda.len()).sum()
    }

    /// The dense trade-off of a target on the rotated weights (for the analytic optimum; its
    /// size is the mode count, so use it at the shipped width, not at 300 zones).
    pub fn trade_off(&self, target: Target) -> TradeOff {
        let k = self.dim();
        let qz = DMatrix::from_diagonal(&DVector::from_iterator(
            k,
            self.modes.iter().flat_map(|m| m.lambda.iter().copied()),
        ));
        let qm = match target {
            Target::Gauge => DMatrix::identity(k, k),
            Target::Bolt(i) => {
                let mut g = DMatrix::zeros(k, self.window + 1);
                let mut row = 0;
                for (mk, m) in self.modes.iter().enumerate() {
                    let v = self.input_modes[(i, mk)];
                    g.rows_mut(row, m.lambda.len()).copy_from(&(&m.g * v));
                    row += m.lambda.len();
                }
                &g * g.transpose()
            }
        };
        TradeOff { qz, qm }
    }

    /// p̃ (time-major, r·(s+1)), h = Hᵀp̃ and the exact indices of rotated weights `w`.
    fn generator(&self, target: Target, w: &[f64], bounds: Bounds) -> Generator {
        let (r, s1) = (self.modes.len(), self.window + 1);
        let norm = w
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt()
            .max(f64::MIN_POSITIVE);
        let mut p = vec![0.0; r * s1];
        let mut h = vec![0.0; r * s1];
        let (mut j1sq, mut fault) = (0.0, DVector::zeros(s1));
        let mut at = 0;
        for (k, m) in self.modes.iter().enumerate() {
            let kappa = m.lambda.len();
            let wk = DVector::from_column_slice(&w[at..at + kappa]) / norm;
            at += kappa;
            let pk = &m.to_p * wk;
            let hk = m.h.transpose() * &pk;
            j1sq += (m.z.transpose() * &pk).norm_squared();
            if let Target::Bolt(i) = target {
                fault += &hk * self.input_modes[(i, k)];
            }
            for t in 0..s1 {
                p[t * r + k] = pk[t];
                h[t * r + k] = hk[t];
            }
        }
        let j2 = match target {
            Target::Gauge => -p.iter().map(|v| v * v).sum::<f64>().sqrt(),
            Target::Bolt(_) => -fault.norm(),
        };
        let indices = Indices {
            j1: j1sq.sqrt(),
            j2,
        };
        Generator {
            target,
            p,
            h,
            indices,
            bounds,
            delta: bounds.delta(indices),
            threshold: None,
        }
    }

    /// Rotated weights of bolt i for genes (z, ρ-gene), and the indices they give.
    fn bolt_weights(
        &self,
        i: usize,
        genes: &[f64],
        rho0: f64,
        w: &mut [f64],
        fault: &mut [f64],
    ) -> Indices {
        let s1 = self.window + 1;
        let rho = rho0 * (RHO_SPAN * genes[s1]).exp();
        let (z, mut at) = (&genes[..s1], 0);
        let (mut norm2, mut j1sq) = (0.0, 0.0);
        fault.iter_mut().for_each(|f| *f = 0.0);
        for (k, m) in self.modes.iter().enumerate() {
            let v = self.input_modes[(i, k)];
            for (j, &lambda) in m.lambda.iter().enumerate() {
                let gz: f64 = (0..s1).map(|t| m.g[(j, t)] * z[t]).sum();
                let c = v * gz / (lambda + rho);
                w[at] = c;
                at += 1;
                norm2 += c * c;
                j1sq += lambda * c * c;
                for (t, f) in fault.iter_mut().enumerate() {
                    *f += v * m.g[(j, t)] * c;
                }
            }
        }
        let fnorm = fault.iter().map(|f| f * f).sum::<f64>().sqrt();
        Indices {
            j1: (j1sq / norm2).sqrt(),
            j2: -fnorm / norm2.sqrt(),
        }
    }

    fn mean_lambda(&self) -> f64 {
        let all: Vec<f64> = self
            .modes
            .iter()
            .flat_map(|m| m.lambda.iter().copied())
            .collect();
        (all.iter().sum::<f64>() / all.len().max(1) as f64).max(f64::MIN_POSITIVE)
    }

    /// The bounds of a rule for one target, the ratio optimum taken in closed form: for a
    /// bolt, z★ is the top eigenvector of Σ_k v_k[i]² G_kᵀ(Λ_k + δ)⁻¹G_k ((s+1)-square); for
    /// the gauge (Ĵ₂ ≡ 1), the lowest λ.
    fn bounds(&self, target: Target, rule: BoundRule) -> Bounds {
        let slack = match rule {
            BoundRule::Fixed(b) => return b,
            BoundRule::RatioOptimum { slack } => slack,
        };
        let delta = 1e-12 * self.mean_lambda();
        let largest = self
            .modes
            .iter()
            .flat_map(|m| m.lambda.iter().copied())
            .fold(0.0, f64::max);
        let floor = DECOUPLED * largest.sqrt().max(f64::MIN_POSITIVE);
        let ix = match target {
            Target::Gauge => {
                let min = self
                    .modes
                    .iter()
                    .flat_map(|m| m.lambda.iter().copied())
                    .fold(f64::INFINITY, f64::min);
                Indices {
                    j1: min.max(0.0).sqrt(),
                    j2: -1.0,
                }
            }
            Target::Bolt(i) => {
                let s1 = self.window + 1;
                let mut sm = DMatrix::zeros(s1, s1);
                for (k, m) in self.modes.iter().enumerate() {
                    let v = self.input_modes[(i, k)];
                    let inv = DMatrix::from_diagonal(&DVector::from_iterator(
                        m.lambda.len(),
                        m.lambda.iter().map(|l| v * v / (l + delta)),
                    ));
                    sm += m.g.transpose() * inv * &m.g;
                }
                let eig = SymmetricEigen::new((&sm + sm.transpose()) * 0.5);
                let z = eig.eigenvectors.column(eig.eigenvalues.imax()).into_owned();
                let mut genes: Vec<f64> = z.iter().copied().collect();
                // ρ = δ: the gene that gives it.
                genes.push((delta / self.mean_lambda()).ln() / RHO_SPAN);
                let mut w = vec![0.0; self.dim()];
                let mut fault = vec![0.0; s1];
                self.bolt_weights(i, &genes, self.mean_lambda(), &mut w, &mut fault)
            }
        };
        Bounds {
            eps1: slack * ix.j1.max(floor),
            eps2: ix.j2.min(-f64::MIN_POSITIVE) / slack,
        }
    }

    /// One generator by the genetic search of §6.2.3.
    pub fn design(
        &self,
        target: Target,
        rule: BoundRule,
        ga: &GaSettings,
    ) -> Result<Generator, DesignError> {
        if let Target::Bolt(i) = target
            && i >= self.input_modes.nrows()
        {
            return Err(DesignError::NoSuchBolt {
                zone: i,
                zones: self.input_modes.nrows(),
            });
        }
        let bounds = self.bounds(target, rule);
        bounds.check().map_err(|reason| DesignError::Invalid {
            key: "bounds".into(),
            reason,
        })?;
        let k = self.dim();
        match target {
            Target::Gauge => {
                let lambda: Vec<f64> = self
                    .modes
                    .iter()
                    .flat_map(|m| m.lambda.iter().copied())
                    .collect();
                let found = minimise(k, ga, |w| {
                    let n2: f64 = w.iter().map(|v| v * v).sum();
                    let j: f64 = w.iter().zip(&lambda).map(|(v, l)| l * v * v).sum();
                    bounds.delta(Indices {
                        j1: (j / n2).sqrt(),
                        j2: -1.0,
                    })
                })?;
                Ok(self.generator(target, &found.best, bounds))
            }
            Target::Bolt(i) => {
                let rho0 = self.mean_lambda();
                let mut w = vec![0.0; k];
                let mut fault = vec![0.0; self.window + 1];
                let found = minimise(self.window + 2, ga, |genes| {
                    bounds.delta(self.bolt_weights(i, genes, rho0, &mut w, &mut fault))
                })?;
                self.bolt_weights(i, &found.best, rho0, &mut w, &mut fault);
                Ok(self.generator(target, &w, bounds))
            }
        }
    }
}

/// The full-width design: every target's generator in mode coordinates of `modal`.
pub fn design_modal(
    modal: &ModalModel,
    targets: &[Target],
    settings: &DesignSettings,
) -> Result<FddDesign, DesignError> {
    let parity = ModalParity::new(modal, settings.window)?;
    let mut generators = Vec::with_capacity(targets.len());
    for (g, &target) in targets.iter().enumerate() {
        let ga = GaSettings {
            seed: generator_seed(&settings.ga, g),
            ..settings.ga
        };
        if let BoundRule::Fixed(b) = settings.bounds {
            check_bounds(g, b)?;
        }
        generators.push(parity.design(target, settings.bounds, &ga)?);
    }
    // The lanes' operating point: the model's own plus each mode's output offset along u_k.
    let mut y0 = modal.output_offset().clone();
    for (k, mode) in modal.modes().iter().enumerate() {
        y0 += modal.output_modes().column(k) * mode.output_offset()[0];
    }
    FddDesign::new(
        parity.window(),
        modal.lanes(),
        modal.zones(),
        Coordinates::Modal {
            output_modes: modal.output_modes().clone(),
            input_modes: modal.input_modes().clone(),
        },
        y0.as_slice().to_vec(),
        modal.input_offset().as_slice().to_vec(),
        generators,
        modal_hash(modal),
    )
}
