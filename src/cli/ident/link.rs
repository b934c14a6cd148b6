//! The experiment's place on the line: it takes the control task's seat. The runtime runs with
//! `tasks.control.process = "external"` and no `filmcd task control`; this process subscribes to
//! the lane-map's profiles and the writer's status and publishes `Setpoints` on the control
//! task's service, so every step goes bolt-writer → CAN → heaters → die → gauge → ingest →
//! lane-map exactly as a controller's would.
//!
//! Setpoints are republished every few milliseconds (the writer holds and raises
//! `control-task-lost` when the control service goes quiet) and changed only when a new
//! traverse arrives, once per traverse, like a controller step.

use std::time::{Duration, Instant};

use filmcd::config::{Placement, RuntimeConfig};
use filmcd::ids::TaskId;
use filmcd::ipc::{Ipc, Pub, Sub};
use filmcd::shm::{LaneProfile, Setpoints, Stamp, WriterStatus, ZONE_AUTO, topic};

use super::Failure;

/// How often the targets are republished while waiting for a traverse.
const REPUBLISH: Duration = Duration::from_millis(5);

/// What arrived with a traverse.
#[derive(Debug, Clone, Copy)]
pub struct TraverseInfo {
    /// The gauge's traverse id.
    pub id: u64,
    /// The lane map found it usable for control.
    pub valid: bool,
    /// Lanes without data in it.
    pub invalid_lanes: usize,
}

pub struct LineLink {
    _ipc: Ipc,
    profiles: Sub<LaneProfile>,
    writer: Sub<WriterStatus>,
    out: Pub<Setpoints>,
    lp: Box<LaneProfile>,
    ws: Box<WriterStatus>,
    msg: Box<Setpoints>,
    zones: usize,
    lanes: usize,
    last_profiles: u64,
    traverse_timeout: Duration,
}

impl LineLink {
    /// Connects to the running line and waits until the writer runs. Refuses a config whose
    /// control task runs inside the runtime (two publishers would fight over the setpoints) and
    /// zones that are not in automatic (the writer would not pass our targets on).
    pub fn connect(cfg: &RuntimeConfig, traverse_timeout: Duration) -> Result<Self, Failure> {
        if cfg.task(TaskId::Control).placement != Placement::External {
            return Err(Failure::Input(format!(
                "{}: tasks.control.process must be \"external\" while identifying: the ident \
                 command takes the control task's place (run `filmcd run` with that config and \
                 no `filmcd task control`)",
                cfg.file.display()
            )));
        }
        let ipc = Ipc::open(&cfg.line_id, &format!("ident{}", std::process::id()))
            .map_err(|e| Failure::Run(e.into()))?;
        let run = |e: filmcd::ipc::IpcError| Failure::Run(e.into());
        let profiles = ipc.subscriber(topic::LANE_PROFILE).map_err(run)?;
        let writer = ipc.subscriber(topic::WRITER_STATUS).map_err(run)?;
        let out = ipc.publisher(topic::SETPOINTS).map_err(run)?;
        let mut link = Self {
            _ipc: ipc,
            profiles,
            writer,
            out,
            lp: Box::default(),
            ws: Box::default(),
            msg: Box::default(),
            zones: cfg.zones,
            lanes: cfg.lanes,
            last_profiles: 0,
            traverse_timeout,
        };
        let t0 = Instant::now();
        while link.ws.started == 0 {
            link.writer.latest(&mut link.ws).map_err(run)?;
            if t0.elapsed() > traverse_timeout {
                return Err(Failure::Run(anyhow::anyhow!(
                    "line {}: the bolt-writer did not report started within {:?}: is `filmcd run` up?",
                    cfg.line_id,
                    traverse_timeout
                )));
            }
            std::thread::sleep(REPUBLISH);
        }
        // Heater nodes boot pre-operational and become available once the writer has started
        // them and heard their heartbeat: give them until the traverse timeout.
        let all_available = |ws: &WriterStatus, n: usize| ws.available[..n].iter().all(|&a| a != 0);
        while !all_available(&link.ws, link.zones) && t0.elapsed() <= traverse_timeout {
            std::thread::sleep(REPUBLISH);
            link.writer.latest(&mut link.ws).map_err(run)?;
        }
        for z in 0..link.zones {
            if link.ws.mode[z] != ZONE_AUTO {
                return Err(Failure::Input(format!(
                    "zone {z} is in manual: put the zones in automatic, the experiment drives them \
                     through the control service"
                )));
            }
            if link.ws.available[z] == 0 {
                return Err(Failure::Input(format!(
                    "zone {z} is unavailable (its heater node is silent): fix it before identifying"
                )));
            }
        }
        link.profiles.latest(&mut link.lp).map_err(run)?;
        link.last_profiles = link.lp.profiles;
        link.msg.zones = link.zones as u32;
        link.msg.initialised = 1;
        // An experiment, not a controller: no model prediction.
        link.msg.predicted_2sigma_pct = f64::NAN;
        let n = link.zones;
        link.msg.target_pct[..n].copy_from_slice(&link.ws.sent_pct[..n]);
        link.publish()?;
        Ok(link)
    }

    pub fn lanes(&self) -> usize {
        self.lanes
    }

    /// The setpoints the writer sends now: the operating point the experiment moves around.
    pub fn sent_pct(&self) -> &[f64] {
        &self.ws.sent_pct[..self.zones]
    }

    /// Lane profile of the last traverse, % deviation from the scan mean (Eq. 4.3).
    pub fn lane_pct(&self) -> &[f64] {
        &self.lp.lane_pct[..self.lanes]
    }

    /// Zone profile of the last traverse (lanes mapped to zones by the lane map), %.
    pub fn zone_pct(&self) -> &[f64] {
        &self.lp.zone_pct[..self.zones]
    }

    /// New targets, in force from now until the next call. Refuses anything outside 0–100 %.
    pub fn set_targets(&mut self, targets: &[f64]) -> Result<(), Failure> {
        if targets.len() != self.zones {
            return Err(Failure::Run(anyhow::anyhow!(
                "{} targets for {} zones",
                targets.len(),
                self.zones
            )));
        }
        if let Some((z, v)) = targets
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && (0.0..=100.0).contains(*v)))
        {
            return Err(Failure::Input(format!(
                "zone {z}: the experiment would set {v} %, outside 0..=100 %: lower the step or \
                 amplitude, or move the operating point"
            )));
        }
        self.msg.target_pct[..self.zones].copy_from_slice(targets);
        self.msg.steps += 1;
        self.publish()
    }

    fn publish(&mut self) -> Result<(), Failure> {
        self.msg.stamp = Stamp {
            cycle: self.ws.stamp.cycle,
            alarms: 0,
            publish_errors: self.out.failures(),
        };
        self.out
            .publish(&self.msg)
            .map_err(|e| Failure::Run(e.into()))
    }

    /// Keeps the targets alive until the lane map completes the next traverse. A traverse the
    /// lane map skipped, or a writer that is not sending our targets by then (operator hold,
    /// safe state, a move limit slower than a traverse), ends the experiment: its record would
    /// not be what was commanded.
    pub fn wait_traverse(&mut self, check_applied: bool) -> Result<TraverseInfo, Failure> {
        let t0 = Instant::now();
        let run = |e: filmcd::ipc::IpcError| Failure::Run(e.into());
        loop {
            self.writer.latest(&mut self.ws).map_err(run)?;
            self.profiles.latest(&mut self.lp).map_err(run)?;
            if self.lp.profiles > self.last_profiles {
                let skipped = self.lp.profiles - self.last_profiles - 1;
                self.last_profiles = self.lp.profiles;
                if skipped > 0 {
                    return Err(Failure::Run(anyhow::anyhow!(
                        "{skipped} traverse(s) completed unseen before traverse {}: this process \
                         was not scheduled for a whole traverse",
                        self.lp.traverse
                    )));
                }
                if check_applied {
                    self.check_applied()?;
                }
                let invalid_lanes = self.lp.lane_valid[..self.lanes]
                    .iter()
                    .filter(|&&v| v == 0)
                    .count();
                return Ok(TraverseInfo {
                    id: self.lp.traverse,
                    valid: self.lp.valid != 0,
                    invalid_lanes,
                });
            }
            if t0.elapsed() > self.traverse_timeout {
                return Err(Failure::Run(anyhow::anyhow!(
                    "no traverse from the lane map for {:?}: is the gauge sending?",
                    self.traverse_timeout
                )));
            }
            self.publish()?;
            std::thread::sleep(REPUBLISH);
        }
    }

    /// After a failed experiment: command the operating point again and keep it alive until the
    /// writer sends it (at most `wait`), so the line is not left stepped when this process ends
    /// and the writer holds what it last sent.
    pub fn restore(&mut self, op: &[f64], wait: Duration) {
        if self.set_targets(op).is_err() {
            return;
        }
        let t0 = Instant::now();
        while t0.elapsed() < wait {
            let _ = self.writer.latest(&mut self.ws);
            let n = self.zones;
            if self.ws.sent_pct[..n]
                .iter()
                .zip(op)
                .all(|(s, o)| (s - o).abs() <= 1e-9)
            {
                return;
            }
            // A failed republish is counted by the publisher (in the next sample's stamp); the
            // loop republishes until the writer shows the operating point anyway.
            let _ = self.publish();
            std::thread::sleep(REPUBLISH);
        }
    }

    fn check_applied(&self) -> Result<(), Failure> {
        let n = self.zones;
        if self.ws.holding != 0 {
            return Err(Failure::Run(anyhow::anyhow!(
                "the bolt-writer is holding (operator hold, safe state or lost control service)"
            )));
        }
        let sent = &self.ws.sent_pct[..n];
        if let Some(z) = (0..n).find(|&z| (sent[z] - self.msg.target_pct[z]).abs() > 1e-9) {
            return Err(Failure::Run(anyhow::anyhow!(
                "zone {z}: the writer sends {} % but the experiment set {} % a traverse ago: \
                 raise writer.max_move_pct or shorten writer.write_period_ms so a step is \
                 applied within a traverse",
                sent[z],
                self.msg.target_pct[z]
            )));
        }
        Ok(())
    }
}
