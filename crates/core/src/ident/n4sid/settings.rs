//! Settings and errors of the subspace identification.

use thiserror::Error;

use crate::ident::data::DataError;
use crate::ident::fit::FitError;
use crate::model::state_space::ModelError;

/// Weighting of the projected data before the SVD (Van Overschee & De Moor's unifying theorem).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Weighting {
    /// W1 = I, W2 = I: SVD of the oblique projection of future outputs on past data.
    N4sid,
    /// W1 = I, W2 = Π⊥(U_f): PO-MOESP, SVD of the L32 block of the LQ factor.
    Moesp,
}

/// How the model order n is chosen from the singular values σ_1 ≥ σ_2 ≥ … of the weighted
/// projection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OrderSelection {
    /// n = argmax σ_n / σ_(n+1) over 1 ≤ n ≤ max_order, ignoring values below `floor·σ_1`
    /// (the largest gap separates the system's modes from the noise floor).
    Auto { max_order: usize, floor: f64 },
    /// A fixed order (the user's override after looking at the singular values).
    Fixed(usize),
}

/// What to do when the estimated A has an eigenvalue on or outside the unit circle.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case", tag = "method")]
pub enum StabilityEnforcement {
    /// Keep A as estimated; the spectral radius is still reported.
    Off,
    /// Re-solve A = Γ_up⁺ [Γ_down; 0] (Maciejowski 1995, "Guaranteed stability with subspace
    /// methods"): appending a zero block row to the shifted observability matrix guarantees
    /// ρ(A) < 1 while leaving well-determined stable poles nearly unchanged.
    Maciejowski,
    /// Scale A by `max_radius / ρ(A)`: every pole moves radially inwards by the same factor.
    Scale { max_radius: f64 },
}

/// All knobs of [`super::identify`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct N4sidSettings {
    pub weighting: Weighting,
    /// Block rows i of the past and future Hankel matrices; must exceed n / outputs.
    pub block_rows: usize,
    pub order: OrderSelection,
    /// Estimate a direct feed-through D (else D = 0, as in thesis Eq. B.1).
    pub feedthrough: bool,
    pub stability: StabilityEnforcement,
    /// Identify about the data means (stored as the model's operating point).
    pub remove_means: bool,
}

impl Default for N4sidSettings {
    fn default() -> Self {
        Self {
            weighting: Weighting::Moesp,
            block_rows: 10,
            order: OrderSelection::Auto {
                max_order: 40,
                floor: 1e-10,
            },
            feedthrough: false,
            stability: StabilityEnforcement::Maciejowski,
            remove_means: true,
        }
    }
}

/// Why an identification failed. Each is a status for the caller, never a panic.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum N4sidError {
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(
        "validation data has {got_inputs} inputs / {got_outputs} outputs, estimation data {inputs} / {outputs}"
    )]
    Dimensions {
        inputs: usize,
        outputs: usize,
        got_inputs: usize,
        got_outputs: usize,
    },
    #[error("n4sid.block_rows: must be at least 1, got 0")]
    BlockRows,
    #[error("{samples} samples are too few for {block_rows} block rows: need at least {needed}")]
    TooFewSamples {
        samples: usize,
        block_rows: usize,
        needed: usize,
    },
    #[error("input {channel} is constant: it does not excite the system")]
    ConstantInput { channel: usize },
    #[error(
        "inputs are not persistently exciting of order {order} (condition number {condition:.3e})"
    )]
    NotExciting { order: usize, condition: f64 },
    #[error("n4sid.order: {order} is not in 1..={available} for these block rows")]
    Order { order: usize, available: usize },
    #[error("the outputs show no response to the inputs (all singular values are zero)")]
    NoResponse,
    #[error("stability.max_radius: must be in (0, 1), got {0}")]
    MaxRadius(f64),
    #[error("numerical failure: {0}")]
    Numerical(&'static str),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Fit(#[from] FitError),
}
