//! The alarm state machine after ISA-18.2: per instance (definition, zone) the states normal,
//! unacknowledged (active), acknowledged (active), returned-to-normal unacknowledged, plus
//! suppressed (by plant state, declared per definition) and shelved (by an operator, until an
//! expiry).
//!
//! The model is pure: [`AlarmModel::update`] takes one step's [`Inputs`] (raised bits, zone
//! conditions, context flags, the cycle, traverse count and UTC they belong to) and reports every
//! [`Transition`]. Delays count cycles or traverses of the inputs and shelving expires against the
//! inputs' UTC, so the same inputs always give the same transitions. Instances are allocated
//! once, in [`AlarmModel::new`]; a step does not allocate.

use filmcd_core::zone::ZoneState;

use super::{Definition, Delay};

/// The state of one alarm instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum State {
    Normal,
    /// Active, not yet acknowledged.
    Unacknowledged,
    /// Active and acknowledged.
    Acknowledged,
    /// No longer active, not yet acknowledged: a short-lived fault is not lost.
    ReturnedUnacknowledged,
    /// Active while its definition's suppressing plant state holds: recorded, not annunciated.
    Suppressed,
    /// Taken off the operator's list until an expiry (or an unshelve).
    Shelved,
}

impl State {
    pub fn name(self) -> &'static str {
        match self {
            State::Normal => "normal",
            State::Unacknowledged => "unacknowledged",
            State::Acknowledged => "acknowledged",
            State::ReturnedUnacknowledged => "returned-unacknowledged",
            State::Suppressed => "suppressed",
            State::Shelved => "shelved",
        }
    }

    /// States an operator still owes an acknowledgement.
    pub fn is_unacknowledged(self) -> bool {
        matches!(self, State::Unacknowledged | State::ReturnedUnacknowledged)
    }
}

/// Why a transition happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    Raised,
    Cleared,
    Acknowledged,
    Suppressed,
    Unsuppressed,
    Shelved,
    Unshelved,
    ShelveExpired,
}

impl Cause {
    pub fn name(self) -> &'static str {
        match self {
            Cause::Raised => "raised",
            Cause::Cleared => "cleared",
            Cause::Acknowledged => "acknowledged",
            Cause::Suppressed => "suppressed",
            Cause::Unsuppressed => "unsuppressed",
            Cause::Shelved => "shelved",
            Cause::Unshelved => "unshelved",
            Cause::ShelveExpired => "shelve-expired",
        }
    }
}

/// When something happened: the cycle and the UTC (ms since the Unix epoch) of the inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct At {
    pub cycle: u64,
    pub utc_ms: u64,
}

/// Plant states that may suppress alarms (see [`super::Suppress`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct Context<'a> {
    pub line_stopped: bool,
    pub start_up: bool,
    /// No zone is in auto: the controller moves nothing (the loop is open).
    pub open_loop: bool,
    /// The line's signals say the gauge cannot measure (stopped, sheet break, parked).
    pub gauge_off_sheet: bool,
    /// The loop closed fewer than the configured traverses ago (`fdd.settle_traverses`).
    pub settling: bool,
    /// Per zone (0-based); a zone not listed suppresses nothing.
    pub zone_states: &'a [ZoneState],
}

/// One step's inputs.
#[derive(Debug, Clone, Copy, Default)]
pub struct Inputs<'a> {
    pub at: At,
    /// Traverses completed so far (for delays counted in traverses).
    pub traverses: u64,
    /// Line-wide conditions, by definition bit.
    pub bits: u64,
    /// Per zone (0-based), the bits of the zoned definitions raised in that zone.
    pub zone_bits: &'a [u64],
    pub context: Context<'a>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Mark {
    cycle: u64,
    traverses: u64,
}

/// One alarm instance: a definition, and a zone for zoned definitions.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Instance {
    pub def: &'static Definition,
    /// 0-based.
    pub zone: Option<u32>,
    pub state: State,
    /// The condition after the on-/off-delay.
    pub active: bool,
    /// The definition's suppressing plant state held at the last step.
    pub suppressed: bool,
    /// UTC (ms) a shelve ends, while shelved.
    pub shelved_until_utc_ms: Option<u64>,
    /// When the condition came, for an instance not normal; `None` for one shelved before its
    /// condition ever came.
    pub first_raised: Option<At>,
    /// When the condition last went away, if it has since it was raised.
    pub cleared: Option<At>,
    /// Where the raw condition began to differ from `active` (the delay runs from here).
    pending: Option<Mark>,
}

/// A change of one instance's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transition {
    pub def: &'static Definition,
    pub zone: Option<u32>,
    pub from: State,
    pub to: State,
    pub cause: Cause,
    pub at: At,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum AlarmError {
    #[error("unknown alarm {0:?}")]
    Unknown(String),
    #[error("alarm {0:?} is not raised")]
    NotRaised(&'static str),
    #[error("alarm {0:?} is not shelved")]
    NotShelved(&'static str),
    #[error("alarm {0:?} is not raised per zone")]
    NotZoned(&'static str),
    #[error("alarm {name:?}: zone {} is outside 1–{zones}", zone + 1)]
    ZoneOutOfRange {
        name: &'static str,
        zone: u32,
        zones: u32,
    },
}

/// Every instance of a set of definitions on a line of `zones` zones.
#[derive(Debug, Clone)]
pub struct AlarmModel {
    defs: &'static [Definition],
    zones: u32,
    /// Instances of `defs[i]` start at `base[i]`.
    base: Vec<usize>,
    instances: Vec<Instance>,
}

fn elapsed(d: Delay, from: Mark, now: &Inputs) -> bool {
    match d {
        Delay::Cycles(n) => now.at.cycle.saturating_sub(from.cycle) >= n,
        Delay::Traverses(n) => now.traverses.saturating_sub(from.traverses) >= n,
    }
}

/// Where an instance goes when nothing holds it back: normal if inactive, else annunciated
/// unless suppressed.
fn entry_state(active: bool, suppressed: bool) -> State {
    match (active, suppressed) {
        (false, _) => State::Normal,
        (true, true) => State::Suppressed,
        (true, false) => State::Unacknowledged,
    }
}

impl Instance {
    fn new(def: &'static Definition, zone: Option<u32>) -> Self {
        Self {
            def,
            zone,
            state: State::Normal,
            active: false,
            suppressed: false,
            shelved_until_utc_ms: None,
            first_raised: None,
            cleared: None,
            pending: None,
        }
    }

    fn condition(&self, i: &Inputs) -> bool {
        match self.zone {
            None => i.bits & self.def.bit != 0,
            Some(z) => i
                .zone_bits
                .get(z as usize)
                .is_some_and(|b| b & self.def.bit != 0),
        }
    }

    fn suppressed_by(&self, c: &Context) -> bool {
        let s = self.def.suppress;
        let zone_held = self.zone.is_some_and(|z| {
            c.zone_states
                .get(z as usize)
                .is_some_and(|&st| !matches!(st, ZoneState::Auto | ZoneState::Edge))
        });
        (s.line_stopped && c.line_stopped)
            || (s.start_up && c.start_up)
            || (s.open_loop && c.open_loop)
            || (s.zone_held && zone_held)
            || (s.gauge_off_sheet && c.gauge_off_sheet)
            || (s.settling && c.settling)
    }

    /// Applies the on-/off-delay; returns the new debounced condition when it changed.
    fn debounce(&mut self, i: &Inputs) -> Option<bool> {
        let raw = self.condition(i);
        if raw == self.active {
            self.pending = None;
            return None;
        }
        let mark = *self.pending.get_or_insert(Mark {
            cycle: i.at.cycle,
            traverses: i.traverses,
        });
        let delay = if raw {
            self.def.on_delay
        } else {
            self.def.off_delay
        };
        if !elapsed(delay, mark, i) {
            return None;
        }
        self.pending = None;
        self.active = raw;
        Some(raw)
    }

    fn go(&mut self, to: State, cause: Cause, at: At) -> Transition {
        let from = self.state;
        if to == State::Normal {
            self.first_raised = None;
            self.cleared = None;
        }
        self.state = to;
        if to != State::Shelved {
            self.shelved_until_utc_ms = None;
        }
        Transition {
            def: self.def,
            zone: self.zone,
            from,
            to,
            cause,
            at,
        }
    }

    /// One step; at most one transition per instance and step.
    fn step(&mut self, i: &Inputs) -> Option<Transition> {
        let edge = self.debounce(i);
        match edge {
            // A new record starts where there is none, and under a shelve (what came before
            // the shelve was the operator's to dismiss).
            Some(true) if matches!(self.state, State::Normal | State::Shelved) => {
                self.first_raised = Some(i.at);
                self.cleared = None;
            }
            Some(false) => self.cleared = Some(i.at),
            _ => {}
        }
        self.suppressed = self.suppressed_by(&i.context);
        let (active, sup, at) = (self.active, self.suppressed, i.at);
        if self.state == State::Shelved {
            let expired = self.shelved_until_utc_ms.is_none_or(|t| at.utc_ms >= t);
            return expired.then(|| self.go(entry_state(active, sup), Cause::ShelveExpired, at));
        }
        use State::*;
        let (to, cause) = match (edge, self.state) {
            (Some(true), Normal | ReturnedUnacknowledged) if sup => (Suppressed, Cause::Suppressed),
            (Some(true), Normal | ReturnedUnacknowledged) => (Unacknowledged, Cause::Raised),
            (Some(false), Unacknowledged) => (ReturnedUnacknowledged, Cause::Cleared),
            (Some(false), Acknowledged | Suppressed) => (Normal, Cause::Cleared),
            (None, Unacknowledged | Acknowledged) if sup => (Suppressed, Cause::Suppressed),
            (None, Suppressed) if !sup => (Unacknowledged, Cause::Unsuppressed),
            _ => return None,
        };
        Some(self.go(to, cause, at))
    }
}

impl AlarmModel {
    /// Instances of every definition: one per line-wide definition, `zones` per zoned one.
    pub fn new(defs: &'static [Definition], zones: u32) -> Self {
        let mut base = Vec::with_capacity(defs.len());
        let mut instances = Vec::new();
        for d in defs {
            base.push(instances.len());
            if d.zoned {
                instances.extend((0..zones).map(|z| Instance::new(d, Some(z))));
            } else {
                instances.push(Instance::new(d, None));
            }
        }
        Self {
            defs,
            zones,
            base,
            instances,
        }
    }

    pub fn definitions(&self) -> &'static [Definition] {
        self.defs
    }

    pub fn zones(&self) -> u32 {
        self.zones
    }

    /// One step of every instance; `on` sees each transition, in definition then zone order.
    pub fn update(&mut self, inputs: &Inputs, mut on: impl FnMut(&Transition)) {
        for inst in &mut self.instances {
            if let Some(t) = inst.step(inputs) {
                on(&t);
            }
        }
    }

    /// Every instance, normal ones included.
    pub fn instances(&self) -> impl Iterator<Item = &Instance> {
        self.instances.iter()
    }

    /// The instances an alarm list shows: every one not normal.
    pub fn logged(&self) -> impl Iterator<Item = &Instance> {
        self.instances.iter().filter(|i| i.state != State::Normal)
    }

    pub fn unacknowledged(&self) -> impl Iterator<Item = &Instance> {
        self.instances
            .iter()
            .filter(|i| i.state.is_unacknowledged())
    }

    /// The instances `name` and `zone` (0-based) select: one, or with no zone given every zone
    /// of a zoned definition.
    fn select(&self, name: &str, zone: Option<u32>) -> Result<std::ops::Range<usize>, AlarmError> {
        let i = self
            .defs
            .iter()
            .position(|d| d.name == name)
            .ok_or_else(|| AlarmError::Unknown(name.to_string()))?;
        let d = &self.defs[i];
        let b = self.base[i];
        match (d.zoned, zone) {
            (false, None) => Ok(b..b + 1),
            (false, Some(_)) => Err(AlarmError::NotZoned(d.name)),
            (true, None) => Ok(b..b + self.zones as usize),
            (true, Some(z)) if z < self.zones => Ok(b + z as usize..b + z as usize + 1),
            (true, Some(z)) => Err(AlarmError::ZoneOutOfRange {
                name: d.name,
                zone: z,
                zones: self.zones,
            }),
        }
    }

    fn def_name(&self, r: &std::ops::Range<usize>) -> &'static str {
        self.instances[r.start].def.name
    }

    /// Acknowledges the selected instances that await it; `NotRaised` if none did.
    pub fn ack(
        &mut self,
        name: &str,
        zone: Option<u32>,
        at: At,
        mut on: impl FnMut(&Transition),
    ) -> Result<usize, AlarmError> {
        let r = self.select(name, zone)?;
        let n = self.ack_range(r.clone(), at, &mut on);
        if n == 0 {
            return Err(AlarmError::NotRaised(self.def_name(&r)));
        }
        Ok(n)
    }

    /// Acknowledges every instance that awaits it; returns how many.
    pub fn ack_all(&mut self, at: At, mut on: impl FnMut(&Transition)) -> usize {
        self.ack_range(0..self.instances.len(), at, &mut on)
    }

    fn ack_range(
        &mut self,
        r: std::ops::Range<usize>,
        at: At,
        on: &mut impl FnMut(&Transition),
    ) -> usize {
        let mut n = 0;
        for inst in &mut self.instances[r] {
            let to = match inst.state {
                State::Unacknowledged => State::Acknowledged,
                State::ReturnedUnacknowledged => State::Normal,
                _ => continue,
            };
            on(&inst.go(to, Cause::Acknowledged, at));
            n += 1;
        }
        n
    }

    /// Shelves the selected instances until `until_utc_ms` (a shelved one gets the new expiry).
    pub fn shelve(
        &mut self,
        name: &str,
        zone: Option<u32>,
        until_utc_ms: u64,
        at: At,
        mut on: impl FnMut(&Transition),
    ) -> Result<usize, AlarmError> {
        let r = self.select(name, zone)?;
        for inst in &mut self.instances[r.clone()] {
            on(&inst.go(State::Shelved, Cause::Shelved, at));
            inst.shelved_until_utc_ms = Some(until_utc_ms);
        }
        Ok(r.len())
    }

    /// Ends the shelve of the selected instances; `NotShelved` if none was.
    pub fn unshelve(
        &mut self,
        name: &str,
        zone: Option<u32>,
        at: At,
        mut on: impl FnMut(&Transition),
    ) -> Result<usize, AlarmError> {
        let r = self.select(name, zone)?;
        let mut n = 0;
        for inst in &mut self.instances[r.clone()] {
            if inst.state == State::Shelved {
                let to = entry_state(inst.active, inst.suppressed);
                on(&inst.go(to, Cause::Unshelved, at));
                n += 1;
            }
        }
        if n == 0 {
            return Err(AlarmError::NotShelved(self.def_name(&r)));
        }
        Ok(n)
    }

    /// Puts back an instance a previous run left unacknowledged (inactive until the inputs say
    /// otherwise).
    pub fn restore_unacknowledged(
        &mut self,
        name: &str,
        zone: Option<u32>,
        first_raised: At,
    ) -> Result<(), AlarmError> {
        let r = self.select(name, zone)?;
        for inst in &mut self.instances[r] {
            inst.state = State::ReturnedUnacknowledged;
            inst.first_raised = Some(first_raised);
        }
        Ok(())
    }

    /// Puts back a shelve a previous run made; it expires as usual.
    pub fn restore_shelved(
        &mut self,
        name: &str,
        zone: Option<u32>,
        until_utc_ms: u64,
    ) -> Result<(), AlarmError> {
        let r = self.select(name, zone)?;
        for inst in &mut self.instances[r] {
            inst.state = State::Shelved;
            inst.shelved_until_utc_ms = Some(until_utc_ms);
        }
        Ok(())
    }
}
