//! The rows the historian writes, built off the cycle thread from the payloads and the socket's
//! alarm transitions and audit records.

use crate::alarm::Transition;
use crate::shm::{LaneProfile, MAX_LANES, MAX_ZONES, Setpoints, WriterStatus};
use filmcd_core::control::ControllerKind;

/// One completed traverse with what the line did around it.
#[derive(Debug, Clone, PartialEq)]
pub struct TraverseRow {
    /// `LaneProfile.profiles`: the runtime's own sequence (a gauge's traverse id may restart).
    pub seq: u64,
    /// `LaneProfile.completed_utc_ns`.
    pub utc_ns: u64,
    pub cycle: u64,
    pub traverse_id: u64,
    pub direction: u8,
    pub valid: bool,
    pub left_edge_mm: f64,
    pub right_edge_mm: f64,
    pub stats: crate::shm::ShmProfileStats,
    pub alarm_bits: u64,
    pub lane_pct: Vec<f64>,
    pub lane_valid: Vec<u8>,
    pub zone_pct: Vec<f64>,
    /// From the controller (`Setpoints`), when it has published.
    pub controller: Option<ControllerKind>,
    pub controller_steps: Option<u64>,
    pub controller_held: Option<bool>,
    pub target_pct: Option<Vec<f64>>,
    /// From the bolt-writer (`WriterStatus`), when it has started.
    pub writer: Option<WriterPart>,
}

/// What the bolt-writer reported in the cycle the traverse was seen.
#[derive(Debug, Clone, PartialEq)]
pub struct WriterPart {
    pub holding: bool,
    pub sent_pct: Vec<f64>,
    pub applied_pct: Vec<f64>,
    pub manual_pct: Vec<f64>,
    pub mode: Vec<u8>,
    pub state: Vec<u8>,
}

impl TraverseRow {
    pub fn from_payloads(
        p: &LaneProfile,
        w: Option<&WriterStatus>,
        s: Option<&Setpoints>,
        other_bits: u64,
    ) -> Self {
        let lanes = (p.lanes as usize).min(MAX_LANES);
        let zones = (p.zones as usize).min(MAX_ZONES);
        let writer = w.filter(|w| w.started == 1).map(|w| {
            let n = (w.zones as usize).min(MAX_ZONES);
            WriterPart {
                holding: w.holding == 1,
                sent_pct: w.sent_pct[..n].to_vec(),
                applied_pct: w.applied_pct[..n].to_vec(),
                manual_pct: w.manual_pct[..n].to_vec(),
                mode: w.mode[..n].to_vec(),
                state: w.state[..n].to_vec(),
            }
        });
        let s = s.filter(|s| s.initialised == 1);
        Self {
            seq: p.profiles,
            utc_ns: p.completed_utc_ns,
            cycle: p.stamp.cycle,
            traverse_id: p.traverse,
            direction: p.direction,
            valid: p.valid == 1,
            left_edge_mm: p.left_edge_mm,
            right_edge_mm: p.right_edge_mm,
            stats: p.stats,
            alarm_bits: p.stamp.alarms | other_bits,
            lane_pct: p.lane_pct[..lanes].to_vec(),
            lane_valid: p.lane_valid[..lanes].to_vec(),
            zone_pct: p.zone_pct[..zones].to_vec(),
            controller: s.and_then(|s| ControllerKind::from_code(s.controller)),
            controller_steps: s.map(|s| s.steps),
            controller_held: s.map(|s| s.held == 1),
            target_pct: s.map(|s| s.target_pct[..(s.zones as usize).min(MAX_ZONES)].to_vec()),
            writer,
        }
    }
}

/// One alarm transition as the control socket's alarm log made it.
#[derive(Debug, Clone, PartialEq)]
pub struct AlarmRow {
    pub utc_ns: u64,
    pub cycle: u64,
    pub name: &'static str,
    pub priority: &'static str,
    /// 1-based, as on the line.
    pub zone: Option<u32>,
    pub from: &'static str,
    pub to: &'static str,
    pub cause: &'static str,
    /// The peer whose request caused it (an acknowledgement, a shelve).
    pub peer_uid: Option<u32>,
}

impl AlarmRow {
    pub fn from_transition(t: &Transition, uid: Option<u32>) -> Self {
        Self {
            utc_ns: t.at.utc_ms.saturating_mul(1_000_000),
            cycle: t.at.cycle,
            name: t.def.name,
            priority: t.def.priority.name(),
            zone: t.zone.map(|z| z + 1),
            from: t.from.name(),
            to: t.to.name(),
            cause: t.cause.name(),
            peer_uid: uid,
        }
    }
}

/// One operator change as audited (`identity::AuditRecord`).
#[derive(Debug, Clone, PartialEq)]
pub struct AuditRow {
    pub utc_ns: u64,
    pub who: String,
    pub role: &'static str,
    pub change: String,
    pub what: String,
    pub old: String,
    pub new: String,
    pub outcome: String,
}

impl AuditRow {
    pub fn from_record(r: &crate::identity::AuditRecord, utc_ns: u64) -> Self {
        Self {
            utc_ns,
            who: r.who.to_string(),
            role: r.role.name(),
            change: r.change.into(),
            what: r.what.into(),
            old: r.old.into(),
            new: r.new.into(),
            outcome: r.outcome.into(),
        }
    }
}

/// What the queue carries to the writer thread.
#[derive(Debug, Clone, PartialEq)]
pub enum Row {
    Traverse(Box<TraverseRow>),
    Alarm(AlarmRow),
    Audit(AuditRow),
}
