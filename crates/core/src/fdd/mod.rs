//! Fault detection and diagnosis by parity relations (thesis chapter 6).
//!
//! - [`parity`]: the stacked matrices W, H, L, M, Z of Eq. 6.3–6.16 and the indices
//!   J₁ = ‖pᵀZ‖ (Eq. 6.17), J₂ = −‖pᵀM‖ (Eq. 6.19);
//! - [`moi`]: the method of inequalities with moving boundaries (Eq. 6.20–6.30) and the analytic
//!   optimum the genetic search is checked against;
//! - [`design`]: a set of residual generators (one for the gauge, one per bolt, §6.4) and the
//!   thesis' own design of it on the full lane model;
//! - [`modal`]: the same design restricted to the model's spatial modes, which scales to 300 zones;
//! - [`threshold`]: thresholds from fault-free residuals for a false-alarm rate;
//! - [`monitor`]: the allocation-free residual evaluation per traverse;
//! - [`device`]: device diagnostics beside the model: a heater's readback against what it was
//!   sent, and its output at 0 % or 100 %;
//! - [`picketing`]: the setpoint profile alternating zone to zone (CD performance, beside the
//!   model-based residuals);
//! - [`alignment`]: the zone map's shift against the bolts' true responses, estimated from the
//!   loop's own moves;
//! - [`file`]: the design file.
//!
//! **Normalisation.** The thesis leaves the scale of p free (p → 0 minimises J₁) and states
//! pᵀW = 0 without enforcing it. Here every generator has ‖p‖ = 1 and p in the left null space
//! of W: the residual does not depend on the unknown state x(k−s) (Eq. 6.6), and white gauge
//! noise of standard deviation σ gives a residual of standard deviation σ whatever the design,
//! so J₁ and J₂ compare designs on one scale. With pᵀW = 0, J₁ = ‖pᵀL‖.

pub mod alignment;
pub mod design;
pub mod device;
pub mod file;
pub mod modal;
pub mod moi;
pub mod monitor;
pub mod parity;
pub mod picketing;
pub mod threshold;

pub use design::{
    Coordinates, DesignError, DesignSettings, FddDesign, Generator, Target, Threshold,
    design_lanes, modal_hash, model_hash,
};
pub use file::{FDD_FILE_VERSION, FddFile, FddFileError, GeneratorFile};
pub use modal::{ModalParity, design_modal};
pub use moi::{BoundRule, Bounds, TradeOff};
pub use monitor::{FddMonitor, GeneratorResidual, MonitorError, Residuals};
pub use parity::{FaultDistribution, Indices, ParityError, ParitySpace};
pub use threshold::{FalseAlarmSpec, ThresholdError, calibrate, residual_series};
