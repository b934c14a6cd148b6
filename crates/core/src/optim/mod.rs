//! General-purpose numerical optimisation used by the designs: the genetic algorithm of thesis
//! Appendix C (used for the parity-relation tuning of §6.2, and open to the observer design).

pub mod ga;

pub use ga::{GaError, GaOutcome, GaSettings, minimise};
