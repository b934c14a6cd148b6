//! The metrics filmcd publishes and the payloads that carry them (docs/integration.md).
//!
//! The edge node (one runtime host's filmcd) has a few metrics of its own; its device, named
//! after the line id, has one fixed list per traverse: the traverse, its statistics, the zones'
//! setpoints, modes and states as arrays (Sparkplug 3.0 `DoubleArray` / `StringArray`: one metric
//! per quantity rather than one per zone, so a 300-zone line has the same 30-odd metrics as a
//! 49-zone one), the controller, and the active alarms of the control socket's alarm model.
//! Births carry every metric with its name, alias and datatype; DATA messages carry only the
//! metrics whose value changed (report by exception), by alias.

use std::borrow::Cow;

use serde_json::Value as Json;

use super::payload::{Metric, Payload, Value, datatype, double_array, string_array};
use crate::alarm;
use crate::control_socket::Snapshot;
use crate::shm::MAX_ZONES;
use filmcd_core::control::ControllerKind;
use filmcd_core::zone::{ZoneMode, ZoneState};

/// The node metric a host writes `true` to in an NCMD to ask for new births.
pub const REBIRTH: &str = "Node Control/Rebirth";
/// Node metric aliases start at 1; the device's at this, so every alias of the edge node is
/// unique.
pub const DEVICE_ALIAS_BASE: u64 = 100;

/// One metric's name, datatype and value (`None`: not known yet, sent as `is_null`).
#[derive(Debug, Clone, PartialEq)]
pub struct Named {
    pub name: Cow<'static, str>,
    pub datatype: u32,
    pub value: Option<Value>,
}

fn named(name: impl Into<Cow<'static, str>>, datatype: u32, value: Option<Value>) -> Named {
    Named {
        name: name.into(),
        datatype,
        value,
    }
}

/// The edge node's own counters, published in NBIRTH and (when changed) NDATA.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeCounters {
    pub published: u64,
    pub dropped: u64,
    pub reconnects: u64,
}

/// The node's metrics after `bdSeq` (which has no alias: NDEATH names it), aliases 1, 2, ….
pub fn node_metrics(line_id: &str, c: NodeCounters) -> Vec<Named> {
    use datatype::*;
    vec![
        named(REBIRTH, BOOLEAN, Some(Value::Boolean(false))),
        named(
            "Properties/Software",
            STRING,
            Some(Value::String(format!(
                "filmcd {}",
                env!("CARGO_PKG_VERSION")
            ))),
        ),
        named(
            "Properties/Line id",
            STRING,
            Some(Value::String(line_id.into())),
        ),
        named(
            "Sparkplug/Published",
            UINT64,
            Some(Value::Long(c.published)),
        ),
        named("Sparkplug/Dropped", UINT64, Some(Value::Long(c.dropped))),
        named(
            "Sparkplug/Reconnects",
            UINT64,
            Some(Value::Long(c.reconnects)),
        ),
    ]
}

/// An alarm instance an operator sees as active: raised and annunciated, acknowledged or not
/// (not suppressed, shelved, or gone and awaiting its acknowledgement).
fn active(a: &Json) -> bool {
    matches!(a["state"].as_str(), Some("unacknowledged" | "acknowledged"))
}

/// The device's metrics for the newest traverse, from the socket's snapshot and its `alarms`
/// view. The list and its order are fixed: index i has alias `DEVICE_ALIAS_BASE + i`.
pub fn device_metrics(s: &Snapshot, alarms: &Json) -> Vec<Named> {
    use datatype::*;
    let p = s.profile.as_deref();
    let st = p.map(|p| p.stats);
    let dbl = |f: fn(&crate::shm::ShmProfileStats) -> f64| st.as_ref().map(|s| Value::Double(f(s)));
    let w = s.writer.as_deref().filter(|w| w.started == 1);
    let nz = w.map_or(0, |w| (w.zones as usize).min(MAX_ZONES));
    let sp = s.setpoints.as_deref().filter(|x| x.initialised == 1);
    let list = alarms["alarms"]
        .as_array()
        .map_or(&[][..], |v| v.as_slice());
    let active_names: Vec<String> = list
        .iter()
        .filter(|a| active(a))
        .filter_map(|a| {
            let name = a["alarm"].as_str()?;
            Some(match a["zone"].as_u64() {
                Some(z) => format!("{name}/{z}"),
                None => name.to_string(),
            })
        })
        .collect();
    let unacknowledged = list
        .iter()
        .filter(|a| {
            matches!(
                a["state"].as_str(),
                Some("unacknowledged" | "returned-unacknowledged")
            )
        })
        .count() as u32;
    let mut v = vec![
        named(
            "Traverse/Sequence",
            UINT64,
            p.map(|p| Value::Long(p.profiles)),
        ),
        named("Traverse/Id", UINT64, p.map(|p| Value::Long(p.traverse))),
        named(
            "Traverse/Completed",
            DATETIME,
            p.map(|p| Value::Long(p.completed_utc_ns / 1_000_000)),
        ),
        named(
            "Traverse/Valid",
            BOOLEAN,
            p.map(|p| Value::Boolean(p.valid == 1)),
        ),
        named("Statistics/Mean um", DOUBLE, dbl(|s| s.mean_um)),
        named(
            "Statistics/Raw 2sigma pct",
            DOUBLE,
            dbl(|s| s.raw_2sigma_pct),
        ),
        named(
            "Statistics/Filtered 2sigma pct",
            DOUBLE,
            dbl(|s| s.filtered_2sigma_pct),
        ),
        named("Statistics/Range pct", DOUBLE, dbl(|s| s.range_pct)),
        named(
            "Statistics/Block traverses",
            UINT64,
            st.map(|s| Value::Long(s.block_traverses)),
        ),
        named(
            "Statistics/Total 2sigma pct",
            DOUBLE,
            dbl(|s| s.total_2sigma_pct),
        ),
        named("Statistics/MD 2sigma pct", DOUBLE, dbl(|s| s.md_2sigma_pct)),
        named("Statistics/CD 2sigma pct", DOUBLE, dbl(|s| s.cd_2sigma_pct)),
        named(
            "Statistics/Residual 2sigma pct",
            DOUBLE,
            dbl(|s| s.residual_2sigma_pct),
        ),
        named(
            "Zones/Count",
            UINT32,
            w.map(|w| Value::Int((w.zones as usize).min(MAX_ZONES) as u32)),
        ),
        named(
            "Zones/Target pct",
            DOUBLE_ARRAY,
            sp.map(|x| double_array(&x.target_pct[..(x.zones as usize).min(MAX_ZONES)])),
        ),
        named(
            "Zones/Sent pct",
            DOUBLE_ARRAY,
            w.map(|w| double_array(&w.sent_pct[..nz])),
        ),
        named(
            "Zones/Applied pct",
            DOUBLE_ARRAY,
            w.map(|w| double_array(&w.applied_pct[..nz])),
        ),
        named(
            "Zones/Mode",
            STRING_ARRAY,
            w.map(|w| {
                let m: Vec<&str> = w.mode[..nz]
                    .iter()
                    .map(|&c| match ZoneMode::from_code(c) {
                        Some(ZoneMode::Manual) => "manual",
                        _ => "auto",
                    })
                    .collect();
                string_array(&m)
            }),
        ),
        named(
            "Zones/State",
            STRING_ARRAY,
            w.map(|w| {
                let m: Vec<&str> = w.state[..nz]
                    .iter()
                    .map(|&c| ZoneState::from_code(c).map_or("none", ZoneState::name))
                    .collect();
                string_array(&m)
            }),
        ),
        named(
            "Controller/Kind",
            STRING,
            sp.and_then(|x| ControllerKind::from_code(x.controller))
                .map(|k| Value::String(k.name().into())),
        ),
        named(
            "Controller/Held",
            BOOLEAN,
            sp.map(|x| Value::Boolean(x.held == 1)),
        ),
        named("Controller/Steps", UINT64, sp.map(|x| Value::Long(x.steps))),
        named(
            "Line/Holding",
            BOOLEAN,
            w.map(|w| Value::Boolean(w.holding == 1)),
        ),
        named(
            "Alarms/Active",
            STRING_ARRAY,
            Some(string_array(&active_names)),
        ),
        named(
            "Alarms/Unacknowledged",
            UINT32,
            Some(Value::Int(unacknowledged)),
        ),
    ];
    for d in alarm::ALL {
        let on = list
            .iter()
            .any(|a| a["alarm"].as_str() == Some(d.name) && active(a));
        v.push(named(
            format!("Alarms/{}", d.name),
            BOOLEAN,
            Some(Value::Boolean(on)),
        ));
    }
    v
}

fn metric(n: &Named, alias: u64, with_name: bool) -> Metric {
    Metric {
        name: with_name.then(|| n.name.to_string()),
        alias: Some(alias),
        datatype: Some(n.datatype),
        is_null: n.value.is_none().then_some(true),
        value: n.value.clone(),
        ..Default::default()
    }
}

/// A birth: every metric with name, alias, datatype and value.
pub fn birth(seq: u64, now_ms: u64, bd_seq: Option<u64>, list: &[Named], base: u64) -> Payload {
    let mut metrics = Vec::with_capacity(list.len() + 1);
    if let Some(b) = bd_seq {
        metrics.push(bd_seq_metric(b));
    }
    metrics.extend(
        list.iter()
            .enumerate()
            .map(|(i, n)| metric(n, base + i as u64, true)),
    );
    Payload {
        timestamp: Some(now_ms),
        metrics,
        seq: Some(seq),
    }
}

/// The metrics of `now` that differ from `last` (same list), by alias; `last` becomes `now`.
/// `None` when nothing changed.
pub fn data(
    seq: u64,
    now_ms: u64,
    last: &mut [Named],
    now: Vec<Named>,
    base: u64,
) -> Option<Payload> {
    let mut metrics = Vec::new();
    for (i, (l, n)) in last.iter_mut().zip(now).enumerate() {
        if *l != n {
            metrics.push(metric(&n, base + i as u64, false));
            *l = n;
        }
    }
    (!metrics.is_empty()).then_some(Payload {
        timestamp: Some(now_ms),
        metrics,
        seq: Some(seq),
    })
}

fn bd_seq_metric(b: u64) -> Metric {
    Metric {
        name: Some("bdSeq".into()),
        datatype: Some(datatype::UINT64),
        value: Some(Value::Long(b)),
        ..Default::default()
    }
}

/// NDEATH: the `bdSeq` of the session it ends, no `seq`.
pub fn ndeath(bd_seq: u64, now_ms: u64) -> Payload {
    Payload {
        timestamp: Some(now_ms),
        metrics: vec![bd_seq_metric(bd_seq)],
        seq: None,
    }
}

/// DDEATH: no metrics.
pub fn ddeath(seq: u64, now_ms: u64) -> Payload {
    Payload {
        timestamp: Some(now_ms),
        metrics: Vec::new(),
        seq: Some(seq),
    }
}

/// True when an NCMD asks for new births: [`REBIRTH`] (by name or its alias, 1) set to true.
pub fn asks_rebirth(p: &Payload) -> bool {
    p.metrics.iter().any(|m| {
        (m.name.as_deref() == Some(REBIRTH) || (m.name.is_none() && m.alias == Some(1)))
            && m.value == Some(Value::Boolean(true))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shm::{LaneProfile, Setpoints, WriterStatus};
    use prost::Message;
    use serde_json::json;

    /// A 49-zone line's snapshot after `traverse` traverses.
    fn snapshot(traverse: u64) -> Snapshot {
        let mut p: Box<LaneProfile> = Box::default();
        p.profiles = traverse;
        p.traverse = 1000 + traverse;
        p.completed_utc_ns = 1_797_500_000_000_000_000 + traverse * 10_000_000_000;
        p.valid = 1;
        p.stats.raw_2sigma_pct = 1.0 + traverse as f64 / 100.0;
        p.stats.filtered_2sigma_pct = 0.8;
        let mut w: Box<WriterStatus> = Box::default();
        w.zones = 49;
        w.started = 1;
        for z in 0..49 {
            w.sent_pct[z] = 50.0 + z as f64 / 10.0 + traverse as f64 / 1000.0;
            w.applied_pct[z] = w.sent_pct[z] - 0.5;
            w.state[z] = ZoneState::Auto.code();
        }
        w.mode[3] = ZoneMode::Manual.code();
        let mut s: Box<Setpoints> = Box::default();
        s.zones = 49;
        s.initialised = 1;
        s.steps = traverse;
        Snapshot {
            writer: Some(w),
            setpoints: Some(s),
            profile: Some(p),
            ..Default::default()
        }
    }

    fn alarms() -> Json {
        json!({"alarms": [
            {"alarm": "zone-unavailable", "zone": 4, "state": "unacknowledged"},
            {"alarm": "gauge-stale", "zone": null, "state": "acknowledged"},
            {"alarm": "solver-failure", "zone": null, "state": "returned-unacknowledged"},
            {"alarm": "profile-invalid", "zone": null, "state": "suppressed"},
        ]})
    }

    fn value<'a>(list: &'a [Named], name: &str) -> &'a Option<Value> {
        &list.iter().find(|n| n.name == name).unwrap().value
    }

    #[test]
    fn active_alarms_are_the_annunciated_ones() {
        let m = device_metrics(&snapshot(1), &alarms());
        assert_eq!(
            value(&m, "Alarms/Active"),
            &Some(string_array(&["zone-unavailable/4", "gauge-stale"]))
        );
        assert_eq!(value(&m, "Alarms/Unacknowledged"), &Some(Value::Int(2)));
        assert_eq!(value(&m, "Alarms/gauge-stale"), &Some(Value::Boolean(true)));
        assert_eq!(
            value(&m, "Alarms/profile-invalid"),
            &Some(Value::Boolean(false)),
            "suppressed is not active"
        );
        let Some(Value::Bytes(modes)) = value(&m, "Zones/Mode") else {
            panic!()
        };
        assert_eq!(modes.split(|&b| b == 0).nth(3), Some(&b"manual"[..]));
    }

    #[test]
    fn a_line_not_started_has_null_zone_metrics() {
        let mut s = snapshot(1);
        s.writer.as_mut().unwrap().started = 0;
        let m = device_metrics(&s, &json!({"alarms": []}));
        assert_eq!(value(&m, "Zones/Sent pct"), &None);
        let b = birth(1, 5, None, &m, DEVICE_ALIAS_BASE);
        let sent = b
            .metrics
            .iter()
            .find(|x| x.name.as_deref() == Some("Zones/Sent pct"))
            .unwrap();
        assert_eq!(
            (sent.is_null, sent.datatype),
            (Some(true), Some(datatype::DOUBLE_ARRAY))
        );
    }

    #[test]
    fn data_carries_only_what_changed_by_alias() {
        let mut last = device_metrics(&snapshot(1), &alarms());
        let n = last.len();
        let d = data(
            2,
            9,
            &mut last,
            device_metrics(&snapshot(2), &alarms()),
            100,
        )
        .unwrap();
        assert!(
            d.metrics
                .iter()
                .all(|m| m.name.is_none() && m.alias.is_some())
        );
        let aliases: Vec<u64> = d.metrics.iter().map(|m| m.alias.unwrap()).collect();
        // Sequence, id, completed, raw 2σ, target? (unchanged), sent, applied, steps.
        assert!(
            aliases.contains(&100) && aliases.contains(&105),
            "{aliases:?}"
        );
        assert!(!aliases.contains(&106), "filtered 2σ did not change");
        assert!(d.metrics.len() < n / 2);
        assert_eq!(
            data(
                3,
                9,
                &mut last,
                device_metrics(&snapshot(2), &alarms()),
                100
            ),
            None,
            "the same sample again changes nothing"
        );
    }

    #[test]
    fn rebirth_is_asked_by_name_or_alias_with_true_only() {
        let ask = |name: Option<&str>, alias, v| Payload {
            metrics: vec![Metric {
                name: name.map(Into::into),
                alias,
                value: Some(Value::Boolean(v)),
                ..Default::default()
            }],
            ..Default::default()
        };
        assert!(asks_rebirth(&ask(Some(REBIRTH), None, true)));
        assert!(asks_rebirth(&ask(None, Some(1), true)));
        assert!(!asks_rebirth(&ask(Some(REBIRTH), None, false)));
        assert!(!asks_rebirth(&ask(Some("Other"), Some(1), true)));
    }

    /// Sizes of the messages at 49 zones (docs/integration.md quotes the live run's; this keeps
    /// them in view): `cargo test --lib sparkplug::metrics -- --nocapture`.
    #[test]
    fn message_sizes_at_49_zones() {
        let first = device_metrics(&snapshot(1), &alarms());
        let dbirth = birth(1, 1, None, &first, DEVICE_ALIAS_BASE)
            .encode_to_vec()
            .len();
        let nbirth = birth(
            0,
            1,
            Some(0),
            &node_metrics("line-1", NodeCounters::default()),
            1,
        )
        .encode_to_vec()
        .len();
        let mut last = first;
        let ddata = data(
            2,
            1,
            &mut last,
            device_metrics(&snapshot(2), &alarms()),
            100,
        )
        .unwrap()
        .encode_to_vec()
        .len();
        println!("NBIRTH {nbirth} B, DBIRTH {dbirth} B, DDATA {ddata} B (49 zones)");
        // Three 49-value double arrays alone are 1176 bytes.
        assert!((1176..4000).contains(&dbirth), "{dbirth}");
        assert!((784..1500).contains(&ddata), "{ddata}");
    }
}
