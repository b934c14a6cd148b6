//! The state of a die-bolt zone: one enum for the controllers, the writer, the control socket and
//! every view, so that "what is zone 17 doing" has one answer everywhere.
//!
//! A zone's state is derived, each cycle, from independent facts with a fixed precedence:
//! configuration (edge, disabled) over the device (unavailable) over monitoring (excluded) over the
//! operator's choice (manual, auto). An operator's choice is kept while a stronger fact holds, so a
//! zone that comes back (a heater node answers again, monitoring releases it) returns to what the
//! operator last asked for — held at its last good value until then, which keeps every transition
//! bumpless.

use serde::{Deserialize, Serialize};

/// What the operator has asked of a zone (persisted across restarts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u8)]
pub enum ZoneMode {
    #[default]
    Auto = 0,
    Manual = 1,
}

impl ZoneMode {
    /// The code carried in shared memory (`WriterStatus::mode`).
    pub const fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(c: u8) -> Option<ZoneMode> {
        [ZoneMode::Auto, ZoneMode::Manual]
            .into_iter()
            .find(|m| m.code() == c)
    }
}

/// What a zone is doing this cycle. Codes start at 1: zeroed shared memory (a status not yet
/// published) reads as no state at all, never as `Auto`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u8)]
pub enum ZoneState {
    /// Driven by the controller.
    Auto = 1,
    /// Held at the operator's manual setpoint; its effect on the profile is known to the model.
    Manual = 2,
    /// Over the trimmed film edge (configuration): held, and its lanes are not part of the fit.
    /// An operator's manual setpoint still reaches the heater; the controller keeps the zone
    /// as an edge zone.
    Edge = 3,
    /// The heater node does not answer or reports a fault: held at its applied value.
    Unavailable = 4,
    /// Taken out of service by an engineer (configuration): held at its applied value.
    Disabled = 5,
    /// Excluded from control by fault monitoring: held at its last good value.
    Excluded = 6,
}

/// The facts a zone's state is derived from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ZoneFacts {
    pub edge: bool,
    pub disabled: bool,
    pub available: bool,
    pub excluded: bool,
    pub mode: ZoneMode,
}

/// The configured facts of every zone: the edge zones at both sides of the sheet and the
/// zones an engineer took out of service.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ZoneLayout {
    pub edge: Vec<bool>,
    pub disabled: Vec<bool>,
}

impl ZoneLayout {
    /// `edge_zones` at each side; `disabled` are 0-based zones (out-of-range ones are the
    /// config's to refuse, and are ignored here).
    pub fn new(zones: usize, edge_zones: usize, disabled: &[usize]) -> Self {
        let edge = (0..zones)
            .map(|z| z < edge_zones || z + edge_zones >= zones)
            .collect();
        let mut d = vec![false; zones];
        for &z in disabled {
            if let Some(v) = d.get_mut(z) {
                *v = true;
            }
        }
        Self { edge, disabled: d }
    }

    pub fn zones(&self) -> usize {
        self.edge.len()
    }

    /// Zone `z`'s facts with the device's and the operator's parts of this cycle.
    pub fn facts(&self, z: usize, available: bool, mode: ZoneMode) -> ZoneFacts {
        ZoneFacts {
            edge: self.edge.get(z).copied().unwrap_or(false),
            disabled: self.disabled.get(z).copied().unwrap_or(false),
            available,
            excluded: false,
            mode,
        }
    }
}

/// Why an operator's request for a zone is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ZoneRequestError {
    #[error("zone is disabled (configuration)")]
    Disabled,
}

impl ZoneState {
    pub const ALL: [ZoneState; 6] = [
        ZoneState::Auto,
        ZoneState::Manual,
        ZoneState::Edge,
        ZoneState::Unavailable,
        ZoneState::Disabled,
        ZoneState::Excluded,
    ];

    /// The state the facts give, by the precedence in the module comment.
    pub fn derive(f: ZoneFacts) -> ZoneState {
        if f.edge {
            ZoneState::Edge
        } else if f.disabled {
            ZoneState::Disabled
        } else if !f.available {
            ZoneState::Unavailable
        } else if f.excluded {
            ZoneState::Excluded
        } else {
            match f.mode {
                ZoneMode::Auto => ZoneState::Auto,
                ZoneMode::Manual => ZoneState::Manual,
            }
        }
    }

    /// Whether an operator may change this zone's mode. Only a disabled zone refuses: a zone
    /// that is unavailable or excluded keeps the request, which applies when it returns.
    pub fn accepts_request(f: ZoneFacts) -> Result<(), ZoneRequestError> {
        if f.disabled {
            Err(ZoneRequestError::Disabled)
        } else {
            Ok(())
        }
    }

    /// True for zones the controller does not move.
    pub fn is_held(self) -> bool {
        self != ZoneState::Auto
    }

    /// True where the zone's lanes take part in the controller's fit: every zone but an edge
    /// zone, whose lanes are over the trimmed edge.
    pub fn lanes_in_fit(self) -> bool {
        self != ZoneState::Edge
    }

    /// The code carried in shared memory (`WriterStatus::state`).
    pub fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(c: u8) -> Option<ZoneState> {
        ZoneState::ALL.into_iter().find(|s| s.code() == c)
    }

    pub fn name(self) -> &'static str {
        match self {
            ZoneState::Auto => "auto",
            ZoneState::Manual => "manual",
            ZoneState::Edge => "edge",
            ZoneState::Unavailable => "unavailable",
            ZoneState::Disabled => "disabled",
            ZoneState::Excluded => "excluded",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts() -> ZoneFacts {
        ZoneFacts {
            available: true,
            ..ZoneFacts::default()
        }
    }

    #[test]
    fn operator_mode_applies_only_without_a_stronger_fact() {
        let mut f = facts();
        assert_eq!(ZoneState::derive(f), ZoneState::Auto);
        f.mode = ZoneMode::Manual;
        assert_eq!(ZoneState::derive(f), ZoneState::Manual);
        f.excluded = true;
        assert_eq!(ZoneState::derive(f), ZoneState::Excluded);
        f.available = false;
        assert_eq!(ZoneState::derive(f), ZoneState::Unavailable);
        f.disabled = true;
        assert_eq!(ZoneState::derive(f), ZoneState::Disabled);
        f.edge = true;
        assert_eq!(ZoneState::derive(f), ZoneState::Edge);
    }

    #[test]
    fn a_zone_that_returns_goes_back_to_the_operators_choice() {
        let mut f = facts();
        f.mode = ZoneMode::Manual;
        f.available = false;
        assert_eq!(ZoneState::derive(f), ZoneState::Unavailable);
        f.available = true;
        assert_eq!(ZoneState::derive(f), ZoneState::Manual);
        f.excluded = true;
        f.mode = ZoneMode::Auto;
        assert_eq!(ZoneState::derive(f), ZoneState::Excluded);
        f.excluded = false;
        assert_eq!(ZoneState::derive(f), ZoneState::Auto);
    }

    #[test]
    fn requests_are_refused_only_for_a_disabled_zone() {
        let mut f = facts();
        f.available = false;
        f.excluded = true;
        f.edge = true;
        assert_eq!(ZoneState::accepts_request(f), Ok(()));
        f.disabled = true;
        assert_eq!(
            ZoneState::accepts_request(f),
            Err(ZoneRequestError::Disabled)
        );
    }

    #[test]
    fn layout_marks_edge_zones_at_both_sides_and_disabled_zones() {
        let l = ZoneLayout::new(7, 2, &[3, 99]);
        assert_eq!(l.edge, [true, true, false, false, false, true, true]);
        assert_eq!(l.disabled, [false, false, false, true, false, false, false]);
        assert_eq!(
            ZoneState::derive(l.facts(3, true, ZoneMode::Auto)),
            ZoneState::Disabled
        );
        assert_eq!(
            ZoneState::derive(l.facts(2, true, ZoneMode::Manual)),
            ZoneState::Manual
        );
        assert_eq!(
            ZoneState::derive(l.facts(6, false, ZoneMode::Auto)),
            ZoneState::Edge
        );
        assert_eq!(
            ZoneState::derive(l.facts(4, false, ZoneMode::Auto)),
            ZoneState::Unavailable
        );
    }

    #[test]
    fn every_state_round_trips_its_code_and_only_auto_moves() {
        for s in ZoneState::ALL {
            assert_eq!(ZoneState::from_code(s.code()), Some(s));
            assert_eq!(s.is_held(), s != ZoneState::Auto);
        }
        assert_eq!(ZoneState::from_code(0), None, "zeroed memory is no state");
        assert_eq!(ZoneState::from_code(7), None);
        for m in [ZoneMode::Auto, ZoneMode::Manual] {
            assert_eq!(ZoneMode::from_code(m.code()), Some(m));
        }
        assert!(!ZoneState::Edge.lanes_in_fit());
        assert!(ZoneState::Excluded.lanes_in_fit());
    }
}
