use filmcd_core::zone::ZoneState;

use super::model::{At, Cause, Context, Inputs, State};
use super::*;

#[test]
fn bits_are_distinct_and_names_round_trip() {
    let mut seen = 0u64;
    for a in ALL {
        assert_eq!(seen & a.bit, 0, "{} reuses a bit", a.name);
        seen |= a.bit;
        assert_eq!(by_name(a.name), Some(*a));
    }
    let v: Vec<_> = names(GAUGE_STALE.bit | CONTROL_TASK_LOST.bit).collect();
    assert_eq!(v, ["control-task-lost", "gauge-stale"]);
}

const PLAIN: Definition = Definition {
    bit: 1,
    name: "plain",
    priority: Priority::High,
    on_delay: Delay::NONE,
    off_delay: Delay::NONE,
    zoned: false,
    suppress: Suppress::NEVER,
};
const DELAYED: Definition = Definition {
    bit: 2,
    name: "delayed",
    on_delay: Delay::Cycles(3),
    off_delay: Delay::Traverses(2),
    ..PLAIN
};
const STOPPABLE: Definition = Definition {
    bit: 4,
    name: "stoppable",
    suppress: Suppress {
        zone_held: false,
        line_stopped: true,
        start_up: true,
        open_loop: false,
        gauge_off_sheet: false,
        settling: false,
    },
    ..PLAIN
};
const ZONED: Definition = Definition {
    bit: 8,
    name: "zoned",
    zoned: true,
    suppress: Suppress {
        zone_held: true,
        line_stopped: false,
        start_up: false,
        open_loop: false,
        gauge_off_sheet: false,
        settling: false,
    },
    ..PLAIN
};
static DEFS: [Definition; 4] = [PLAIN, DELAYED, STOPPABLE, ZONED];

/// Drives a model of [`DEFS`] on 3 zones one cycle at a time and keeps what it reported.
struct Rig {
    m: AlarmModel,
    cycle: u64,
    traverses: u64,
    line_stopped: bool,
    start_up: bool,
    settling: bool,
    zone_states: [ZoneState; 3],
    zone_bits: [u64; 3],
    seen: Vec<(&'static str, Option<u32>, State, Cause)>,
}

impl Rig {
    fn new() -> Self {
        Self {
            m: AlarmModel::new(&DEFS, 3),
            cycle: 0,
            traverses: 0,
            line_stopped: false,
            start_up: false,
            settling: false,
            zone_states: [ZoneState::Auto; 3],
            zone_bits: [0; 3],
            seen: Vec::new(),
        }
    }

    fn at(&self) -> At {
        At {
            cycle: self.cycle,
            utc_ms: 1_000_000 + self.cycle * 10,
        }
    }

    /// One cycle with `bits` raised; returns the transitions of this cycle.
    fn step(&mut self, bits: u64) -> Vec<(&'static str, Option<u32>, State, Cause)> {
        self.cycle += 1;
        let inputs = Inputs {
            at: self.at(),
            traverses: self.traverses,
            bits,
            zone_bits: &self.zone_bits,
            context: Context {
                line_stopped: self.line_stopped,
                start_up: self.start_up,
                open_loop: false,
                gauge_off_sheet: false,
                settling: self.settling,
                zone_states: &self.zone_states,
            },
        };
        let mut out = Vec::new();
        self.m
            .update(&inputs, |t| out.push((t.def.name, t.zone, t.to, t.cause)));
        self.seen.extend(out.iter().copied());
        out
    }

    fn state(&self, name: &str, zone: Option<u32>) -> State {
        self.m
            .instances()
            .find(|i| i.def.name == name && i.zone == zone)
            .map(|i| i.state)
            .unwrap()
    }

    fn ack(&mut self, name: &str) -> Result<usize, AlarmError> {
        let at = self.at();
        self.m.ack(name, None, at, |_| {})
    }
}

#[test]
fn raise_clear_and_ack_in_every_state() {
    let mut r = Rig::new();
    assert_eq!(
        r.ack("plain"),
        Err(AlarmError::NotRaised("plain")),
        "normal"
    );
    assert_eq!(
        r.step(1),
        [("plain", None, State::Unacknowledged, Cause::Raised)]
    );
    let first = r.m.logged().next().unwrap().first_raised.unwrap();
    assert_eq!(first.cycle, 1);
    assert_eq!(r.ack("plain"), Ok(1), "unacknowledged → acknowledged");
    assert_eq!(r.state("plain", None), State::Acknowledged);
    assert_eq!(r.ack("plain"), Err(AlarmError::NotRaised("plain")), "acked");
    assert_eq!(r.step(0), [("plain", None, State::Normal, Cause::Cleared)]);
    assert_eq!(r.m.logged().count(), 0);
    // Raised and gone before anyone looked: kept until acknowledged.
    r.step(1);
    assert_eq!(
        r.step(0),
        [("plain", None, State::ReturnedUnacknowledged, Cause::Cleared)]
    );
    let i = r.m.logged().next().unwrap();
    assert_eq!(
        (i.first_raised.unwrap().cycle, i.cleared.unwrap().cycle),
        (3, 4)
    );
    // Back before the acknowledgement: active again, first raised unchanged.
    r.step(1);
    assert_eq!(r.state("plain", None), State::Unacknowledged);
    assert_eq!(r.m.logged().next().unwrap().first_raised.unwrap().cycle, 3);
    r.step(0);
    assert_eq!(r.ack("plain"), Ok(1), "returned → normal");
    assert_eq!(r.state("plain", None), State::Normal);
    assert!(matches!(r.ack("fire"), Err(AlarmError::Unknown(_))));
}

#[test]
fn on_delay_counts_cycles_and_off_delay_traverses() {
    let mut r = Rig::new();
    r.step(2);
    r.step(2);
    r.step(0);
    r.step(2);
    r.step(2);
    r.step(2);
    assert_eq!(r.state("delayed", None), State::Normal, "chatter filtered");
    assert_eq!(
        r.step(2),
        [("delayed", None, State::Unacknowledged, Cause::Raised)]
    );
    assert_eq!(r.m.logged().next().unwrap().first_raised.unwrap().cycle, 7);
    // Off-delay: two traverses without the condition, however many cycles that takes.
    for _ in 0..20 {
        assert!(r.step(0).is_empty());
    }
    r.traverses += 1;
    assert!(r.step(0).is_empty());
    r.traverses += 1;
    assert_eq!(
        r.step(0),
        [(
            "delayed",
            None,
            State::ReturnedUnacknowledged,
            Cause::Cleared
        )]
    );
}

#[test]
fn suppression_records_and_releases() {
    let mut r = Rig::new();
    r.line_stopped = true;
    assert_eq!(
        r.step(4),
        [("stoppable", None, State::Suppressed, Cause::Suppressed)]
    );
    assert_eq!(r.ack("stoppable"), Err(AlarmError::NotRaised("stoppable")));
    assert_eq!(r.m.logged().count(), 1, "recorded, not dropped");
    r.line_stopped = false;
    assert_eq!(
        r.step(4),
        [(
            "stoppable",
            None,
            State::Unacknowledged,
            Cause::Unsuppressed
        )]
    );
    // Entering suppression while annunciated.
    r.start_up = true;
    assert_eq!(
        r.step(4),
        [("stoppable", None, State::Suppressed, Cause::Suppressed)]
    );
    assert_eq!(
        r.step(0),
        [("stoppable", None, State::Normal, Cause::Cleared)]
    );
    // A plain definition ignores the plant state.
    assert_eq!(r.step(1)[0].2, State::Unacknowledged);
}

#[test]
fn zoned_instances_follow_their_zone_state() {
    let mut r = Rig::new();
    r.zone_states[1] = ZoneState::Manual;
    r.zone_bits = [0, 8, 8];
    let t = r.step(0);
    assert_eq!(
        t,
        [
            ("zoned", Some(1), State::Suppressed, Cause::Suppressed),
            ("zoned", Some(2), State::Unacknowledged, Cause::Raised),
        ]
    );
    r.zone_states[1] = ZoneState::Auto;
    assert_eq!(
        r.step(0),
        [("zoned", Some(1), State::Unacknowledged, Cause::Unsuppressed)]
    );
    let at = r.at();
    assert_eq!(r.m.ack("zoned", Some(2), at, |_| {}), Ok(1));
    assert_eq!(r.state("zoned", Some(1)), State::Unacknowledged);
    assert_eq!(r.m.ack("zoned", None, at, |_| {}), Ok(1), "every zone");
    assert_eq!(
        r.m.ack("zoned", Some(3), at, |_| {}),
        Err(AlarmError::ZoneOutOfRange {
            name: "zoned",
            zone: 3,
            zones: 3
        })
    );
    assert_eq!(
        r.m.ack("plain", Some(0), at, |_| {}),
        Err(AlarmError::NotZoned("plain"))
    );
    // An edge zone's setpoint stands still: judged like a zone in auto; a disabled one is not.
    r.zone_states[0] = ZoneState::Edge;
    r.zone_states[1] = ZoneState::Disabled;
    r.zone_bits = [8, 8, 8];
    assert_eq!(
        r.step(0),
        [
            ("zoned", Some(0), State::Unacknowledged, Cause::Raised),
            ("zoned", Some(1), State::Suppressed, Cause::Suppressed),
        ]
    );
}

#[test]
fn shelve_hides_until_expiry_or_unshelve() {
    let mut r = Rig::new();
    r.step(1);
    let at = r.at();
    let until = at.utc_ms + 50;
    let mut t = Vec::new();
    assert_eq!(
        r.m.shelve("plain", None, until, at, |x| t.push(x.cause)),
        Ok(1)
    );
    assert_eq!(t, [Cause::Shelved]);
    assert_eq!(r.ack("plain"), Err(AlarmError::NotRaised("plain")));
    // Condition comes and goes while shelved: nothing is annunciated.
    assert!(r.step(0).is_empty());
    assert!(r.step(1).is_empty());
    assert_eq!(r.state("plain", None), State::Shelved);
    for _ in 0..2 {
        r.step(1);
    }
    // utc advances 10 ms a cycle: the shelve ends at cycle 6, the alarm still active.
    assert_eq!(
        r.step(1),
        [("plain", None, State::Unacknowledged, Cause::ShelveExpired)]
    );
    let i = r.m.logged().next().unwrap();
    assert_eq!(
        (i.first_raised.unwrap().cycle, i.cleared),
        (3, None),
        "raised again under the shelve: the record starts there"
    );
    // Unshelve by hand, condition gone meanwhile.
    let at = r.at();
    r.m.shelve("plain", None, u64::MAX, at, |_| {}).unwrap();
    r.step(0);
    assert_eq!(r.m.unshelve("plain", None, at, |_| {}), Ok(1));
    assert_eq!(r.state("plain", None), State::Normal);
    // Shelved before its condition ever came: listed, with no time raised.
    r.m.shelve("delayed", None, u64::MAX, at, |_| {}).unwrap();
    assert_eq!(r.m.logged().next().unwrap().first_raised, None);
    assert_eq!(
        r.m.unshelve("plain", None, at, |_| {}),
        Err(AlarmError::NotShelved("plain"))
    );
}

#[test]
fn unshelve_under_suppression_is_suppressed_and_restore_round_trips() {
    let mut r = Rig::new();
    let at = r.at();
    r.m.shelve("stoppable", None, u64::MAX, at, |_| {}).unwrap();
    r.line_stopped = true;
    r.step(4);
    r.m.unshelve("stoppable", None, r.at(), |_| {}).unwrap();
    assert_eq!(r.state("stoppable", None), State::Suppressed);

    let mut m = AlarmModel::new(&DEFS, 3);
    let raised = At {
        cycle: 7,
        utc_ms: 70,
    };
    m.restore_unacknowledged("zoned", Some(2), raised).unwrap();
    m.restore_shelved("plain", None, 99).unwrap();
    let states: Vec<_> = m.logged().map(|i| (i.def.name, i.zone, i.state)).collect();
    assert_eq!(
        states,
        [
            ("plain", None, State::Shelved),
            ("zoned", Some(2), State::ReturnedUnacknowledged)
        ]
    );
    assert!(m.restore_shelved("gone", None, 1).is_err());
}

#[test]
fn same_inputs_same_transitions() {
    let run = || {
        let mut r = Rig::new();
        for k in 0..200u64 {
            r.line_stopped = k % 37 < 5;
            r.zone_bits = [(k % 3 == 0) as u64 * 8, 0, 8];
            if k % 11 == 0 {
                r.traverses += 1;
            }
            r.step(k % 7 % 3);
        }
        r.seen
    };
    let a = run();
    assert!(a.len() > 20);
    assert_eq!(a, run());
}
