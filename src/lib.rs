//! filmcd: the cross-directional thickness control runtime.
//!
//! See ARCHITECTURE.md for the module map, the data flow of one cycle and the invariants.

pub mod alarm;
pub mod can;
pub mod clock;
pub mod config;
pub mod control_socket;
pub mod historian;
pub mod hmi;
pub mod identity;
pub mod ids;
pub mod ipc;
pub mod lockstep;
pub mod monitor;
pub mod opcua;
pub mod persist;
pub mod record;
pub mod rt;
pub mod runtime;
pub mod scheduler;
pub mod shm;
pub mod sparkplug;
pub mod stats;
pub mod tasks;
