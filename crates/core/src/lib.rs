//! filmcd-core: the control maths, models and wire formats of filmcd.
//!
//! Nothing here does I/O or depends on an async runtime, shared memory or a CAN stack; the
//! runtime crate (`filmcd`) and the HIL plant (`filmcd-plant`) put these pieces at their edges.

pub mod control;
pub mod fdd;
pub mod ident;
pub mod lanemap;
pub mod line_state;
pub mod model;
pub mod optim;
pub mod response;
pub mod truth;
pub mod wire;
pub mod zone;
