//! filmcd-plant library: the plant's parts, so tests and benches can drive them in-process.

pub mod bus;
pub mod config;
pub mod file;
pub mod gauge;
pub mod heaters;
pub mod line;
pub mod line_plc;
pub mod lockstep;
pub mod pace;
pub mod process;
pub mod scenario;
