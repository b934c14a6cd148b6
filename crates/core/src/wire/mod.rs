//! Wire formats: the bytes that cross a process or machine boundary. Each module carries its
//! own version constant; internal types are converted at these edges, never sent as they are.

pub mod can;
pub mod cannelloni;
pub mod dbc;
pub mod diebolt;
pub mod gauge;
pub mod line_plc;
pub mod lockstep;
