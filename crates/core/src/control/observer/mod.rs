//! The observer-based IMC controller of thesis §5.2 (Fig. 5.2), in discrete time, on the
//! CD-structured (modal) state-space model.
//!
//! Per traverse k, with the modes' output directions U (lanes × r), input directions V
//! (zones × r) and one SISO model (A_k, B_k, C_k, D_k) per mode:
//! 1. observer (Eq. 5.9): x̃(k+1) = A x̃(k) + B u(k) + K (y(k) − C x̃(k)), mode by mode:
//!    x̃_k ← A_k x̃_k + B_k v_kᵀu + K_k u_kᵀr, driven by the setpoints actually applied;
//! 2. residual r = y − C x̃ − D u on the usable lanes;
//! 3. at steady state both terms of Eq. 5.38 change: x̃ = (I − A)⁻¹(B u + K r), so
//!    y = C(I − A)⁻¹B u + (I + C(I − A)⁻¹K) r (+ D u); the second term is the disturbance the
//!    setpoints have to cancel, compensated per lane by G_c of Eq. 5.33 (tuning β);
//! 4. the non-linear element, Eq. 5.39: u = argmin ‖W^½ (G_ss u + G_c[(I + C(I − A)⁻¹K) r])‖
//!    under the IMC's constraints (box, move, mean, bending; [`super::dense_qp`]), with
//!    G_ss = U diag(g_k) Vᵀ dense.
//!
//! With K = 0 it is the IMC of §5.1.2 on the same model (tests). The gain K is designed offline
//! by eigenstructure assignment ([`design`], [`gain`]) and kept in the observer file ([`file`]).

mod controller;
pub mod design;
pub mod file;
pub mod gain;

use nalgebra::{DMatrix, DVector};

pub use controller::{Observer, ObserverBuildError};
pub use design::{
    DesignError, DesignSettings, GainDesign, ModalGainDesign, design_gain, design_modal,
    kalman_modal,
};
pub use file::{OBSERVER_FILE_VERSION, ObserverFile, ObserverFileError};
pub use gain::{AssignError, EigenRegion};

/// One spatial mode's SISO model ũ_k → ỹ_k (A n_k × n_k, B n_k × 1, C 1 × n_k).
#[derive(Debug, Clone, PartialEq)]
pub struct ModeModel {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: f64,
}

/// The CD-structured model the observer runs on, as plain matrices (`core::model::modal`
/// builds it from a validated `ModalModel`, each mode reduced to its observable part):
/// y − y₀ = Σ_k u_k ỹ_k, ũ_k = v_kᵀ (u − u₀).
#[derive(Debug, Clone, PartialEq)]
pub struct ObserverModel {
    pub modes: Vec<ModeModel>,
    /// U, lanes × r, orthonormal columns.
    pub output_modes: DMatrix<f64>,
    /// V, zones × r, orthonormal columns.
    pub input_modes: DMatrix<f64>,
    pub input_offset: DVector<f64>,
    pub output_offset: DVector<f64>,
}

impl ModeModel {
    /// The observable part of the mode, with the same transfer function: with the
    /// observability matrix O = [C; CA; …; CAⁿ⁻¹] and T an orthonormal basis of its row space,
    /// (TᵀAT, TᵀB, CT, D). O's null space (the unobservable states) is A-invariant and unseen by
    /// C, so nothing is lost; no gain can move an unobservable eigenvalue, so eigenstructure
    /// assignment needs this form. The delay-line realisation of Eq. 5.1 carries one such state.
    pub fn observable_part(&self) -> ModeModel {
        let n = self.a.nrows();
        let mut o = DMatrix::zeros(n, n);
        let mut row = self.c.clone();
        for i in 0..n {
            o.set_row(i, &row.row(0));
            row = &row * &self.a;
        }
        let svd = o.svd(false, true);
        let Some(vt) = svd.v_t else {
            return self.clone();
        };
        let largest = svd.singular_values.iter().fold(0.0f64, |m, &s| m.max(s));
        let keep: Vec<usize> = (0..svd.singular_values.len())
            .filter(|&i| svd.singular_values[i] > 1e-9 * largest)
            .collect();
        if keep.len() == n || keep.is_empty() {
            return self.clone();
        }
        let t = DMatrix::from_fn(n, keep.len(), |r, c| vt[(keep[c], r)]);
        ModeModel {
            a: t.transpose() * &self.a * &t,
            b: t.transpose() * &self.b,
            c: &self.c * &t,
            d: self.d,
        }
    }
}

impl ObserverModel {
    pub fn zones(&self) -> usize {
        self.input_modes.nrows()
    }
    pub fn lanes(&self) -> usize {
        self.output_modes.nrows()
    }
}
