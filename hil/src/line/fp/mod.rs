//! The first-principles line (thesis ch. 3–4): die flow network → casting drum → pre-heat rolls →
//! forward draw → cooling rolls → coaters → stenter (pre-heat, sideways draw, crystallisation
//! with toe-in, cooling), in process order of thesis Fig. 3.1, each unit on an MD × CD mesh.
//!
//! Lanes are material CD strips followed from die to gauge. Lane widths change only at the
//! deformation modules (neck-in, sideways draw, toe-in); after the sideways draw they follow its
//! latest solution rather than being carried along MD (a simplification during transients).

mod die;
mod draw;
mod gain;
mod interface;
mod march;
mod mesh;
pub mod params;
mod report;
mod response;
mod setup;
mod state;

pub use params::FpParams;
pub use response::{RESPONSE_STEP_PCT, peak_lane};
pub use state::{FirstPrinciplesLine, FpBuildError, FpInputs};
