//! The models the controllers and monitoring run on, and their files on disk. One naming scheme:
//!
//! - the *line model* is the plant's physics (die response, first principles) and lives in the
//!   plant crate, never here;
//! - a *state-space model* ([`state_space`]) is an identified or realised (A, B, C, D) with its
//!   operating point;
//! - a *model file* is a file on disk: the controllers' model (thesis Eq. 5.1 with the response of
//!   Eq. 4.2–4.4, written by bump identification, [`control_file`]) or an identified state-space
//!   model with its provenance ([`state_space_file`]).

pub mod control_file;
pub mod modal;
pub mod state_space;
pub mod state_space_file;

pub use control_file::ControlModelFile;
pub use modal::{ModalError, ModalModel, ModeSelection};
pub use state_space::{ModelError, StateSpaceModel, spectral_radius};
pub use state_space_file::{IdentMeta, IdentifiedModel, StateSpaceFile, StateSpaceFileError};
