//! The `filmcd-plant` process: the line model, the heater nodes behind a cannelloni hub, and
//! the scanning gauge sending UDP frames, stepped together in process time at `time.scale` ×
//! wall time, or in lockstep with the runtime (`crate::lockstep`) as fast as the CPU allows.
//! Also writes the truth log that the demo and the HIL tests judge the loop by.

use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use filmcd_core::truth::TruthRecord;
use filmcd_core::wire::gauge::{GaugeSample, MAX_FRAME_LEN, MAX_SAMPLES_PER_FRAME, encode_frame};

use crate::bus::{CanHub, HubConfig};
use crate::config::PlantConfig;
use crate::gauge::{GaugeEmulator, GaugeEmulatorConfig, GaugeEmulatorConfigRaw};
use crate::heaters::{HeaterNodes, HeaterNodesConfigRaw};
use crate::line_plc::{LineNow, LinePlcNode};
use crate::lockstep::{LockstepError, PlantLockstep};
use crate::pace::Pace;
use crate::scenario::Scenario;

#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    #[error("{0}")]
    Config(String),
    #[error("{file}: {key}: {reason}")]
    Key {
        file: String,
        key: String,
        reason: String,
    },
    #[error("cannot start the CAN hub: {0}")]
    Hub(String),
    #[error("gauge socket: {0}")]
    Gauge(std::io::Error),
    #[error("truth log {0}: {1}")]
    Truth(PathBuf, std::io::Error),
    #[error(transparent)]
    Lockstep(#[from] LockstepError),
}

/// Everything the process needs: the config validated, `[can]`'s heater settings parsed (they are
/// validated against the line's zones when the plant starts).
pub struct PlantSetup {
    pub cfg: PlantConfig,
    /// `[can]` less `listen`: the heater nodes.
    pub can: HeaterNodesConfigRaw,
    pub can_listen: SocketAddr,
    pub gauge: GaugeEmulatorConfig,
    pub gauge_to: SocketAddr,
    pub scenario: Option<Scenario>,
    pub file: String,
}

impl PlantSetup {
    pub fn load(
        path: &std::path::Path,
        scenario: Option<&std::path::Path>,
    ) -> Result<Self, PlantError> {
        let file = path.display().to_string();
        let cfg = PlantConfig::load(path).map_err(|e| PlantError::Config(e.to_string()))?;
        let key = |key: &str, reason: String| PlantError::Key {
            file: file.clone(),
            key: key.into(),
            reason,
        };
        let mut can_table = cfg.can.clone();
        let can_listen = match can_table.remove("listen") {
            Some(toml::Value::String(s)) => s.parse().map_err(|_| {
                key(
                    "can.listen",
                    format!("must be an address like 127.0.0.1:20000, got {s:?}"),
                )
            })?,
            Some(other) => {
                return Err(key(
                    "can.listen",
                    format!("must be a string address, got {other}"),
                ));
            }
            None => SocketAddr::from(([127, 0, 0, 1], 20000)),
        };
        let can: HeaterNodesConfigRaw = can_table
            .try_into()
            .map_err(|e: toml::de::Error| key("can", e.message().into()))?;
        let mut gauge_table = cfg.gauge.clone();
        let gauge_to = match gauge_table.remove("send_to") {
            Some(toml::Value::String(s)) => s
                .parse()
                .map_err(|_| key("gauge.send_to", format!("must be an address, got {s:?}")))?,
            Some(other) => {
                return Err(key(
                    "gauge.send_to",
                    format!("must be a string address, got {other}"),
                ));
            }
            None => "127.0.0.1:47800"
                .parse()
                .map_err(|_| key("gauge.send_to", "default".into()))?,
        };
        let graw: GaugeEmulatorConfigRaw = gauge_table
            .try_into()
            .map_err(|e: toml::de::Error| key("gauge", e.message().into()))?;
        let gauge = GaugeEmulatorConfig::from_raw(&graw)
            .map_err(|e| PlantError::Config(format!("{file}: {e}")))?;
        let scenario = scenario
            .map(|p| Scenario::load(p).map_err(|e| PlantError::Config(e.to_string())))
            .transpose()?;
        Ok(Self {
            cfg,
            can,
            can_listen,
            gauge,
            gauge_to,
            scenario,
            file,
        })
    }
}

/// Options of one run.
pub struct RunOptions {
    pub truth_log: Option<PathBuf>,
    /// Stop after this much process time.
    pub duration_s: Option<f64>,
    /// Period of the plant loop: wall time, or in lockstep the runtime's time.
    pub tick: Duration,
    pub seed: u64,
    /// Step in lockstep with the runtime on the tick block created at this path.
    pub lockstep: Option<PathBuf>,
    /// Where the plant keeps its timing (`pace::PlantTiming`, JSON): how far behind wall
    /// time it fell. Written every second and at the end of a wall-time run.
    pub status_file: Option<PathBuf>,
}

/// Runs until `stop` is set or the duration has passed.
pub fn run(setup: PlantSetup, opts: RunOptions, stop: Arc<AtomicBool>) -> Result<(), PlantError> {
    let scale = setup.cfg.time.scale;
    let mut line = setup
        .cfg
        .line
        .build()
        .map_err(|e| PlantError::Config(e.to_string()))?;
    let zones = line.zones();
    let lanes = line.lanes();
    // Heater timing is in wall seconds on the wire; the plant steps heaters in process time.
    let mut hraw = setup.can.clone();
    hraw.heartbeat_period_s *= scale;
    hraw.status_period_s *= scale;
    let hcfg = hraw.validate(zones, "can").map_err(|e| PlantError::Key {
        file: setup.file.clone(),
        key: e.key,
        reason: e.reason,
    })?;
    let mut heaters = HeaterNodes::new(hcfg);
    let mut plc = setup.cfg.line_plc.map(LinePlcNode::new);
    let mut line_now = LineNow::default();
    let hub = CanHub::start(HubConfig::new(setup.can_listen))
        .map_err(|e| PlantError::Hub(e.to_string()))?;
    let udp = UdpSocket::bind("127.0.0.1:0").map_err(PlantError::Gauge)?;
    // Created once the hub listens: a runtime that finds the block can connect at once.
    let mut lockstep = opts
        .lockstep
        .as_ref()
        .map(|p| PlantLockstep::create(p, opts.tick))
        .transpose()?;
    let mut gauge = GaugeEmulator::new(&setup.gauge, opts.seed);
    let mut truth = opts
        .truth_log
        .as_ref()
        .map(|p| {
            std::fs::File::create(p)
                .map(std::io::BufWriter::new)
                .map_err(|e| PlantError::Truth(p.clone(), e))
        })
        .transpose()?;
    if let (Some(t), Some(path)) = (&mut truth, &opts.truth_log) {
        serde_json::to_writer(&mut *t, &line.truth_header())
            .map_err(|e| PlantError::Truth(path.clone(), e.into()))?;
        let _ = writeln!(t);
    }

    let mut state = setup.scenario.as_ref().map(|s| s.new_state());
    let mut silent: Vec<u32> = Vec::new();
    let mut heater_faults: Vec<(usize, crate::heaters::HeaterFault)> = Vec::new();
    let mut stuck: Vec<usize> = Vec::new();
    let mut out_frames = Vec::new();
    let mut samples: Vec<GaugeSample> = Vec::new();
    let mut frame = [0u8; MAX_FRAME_LEN];
    let mut frame_seq = 0u32;
    let mut gauge_resets = 0u32;
    let mut profile_um = vec![0.0; lanes];
    let mut next_truth = 0.0;
    let truth_every = gauge.traverse_time_s(line.width_mm()) / 2.0;
    let dt = opts.tick.as_secs_f64() * scale;
    let start = Instant::now();
    let mut k: u32 = 0;
    let mut pace = Pace::new(opts.status_file.clone());
    tracing::info!(zones, lanes, scale, can = %setup.can_listen, gauge_to = %setup.gauge_to, "plant running");
    while !stop.load(Ordering::Relaxed) {
        let t = line.time_s();
        if opts.duration_s.is_some_and(|d| t >= d) {
            break;
        }
        if let (Some(sc), Some(st)) = (&setup.scenario, &mut state) {
            sc.active_at_into(t, st);
            if let Err(e) = line.apply_scenario(st) {
                tracing::warn!(error = %e, "scenario input refused");
            }
            gauge.set_bias_pct(st.gauge_bias_pct);
            // A stopped line parks the head off the sheet, as a parked head does.
            gauge.set_scan_gap(st.scan_gap || !st.line_running || st.gauge_parked);
            gauge.set_no_sheet(st.sheet_break);
            let now = LineNow {
                running: st.line_running,
                sheet_break: st.sheet_break,
                gauge_on_sheet: !st.gauge_parked,
                speed_multiplier: st.speed_multiplier * st.line_speed_multiplier,
                silent: plc
                    .as_ref()
                    .is_some_and(|p| st.silent_nodes.contains(&u32::from(p.node_id()))),
            };
            let flags = |n: &LineNow| (n.running, n.sheet_break, n.gauge_on_sheet, n.silent);
            if flags(&now) != flags(&line_now) {
                tracing::info!(
                    t_s = t,
                    running = now.running,
                    sheet_break = now.sheet_break,
                    gauge_on_sheet = now.gauge_on_sheet,
                    plc_silent = now.silent,
                    speed_multiplier = now.speed_multiplier,
                    "line (scenario)"
                );
            }
            line_now = now;
            if st.gauge_traverse_resets > gauge_resets {
                // A reboot: the datagram counter starts again now, the traverse counter at the
                // gauge's next traverse.
                gauge_resets = st.gauge_traverse_resets;
                gauge.restart_traverse_counter();
                frame_seq = 0;
                tracing::info!(t_s = t, "gauge reboot (scenario)");
            }
            if st.silent_nodes != silent {
                for n in &silent {
                    heaters.set_silent(*n as u8, false);
                }
                for n in &st.silent_nodes {
                    heaters.set_silent(*n as u8, true);
                }
                silent.clone_from(&st.silent_nodes);
            }
            if st.stuck_zones != stuck {
                // A stuck bolt's heater keeps its applied setpoint and reports it, whatever it
                // is sent (the line model holds the bolt as well).
                for &z in &stuck {
                    heaters.set_stuck(z, false);
                }
                for &z in &st.stuck_zones {
                    heaters.set_stuck(z, true);
                    tracing::info!(t_s = t, zone = z + 1, "heater stuck (scenario)");
                }
                stuck.clone_from(&st.stuck_zones);
            }
            if st.heater_faults != heater_faults {
                // Faults that went are reset, those in force (re)stated: the nodes send an
                // emergency only on a change.
                for &(z, _) in &heater_faults {
                    if !st.heater_faults.iter().any(|&(y, _)| y == z) {
                        heaters.set_heater_fault(z, None);
                        tracing::info!(t_s = t, zone = z + 1, "heater fault cleared (scenario)");
                    }
                }
                for &(z, f) in &st.heater_faults {
                    if heaters.heater_fault(z) != Some(f) {
                        tracing::info!(t_s = t, zone = z + 1, fault = ?f, "heater fault (scenario)");
                    }
                    heaters.set_heater_fault(z, Some(f));
                }
                heater_faults.clone_from(&st.heater_faults);
            }
        }
        if let Some(ls) = &mut lockstep {
            match ls.before_step(&hub, &stop, |f| heaters.on_frame(f)) {
                Ok(true) => {}
                Ok(false) => break,
                Err(e) => {
                    ls.finish(true);
                    return Err(e.into());
                }
            }
        }
        while let Some(f) = hub.try_recv() {
            heaters.on_frame(&f);
        }
        out_frames.clear();
        heaters.step(dt, &mut out_frames);
        if let Some(p) = &mut plc {
            p.step(dt, &line_now, &mut out_frames);
        }
        for f in &out_frames {
            hub.send(f);
        }
        if let Some(ls) = &mut lockstep {
            ls.sent_can(out_frames.len());
        }
        if let Err(e) = line.step(dt, heaters.applied_pct()) {
            tracing::warn!(error = %e, "line step refused");
        }
        samples.clear();
        gauge.advance(line.time_s(), line.as_ref(), &mut samples);
        for chunk in samples.chunks(MAX_SAMPLES_PER_FRAME) {
            if let Ok(n) = encode_frame(frame_seq, chunk, &mut frame) {
                frame_seq = frame_seq.wrapping_add(1);
                // A lost datagram is what a real gauge link does too; the runtime copes (in
                // lockstep only datagrams that left are counted, so it waits for none lost here).
                let sent = udp.send_to(&frame[..n], setup.gauge_to).is_ok();
                if let (true, Some(ls)) = (sent, &mut lockstep) {
                    ls.sent_gauge();
                }
            }
        }
        if let Some(tl) = &mut truth
            && line.time_s() >= next_truth
        {
            next_truth += truth_every;
            line.true_lane_profile_um(&mut profile_um);
            let mean = profile_um.iter().sum::<f64>() / lanes as f64;
            let pct: Vec<f64> = profile_um
                .iter()
                .map(|h| (h - mean) / mean * 100.0)
                .collect();
            let record = TruthRecord {
                t_s: line.time_s(),
                lane_pct: pct.into(),
                applied_pct: heaters.applied_pct().into(),
            };
            let _ = serde_json::to_writer(&mut *tl, &record);
            let _ = writeln!(tl);
            let _ = tl.flush();
        }
        if let Some(ls) = &mut lockstep {
            ls.after_step();
            continue;
        }
        k = k.wrapping_add(1);
        let next = start + opts.tick * k;
        let now = Instant::now();
        // Behind: no sleep, so the loop catches up as fast as it can; the lag is reported.
        let lag = now.saturating_duration_since(next);
        pace.on_tick(lag, now - start, line.time_s());
        if let Some(wait) = next.checked_duration_since(now) {
            std::thread::sleep(wait);
        }
    }
    if lockstep.is_none() {
        pace.finish();
    }
    if let Some(t) = &mut truth {
        let _ = t.flush();
    }
    if let Some(ls) = &lockstep {
        ls.end();
    }
    Ok(())
}
