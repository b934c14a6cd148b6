//! `filmcd demo`: starts the HIL plant and the runtime as separate processes on loopback, runs
//! open loop for a few traverses, closes the loop, and reports the CD 2σ against the best the
//! actuators can reach.

mod alarms;
mod deadline;
mod pace;
mod setpoints;
mod summary;

use std::path::{Path, PathBuf};
use std::process::{Child, Command as Proc, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use filmcd::ipc::Ipc;
use filmcd::shm::{Command, FddStatus, LaneProfile, Setpoints, Stats, WriterStatus, topic};
use filmcd_core::control::ControllerKind;

use pace::Pace;
pub use summary::Summary;

#[derive(Args, Debug, Clone)]
pub struct DemoArgs {
    /// Controller that closes the loop.
    #[arg(long, default_value = "imc", value_parser = ["imc", "industrial", "observer"])]
    pub controller: String,
    /// Switch the controller at a process time once the loop is closed, as an operator's
    /// `set-controller` would: `SECONDS:CONTROLLER` (e.g. `900:observer`); repeatable, in order.
    #[arg(long = "switch", value_name = "SECONDS:CONTROLLER", value_parser = parse_switch)]
    pub switches: Vec<(f64, ControllerKind)>,
    /// Load a recipe at a process time once the loop is closed, as an engineer's `filmcdctl
    /// recipe load` would: `SECONDS:NAME` (e.g. `900:sc2`); repeatable, in order. The demo's
    /// recipes are `recipes-fp/` on the first-principles line at 49 zones, else `recipes/`.
    #[arg(long = "recipe", value_name = "SECONDS:NAME", value_parser = parse_recipe_at)]
    pub recipe_loads: Vec<(f64, String)>,
    /// The observer-based controller's gains (`[control.observer] design_file`, from `filmcd
    /// design observer`); without it the runtime designs them at start.
    #[arg(long)]
    pub observer_design: Option<PathBuf>,
    /// Process seconds to simulate.
    #[arg(long, default_value_t = 900.0)]
    pub duration: f64,
    /// Plant model: the industrial die response model or the first-principles line (SC1 preset).
    #[arg(long, default_value = "die-response", value_parser = ["die-response", "first-principles"])]
    pub plant: String,
    /// Seed of the plant's CD disturbance.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Scenario file for the plant (disturbances, faults).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Actuator zones (lanes = 5 per zone).
    #[arg(long, default_value_t = 49)]
    pub zones: usize,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Process seconds per wall second. Refused (before anything starts) where the controller's
    /// step, timed at start, would not meet its deadline of a quarter traverse of wall time, or
    /// where a cycle's gauge samples would not fit the ingest's batch with headroom; the refusal
    /// names the largest scale that fits.
    #[arg(long, default_value_t = 15.0)]
    pub time_scale: f64,
    /// Traverses run open loop before the loop is closed.
    #[arg(long, default_value_t = 4)]
    pub open_loop_traverses: u64,
    /// Folder holding line.toml, plant-die-response.toml and plant-fp-sc1.toml.
    #[arg(long, default_value = "runtime-config")]
    pub config_dir: PathBuf,
    /// Keep the work folder (configs, logs, truth log) here instead of a temporary one.
    #[arg(long)]
    pub work_dir: Option<PathBuf>,
    /// Model-plant mismatch, %: the plant's response width σ and gain kp are this much larger
    /// than the controllers' model (negative: smaller), as in thesis §5.3. −50..=50.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub plant_mismatch: f64,
    /// Process time the steady-state window starts, s (default: the last 20 % of the closed
    /// loop). Bound hits and the operating mean are counted from the earlier of this and the
    /// middle of the closed loop.
    #[arg(long)]
    pub steady_from: Option<f64>,
    /// Plant and runtime advance in lockstep on a shared tick, as fast as the CPU allows, not
    /// on the wall clock; the same --seed gives the same figures. --time-scale still sets the
    /// plant's seconds per runtime second.
    #[arg(long)]
    pub lockstep: bool,
    /// Where the web HMI listens (default: a free loopback port).
    #[arg(long)]
    pub hmi_listen: Option<std::net::SocketAddr>,
    /// The HMI's users file (default: one made for this run with an operator `operator` and a
    /// fresh password, printed at start).
    #[arg(long)]
    pub hmi_users: Option<PathBuf>,
    /// Record the runtime's inputs here (`filmcd run --record`; for `filmcd fdd design
    /// --record` with the work folder's line.toml).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Run the fault monitor with this design file (`[fdd] design_file`).
    #[arg(long)]
    pub fdd_design: Option<PathBuf>,
    /// What an actuator fault does: alarm only, or exclude the zone (`[fdd] response`).
    #[arg(long, default_value = "alarm", value_parser = ["alarm", "exclude"])]
    pub fdd_response: String,
    /// The plant's line PLC sends its status message and the runtime takes the line's state
    /// from it (`[line_signals] source = "can"`, docs/operations.md): stops, sheet breaks,
    /// parked gauge and speed changes of a scenario reach the loop as they would on a line.
    #[arg(long)]
    pub line_signals: bool,
}

fn parse_switch(s: &str) -> Result<(f64, ControllerKind), String> {
    let (t, name) = s
        .split_once(':')
        .ok_or_else(|| format!("expected SECONDS:CONTROLLER, got {s:?}"))?;
    let t: f64 = t
        .parse()
        .map_err(|_| format!("{t:?} is not a number of seconds"))?;
    if !(t.is_finite() && t >= 0.0) {
        return Err(format!("the time must be a non-negative number, got {t}"));
    }
    let k = ControllerKind::from_name(name)
        .ok_or_else(|| format!("{name:?} is not industrial, imc or observer"))?;
    Ok((t, k))
}

fn parse_recipe_at(s: &str) -> Result<(f64, String), String> {
    let (t, name) = s
        .split_once(':')
        .ok_or_else(|| format!("expected SECONDS:NAME, got {s:?}"))?;
    let t: f64 = t
        .parse()
        .map_err(|_| format!("{t:?} is not a number of seconds"))?;
    if !(t.is_finite() && t >= 0.0) || name.is_empty() {
        return Err(format!(
            "expected a non-negative time and a recipe name, got {s:?}"
        ));
    }
    Ok((t, name.to_string()))
}

fn free_port(udp: bool) -> anyhow::Result<u16> {
    Ok(if udp {
        std::net::UdpSocket::bind("127.0.0.1:0")?
            .local_addr()?
            .port()
    } else {
        std::net::TcpListener::bind("127.0.0.1:0")?
            .local_addr()?
            .port()
    })
}

fn set(t: &mut toml::Table, path: &[&str], v: toml::Value) -> anyhow::Result<()> {
    let mut cur = t;
    for k in &path[..path.len() - 1] {
        cur = cur
            .entry(k.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()))
            .as_table_mut()
            .with_context(|| format!("[{k}] must be a table"))?;
    }
    cur.insert(path[path.len() - 1].to_string(), v);
    Ok(())
}

fn read_table(p: &Path) -> anyhow::Result<toml::Table> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    text.parse()
        .with_context(|| format!("parsing {}", p.display()))
}

/// Ends the child when dropped, so no process outlives the demo however it ends: SIGTERM
/// first (both children shut down cleanly on it), SIGKILL if it is still there after a grace.
struct Guard(Child);
impl Drop for Guard {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            // SAFETY: plain kill(2) on our own child's pid, not yet reaped (try_wait said so).
            unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
            let t = Instant::now();
            while t.elapsed() < CHILD_GRACE {
                if let Ok(Some(_)) = self.0.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            // Killed, it leaves its shared-memory and node files to the next iceoryx2 user's
            // dead-node cleanup: say so rather than leave them silently.
            eprintln!(
                "filmcd demo: child {} did not end within {} s of SIGTERM; killed",
                self.0.id(),
                CHILD_GRACE.as_secs()
            );
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// How long a child may take to end on SIGTERM before it is killed (a runtime flushing its
/// historian and state on a loaded 2-core host has been seen to need more than 3 s).
const CHILD_GRACE: Duration = Duration::from_secs(10);

/// Makes the child get SIGTERM when the demo dies, however it dies (even SIGKILL, which runs
/// no destructor): the kernel's parent-death signal.
fn die_with_parent(cmd: &mut Proc) {
    use std::os::unix::process::CommandExt;
    // SAFETY: the hook runs in the child between fork and exec, where only async-signal-safe
    // calls are allowed: prctl(2), getppid(2) and _exit(2) are. It captures a plain integer.
    // The signal follows the *thread* that forked: the demo spawns from its main thread, which
    // lives as long as the demo.
    let parent = std::process::id() as libc::pid_t;
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                libc::SIGTERM as libc::c_ulong,
                0,
                0,
                0,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            // The demo died before the prctl took effect: no signal will come, so go now.
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
}

/// SIGTERM or SIGINT received: the demo ends its children and removes its temporary folder.
fn interrupted(flag: &AtomicBool, work: &Path) -> anyhow::Result<()> {
    if flag.load(Ordering::Relaxed) {
        bail!(
            "stopped by a signal; the plant and the runtime were ended ({} removed unless --work-dir)",
            work.display()
        );
    }
    Ok(())
}

fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let p = exe.with_file_name(name);
    if !p.exists() {
        bail!(
            "{} not found beside {}: build the workspace (cargo build --release --workspace)",
            name,
            exe.display()
        );
    }
    Ok(p)
}

pub fn run(a: DemoArgs) -> anyhow::Result<()> {
    if !(a.duration.is_finite() && a.duration > 0.0) {
        bail!(
            "--duration: must be a positive number of process seconds, got {}",
            a.duration
        );
    }
    if !(a.time_scale.is_finite() && a.time_scale > 0.0 && a.time_scale <= 1000.0) {
        bail!("--time-scale: must be in (0, 1000], got {}", a.time_scale);
    }
    if a.zones < 5 || a.zones > 300 {
        bail!("--zones: must be between 5 and 300, got {}", a.zones);
    }
    if !(a.plant_mismatch.is_finite() && (-50.0..=50.0).contains(&a.plant_mismatch)) {
        bail!(
            "--plant-mismatch: must be a percentage in -50..=50, got {}",
            a.plant_mismatch
        );
    }
    if a.switches.windows(2).any(|w| w[1].0 < w[0].0) {
        bail!("--switch: give the switches in time order");
    }
    if a.recipe_loads.windows(2).any(|w| w[1].0 < w[0].0) {
        bail!("--recipe: give the loads in time order");
    }
    if let Some(t) = a.steady_from
        && !(t.is_finite() && t >= 0.0 && t < a.duration)
    {
        bail!(
            "--steady-from: must be in 0..duration ({}), got {t}",
            a.duration
        );
    }
    let lanes = a.zones * 5;
    // From here on SIGTERM/SIGINT set the flag instead of killing the demo outright, so it can
    // end its children and clean up (the loops below check it).
    let signalled = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, signalled.clone())?;
    }
    // Declared before the processes' guards, so it is dropped after them.
    let mut scratch = Scratch::default();
    let work = match &a.work_dir {
        Some(d) => {
            std::fs::create_dir_all(d)?;
            d.clone()
        }
        None => {
            let t = tempdir()?;
            scratch.dir = Some(t.clone());
            t
        }
    };
    let line_id = format!("demo{}", std::process::id());
    let (gauge_port, can_port) = (free_port(true)?, free_port(false)?);

    let mut rt = read_table(&a.config_dir.join("line.toml"))?;
    set(&mut rt, &["line", "id"], line_id.clone().into())?;
    set(&mut rt, &["line", "zones"], (a.zones as i64).into())?;
    set(&mut rt, &["line", "lanes"], (lanes as i64).into())?;
    set(
        &mut rt,
        &["gauge", "listen"],
        format!("127.0.0.1:{gauge_port}").into(),
    )?;
    set(
        &mut rt,
        &["can", "address"],
        format!("127.0.0.1:{can_port}").into(),
    )?;
    set(
        &mut rt,
        &["control", "controller"],
        a.controller.clone().into(),
    )?;
    // The demo's own socket, and no persisted state: every demo starts fresh.
    set(
        &mut rt,
        &["socket", "path"],
        work.join("control.sock").display().to_string().into(),
    )?;
    set(&mut rt, &["socket", "persist_path"], "".into())?;
    // The run's history, in the work folder.
    let history_db = work.join("history.sqlite");
    set(&mut rt, &["historian", "enabled"], true.into())?;
    set(
        &mut rt,
        &["historian", "path"],
        history_db.display().to_string().into(),
    )?;
    let hmi = hmi_setup(&a, &work, &mut rt)?;
    if a.line_signals {
        set(&mut rt, &["line_signals", "source"], "can".into())?;
    }
    // The shipped recipes, for `filmcdctl recipe load` against the demo: on the first-principles
    // line its grades (their models measured on it at 49 × 245), else the line-independent ones.
    let grades = a.config_dir.join("recipes-fp");
    let recipes = if first_principles_plant(&a) && grades.is_dir() && a.zones == 49 {
        grades
    } else {
        a.config_dir.join("recipes")
    };
    if recipes.is_dir() {
        let dir = std::fs::canonicalize(&recipes)?;
        set(
            &mut rt,
            &["recipes", "dir"],
            dir.display().to_string().into(),
        )?;
    }
    if let Some(d) = &a.fdd_design {
        let d =
            std::fs::canonicalize(d).with_context(|| format!("--fdd-design {}", d.display()))?;
        set(
            &mut rt,
            &["fdd", "design_file"],
            d.display().to_string().into(),
        )?;
    }
    set(&mut rt, &["fdd", "response"], a.fdd_response.clone().into())?;
    if let Some(d) = &a.observer_design {
        let d = std::fs::canonicalize(d)
            .with_context(|| format!("--observer-design {}", d.display()))?;
        set(
            &mut rt,
            &["control", "observer", "design_file"],
            d.display().to_string().into(),
        )?;
    }
    if first_principles_plant(&a) {
        overlay_fp_model(
            &mut rt,
            &a.config_dir.join("model-fp-sc1.toml"),
            a.zones,
            lanes,
        )?;
    }
    // A step's result takes effect `solve_deadline_ms` (wall) after its traverse; the next
    // traverse is not stepped while one is pending. Sped up, a traverse can be shorter than the
    // shipped 500 ms, and the loop would act on every second or third traverse only, against a
    // model whose α and d count every traverse. Keep the deadline within a quarter traverse.
    let traverse = traverse_s(&a.config_dir, first_principles_plant(&a), a.zones)?;
    let configured_deadline_ms = rt
        .get("control")
        .and_then(|c| c.get("solve_deadline_ms"))
        .and_then(|v| v.as_float())
        .unwrap_or(500.0);
    let deadline_ms = deadline::deadline_ms(configured_deadline_ms, traverse, a.time_scale);
    set(
        &mut rt,
        &["control", "solve_deadline_ms"],
        deadline_ms.into(),
    )?;
    scale_device_times(&mut rt, a.time_scale)?;
    let rt_path = work.join("line.toml");
    std::fs::write(&rt_path, toml::to_string(&rt)?)?;
    let mut cfg =
        filmcd::config::RuntimeConfig::load(&rt_path).map_err(|e| anyhow::anyhow!("{e}"))?;
    let observer_used =
        a.controller == "observer" || a.switches.iter().any(|s| s.1 == ControllerKind::Observer);
    if observer_used && a.observer_design.is_none() {
        // The runtime alone would take the Kalman gain: the demo runs the designed one.
        let file = observer_design(&cfg, &work, a.json)?;
        set(
            &mut rt,
            &["control", "observer", "design_file"],
            file.display().to_string().into(),
        )?;
        std::fs::write(&rt_path, toml::to_string(&rt)?)?;
        cfg = filmcd::config::RuntimeConfig::load(&rt_path).map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    // Before anything starts: a scale at which the step cannot meet its deadline would hold
    // late steps and raise `solver-failure` in a fault-free run. In lockstep the control task
    // waits for every step, so no deadline applies.
    let step_check = if a.lockstep {
        None
    } else {
        let mut kinds = vec![cfg.control.controller];
        for &(_, k) in &a.switches {
            if !kinds.contains(&k) {
                kinds.push(k);
            }
        }
        let worst = deadline::measure(&cfg, &kinds)?;
        let period_ms = cfg.scheduler.period.as_secs_f64() * 1e3;
        let gauge = deadline::gauge_rate(
            gauge_sample_rate_hz(&a.config_dir, first_principles_plant(&a))?,
            period_ms,
            a.time_scale,
        );
        let check = deadline::decide(
            worst,
            period_ms,
            configured_deadline_ms,
            traverse,
            a.time_scale,
            gauge,
        )
        .inspect_err(|_| {
            // A refused argument: nothing in the folder to look into.
            scratch.passed = true;
        })?;
        let said = format!(
            "controller step: {:.2} ms at worst, deadline {:.1} ms at --time-scale {} (fits up to {})",
            check.worst_step_ms,
            check.deadline_ms,
            a.time_scale,
            check
                .largest_scale
                .map_or("none".to_string(), |s| format!("{s:.0}"))
        );
        if a.json {
            eprintln!("{said}");
        } else {
            println!("{said}");
        }
        Some(check)
    };

    let first_principles = first_principles_plant(&a);
    let plant_file = plant_file(first_principles);
    let mut pl = read_table(&a.config_dir.join(plant_file))?;
    set(&mut pl, &["line", "zones"], (a.zones as i64).into())?;
    set(&mut pl, &["line", "lanes"], (lanes as i64).into())?;
    if !first_principles {
        set(
            &mut pl,
            &["line", "width_mm"],
            (100.0 * a.zones as f64).into(),
        )?;
        // Mismatch against the controllers' model: width σ and gain kp scaled by 1 + p.
        let f = 1.0 + a.plant_mismatch / 100.0;
        let m = &cfg.control.model;
        set(&mut pl, &["line", "kp"], (m.kp * f).into())?;
        set(&mut pl, &["line", "sigma2"], (m.sigma2 * f * f).into())?;
    } else if a.plant_mismatch != 0.0 {
        bail!("--plant-mismatch: only for the die-response plant");
    }
    set(&mut pl, &["line", "seed"], (a.seed as i64).into())?;
    set(&mut pl, &["time", "scale"], a.time_scale.into())?;
    set(
        &mut pl,
        &["can", "listen"],
        format!("127.0.0.1:{can_port}").into(),
    )?;
    // The heater nodes group the zones as the runtime's writer does: a different grouping
    // would put every setpoint on the wrong zone.
    set(
        &mut pl,
        &["can", "zones_per_node"],
        i64::from(cfg.can.zones_per_node).into(),
    )?;
    set(
        &mut pl,
        &["can", "first_node_id"],
        i64::from(cfg.can.first_node_id).into(),
    )?;
    set(
        &mut pl,
        &["gauge", "send_to"],
        format!("127.0.0.1:{gauge_port}").into(),
    )?;
    if a.line_signals {
        set(&mut pl, &["line_plc", "enabled"], true.into())?;
        set(
            &mut pl,
            &["line_plc", "node_id"],
            i64::from(cfg.line_signals.plc.map_or(112, |p| p.node_id())).into(),
        )?;
    }
    let pl_path = work.join("plant.toml");
    std::fs::write(&pl_path, toml::to_string(&pl)?)?;

    let truth = work.join("truth.jsonl");
    let plant_status = work.join("plant-status.json");
    let log = |n: &str| -> anyhow::Result<Stdio> {
        Ok(Stdio::from(std::fs::File::create(work.join(n))?))
    };
    let mut plant_cmd = Proc::new(sibling("filmcd-plant")?);
    plant_cmd
        .arg("--config")
        .arg(&pl_path)
        .arg("--truth-log")
        .arg(&truth)
        .arg("--duration")
        .arg(a.duration.to_string())
        .arg("--status-file")
        .arg(&plant_status);
    if let Some(s) = &a.scenario {
        plant_cmd.arg("--scenario").arg(s);
    }
    let tick_path = a.lockstep.then(|| lockstep_path(&work, &line_id));
    scratch.tick.clone_from(&tick_path);
    if let Some(p) = &tick_path {
        plant_cmd.arg("--lockstep").arg(p);
    }
    die_with_parent(&mut plant_cmd);
    let mut plant = Guard(
        plant_cmd
            .stdout(log("plant.log")?)
            .stderr(log("plant.err")?)
            .spawn()?,
    );
    let plant_spawned = Instant::now();
    // Before the runtime starts, so it is held before its first cycle.
    let lockstep_pace = match &tick_path {
        Some(p) => Some(Pace::lockstep(p, a.time_scale, &mut plant.0)?),
        None => None,
    };
    let mut runtime_cmd = Proc::new(std::env::current_exe()?);
    runtime_cmd.args(["run", "--config"]).arg(&rt_path);
    if let Some(r) = &a.record {
        runtime_cmd.arg("--record").arg(r);
    }
    if let Some(p) = &tick_path {
        runtime_cmd.arg("--lockstep").arg(p);
    }
    die_with_parent(&mut runtime_cmd);
    let runtime = Guard(
        runtime_cmd
            .stdout(log("runtime.log")?)
            .stderr(log("runtime.err")?)
            .spawn()?,
    );

    let ipc = Ipc::open(&line_id, "demo")?;
    let cmds = ipc.publisher::<Command>(topic::COMMANDS)?;
    let profiles = ipc.subscriber::<LaneProfile>(topic::LANE_PROFILE)?;
    let writer = ipc.subscriber::<WriterStatus>(topic::WRITER_STATUS)?;
    let stats_sub = ipc.subscriber::<Stats>(topic::STATS)?;
    let setpoints = ipc.subscriber::<Setpoints>(topic::SETPOINTS)?;
    let fdd = ipc.subscriber::<FddStatus>(topic::FDD)?;
    let mut fdd_status = Box::<FddStatus>::default();
    let mut alarms = alarms::DemoAlarms::new(a.zones, cfg.fdd.settle_traverses);
    let (mut lp, mut ws, mut stats, mut sp) = (
        Box::<LaneProfile>::default(),
        Box::<WriterStatus>::default(),
        Box::<Stats>::default(),
        Box::<Setpoints>::default(),
    );
    let all = |id, kind| Command {
        id,
        kind,
        zone_first: 0,
        zone_last: a.zones as u32 - 1,
        _pad: 0,
        value: 0.0,
    };

    if a.json {
        eprintln!("{}", hmi.banner());
    } else {
        println!("{}", hmi.banner());
    }
    let started = Instant::now();
    let mut pace = lockstep_pace.unwrap_or_else(|| Pace::wall(a.time_scale));
    while ws.started == 0 {
        if let Err(e) = interrupted(&signalled, &work) {
            scratch.passed = true;
            return Err(e);
        }
        check_plant_exit(&mut plant.0, &work)?;
        writer.latest(&mut ws)?;
        if started.elapsed() > Duration::from_secs(30) {
            bail!(
                "the runtime did not start writing within 30 s (see {})",
                work.display()
            );
        }
        if !pace.advance(&mut plant.0)? {
            bail!(
                "the plant ended before the runtime started writing (see {})",
                work.display()
            );
        }
    }
    cmds.publish(&all(1, Command::SET_MANUAL))?;
    let mut loads = a
        .recipe_loads
        .iter()
        .map(|(t, name)| {
            let i = cfg.recipes.iter().position(|r| &r.name == name);
            let i = i.with_context(|| {
                let known: Vec<&str> = cfg.recipes.iter().map(|r| r.name.as_str()).collect();
                format!("--recipe: no recipe {name:?} on this line (it has {known:?})")
            })?;
            Ok((*t, i, name.as_str()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?
        .into_iter()
        .peekable();
    let mut s = Summary::new(&a, &cfg);
    let mut last_profiles = 0;
    let mut closed_at: Option<f64> = None;
    let mut last_steps = 0;
    let mut switches = a.switches.iter().peekable();
    let n = a.zones;
    while pace.advance(&mut plant.0)? {
        if let Err(e) = interrupted(&signalled, &work) {
            // Not a failure to keep the folder for: an operator's stop.
            scratch.passed = true;
            return Err(e);
        }
        profiles.latest(&mut lp)?;
        stats_sub.latest(&mut stats)?;
        let new_setpoints = setpoints.latest(&mut sp)? > 0;
        let new_writer = writer.latest(&mut ws)? > 0;
        // What the runtime sent once the loop is closed: every control step's targets (a step
        // takes at least one traverse, far longer than this poll) and the writer's values.
        if closed_at.is_some() {
            let now = pace.now_s();
            if let Some(&&(t, kind)) = switches.peek()
                && now >= t
            {
                switches.next();
                let id = 3 + s.switches.len() as u64;
                cmds.publish(&Command {
                    value: f64::from(kind.code()),
                    ..all(id, Command::SET_CONTROLLER)
                })?;
                s.on_switch(now, kind);
                if !a.json {
                    println!("switching to {} at {now:.0} s", kind.name());
                }
            }
            if let Some(&(t, index, name)) = loads.peek()
                && now >= t
            {
                loads.next();
                let id = 1000 + s.recipe_loads.len() as u64;
                cmds.publish(&Command {
                    value: index as f64,
                    ..all(id, Command::LOAD_RECIPE)
                })?;
                s.recipe_loads.push(summary::RecipeLoad {
                    at_s: now,
                    recipe: name.to_string(),
                    command_id: id,
                    status: None,
                });
                if !a.json {
                    println!("loading recipe {name} at {now:.0} s");
                }
            }
            if new_writer {
                s.on_command_status(ws.last_command_id, ws.last_command_status);
            }
            if new_setpoints && sp.initialised != 0 && sp.steps != last_steps {
                last_steps = sp.steps;
                s.setpoints.on_step(now, &sp.target_pct[..n]);
            }
            if new_writer {
                s.setpoints.on_sent(&ws.sent_pct[..n]);
            }
        }
        if new_writer {
            s.on_line_state(pace.now_s(), &ws);
        }
        let snap = &mut alarms.snap;
        snap.profile = Some(lp.clone());
        snap.writer = Some(ws.clone());
        snap.setpoints = Some(sp.clone());
        snap.stats = Some(stats.clone());
        if fdd.latest(&mut fdd_status)? > 0 {
            snap.fdd = Some(fdd_status.clone());
        }
        // The plant closes its bus when its run ends, a moment before it exits: what the
        // runtime reports from then on is the end of the demo, not an alarm of the line. On the
        // wall clock the plant's time is reckoned from its spawn (an upper bound of it).
        let plant_s = match &pace {
            Pace::Wall { scale, .. } => plant_spawned.elapsed().as_secs_f64() * scale,
            Pace::Lockstep { .. } => pace.now_s(),
        };
        if plant_s < a.duration {
            alarms.observe(pace.now_s());
        }
        if lp.profiles > last_profiles {
            last_profiles = lp.profiles;
            let closed = closed_at.is_some();
            s.on_traverse(lp.traverse, lp.valid != 0, lp.stats.raw_2sigma_pct, closed);
            if !a.json {
                println!(
                    "traverse {:>4}  {}  measured CD 2σ {:6.3} %{}",
                    lp.traverse,
                    if closed { "closed" } else { "open  " },
                    lp.stats.raw_2sigma_pct,
                    if lp.valid == 0 { "  (invalid)" } else { "" }
                );
            }
            if !closed && s.open_traverses >= a.open_loop_traverses {
                cmds.publish(&all(2, Command::SET_AUTO))?;
                closed_at = Some(pace.now_s());
                if !a.json {
                    println!("closing the loop ({})", a.controller);
                }
            }
        }
    }
    check_plant_exit(&mut plant.0, &work)?;
    stats_sub.latest(&mut stats)?;
    // SIGTERM is how systemd stops it too.
    // SAFETY: plain kill(2) on our own child's pid.
    unsafe { libc::kill(runtime.0.id() as i32, libc::SIGTERM) };
    drop(runtime);
    let mut summary = s.finish(&truth, closed_at, &stats)?;
    summary.hmi_url = Some(hmi.url.clone());
    // Only a wall-time plant writes it (in lockstep the plant owns time and cannot lag).
    summary.plant_timing = std::fs::read_to_string(&plant_status)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    summary.history_db = Some(history_db.display().to_string());
    summary.history_traverses = history_traverses(&history_db);
    summary.alarms = alarms.runs;
    summary.controller_step = step_check;
    if a.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        summary.print();
        if a.work_dir.is_none() {
            println!(
                "(the temporary work folder, history included, goes at exit; keep it with --work-dir)"
            );
        }
    }
    scratch.passed = true;
    Ok(())
}

/// `filmcd design observer --config <the demo's line.toml>` in-process: the observer file for
/// the demo line's model, in the work folder.
fn observer_design(
    cfg: &filmcd::config::RuntimeConfig,
    work: &Path,
    json: bool,
) -> anyhow::Result<PathBuf> {
    let settings = filmcd::runtime::observer::line_design_settings();
    let t = Instant::now();
    let file = filmcd::runtime::observer::design(
        &cfg.control.model,
        &cfg.file.display().to_string(),
        &settings,
        cfg.control.imc.filter_beta,
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let said = format!(
        "observer gains designed for the demo line in {:.1} s: J₁ {:.4} (Kalman gain {:.4})",
        t.elapsed().as_secs_f64(),
        file.design.j1,
        file.design.kalman_j1
    );
    if json {
        eprintln!("{said}");
    } else {
        println!("{said}");
    }
    let path = work.join("line.observer.toml");
    std::fs::write(&path, toml::to_string(&file)?)?;
    Ok(path)
}

/// Traverses the run's historian kept (read after the runtime ended); `None` if unreadable.
fn history_traverses(db: &Path) -> Option<u64> {
    use filmcd::historian::query::{Query, Reader, What};
    let reader = Reader::new(db.to_path_buf(), 10_000);
    let mut q = Query {
        from_utc_ns: 0,
        to_utc_ns: u64::MAX,
        what: What::Stats,
        zone: None,
        after: None,
        limit: None,
    };
    let mut n = 0u64;
    loop {
        let page = reader.query(&q).ok()?;
        n += page.rows.len() as u64;
        match page.next {
            Some(c) => q.after = Some(c),
            None => return Some(n),
        }
    }
}

/// The demo's HMI: its URL and, when the demo made the users file, the operator's password.
struct DemoHmi {
    url: String,
    password: Option<String>,
}

impl DemoHmi {
    fn banner(&self) -> String {
        match &self.password {
            Some(p) => format!("HMI: {} (user operator, password {p})", self.url),
            None => format!("HMI: {}", self.url),
        }
    }
}

/// Enables `[hmi]` in the demo's config on a loopback port, with a users file.
fn hmi_setup(a: &DemoArgs, work: &Path, rt: &mut toml::Table) -> anyhow::Result<DemoHmi> {
    let listen = match a.hmi_listen {
        Some(l) => l,
        None => std::net::SocketAddr::from(([127, 0, 0, 1], free_port(false)?)),
    };
    let (users, password) = match &a.hmi_users {
        Some(f) => (
            std::fs::canonicalize(f).with_context(|| format!("--hmi-users {}", f.display()))?,
            None,
        ),
        None => {
            let f = work.join("hmi-users.toml");
            let mut b = [0u8; 9];
            rand::Rng::fill(&mut rand::rng(), &mut b);
            let p: String = b.iter().map(|x| format!("{x:02x}")).collect();
            filmcd::hmi::users::set_user(&f, "operator", filmcd::identity::Role::Operator, &p)?;
            (std::fs::canonicalize(&f)?, Some(p))
        }
    };
    set(rt, &["hmi", "enabled"], true.into())?;
    set(rt, &["hmi", "listen"], listen.to_string().into())?;
    set(
        rt,
        &["hmi", "users_file"],
        users.display().to_string().into(),
    )?;
    Ok(DemoHmi {
        url: format!("http://{listen}/"),
        password,
    })
}

/// The demo's temporary work folder (no `--work-dir`): removed after a run that completed or
/// was stopped by a signal, kept after a failure, whose message names it. The lockstep tick
/// block is removed in every case (it tells nothing after the run).
#[derive(Default)]
struct Scratch {
    dir: Option<PathBuf>,
    tick: Option<PathBuf>,
    passed: bool,
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if let Some(t) = &self.tick {
            let _ = std::fs::remove_file(t);
        }
        if let (Some(d), true) = (&self.dir, self.passed) {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

/// The controllers' model of the first-principles line: [control.model] and [lanemap] of the
/// shipped file measured on the plant (hil/tests/fp_zone_response.rs) replace line.toml's,
/// which describe the die response model.
fn overlay_fp_model(
    rt: &mut toml::Table,
    file: &Path,
    zones: usize,
    lanes: usize,
) -> anyhow::Result<()> {
    let model = read_table(file)?;
    let size = |k: &str| model.get(k).and_then(|v| v.as_integer());
    if size("zones") != Some(zones as i64) || size("lanes") != Some(lanes as i64) {
        bail!(
            "{} was measured at {:?} zones × {:?} lanes; run the demo with --zones to match",
            file.display(),
            size("zones"),
            size("lanes")
        );
    }
    for path in [["control", "model"].as_slice(), ["lanemap"].as_slice()] {
        let table = path
            .iter()
            .try_fold(&model, |t, k| t.get(*k)?.as_table())
            .with_context(|| format!("{}: [{}] missing", file.display(), path.join(".")))?;
        for (k, v) in table {
            let mut key = path.to_vec();
            key.push(k);
            set(rt, &key, v.clone())?;
        }
    }
    Ok(())
}

/// Fails with the plant's own error when it has exited unsuccessfully (a config it refused, a
/// port it could not bind): the plant validates its config, the demo only writes it.
fn check_plant_exit(plant: &mut Child, work: &Path) -> anyhow::Result<()> {
    let status = match plant.try_wait()? {
        Some(status) if !status.success() => status,
        _ => return Ok(()),
    };
    let log = work.join("plant.err");
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    // The error is the last thing the plant writes; earlier lines are its running log.
    let tail = lines[lines.len().saturating_sub(PLANT_ERR_LINES)..].join("\n");
    bail!(
        "the plant failed ({status}):\n{tail}\n(its log: {})",
        log.display()
    )
}

/// Lines of the plant's stderr a failure report quotes.
const PLANT_ERR_LINES: usize = 5;

fn first_principles_plant(a: &DemoArgs) -> bool {
    a.plant == "first-principles"
}

fn plant_file(first_principles: bool) -> &'static str {
    if first_principles {
        "plant-fp-sc1.toml"
    } else {
        "plant-die-response.toml"
    }
}

/// One gauge traverse in process seconds, from the plant file's `[gauge]` (its defaults where a
/// key is left out) over the demo's sheet width (100 mm per zone on the die-response plant).
fn traverse_s(config_dir: &Path, first_principles: bool, zones: usize) -> anyhow::Result<f64> {
    let pl = read_table(&config_dir.join(plant_file(first_principles)))?;
    let g = pl.get("gauge").and_then(|g| g.as_table());
    let key = |k: &str, default: f64| {
        g.and_then(|g| g.get(k))
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .unwrap_or(default)
    };
    let width_mm = if first_principles {
        pl.get("line")
            .and_then(|l| l.get("width_mm"))
            .and_then(|v| v.as_float())
            .unwrap_or(100.0 * zones as f64)
    } else {
        100.0 * zones as f64
    };
    let speed = key("speed_m_s", 0.25);
    if !(speed.is_finite() && speed > 0.0) {
        bail!("gauge.speed_m_s: must be a positive number, got {speed}");
    }
    Ok((width_mm + 2.0 * key("margin_mm", 100.0)) / (speed * 1000.0) + key("dwell_s", 1.0))
}

/// The plant gauge's samples per process second (its `[gauge] sample_rate_hz`, 200 if unset).
fn gauge_sample_rate_hz(config_dir: &Path, first_principles: bool) -> anyhow::Result<f64> {
    let pl = read_table(&config_dir.join(plant_file(first_principles)))?;
    let rate = pl
        .get("gauge")
        .and_then(|g| g.get("sample_rate_hz"))
        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        .unwrap_or(200.0);
    if !(rate.is_finite() && rate > 0.0) {
        bail!("gauge.sample_rate_hz: must be a positive number, got {rate}");
    }
    Ok(rate)
}

/// The tick block in /dev/shm (memory, never written back to a disk) where there is one.
fn lockstep_path(work: &Path, line_id: &str) -> PathBuf {
    let shm = Path::new("/dev/shm");
    if shm.is_dir() {
        shm.join(format!("filmcd-{line_id}.tick"))
    } else {
        work.join("lockstep.tick")
    }
}

fn tempdir() -> anyhow::Result<PathBuf> {
    let d = std::env::temp_dir().join(format!("filmcd-demo-{}", std::process::id()));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}

/// The device diagnostics' debounce times are the line's: a heater lags in process time, and
/// the runtime here runs `scale` process seconds per wall second, so its times shrink with it
/// (to no less than two cycles).
fn scale_device_times(rt: &mut toml::Table, scale: f64) -> anyhow::Result<()> {
    let period_ms = rt
        .get("scheduler")
        .and_then(|s| s.get("period_ms"))
        .and_then(toml::Value::as_float)
        .unwrap_or(100.0);
    let d = filmcd::config::raw::RawWriter::default();
    for (key, default_ms) in [
        ("readback_alarm_ms", d.readback_alarm_ms),
        ("saturated_alarm_ms", d.saturated_alarm_ms),
    ] {
        let ms = rt
            .get("writer")
            .and_then(|w| w.get(key))
            .and_then(toml::Value::as_float)
            .unwrap_or(default_ms);
        set(
            rt,
            &["writer", key],
            (ms / scale).max(2.0 * period_ms).into(),
        )?;
    }
    Ok(())
}
