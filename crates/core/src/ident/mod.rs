//! System identification maths (thesis Appendix B and §4.2.1): PRBS excitation, subspace
//! identification (N4SID/MOESP) with the fit of Eq. B.6, the spatially reduced identification
//! for full-width CD problems, and bump-test estimation of the die response (Eq. 4.1–4.4).
//!
//! Everything here is offline maths on recorded data; experiments and files are the runtime's.

pub mod bump;
pub mod cd;
pub mod data;
pub mod fit;
pub mod hash;
pub mod n4sid;
pub mod prbs;
pub mod record;
pub mod synthetic;

pub use crate::model::modal::{ModeSelection, SpatialBasis};
pub use cd::{CdError, CdModel, identify_cd};
pub use data::{DataError, IoData};
pub use fit::{FitError, Validation, fit_percent, validate};
pub use n4sid::{
    N4sidError, N4sidSettings, OrderSelection, StabilityEnforcement, Weighting, identify,
    identify_model,
};
pub use prbs::{Prbs, PrbsError, PrbsSpec};
pub use record::{Record, RecordError};
