//! The live feed: after every event of the control socket (a traverse, an alarm transition) and
//! once a second, the HMI reads the socket's views and publishes one frame. Frames go out with
//! latest-value semantics (a `watch` channel): a slow browser gets the newest frame when it
//! next reads and skips the ones in between (counted), so no buffer grows with a stalled client.
//! The last traverses are kept for the contour and the trends.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use serde_json::{Value, json};
use tokio::sync::{broadcast, watch};

use crate::control_socket::Gateway;
use crate::control_socket::protocol::Request;
use crate::identity::{Identity, Role};

/// What the screens show of the line that never changes while it runs.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LineFacts {
    pub line_id: String,
    pub zones: usize,
    pub lanes: usize,
    /// Zones at each sheet edge the controller leaves alone.
    pub edge_zones: usize,
    /// Second-difference (bending) limit on the setpoints, % (None: not configured).
    pub bending_limit_pct: Option<f64>,
    /// The writer's hard setpoint limits, %.
    pub setpoint_min_pct: f64,
    pub setpoint_max_pct: f64,
    /// The controllers an operator may choose.
    pub controllers: Vec<&'static str>,
    /// The line's recipes an engineer may load (docs/operations.md).
    pub recipes: Vec<String>,
}

/// One published frame: a sequence number and its JSON text.
#[derive(Debug)]
pub struct Frame {
    pub seq: u64,
    pub json: String,
}

/// One traverse's figures for the trends.
#[derive(Debug, Clone, serde::Serialize)]
struct TrendPoint {
    utc_ms: Value,
    traverse: u64,
    raw_2sigma_pct: f64,
    filtered_2sigma_pct: f64,
    /// The controller model's predicted steady-state 2σ for the targets in force when the
    /// traverse was seen (null when not known): a prediction, not a measurement.
    predicted_2sigma_pct: f64,
    mean_um: f64,
    md_2sigma_pct: f64,
    cd_2sigma_pct: f64,
    residual_2sigma_pct: f64,
}

struct History {
    contour: VecDeque<(u64, Value)>,
    trend: VecDeque<TrendPoint>,
    last_profiles: u64,
}

pub struct Feed {
    facts: LineFacts,
    latest: watch::Sender<Arc<Frame>>,
    history: Mutex<History>,
    contour_len: usize,
    trend_len: usize,
    /// Frames a stream skipped because its browser read slower than frames came (all streams).
    pub dropped: AtomicU64,
}

fn f(v: &Value, k: &str) -> f64 {
    v.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

impl Feed {
    pub fn new(facts: LineFacts, contour_len: usize, trend_len: usize) -> Arc<Self> {
        let first = Arc::new(Frame {
            seq: 0,
            json: json!({"seq": 0, "line": &facts}).to_string(),
        });
        Arc::new(Self {
            facts,
            latest: watch::channel(first).0,
            history: Mutex::new(History {
                contour: VecDeque::with_capacity(contour_len),
                trend: VecDeque::with_capacity(trend_len),
                last_profiles: 0,
            }),
            contour_len,
            trend_len,
            dropped: AtomicU64::new(0),
        })
    }

    /// A reader for one live stream; its first frame is the current one.
    pub fn reader(self: &Arc<Self>) -> FrameReader {
        let mut rx = self.latest.subscribe();
        rx.mark_changed();
        FrameReader {
            rx,
            last: 0,
            feed: self.clone(),
        }
    }

    pub fn latest(&self) -> Arc<Frame> {
        self.latest.borrow().clone()
    }

    /// The kept traverses: `contour` oldest first (traverse id, lane profile), and `trend`.
    pub fn history(&self) -> Value {
        let h = self.history.lock().unwrap_or_else(PoisonError::into_inner);
        let contour: Vec<Value> = h
            .contour
            .iter()
            .map(|(t, p)| json!({"traverse": t, "lane_pct": p}))
            .collect();
        json!({"contour": contour, "trend": h.trend.iter().collect::<Vec<_>>()})
    }

    fn record(&self, profile: &Value, status: &Value) {
        let profiles = profile.get("profiles").and_then(Value::as_u64).unwrap_or(0);
        let mut h = self.history.lock().unwrap_or_else(PoisonError::into_inner);
        if profiles == h.last_profiles {
            return;
        }
        h.last_profiles = profiles;
        let traverse = profile.get("traverse").and_then(Value::as_u64).unwrap_or(0);
        if h.contour.len() == self.contour_len {
            h.contour.pop_front();
        }
        let lanes = profile.get("lane_pct").cloned().unwrap_or(Value::Null);
        h.contour.push_back((traverse, lanes));
        let st = profile.get("stats").cloned().unwrap_or(Value::Null);
        if h.trend.len() == self.trend_len {
            h.trend.pop_front();
        }
        h.trend.push_back(TrendPoint {
            utc_ms: profile
                .get("completed_utc_ms")
                .cloned()
                .unwrap_or(Value::Null),
            traverse,
            raw_2sigma_pct: f(&st, "raw_2sigma_pct"),
            filtered_2sigma_pct: f(&st, "filtered_2sigma_pct"),
            predicted_2sigma_pct: f(status, "predicted_2sigma_pct"),
            mean_um: f(&st, "mean_um"),
            md_2sigma_pct: f(&st, "md_2sigma_pct"),
            cd_2sigma_pct: f(&st, "cd_2sigma_pct"),
            residual_2sigma_pct: f(&st, "residual_2sigma_pct"),
        });
    }

    fn publish(&self, json: String) {
        let seq = self.latest.borrow().seq + 1;
        self.latest.send_replace(Arc::new(Frame { seq, json }));
    }

    /// Reads the views and publishes a frame.
    async fn refresh(&self, gw: &Gateway) {
        let who = || Identity::Service("hmi-feed");
        let read = |r: Request| gw.request(who(), Role::Viewer, r);
        let status = read(Request::Status).await.unwrap_or(Value::Null);
        let zones = read(Request::Zones).await.unwrap_or(Value::Null);
        let profile = read(Request::Profile).await.unwrap_or(Value::Null);
        let alarms = read(Request::Alarms).await.unwrap_or(Value::Null);
        if !profile.is_null() {
            self.record(&profile, &status);
        }
        let seq = self.latest.borrow().seq + 1;
        let json = json!({
            "seq": seq, "line": &self.facts, "status": status, "zones": zones,
            "profile": profile, "alarms": alarms["alarms"],
        })
        .to_string();
        self.publish(json);
    }

    /// Runs until the socket's event stream closes.
    pub async fn run(self: Arc<Self>, gw: Gateway) {
        let mut events = gw.events();
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                ev = events.recv() => match ev {
                    Ok(_) | Err(broadcast::error::RecvError::Lagged(_)) => {}
                    Err(broadcast::error::RecvError::Closed) => return,
                },
                _ = tick.tick() => {}
            }
            // A burst of events (alarms raised together) makes one frame.
            while events.try_recv().is_ok() {}
            self.refresh(&gw).await;
        }
    }
}

/// One live stream's view of the feed: the newest frame each time it asks, with the frames it
/// skipped counted in [`Feed::dropped`]. Holds one frame at most, however slow its reader.
pub struct FrameReader {
    rx: watch::Receiver<Arc<Frame>>,
    last: u64,
    feed: Arc<Feed>,
}

impl FrameReader {
    /// The next frame newer than the last one read; `None` once the feed is gone.
    pub async fn next(&mut self) -> Option<Arc<Frame>> {
        self.rx.changed().await.ok()?;
        let fr = self.rx.borrow_and_update().clone();
        if self.last != 0 && fr.seq > self.last + 1 {
            self.feed
                .dropped
                .fetch_add(fr.seq - self.last - 1, Ordering::Relaxed);
        }
        self.last = fr.seq;
        Some(fr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts() -> LineFacts {
        LineFacts {
            line_id: "t".into(),
            zones: 3,
            lanes: 15,
            edge_zones: 0,
            bending_limit_pct: None,
            setpoint_min_pct: 0.0,
            setpoint_max_pct: 100.0,
            controllers: vec!["imc"],
            recipes: vec![],
        }
    }

    #[test]
    fn a_stalled_reader_gets_the_newest_frame_and_the_skipped_ones_are_counted() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        rt.block_on(async {
            let feed = Feed::new(facts(), 4, 4);
            let mut r = feed.reader();
            assert_eq!(r.next().await.unwrap().seq, 0);
            feed.publish("a".into());
            assert_eq!(r.next().await.unwrap().seq, 1);
            // 1000 frames while the browser does not read: one is kept, not 1000.
            for i in 0..1000 {
                feed.publish(format!("{i}"));
            }
            let f = r.next().await.unwrap();
            assert_eq!((f.seq, f.json.as_str()), (1001, "999"));
            assert_eq!(feed.dropped.load(Ordering::Relaxed), 999);
        });
    }
}
