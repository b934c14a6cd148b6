//! Assembly: builds the tasks a process runs (all local ones, or one for `filmcd task`), the
//! scheduler and its inputs, and runs them live on a cycle thread or unpaced from a recording.

mod dump;
mod inputs;
pub mod observer;

pub use dump::{DumpError, Dumper, TOPICS};
pub use inputs::{LiveInputs, ReplayInputs};

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::can::cannelloni::{CannelloniBus, CannelloniConfig};
use crate::can::socketcan_bus::SocketCanBus;
use crate::can::writer::BoltWriter;
use crate::can::{CanBus, CanBusError, CanFrame};
use crate::clock::{Clock, MonotonicClock, VirtualClock};
use crate::config::{CanTransport, Placement, RuntimeConfig};
use crate::ids::TaskId;
use crate::ipc::{Ipc, IpcError};
use crate::lockstep::{Lockstep, LockstepBus, LockstepClock, LockstepError, LockstepGauge};
use crate::record::{Player, Recorder, RecordingError, SharedPlayer};
use crate::scheduler::{CycleInputs, Scheduler};
use crate::shm::{Stats, topic};
use crate::tasks::busrec::{RecordingBus, ReplayBus, Unrecorded};
use crate::tasks::control::{ControlSettings, ControlTask, RecipeSettings};
use crate::tasks::ingest::{
    AllowedSender, GaugeSource, IngestTask, MalformedRate, ReplayGauge, UdpGauge,
};
use crate::tasks::lanemap::{LaneMapSettings, LaneMapTask};
use crate::tasks::line::{LineInterlock, LineSettings};
use crate::tasks::solver::{GradeControl, Health, SolverLink};
use crate::tasks::writer::{RecipeLimits, WriterTask, ZoneStart};
use filmcd_core::control::ControllerKind;
use filmcd_core::wire::lockstep::WAIT_LIMIT;

#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error(transparent)]
    Dump(#[from] DumpError),
    #[error("gauge socket {addr}: {source}")]
    GaugeSocket {
        addr: std::net::SocketAddr,
        source: std::io::Error,
    },
    #[error("CAN: {0}")]
    Can(CanBusError),
    #[error("{0}")]
    Build(String),
    #[error("cycle thread: {0}")]
    Thread(String),
    #[error(transparent)]
    Lockstep(#[from] LockstepError),
    #[error("lockstep: {0}")]
    LockstepFailed(String),
    #[error(
        "the controller worker failed ({0} panic(s), see the log): a replay or lockstep run needs every controller result, so it ends here"
    )]
    ControllerFailed(u64),
}

/// What a process runs and records.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Run only this task (a task process); `None` runs every task placed `local`.
    pub only: Option<TaskId>,
    pub record: Option<PathBuf>,
    pub dump: Option<PathBuf>,
    pub max_cycles: Option<u64>,
    /// Restored state: zone modes/manual values and controller (bumpless restart).
    pub start: Start,
    /// Called on the cycle thread at the start of each cycle (tests).
    pub cycle_hook: Option<fn(u64)>,
    /// Advance in lockstep with the HIL plant on the tick block at this path instead of on
    /// the wall clock (`filmcd run --lockstep`).
    pub lockstep: Option<PathBuf>,
}

#[derive(Debug, Clone, Default)]
pub struct Start {
    pub zones: ZoneStart,
    pub controller: Option<ControllerKind>,
    /// The recipe in force when the runtime stopped (its index), restored.
    pub recipe: Option<usize>,
}

/// Where a task's external input comes from.
enum Inputs {
    Live { recorder: Option<Recorder> },
    Replay(SharedPlayer),
}

/// A live bus that can stand in for any configured transport.
enum LiveBus {
    Cannelloni(CannelloniBus),
    SocketCan(SocketCanBus),
}

impl CanBus for LiveBus {
    fn send(&mut self, f: &CanFrame) -> Result<(), CanBusError> {
        match self {
            LiveBus::Cannelloni(b) => b.send(f),
            LiveBus::SocketCan(b) => b.send(f),
        }
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, CanBusError> {
        match self {
            LiveBus::Cannelloni(b) => b.try_recv(),
            LiveBus::SocketCan(b) => b.try_recv(),
        }
    }
    fn reconnect(&mut self) -> Result<(), CanBusError> {
        match self {
            LiveBus::Cannelloni(b) => b.reconnect(),
            LiveBus::SocketCan(b) => b.reconnect(),
        }
    }
    fn is_connected(&self) -> bool {
        match self {
            LiveBus::Cannelloni(b) => b.is_connected(),
            LiveBus::SocketCan(b) => b.is_connected(),
        }
    }
}

const RING: usize = 8 << 20;

fn wanted(cfg: &RuntimeConfig, opts: &RunOptions, id: TaskId) -> bool {
    match opts.only {
        Some(only) => only == id,
        None => cfg.task(id).placement == Placement::Local,
    }
}

fn build<C: Clock>(
    cfg: &RuntimeConfig,
    opts: &RunOptions,
    ipc: &Ipc,
    inputs: &mut Inputs,
    clock: C,
    lockstep: Option<&Arc<Lockstep>>,
) -> Result<(Scheduler<C>, Option<Arc<Health>>), RuntimeError> {
    let period_ns = cfg.scheduler.period.as_nanos() as u64;
    let replay = matches!(inputs, Inputs::Replay(_));
    let cycle_inputs: Box<dyn CycleInputs> = match inputs {
        Inputs::Live { recorder } => {
            let site = recorder.as_mut().map(|r| r.site(RING));
            Box::new(LiveInputs::new(ipc.subscriber(topic::COMMANDS)?, site))
        }
        Inputs::Replay(p) => Box::new(ReplayInputs(p.clone())),
    };
    let mut sched = Scheduler::new(clock, cfg.scheduler.clone(), cycle_inputs);
    let mut health = None;
    if wanted(cfg, opts, TaskId::GaugeIngest) {
        let mut source: Box<dyn GaugeSource> = match inputs {
            Inputs::Live { recorder } => {
                let site = recorder.as_mut().map(|r| r.site(RING));
                let addr = cfg.gauge.listen;
                let allowed = AllowedSender {
                    ip: cfg.gauge.source.ip,
                    port: cfg.gauge.source.port,
                };
                Box::new(
                    UdpGauge::bind(addr, allowed, site)
                        .map_err(|source| RuntimeError::GaugeSocket { addr, source })?,
                )
            }
            Inputs::Replay(p) => Box::new(ReplayGauge::new(p.clone())),
        };
        if let Some(l) = lockstep {
            source = Box::new(LockstepGauge::new(source, l.clone()));
        }
        let stale = (cfg.gauge.stale_timeout.as_nanos() as u64).div_ceil(period_ns);
        let malformed = MalformedRate::new(
            cfg.gauge.malformed_alarm_count,
            (cfg.gauge.malformed_alarm_window.as_nanos() as u64).div_ceil(period_ns),
        );
        let t = IngestTask::new(source, ipc.publisher(topic::GAUGE_BATCH)?, stale, malformed);
        sched.add(Box::new(t), cfg.task(TaskId::GaugeIngest).clone());
    }
    if wanted(cfg, opts, TaskId::LaneMap) {
        let settings = LaneMapSettings {
            guard: cfg.gauge.traverse_guard,
            no_traverse_after: (cfg.gauge.no_traverse_timeout.as_nanos() as u64)
                .div_ceil(period_ns),
        };
        let t = LaneMapTask::new(
            &cfg.lanemap,
            settings,
            ipc.subscriber(topic::GAUGE_BATCH)?,
            ipc.publisher(topic::LANE_PROFILE)?,
        );
        sched.add(Box::new(t), cfg.task(TaskId::LaneMap).clone());
    }
    if wanted(cfg, opts, TaskId::Control) {
        let c = &cfg.control;
        let mut imc = c.imc;
        if lockstep.is_some() {
            // The QP's wall-time limit would make a result depend on the machine's load.
            imc.time_limit_ms = WAIT_LIMIT.as_secs_f64() * 1e3;
        }
        let observer = observer::recipe(c).map_err(RuntimeError::Build)?;
        let base = GradeControl {
            model: c.model.clone(),
            industrial: c.industrial,
            imc,
            schedule: c.schedule.clone().map(std::sync::Arc::new),
        };
        let grades = cfg
            .recipes
            .iter()
            .map(|r| grade_control(&r.controllers, &base, lockstep.is_some()))
            .collect();
        let link = SolverLink::start(base, observer, cfg.fdd.design.clone(), grades)
            .map_err(|e| RuntimeError::Build(e.to_string()))?;
        health = Some(link.health());
        let settings = ControlSettings {
            zones: cfg.zones,
            lanes: cfg.lanes,
            controller: opts.start.controller.unwrap_or(c.controller),
            due_cycles: c.due_cycles,
            // Replay and lockstep wait for a step at its due cycle, so its speed changes nothing.
            wait_for_worker: (replay || lockstep.is_some()).then_some(WAIT_LIMIT),
            // Where every result must arrive, a failed worker ends the run.
            stop_on_failure: (replay || lockstep.is_some()).then(|| sched.stop_handle()),
            fdd: cfg.fdd.design.clone(),
            picketing: cfg.fdd.picketing,
            alignment: cfg
                .fdd
                .alignment
                .map(|limits| alignment_monitor(&cfg.control.model, limits)),
            recipes: cfg
                .recipes
                .iter()
                .map(|r| RecipeSettings {
                    controller: r.controller,
                    target_pct: r.target_pct.clone(),
                })
                .collect(),
        };
        let fdd_out = match &cfg.fdd.design {
            Some(_) => Some(ipc.publisher(topic::FDD)?),
            None => None,
        };
        let t = ControlTask::new(
            settings,
            ipc.subscriber(topic::LANE_PROFILE)?,
            ipc.subscriber(topic::WRITER_STATUS)?,
            ipc.publisher(topic::SETPOINTS)?,
            link,
            fdd_out,
        );
        sched.add(Box::new(t), cfg.task(TaskId::Control).clone());
    }
    if wanted(cfg, opts, TaskId::BoltWriter) {
        let bus: Box<dyn crate::tasks::writer::WriterBus> = match inputs {
            Inputs::Live { recorder } => {
                let live = match &cfg.can.transport {
                    CanTransport::Cannelloni(addr) => {
                        let mut cc = CannelloniConfig::new(*addr);
                        cc.connect_timeout = cfg.writer.connect_timeout;
                        let mut b = CannelloniBus::disconnected(cc);
                        if let Err(e) = b.reconnect() {
                            tracing::warn!(%addr, error = %e, "CAN gateway not reachable yet; the writer retries with backoff");
                        }
                        LiveBus::Cannelloni(b)
                    }
                    CanTransport::SocketCan(ifname) => {
                        LiveBus::SocketCan(SocketCanBus::open(ifname).map_err(RuntimeError::Can)?)
                    }
                };
                let live = LockstepBus::new(live, lockstep.cloned());
                match recorder.as_mut().map(|r| r.site(RING)) {
                    Some(site) => Box::new(RecordingBus::new(live, site)),
                    None => Box::new(Unrecorded(live)),
                }
            }
            Inputs::Replay(p) => Box::new(ReplayBus::new(p.clone())),
        };
        let mut writer = BoltWriter::new(cfg.writer.bolt.clone())
            .map_err(|e| RuntimeError::Build(e.to_string()))?;
        if let Some(plc) = cfg.line_signals.plc {
            writer = writer.with_line_plc(plc);
        }
        let t = WriterTask::new(
            writer,
            bus,
            ipc.subscriber(topic::SETPOINTS)?,
            ipc.publisher(topic::WRITER_STATUS)?,
            cfg.writer.control_timeout_cycles,
            ZoneStart {
                layout: cfg.control.layout(cfg.zones),
                ..opts.start.zones.clone()
            },
        );
        let t = t.with_device_limits(cfg.writer.device);
        let t = match (&cfg.fdd.design, cfg.fdd.response) {
            (Some(_), crate::config::FaultResponse::Exclude) => {
                t.exclude_on_fault(ipc.subscriber(topic::FDD)?)
            }
            _ => t,
        };
        let t = t.with_recipes(
            cfg.recipes
                .iter()
                .map(|r| RecipeLimits {
                    min_pct: r.limits.min_pct,
                    max_pct: r.limits.max_pct,
                    line_speed_m_min: r.line_speed_m_min,
                    transport_traverses: r.controllers.model.as_ref().map_or(0, |m| m.delay as u32),
                })
                .collect(),
            opts.start.recipe,
        );
        let t = match cfg.line_signals.plc {
            Some(_) => t.with_line_interlock(LineInterlock::new(
                LineSettings {
                    timeout_cycles: cfg.line_signals.timeout_cycles,
                    engage: cfg.line_signals.engage,
                },
                ipc.subscriber(topic::LANE_PROFILE)?,
            )),
            None => t,
        };
        sched.add(Box::new(t), cfg.task(TaskId::BoltWriter).clone());
    }
    Ok((sched, health))
}

/// After a run that needed every controller result (replay, lockstep): an error if the worker
/// failed.
/// A product recipe's controller settings over the line's (`None`: it changes none of them).
/// A recipe with its own model takes only its own schedule: the line's was measured for the
/// line's model.
fn grade_control(
    g: &crate::config::recipe::GradeControllers,
    base: &GradeControl,
    lockstep: bool,
) -> Option<GradeControl> {
    if g.is_line_default() {
        return None;
    }
    let mut imc = g.imc.unwrap_or(base.imc);
    if let Some(m) = g.operating_mean_pct {
        imc.operating_mean_pct = m;
    }
    if lockstep {
        // As the line's: the QP's wall-time limit would make a result depend on the load.
        imc.time_limit_ms = WAIT_LIMIT.as_secs_f64() * 1e3;
    }
    let own = g.schedule.clone().map(Arc::new);
    Some(GradeControl {
        model: g.model.clone().unwrap_or_else(|| base.model.clone()),
        industrial: g.industrial.unwrap_or(base.industrial),
        imc,
        schedule: if g.model.is_some() {
            own
        } else {
            own.or_else(|| base.schedule.clone())
        },
    })
}

fn worker_failed(health: &Option<Arc<Health>>) -> Result<(), RuntimeError> {
    match health.as_ref().map_or(0, |h| h.failures()) {
        0 => Ok(()),
        n => Err(RuntimeError::ControllerFailed(n)),
    }
}

fn role(opts: &RunOptions) -> String {
    match opts.only {
        Some(t) => format!("task-{}", t.name()),
        None => "runtime".into(),
    }
}

/// Runs live on a cycle thread until `stop` is set (or `max_cycles`). Returns the last stats.
pub fn run_live(
    cfg: &RuntimeConfig,
    opts: &RunOptions,
    stop: Arc<AtomicBool>,
) -> Result<Stats, RuntimeError> {
    let cfg = cfg.clone();
    let opts = opts.clone();
    let dump_stop = Arc::new(AtomicBool::new(false));
    let dumper = match &opts.dump {
        Some(path) => Some(spawn_dumper(
            cfg.line_id.clone(),
            path.clone(),
            dump_stop.clone(),
        )?),
        None => None,
    };
    let handle = std::thread::Builder::new()
        .name("filmcd-cycle".into())
        .spawn(move || -> Result<Stats, RuntimeError> {
            let granted = crate::rt::apply(&cfg.rt);
            tracing::info!(?granted, "real-time settings");
            match &opts.lockstep {
                None => cycle_thread(&cfg, &opts, stop, MonotonicClock, None),
                Some(path) => {
                    if let Some(id) = TaskId::ALL
                        .into_iter()
                        .find(|id| !wanted(&cfg, &opts, *id))
                    {
                        return Err(RuntimeError::Build(format!(
                            "--lockstep: every task must run in this process; {} is placed external",
                            id.name()
                        )));
                    }
                    let link = Lockstep::attach(path)?;
                    let clock = LockstepClock::new(link.clone());
                    let r = cycle_thread(&cfg, &opts, stop, clock, Some(&link));
                    link.finish(r.is_err());
                    match link.failure() {
                        Some(why) => Err(RuntimeError::LockstepFailed(why.to_string())),
                        None => r,
                    }
                }
            }
        })
        .map_err(|e| RuntimeError::Thread(e.to_string()))?;
    let result = handle
        .join()
        .map_err(|_| RuntimeError::Thread("cycle thread panicked".into()))?;
    dump_stop.store(true, Ordering::Relaxed);
    if let Some(d) = dumper {
        d.join()
            .map_err(|_| RuntimeError::Thread("dump thread panicked".into()))??;
    }
    result
}

/// The cycle thread's run on `clock`: builds the tasks, runs them, finishes the recording.
fn cycle_thread<C: Clock>(
    cfg: &RuntimeConfig,
    opts: &RunOptions,
    stop: Arc<AtomicBool>,
    clock: C,
    lockstep: Option<&Arc<Lockstep>>,
) -> Result<Stats, RuntimeError> {
    let ipc = Ipc::open(&cfg.line_id, &role(opts))?;
    let mut recorder = opts.record.as_ref().map(|p| Recorder::new(p));
    let mut inputs = Inputs::Live {
        recorder: recorder.take(),
    };
    let (mut sched, health) = build(cfg, opts, &ipc, &mut inputs, clock, lockstep)?;
    sched.publish_stats(ipc.publisher(topic::STATS)?);
    sched.set_cycle_hook(opts.cycle_hook);
    if let Some(l) = lockstep {
        l.set_stop(sched.stop_handle());
    }
    if let Inputs::Live { recorder: Some(r) } = &mut inputs {
        r.start()?;
    }
    let sched_stop = sched.stop_handle();
    let watcher = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) && !sched_stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(20));
            }
            sched_stop.store(true, Ordering::Relaxed);
        })
    };
    sched.run(opts.max_cycles);
    sched.stop_handle().store(true, Ordering::Relaxed);
    let _ = watcher.join();
    sched.refresh_stats();
    if let Inputs::Live { recorder: Some(r) } = inputs {
        let lost = r.lost();
        r.finish()?;
        if lost > 0 {
            tracing::warn!(lost, "recording incomplete: rings overflowed");
        }
    }
    if lockstep.is_some() {
        worker_failed(&health)?;
    }
    Ok(*sched.stats())
}

fn spawn_dumper(
    line_id: String,
    path: PathBuf,
    stop: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<Result<(), RuntimeError>>, RuntimeError> {
    // The dumper subscribes before the tasks publish, so it sees every sample from the first.
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let h = std::thread::spawn(move || -> Result<(), RuntimeError> {
        let ipc = match Ipc::open(&line_id, "dump") {
            Ok(i) => i,
            Err(e) => {
                let _ = ready_tx.send(Err(e.to_string()));
                return Err(e.into());
            }
        };
        let mut d = match Dumper::new(&ipc, &path) {
            Ok(d) => d,
            Err(e) => {
                let _ = ready_tx.send(Err(e.to_string()));
                return Err(e.into());
            }
        };
        let _ = ready_tx.send(Ok(()));
        while !stop.load(Ordering::Relaxed) {
            d.poll()
                .map_err(|e| DumpError::Io(path.display().to_string(), e))?;
            std::thread::sleep(Duration::from_micros(500));
        }
        d.finish()
            .map_err(|e| DumpError::Io(path.display().to_string(), e))?;
        Ok(())
    });
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(h),
        Ok(Err(e)) => Err(RuntimeError::Build(e)),
        Err(_) => Err(RuntimeError::Thread("dump thread ended early".into())),
    }
}

/// What a replay did.
#[derive(Debug, Clone, Copy)]
pub struct ReplayReport {
    pub cycles: u64,
    pub samples_dumped: u64,
    pub records_lost_in_recording: u64,
}

/// Replays a recording through every task, unpaced, dumping every published sample.
pub fn replay(
    cfg: &RuntimeConfig,
    recording: &std::path::Path,
    dump: &std::path::Path,
) -> Result<ReplayReport, RuntimeError> {
    let player = Player::load(recording)?;
    let lost = player.lost();
    let cycles: Vec<u64> = player.cycles().iter().map(|(c, _)| *c).collect();
    let shared: SharedPlayer = Arc::new(Mutex::new(player));
    // A replay has its own namespace, so it can run beside the live runtime of the same line.
    let mut cfg = cfg.clone();
    cfg.line_id = format!("{}-replay{}", cfg.line_id, std::process::id());
    let ipc = Ipc::open(&cfg.line_id, "replay")?;
    let mut dumper = Dumper::new(&ipc, dump)?;
    let mut inputs = Inputs::Replay(shared);
    let opts = RunOptions::default();
    let (mut sched, health) = build(&cfg, &opts, &ipc, &mut inputs, VirtualClock::new(0), None)?;
    let mut io_err = None;
    sched.run_cycles(cycles.iter().copied(), |_| {
        if io_err.is_none()
            && let Err(e) = dumper.poll()
        {
            io_err = Some(e);
        }
    });
    if let Some(e) = io_err {
        return Err(DumpError::Io(dump.display().to_string(), e).into());
    }
    worker_failed(&health)?;
    let samples = dumper
        .finish()
        .map_err(|e| DumpError::Io(dump.display().to_string(), e))?;
    Ok(ReplayReport {
        cycles: cycles.len() as u64,
        samples_dumped: samples,
        records_lost_in_recording: lost,
    })
}

/// One traverse as the control task posted it: the lane profile and the setpoints that stand
/// for u(k) with it (the writer's status of the cycle before the profile arrived, manual zones
/// at their manual value), the input of the fault monitor (`core::fdd`).
pub struct ReplayedTraverse<'a> {
    /// The gauge's traverse id.
    pub traverse: u64,
    /// The cycle the traverse completed in.
    pub cycle: u64,
    /// Profiles completed since start (consecutive traverses differ by one).
    pub profiles: u64,
    pub valid: bool,
    /// The writer had taken its start values (the control task posts nothing before).
    pub writer_started: bool,
    pub lane_pct: &'a [f64],
    pub applied_pct: &'a [f64],
}

/// Replays a recording through every task, unpaced, and hands every completed traverse to
/// `on` (offline fault-monitor design and evaluation: `filmcd fdd`). The runtime's own fault
/// monitor is not run. Returns the cycles replayed.
pub fn replay_traverses(
    cfg: &RuntimeConfig,
    recording: &std::path::Path,
    mut on: impl FnMut(&ReplayedTraverse),
) -> Result<u64, RuntimeError> {
    let player = Player::load(recording)?;
    let cycles: Vec<u64> = player.cycles().iter().map(|(c, _)| *c).collect();
    let shared: SharedPlayer = Arc::new(Mutex::new(player));
    let mut cfg = cfg.clone();
    cfg.line_id = format!("{}-fdd{}", cfg.line_id, std::process::id());
    cfg.fdd = crate::config::FddConfig::default();
    let ipc = Ipc::open(&cfg.line_id, "replay")?;
    let profile_in = ipc.subscriber::<crate::shm::LaneProfile>(topic::LANE_PROFILE)?;
    let writer_in = ipc.subscriber::<crate::shm::WriterStatus>(topic::WRITER_STATUS)?;
    let mut inputs = Inputs::Replay(shared);
    let (mut sched, health) = build(
        &cfg,
        &RunOptions::default(),
        &ipc,
        &mut inputs,
        VirtualClock::new(0),
        None,
    )?;
    let (zones, lanes) = (cfg.zones, cfg.lanes);
    let mut profile = Box::<crate::shm::LaneProfile>::default();
    let mut writer = Box::<crate::shm::WriterStatus>::default();
    let mut before = Box::<crate::shm::WriterStatus>::default();
    let mut applied = vec![0.0; zones];
    let mut last_profiles = 0;
    let mut err = None;
    sched.run_cycles(cycles.iter().copied(), |cycle| {
        let res = (|| -> Result<(), IpcError> {
            profile_in.latest(&mut profile)?;
            if profile.profiles > last_profiles {
                last_profiles = profile.profiles;
                crate::tasks::control::applied_setpoints(&before, zones, &mut applied);
                on(&ReplayedTraverse {
                    traverse: profile.traverse,
                    cycle,
                    profiles: profile.profiles,
                    valid: profile.valid != 0,
                    writer_started: before.started != 0,
                    lane_pct: &profile.lane_pct[..lanes],
                    applied_pct: &applied,
                });
            }
            if writer_in.latest(&mut writer)? > 0 {
                *before = *writer;
            }
            Ok(())
        })();
        if let (Err(e), None) = (res, &err) {
            err = Some(e);
        }
    });
    if let Some(e) = err {
        return Err(e.into());
    }
    worker_failed(&health)?;
    Ok(cycles.len() as u64)
}

/// The zone-map alignment estimate on the line's own model.
fn alignment_monitor(
    m: &filmcd_core::control::ControlModel,
    limits: filmcd_core::fdd::alignment::AlignmentLimits,
) -> filmcd_core::fdd::alignment::AlignmentMonitor {
    let centres: Vec<f64> = (0..m.zones).map(|n| m.centre_lane(n)).collect();
    let model = filmcd_core::fdd::alignment::AlignmentModel {
        lanes: m.lanes,
        zone_centres: &centres,
        kp: m.kp,
        sigma2: m.sigma2,
        alpha: m.alpha,
        delay: m.delay,
    };
    filmcd_core::fdd::alignment::AlignmentMonitor::new(&model, limits)
}
