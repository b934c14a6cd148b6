//! The mixed fault schedule, planned in wall seconds from the end of the settling time: rounds
//! of faults, each followed by a quiet recovery window in which the CD 2σ must come back. Every
//! round has the heater-node, gauge and control-task faults; the runtime and the plant are
//! killed in round 0 and then every fourth round (so most incarnations live several rounds
//! and a slow leak shows in their resource series); the MQTT broker and the PostgreSQL server,
//! where the soak has them, every other round.

/// One injected fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// A heater node sends nothing (plant scenario `silent-node`).
    SilentNode,
    /// The gauge stops scanning (plant scenario `scan-gap`): no datagrams.
    ScanGap,
    /// The gauge reboots (plant scenario `gauge-traverse-reset`): its counters restart.
    GaugeReset,
    /// `kill -9` of the control task's own process, started again after the fault's span.
    ControlKill,
    /// `kill -9` of the plant (heaters, bus hub, gauge), started again after the span.
    PlantRestart,
    /// `kill -9` of the runtime, started again after the span.
    RuntimeKill,
    /// `kill -9` of the MQTT broker the runtime's Sparkplug B client publishes to, started
    /// again after the span.
    BrokerRestart,
    /// `kill -9` of the PostgreSQL server the runtime's historian replicates to, started again
    /// after the span.
    PgRestart,
}

impl Fault {
    pub fn name(self) -> &'static str {
        match self {
            Fault::SilentNode => "heater node silent",
            Fault::ScanGap => "gauge scan gap",
            Fault::GaugeReset => "gauge reboot (counters reset)",
            Fault::ControlKill => "control task kill -9",
            Fault::PlantRestart => "plant kill -9 and restart",
            Fault::RuntimeKill => "runtime kill -9 and restart",
            Fault::BrokerRestart => "MQTT broker kill -9 and restart",
            Fault::PgRestart => "PostgreSQL server kill -9 and restart",
        }
    }

    /// Wall seconds the fault lasts (a killed process stays down this long). The PostgreSQL
    /// server's outage must outlast the replicator's noticing it (a poll) and the soak's
    /// `unreachable_alarm_s` with a margin, or no alarm is due.
    pub fn span_s(self) -> f64 {
        match self {
            Fault::SilentNode | Fault::ScanGap | Fault::PgRestart => 3.0,
            Fault::GaugeReset => 0.0,
            Fault::ControlKill
            | Fault::PlantRestart
            | Fault::RuntimeKill
            | Fault::BrokerRestart => 2.0,
        }
    }

    /// Wall seconds of recovery after the fault, of the run's `recovery_s`: the broker's and
    /// the server's restarts touch neither the loop nor the bus, so they need only the time for
    /// the clients to reconnect (the Sparkplug host's first retry after a second, births, data;
    /// the replicator's retry within half a second and its backlog of a few seconds' rows).
    pub fn recovery_s(self, recovery_s: f64) -> f64 {
        match self {
            Fault::BrokerRestart => recovery_s.min(8.0),
            Fault::PgRestart => recovery_s.min(6.0),
            _ => recovery_s,
        }
    }

    /// Every alarm the fault must raise and then clear: each inner list is one requirement,
    /// met by any of its alarms (a lost bus is reported as the bus or as its silent nodes).
    /// A killed runtime raises nothing itself; its restart is checked otherwise.
    pub fn expected(self) -> &'static [&'static [&'static str]] {
        match self {
            Fault::SilentNode => &[&["heater-node-silent"]],
            Fault::ScanGap => &[&["gauge-stale"]],
            Fault::GaugeReset => &[&["gauge-traverse-reset"]],
            Fault::ControlKill => &[&["control-task-lost"]],
            Fault::PlantRestart => &[&["gauge-stale"], &["can-bus-error", "heater-node-silent"]],
            Fault::RuntimeKill => &[],
            Fault::BrokerRestart => &[&["sparkplug-disconnected"]],
            Fault::PgRestart => &[&["historian-server-unreachable"]],
        }
    }

    /// Injected by the plant's scenario (planned before the plant starts).
    pub fn in_scenario(self) -> bool {
        matches!(self, Fault::SilentNode | Fault::ScanGap | Fault::GaugeReset)
    }
}

/// One planned fault: wall seconds from the schedule's start.
#[derive(Debug, Clone, Copy)]
pub struct Slot {
    pub round: usize,
    pub fault: Fault,
    pub start_s: f64,
    /// Start of the next slot (or the end of the run): the recovery window ends here.
    pub next_s: f64,
}

impl Slot {
    pub fn end_s(&self) -> f64 {
        self.start_s + self.fault.span_s()
    }
}

/// The servers outside the runtime the soak has, and so restarts.
#[derive(Debug, Clone, Copy, Default)]
pub struct Servers {
    /// The MQTT broker of `[sparkplug]`.
    pub mqtt: bool,
    /// The PostgreSQL server of `[historian.postgres]`.
    pub postgres: bool,
}

/// The faults of round `r`, in order.
pub fn round(r: usize, servers: Servers) -> Vec<Fault> {
    let mut v = vec![
        Fault::SilentNode,
        Fault::ScanGap,
        Fault::GaugeReset,
        Fault::ControlKill,
    ];
    if r.is_multiple_of(4) {
        v.push(Fault::RuntimeKill);
    }
    if r.is_multiple_of(2) {
        v.push(Fault::PlantRestart);
        if servers.mqtt {
            v.push(Fault::BrokerRestart);
        }
        if servers.postgres {
            v.push(Fault::PgRestart);
        }
    }
    v
}

/// Whole rounds until `span_s` wall seconds are filled (at least one), each fault followed by
/// its share of `recovery_s`.
pub fn plan(span_s: f64, recovery_s: f64, servers: Servers) -> Vec<Slot> {
    let mut slots: Vec<Slot> = Vec::new();
    let mut t = 0.0;
    let mut r = 0;
    while r == 0 || t < span_s {
        for f in round(r, servers) {
            slots.push(Slot {
                round: r,
                fault: f,
                start_s: t,
                next_s: 0.0,
            });
            t += f.span_s() + f.recovery_s(recovery_s);
        }
        r += 1;
    }
    let starts: Vec<f64> = slots.iter().skip(1).map(|s| s.start_s).chain([t]).collect();
    for (s, next) in slots.iter_mut().zip(starts) {
        s.next_s = next;
    }
    slots
}

/// The scenario file of a plant incarnation started `at_s` wall seconds into the schedule and
/// ended by the next plant restart at `until_s`: the scenario faults planned in between, in
/// the plant's process seconds.
pub fn scenario(slots: &[Slot], at_s: f64, until_s: f64, scale: f64, node: u32) -> String {
    let mut s = String::from("name = \"soak\"\ndescription = \"tests/soak.rs fault schedule\"\n");
    for slot in slots
        .iter()
        .filter(|s| s.fault.in_scenario() && s.start_s >= at_s && s.start_s < until_s)
    {
        let start = ((slot.start_s - at_s) * scale).max(0.0);
        let end = (slot.end_s() - at_s) * scale;
        let ev = match slot.fault {
            Fault::SilentNode => format!(
                "kind = \"silent-node\"\nnode_id = {node}\nstart_s = {start}\nend_s = {end}\n"
            ),
            Fault::ScanGap => {
                format!("kind = \"scan-gap\"\nstart_s = {start}\nend_s = {end}\n")
            }
            Fault::GaugeReset => format!("kind = \"gauge-traverse-reset\"\nstart_s = {start}\n"),
            _ => continue,
        };
        s.push_str("\n[[event]]\n");
        s.push_str(&ev);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOTH: Servers = Servers {
        mqtt: true,
        postgres: true,
    };

    #[test]
    fn round_zero_has_every_fault_and_later_rounds_space_the_restarts() {
        let p = plan(10.0, 5.0, BOTH);
        let kinds: Vec<Fault> = p.iter().map(|s| s.fault).collect();
        for f in [
            Fault::SilentNode,
            Fault::ScanGap,
            Fault::GaugeReset,
            Fault::ControlKill,
            Fault::RuntimeKill,
            Fault::PlantRestart,
            Fault::BrokerRestart,
            Fault::PgRestart,
        ] {
            assert!(kinds.contains(&f), "{f:?}");
        }
        assert_eq!(round(1, BOTH).len(), 4);
        for f in [Fault::PlantRestart, Fault::BrokerRestart, Fault::PgRestart] {
            assert!(round(2, BOTH).contains(&f), "{f:?}");
        }
        assert!(!round(2, BOTH).contains(&Fault::RuntimeKill));
        let none = plan(10.0, 5.0, Servers::default());
        assert!(
            !none
                .iter()
                .any(|s| matches!(s.fault, Fault::BrokerRestart | Fault::PgRestart))
        );
    }
}
