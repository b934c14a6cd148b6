//! Identities every layer of the runtime names: the line tasks here, the controller kind and the
//! zone state from filmcd-core. This module imports nothing of the runtime, so config, tasks, the
//! scheduler, shared memory and the control socket can all use it without a cycle.

pub use filmcd_core::control::ControllerKind;
pub use filmcd_core::zone::{ZoneMode, ZoneState};

/// The four line tasks, in their fixed order inside a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TaskId {
    GaugeIngest,
    LaneMap,
    Control,
    BoltWriter,
}

impl TaskId {
    pub const ALL: [TaskId; 4] = [
        TaskId::GaugeIngest,
        TaskId::LaneMap,
        TaskId::Control,
        TaskId::BoltWriter,
    ];

    pub fn name(self) -> &'static str {
        match self {
            TaskId::GaugeIngest => "gauge-ingest",
            TaskId::LaneMap => "lane-map",
            TaskId::Control => "control",
            TaskId::BoltWriter => "bolt-writer",
        }
    }

    pub fn from_name(s: &str) -> Option<TaskId> {
        TaskId::ALL.into_iter().find(|t| t.name() == s)
    }

    pub fn index(self) -> usize {
        self as usize
    }
}
