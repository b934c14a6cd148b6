//! `GET /metrics`: the runtime's figures in the Prometheus text format (or OpenMetrics when the
//! scraper asks for it), built at each scrape on the HMI thread from a copy of the newest
//! payloads. Names are under `filmcd_`, in base units (seconds, metres, ratios); labels are
//! bounded (task, zone number, state, alarm name — never lanes).

use std::fmt::Write as _;
use std::sync::Mutex;
use std::sync::atomic::AtomicU64;

use filmcd_core::line_state::LineState;
use filmcd_core::zone::ZoneState;
use prometheus_client::encoding::{EncodeLabelSet, EncodeMetric, MetricEncoder, NoLabelSet};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::info::Info;
use prometheus_client::metrics::{MetricType, TypedMetric};
use prometheus_client::registry::Registry;
use serde_json::Value;

use crate::control_socket::Snapshot;
use crate::ids::TaskId;
use crate::shm::{TIMING_BUCKET_BOUNDS_NS, TimingSummary};

/// A histogram whose buckets were counted elsewhere (the scheduler, at fixed bounds).
#[derive(Debug, Default)]
struct FixedHistogram(Mutex<Option<TimingSummary>>);

impl FixedHistogram {
    fn set(&self, t: &TimingSummary) {
        *self
            .0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(*t);
    }
}

impl TypedMetric for FixedHistogram {
    const TYPE: MetricType = MetricType::Histogram;
}

impl EncodeMetric for FixedHistogram {
    fn encode(&self, mut e: MetricEncoder) -> Result<(), std::fmt::Error> {
        let t = self
            .0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .unwrap_or_default();
        let mut buckets: Vec<(f64, u64)> = TIMING_BUCKET_BOUNDS_NS
            .iter()
            .zip(&t.bucket_counts)
            .map(|(&b, &n)| (b as f64 / 1e9, n))
            .collect();
        buckets.push((f64::INFINITY, t.bucket_counts[t.bucket_counts.len() - 1]));
        let count: u64 = t.bucket_counts.iter().sum();
        let sum_s = t.mean_us * t.samples as f64 / 1e6;
        e.encode_histogram::<NoLabelSet>(sum_s, count, &buckets, None)
    }

    fn metric_type(&self) -> MetricType {
        MetricType::Histogram
    }
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct TaskLabel {
    task: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct LineStateLabel {
    state: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct TopicLabel {
    topic: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct KindLabel {
    kind: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct ZoneKind {
    zone: u32,
    kind: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct ZoneStateLabel {
    zone: u32,
    state: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct AlarmLabel {
    alarm: String,
}

/// What the HMI itself counts, for its own metrics.
pub struct HmiCounters<'a> {
    pub streams: usize,
    pub dropped_frames: &'a AtomicU64,
}

fn counter(reg: &mut Registry, name: &str, help: &str, v: u64) {
    let c: Counter = Counter::default();
    c.inc_by(v);
    reg.register(name, help, c);
}

fn gauge(reg: &mut Registry, name: &str, help: &str, v: f64) {
    let g: Gauge<f64, AtomicU64> = Gauge::default();
    g.set(v);
    reg.register(name, help, g);
}

fn histogram(reg: &mut Registry, name: &str, help: &str, t: &TimingSummary) {
    let h = FixedHistogram::default();
    h.set(t);
    reg.register(name, help, h);
}

fn timing(reg: &mut Registry, s: &Snapshot) {
    let Some(st) = s.stats.as_deref() else {
        return;
    };
    counter(reg, "cycles", "Scheduler cycles run since start", st.cycles);
    counter(
        reg,
        "cycle_overruns",
        "Cycles that ran past their period",
        st.overruns,
    );
    gauge(
        reg,
        "safe_state",
        "1 while the runtime holds in its overrun safe state",
        f64::from(st.safe_state),
    );
    histogram(
        reg,
        "cycle_start_latency_seconds",
        "Lateness of each cycle's start behind its nominal time",
        &st.cycle_start_latency,
    );
    histogram(
        reg,
        "cycle_execution_seconds",
        "Time from a cycle's start to its last task's end",
        &st.cycle_execution,
    );
    let start: Family<TaskLabel, FixedHistogram> = Family::default();
    let exec: Family<TaskLabel, FixedHistogram> = Family::default();
    let runs: Family<TaskLabel, Counter> = Family::default();
    let over: Family<TaskLabel, Counter> = Family::default();
    for t in TaskId::ALL {
        let x = &st.tasks[t.index()];
        let l = TaskLabel { task: t.name() };
        start.get_or_create(&l).set(&x.start_latency);
        exec.get_or_create(&l).set(&x.execution);
        runs.get_or_create(&l).inc_by(x.runs);
        over.get_or_create(&l).inc_by(x.budget_overruns);
    }
    reg.register(
        "task_start_latency_seconds",
        "Lateness of each task's start behind the cycle's nominal start",
        start,
    );
    reg.register(
        "task_execution_seconds",
        "Execution time of each task run",
        exec,
    );
    reg.register("task_runs", "Runs of each task", runs);
    reg.register(
        "task_budget_overruns",
        "Task runs longer than the task's budget",
        over,
    );
}

fn profile(reg: &mut Registry, s: &Snapshot, now_utc_ms: u64) {
    let Some(p) = s.profile.as_deref() else {
        return;
    };
    counter(
        reg,
        "traverses",
        "Gauge traverses mapped to lanes since start",
        p.profiles,
    );
    let two_sigma: Family<KindLabel, Gauge<f64, AtomicU64>> = Family::default();
    for (kind, v) in [
        ("raw", p.stats.raw_2sigma_pct),
        ("filtered", p.stats.filtered_2sigma_pct),
    ] {
        two_sigma.get_or_create(&KindLabel { kind }).set(v / 100.0);
    }
    reg.register(
        "cd_two_sigma_ratio",
        "CD 2-sigma of the latest traverse's lane profile, as a fraction of the mean",
        two_sigma,
    );
    // A separate family from the measured kinds: the controller model's prediction, absent
    // while it is not known (before the first step, a held step).
    if let Some(sp) = s.setpoints.as_deref()
        && sp.predicted_2sigma_pct.is_finite()
    {
        gauge(
            reg,
            "cd_predicted_two_sigma_ratio",
            "CD 2-sigma the controller's model predicts at steady state for its current targets, as a fraction of the mean (a model prediction, not a measurement)",
            sp.predicted_2sigma_pct / 100.0,
        );
    }
    gauge(
        reg,
        "profile_mean_meters",
        "Mean thickness of the latest traverse",
        p.stats.mean_um * 1e-6,
    );
    if p.completed_utc_ns > 0 {
        let age_ms = now_utc_ms.saturating_sub(p.completed_utc_ns / 1_000_000);
        gauge(
            reg,
            "traverse_age_seconds",
            "Time since the latest traverse completed",
            age_ms as f64 / 1e3,
        );
    }
}

fn zones(reg: &mut Registry, s: &Snapshot) {
    let Some(w) = s.writer.as_deref() else {
        return;
    };
    let n = (w.zones as usize).min(w.sent_pct.len());
    let setpoint: Family<ZoneKind, Gauge<f64, AtomicU64>> = Family::default();
    let state: Family<ZoneStateLabel, Gauge<i64>> = Family::default();
    for i in 0..n {
        let zone = i as u32 + 1;
        setpoint
            .get_or_create(&ZoneKind { zone, kind: "sent" })
            .set(w.sent_pct[i] / 100.0);
        setpoint
            .get_or_create(&ZoneKind {
                zone,
                kind: "applied",
            })
            .set(w.applied_pct[i] / 100.0);
        let now = ZoneState::from_code(w.state[i]);
        for st in ZoneState::ALL {
            state
                .get_or_create(&ZoneStateLabel {
                    zone,
                    state: st.name(),
                })
                .set(i64::from(now == Some(st)));
        }
    }
    reg.register(
        "zone_setpoint_ratio",
        "Die-bolt setpoint per zone as a fraction of full output: sent by the runtime, applied as the heater reports",
        setpoint,
    );
    reg.register(
        "zone_state",
        "1 for each zone's current state (auto, manual, edge, unavailable, disabled, excluded)",
        state,
    );
    counter(
        reg,
        "can_frames_sent",
        "CAN frames the bolt-writer sent",
        w.frames_sent,
    );
    counter(
        reg,
        "can_frames_received",
        "CAN frames the bolt-writer received",
        w.frames_received,
    );
    counter(
        reg,
        "can_frame_errors",
        "CAN frames refused as malformed",
        w.malformed_frames,
    );
    counter(
        reg,
        "can_reconnects",
        "Reconnections of the CAN transport",
        w.reconnects,
    );
}

fn alarms(reg: &mut Registry, list: &Value) {
    let active: Family<AlarmLabel, Gauge<i64>> = Family::default();
    let unack: Family<AlarmLabel, Gauge<i64>> = Family::default();
    for def in crate::alarm::ALL {
        let l = AlarmLabel {
            alarm: def.name.into(),
        };
        active.get_or_create(&l).set(0);
        unack.get_or_create(&l).set(0);
    }
    for a in list["alarms"].as_array().into_iter().flatten() {
        let Some(name) = a["alarm"].as_str() else {
            continue;
        };
        let l = AlarmLabel { alarm: name.into() };
        if a["active"].as_bool() == Some(true) {
            active.get_or_create(&l).inc();
        }
        if a["state"]
            .as_str()
            .is_some_and(|s| s.contains("unacknowledged"))
        {
            unack.get_or_create(&l).inc();
        }
    }
    reg.register(
        "alarms_active",
        "Active instances of each alarm (a zoned alarm counts each zone)",
        active,
    );
    reg.register(
        "alarms_unacknowledged",
        "Instances of each alarm awaiting acknowledgement",
        unack,
    );
}

/// The registry of one scrape.
/// The line's state (1 for the state it is in, 0 for the others) and the PLC's speed, with
/// `[line_signals]` only.
fn line(reg: &mut Registry, s: &Snapshot) {
    let Some(w) = s.writer.as_deref().filter(|w| w.line_signals != 0) else {
        return;
    };
    let states: Family<LineStateLabel, Gauge> = Family::default();
    for st in LineState::ALL {
        let on = i64::from(st.code() == w.line_state);
        states
            .get_or_create(&LineStateLabel { state: st.name() })
            .set(on);
    }
    reg.register(
        "line_state",
        "The line's state from its PLC's signals: 1 for the state it is in",
        states,
    );
    if w.line_speed_m_min >= 0.0 {
        gauge(
            reg,
            "line_speed_m_per_min",
            "Line speed the line PLC reports, m/min",
            w.line_speed_m_min,
        );
    }
    counter(
        reg,
        "line_state_transitions",
        "Changes of the line's state since the runtime started",
        w.line_transitions,
    );
}

pub fn registry(s: &Snapshot, alarm_list: &Value, hmi: &HmiCounters, now_utc_ms: u64) -> Registry {
    let mut reg = Registry::with_prefix("filmcd");
    reg.register(
        "build",
        "The running filmcd build",
        Info::new(vec![
            ("version", env!("CARGO_PKG_VERSION").to_string()),
            ("shm_version", crate::shm::SHM_VERSION.to_string()),
        ]),
    );
    timing(&mut reg, s);
    profile(&mut reg, s, now_utc_ms);
    zones(&mut reg, s);
    if let Some(g) = s.gauge.as_deref() {
        counter(
            &mut reg,
            "scanner_frames_received",
            "Datagrams accepted from the scanning gauge",
            g.frames,
        );
        counter(
            &mut reg,
            "scanner_frames_malformed",
            "Datagrams from the scanning gauge refused by the decoder",
            g.malformed_frames,
        );
        counter(
            &mut reg,
            "scanner_frames_lost",
            "Datagrams the gauge sent that never arrived (gaps in its sequence numbers)",
            g.lost_frames,
        );
        counter(
            &mut reg,
            "scanner_frames_late",
            "Datagrams that arrived after a later one or twice (still used)",
            g.late_frames,
        );
        counter(
            &mut reg,
            "scanner_frame_seq_restarts",
            "Times the gauge's sequence numbering restarted or jumped (a gauge reboot); not counted as lost",
            g.frame_seq_restarts,
        );
        counter(
            &mut reg,
            "scanner_frames_foreign",
            "Datagrams from a sender other than gauge.source, dropped unread",
            g.foreign_frames,
        );
    }
    let failed: Family<TopicLabel, Counter> = Family::default();
    for (topic, n) in s.publish_errors() {
        if let Some(n) = n {
            failed.get_or_create(&TopicLabel { topic }).inc_by(n);
        }
    }
    reg.register(
        "publish_errors",
        "Samples a task failed to publish on its topic (counted by the producer)",
        failed,
    );
    alarms(&mut reg, alarm_list);
    line(&mut reg, s);
    gauge(
        &mut reg,
        "hmi_streams",
        "Browser pages connected to the HMI's live stream",
        hmi.streams as f64,
    );
    counter(
        &mut reg,
        "hmi_stream_frames_dropped",
        "Live frames skipped because a browser read slower than frames came",
        hmi.dropped_frames
            .load(std::sync::atomic::Ordering::Relaxed),
    );
    reg
}

/// Content type and body: OpenMetrics when the scraper's `Accept` asks for it.
pub fn encode(reg: &Registry, accept: &str) -> (&'static str, String) {
    let mut out = String::new();
    if accept.contains("application/openmetrics-text") {
        // Encoding into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut out, reg);
        if !out.ends_with('\n') {
            out.push('\n');
        }
        (
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
            out,
        )
    } else {
        let _ = prometheus_client::encoding::prometheus_text::encode(&mut out, reg);
        if !out.ends_with('\n') {
            let _ = writeln!(out);
        }
        (
            prometheus_client::encoding::prometheus_text::CONTENT_TYPE,
            out,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_state_is_one_gauge_per_state_with_the_speed_beside_it() {
        let mut s = Snapshot::default();
        let mut w: Box<crate::shm::WriterStatus> = Box::default();
        s.writer = Some(w.clone());
        let dropped = AtomicU64::new(0);
        let hmi = HmiCounters {
            streams: 0,
            dropped_frames: &dropped,
        };
        let (_, text) = encode(&registry(&s, &Value::Array(vec![]), &hmi, 0), "text/plain");
        assert!(
            !text.contains("filmcd_line_state"),
            "no signals, no metric: {text}"
        );
        w.line_signals = 1;
        w.line_state = LineState::SheetBreak.code();
        w.line_speed_m_min = 181.5;
        w.line_transitions = 4;
        s.writer = Some(w);
        let (_, text) = encode(&registry(&s, &Value::Array(vec![]), &hmi, 0), "text/plain");
        assert!(
            text.contains("filmcd_line_state{state=\"sheet-break\"} 1"),
            "{text}"
        );
        assert!(
            text.contains("filmcd_line_state{state=\"running\"} 0"),
            "{text}"
        );
        assert!(text.contains("filmcd_line_speed_m_per_min 181.5"), "{text}");
        assert!(
            text.contains("filmcd_line_state_transitions_total 4"),
            "{text}"
        );
    }

    #[test]
    fn publish_errors_are_a_counter_per_topic() {
        let mut s = Snapshot::default();
        let mut w: Box<crate::shm::WriterStatus> = Box::default();
        w.stamp.publish_errors = 7;
        s.writer = Some(w);
        let dropped = AtomicU64::new(0);
        let hmi = HmiCounters {
            streams: 0,
            dropped_frames: &dropped,
        };
        let reg = registry(&s, &Value::Array(vec![]), &hmi, 0);
        let (_, text) = encode(&reg, "text/plain");
        assert!(
            text.contains("filmcd_publish_errors_total{topic=\"writer-status\"} 7"),
            "{text}"
        );
        assert!(
            !text.contains("topic=\"setpoints\""),
            "not seen, not counted: {text}"
        );
    }
}
