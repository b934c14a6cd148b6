//! The publisher's two tasks on its thread: `collect` turns the socket's traverse events into
//! samples on the bounded queue; `run` keeps MQTT sessions with the broker (a fresh client per
//! CONNECT, as each carries its own NDEATH will) and publishes births, data and deaths.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use prost::Message;
use rumqttc::{AsyncClient, Event, EventLoop, LastWill, MqttOptions, Outgoing, Packet, QoS};
use serde_json::Value as Json;
use tokio::sync::{mpsc, oneshot};

use super::metrics::{self, DEVICE_ALIAS_BASE, Named, NodeCounters};
use super::payload::Payload;
use super::{Health, Topics};
use crate::clock::{Clock, MonotonicClock};
use crate::config::sparkplug::SparkplugConfig;
use crate::control_socket::Gateway;

/// How often the counters go to the socket (and `sparkplug-disconnected` with them).
const REPORT_EVERY: Duration = Duration::from_millis(500);
/// Largest MQTT packet either way: a DBIRTH at 320 zones is about 16 kB.
const MAX_PACKET: usize = 256 * 1024;
/// On a stop, how long DDEATH, NDEATH and DISCONNECT may take to leave.
const GOODBYE_LIMIT: Duration = Duration::from_secs(2);

type Sample = Vec<Named>;

fn now_ms() -> u64 {
    MonotonicClock.utc() / 1_000_000
}

/// Reads the socket's traverse events; each becomes one sample of the line (the socket's
/// snapshot and alarm list just after it). A full queue drops the sample and counts it.
async fn collect(gw: Gateway, tx: mpsc::Sender<Sample>, health: Arc<Health>) {
    use tokio::sync::broadcast::error::RecvError;
    let mut events = gw.events();
    let mut last_seq = None;
    loop {
        match events.recv().await {
            Ok(line) => {
                let Ok(ev) = serde_json::from_str::<Json>(&line) else {
                    continue;
                };
                if ev["event"] != "traverse" {
                    continue;
                }
                let Ok((snap, alarms)) = gw.snapshot().await else {
                    health.drop_one();
                    continue;
                };
                // Two events read after one snapshot would publish the same traverse twice.
                let seq = snap.profile.as_ref().map(|p| p.profiles);
                if seq == last_seq {
                    continue;
                }
                last_seq = seq;
                if tx
                    .try_send(metrics::device_metrics(&snap, &alarms))
                    .is_err()
                {
                    health.drop_one();
                }
            }
            Err(RecvError::Lagged(n)) => {
                health.missed.fetch_add(n, Ordering::Relaxed);
            }
            Err(RecvError::Closed) => return,
        }
    }
}

fn options(cfg: &SparkplugConfig, t: &Topics, bd_seq: u64, pw: &Option<String>) -> MqttOptions {
    let mut o = MqttOptions::new(&cfg.client_id, &cfg.host, cfg.port);
    o.set_keep_alive(cfg.keepalive);
    // Sparkplug 3.0: a clean session, and NDEATH as the will at QoS 1, not retained.
    o.set_clean_session(true);
    o.set_last_will(LastWill::new(
        &t.ndeath,
        metrics::ndeath(bd_seq, now_ms()).encode_to_vec(),
        QoS::AtLeastOnce,
        false,
    ));
    if let (Some((user, _)), Some(pw)) = (&cfg.login, pw) {
        o.set_credentials(user, pw);
    }
    o.set_max_packet_size(MAX_PACKET, MAX_PACKET);
    o
}

/// One session's state: the client, the `seq` of the next message, and what the host was last
/// told of the node and the device (for report by exception).
struct Session<'a> {
    client: AsyncClient,
    topics: &'a Topics,
    line_id: &'a str,
    health: &'a Health,
    bd_seq: u64,
    seq: u64,
    node: Option<Vec<Named>>,
    device: Option<Vec<Named>>,
}

impl Session<'_> {
    /// Hands one message to the client; the `seq` is used only if it was taken.
    fn send(&mut self, topic: &str, p: &Payload) -> bool {
        let ok = self
            .client
            .try_publish(topic, QoS::AtMostOnce, false, p.encode_to_vec())
            .is_ok();
        if ok {
            self.seq = (self.seq + 1) % 256;
        } else {
            self.health.drop_one();
        }
        ok
    }

    fn counters(&self) -> NodeCounters {
        let n = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
        NodeCounters {
            published: n(&self.health.published),
            dropped: n(&self.health.dropped),
            reconnects: n(&self.health.reconnects),
        }
    }

    /// NBIRTH (seq 0) and, once a sample exists, DBIRTH.
    fn births(&mut self, latest: &Option<Sample>) {
        self.seq = 0;
        self.device = None;
        let node = metrics::node_metrics(self.line_id, self.counters());
        let p = metrics::birth(0, now_ms(), Some(self.bd_seq), &node, 1);
        let t = self.topics;
        self.node = self.send(&t.nbirth, &p).then_some(node);
        if let Some(s) = latest {
            self.device_sample(s.clone());
        }
    }

    fn device_sample(&mut self, s: Sample) {
        if self.node.is_none() {
            // No NBIRTH went out: a host would ignore data; the next births carry it.
            self.health.drop_one();
            return;
        }
        let seq = self.seq;
        match &self.device {
            None => {
                let p = metrics::birth(seq, now_ms(), None, &s, DEVICE_ALIAS_BASE);
                let t = self.topics;
                if self.send(&t.dbirth, &p) {
                    self.device = Some(s);
                }
            }
            Some(last) => {
                let mut next = last.clone();
                if let Some(p) = metrics::data(seq, now_ms(), &mut next, s, DEVICE_ALIAS_BASE) {
                    let t = self.topics;
                    if self.send(&t.ddata, &p) {
                        self.device = Some(next);
                    }
                }
            }
        }
    }

    fn node_data(&mut self) {
        let Some(last) = &self.node else {
            return;
        };
        let mut next = last.clone();
        let now = metrics::node_metrics(self.line_id, self.counters());
        if let Some(p) = metrics::data(self.seq, now_ms(), &mut next, now, 1) {
            let t = self.topics;
            if self.send(&t.ndata, &p) {
                self.node = Some(next);
            }
        }
    }

    fn command(&mut self, payload: &[u8], latest: &Option<Sample>) {
        match Payload::decode(payload) {
            Ok(p) if metrics::asks_rebirth(&p) => {
                tracing::info!("sparkplug: rebirth requested");
                self.health.rebirths.fetch_add(1, Ordering::Relaxed);
                self.births(latest);
            }
            Ok(_) => {}
            Err(e) => {
                self.health.bad_commands.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(error = %e, "sparkplug: NCMD payload does not decode; ignored");
            }
        }
    }

    /// DDEATH and NDEATH, then DISCONNECT (after which the broker drops the will), each given
    /// a bounded time to leave.
    async fn goodbye(&mut self, el: &mut EventLoop) {
        if self.device.is_some() {
            let p = metrics::ddeath(self.seq, now_ms());
            let t = self.topics;
            self.send(&t.ddeath, &p);
        }
        let t = self.topics;
        self.send(&t.ndeath, &metrics::ndeath(self.bd_seq, now_ms()));
        let _ = self.client.try_disconnect();
        let _ = tokio::time::timeout(GOODBYE_LIMIT, async {
            loop {
                match el.poll().await {
                    Ok(Event::Outgoing(Outgoing::Publish(_))) => {
                        self.health.published.fetch_add(1, Ordering::Relaxed);
                    }
                    Ok(Event::Outgoing(Outgoing::Disconnect)) | Err(_) => return,
                    Ok(_) => {}
                }
            }
        })
        .await;
    }
}

enum Connect {
    Up,
    Failed(String),
    Stop,
}

/// Runs sessions until `stop`.
pub(super) async fn run(
    cfg: SparkplugConfig,
    line_id: String,
    password: Option<String>,
    gw: Gateway,
    health: Arc<Health>,
    mut stop: oneshot::Receiver<()>,
) {
    let (tx, mut rx) = mpsc::channel::<Sample>(cfg.queue_messages);
    tokio::task::spawn_local(collect(gw.clone(), tx, health.clone()));
    let topics = Topics::new(&cfg.group_id, &cfg.edge_node_id, &line_id);
    let mut report = tokio::time::interval(REPORT_EVERY);
    let mut node_tick = tokio::time::interval(cfg.node_data_every);
    let mut latest: Option<Sample> = None;
    let mut next_bd_seq = 0u64;
    let mut backoff = cfg.reconnect_min;
    let mut sessions = 0u64;
    let mut outage_logged = false;
    loop {
        let bd_seq = next_bd_seq;
        next_bd_seq = (next_bd_seq + 1) % 256;
        health.bd_seq.store(bd_seq, Ordering::Relaxed);
        // Room for a birth pair and a few samples; past that the client is full and drops.
        let (client, mut el) = AsyncClient::new(
            options(&cfg, &topics, bd_seq, &password),
            cfg.queue_messages + 4,
        );
        let outcome = loop {
            tokio::select! {
                ev = el.poll() => match ev {
                    Ok(Event::Incoming(Packet::ConnAck(_))) => break Connect::Up,
                    Ok(_) => {}
                    Err(e) => break Connect::Failed(e.to_string()),
                },
                Some(s) = rx.recv() => {
                    latest = Some(s);
                    health.drop_one();
                }
                _ = report.tick() => {
                    gw.report(health.report(cfg.disconnected_alarm));
                }
                _ = &mut stop => break Connect::Stop,
            }
        };
        match outcome {
            Connect::Stop => return,
            Connect::Failed(e) => {
                if !outage_logged {
                    tracing::warn!(error = %e, broker = %format!("{}:{}", cfg.host, cfg.port),
                        "sparkplug: broker unreachable; retrying with backoff");
                    outage_logged = true;
                }
                health.set_connected(false);
            }
            Connect::Up => {
                tracing::info!(bd_seq, broker = %format!("{}:{}", cfg.host, cfg.port),
                    "sparkplug: connected");
                backoff = cfg.reconnect_min;
                if sessions > 0 {
                    health.reconnects.fetch_add(1, Ordering::Relaxed);
                }
                sessions += 1;
                health.set_connected(true);
                let mut s = Session {
                    client,
                    topics: &topics,
                    line_id: &line_id,
                    health: &health,
                    bd_seq,
                    seq: 0,
                    node: None,
                    device: None,
                };
                let _ = s.client.try_subscribe(&topics.ncmd, QoS::AtLeastOnce);
                s.births(&latest);
                node_tick.reset();
                let ended = loop {
                    tokio::select! {
                        ev = el.poll() => match ev {
                            Ok(Event::Incoming(Packet::Publish(p))) if p.topic == topics.ncmd => {
                                s.command(&p.payload, &latest);
                            }
                            Ok(Event::Outgoing(Outgoing::Publish(_))) => {
                                health.published.fetch_add(1, Ordering::Relaxed);
                            }
                            Ok(_) => {}
                            Err(e) => break Some(e.to_string()),
                        },
                        Some(sample) = rx.recv() => {
                            latest = Some(sample.clone());
                            s.device_sample(sample);
                        }
                        _ = node_tick.tick() => s.node_data(),
                        _ = report.tick() => {
                            gw.report(health.report(cfg.disconnected_alarm));
                        }
                        _ = &mut stop => break None,
                    }
                };
                match ended {
                    None => {
                        s.goodbye(&mut el).await;
                        health.set_connected(false);
                        gw.report(health.report(cfg.disconnected_alarm));
                        return;
                    }
                    Some(e) => {
                        tracing::warn!(error = %e, "sparkplug: broker connection lost; reconnecting");
                        outage_logged = true;
                        health.set_connected(false);
                    }
                }
            }
        }
        // Wait out the backoff, still taking samples (the newest is kept for the next DBIRTH).
        let wait = tokio::time::sleep(backoff);
        tokio::pin!(wait);
        loop {
            tokio::select! {
                _ = &mut wait => break,
                Some(s) = rx.recv() => {
                    latest = Some(s);
                    health.drop_one();
                }
                _ = report.tick() => {
                    gw.report(health.report(cfg.disconnected_alarm));
                }
                _ = &mut stop => return,
            }
        }
        backoff = (backoff * 2).min(cfg.reconnect_max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sparkplug::payload::{Value, datatype};

    fn sample(i: u64) -> Sample {
        vec![Named {
            name: "Traverse/Sequence".into(),
            datatype: datatype::UINT64,
            value: Some(Value::Long(i)),
        }]
    }

    fn session<'a>(topics: &'a Topics, health: &'a Health, cap: usize) -> (Session<'a>, EventLoop) {
        let (client, el) = AsyncClient::new(MqttOptions::new("t", "127.0.0.1", 1), cap);
        let s = Session {
            client,
            topics,
            line_id: "l",
            health,
            bd_seq: 7,
            seq: 0,
            node: None,
            device: None,
        };
        (s, el)
    }

    #[test]
    fn seq_counts_every_message_and_wraps_after_255() {
        let (topics, health) = (Topics::new("g", "n", "l"), Health::new());
        let (mut s, _el) = session(&topics, &health, 400);
        s.births(&Some(sample(0)));
        assert_eq!(s.seq, 2, "NBIRTH took 0, DBIRTH 1");
        for i in 1..=300 {
            s.device_sample(sample(i));
        }
        assert_eq!(s.seq, 302 % 256);
        s.device_sample(sample(300));
        assert_eq!(s.seq, 302 % 256, "nothing changed: no DDATA, no seq");
        s.births(&None);
        assert_eq!(s.seq, 1, "a rebirth starts again at 0");
        assert_eq!(health.dropped.load(Ordering::Relaxed), 0);
    }

    #[test]
    fn a_command_that_does_not_decode_is_counted_not_obeyed() {
        let (topics, health) = (Topics::new("g", "n", "l"), Health::new());
        let (mut s, _el) = session(&topics, &health, 8);
        s.births(&None);
        s.command(&[0xff, 0xff, 0xff], &None);
        assert_eq!(health.bad_commands.load(Ordering::Relaxed), 1);
        assert_eq!(health.rebirths.load(Ordering::Relaxed), 0);
        assert_eq!(s.seq, 1, "no births sent");
        let ask = metrics::node_metrics("l", NodeCounters::default());
        let mut rebirth = metrics::birth(0, 0, None, &ask[..1], 1);
        rebirth.metrics[0].value = Some(Value::Boolean(true));
        s.command(&rebirth.encode_to_vec(), &None);
        assert_eq!(health.rebirths.load(Ordering::Relaxed), 1);
    }

    #[test]
    fn a_full_client_drops_counts_and_keeps_its_seq() {
        let (topics, health) = (Topics::new("g", "n", "l"), Health::new());
        let (mut s, _el) = session(&topics, &health, 2);
        s.births(&Some(sample(0)));
        assert_eq!(s.seq, 2);
        s.device_sample(sample(1));
        assert_eq!(s.seq, 2, "the client was full");
        assert_eq!(health.dropped.load(Ordering::Relaxed), 1);
        assert_eq!(
            s.device.as_ref().unwrap()[0].value,
            Some(Value::Long(0)),
            "what the host was told stays what it was told"
        );
    }
}
