//! The four line tasks, each a [`crate::scheduler::Task`] over shared-memory ports.

pub mod busrec;
pub mod control;
pub mod fdd;
pub mod ingest;
pub mod lanemap;
pub mod line;
pub mod solver;
pub mod writer;
