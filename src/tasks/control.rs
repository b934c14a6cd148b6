//! The control task: once per new valid traverse it hands the lane profile, the writer's
//! current setpoints and the zone roles to the controller worker, and publishes the targets.
//! It publishes every cycle it runs, so the writer can tell a lost control task from a quiet one.
//! A failed controller worker (a panic, caught and restarted by the worker's supervision)
//! raises `controller-failed` until the restarted worker has made a good step; meanwhile the
//! targets stay the last good ones and the writer holds. In replay and lockstep, where every
//! result must arrive, a failure ends the run instead (the caller reports it as an error).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use filmcd_core::control::{HoldReason, StepStatus, ZoneState};

use crate::alarm;
use crate::ids::TaskId;
use crate::ipc::{Latest, Pub, Sub};
use crate::scheduler::{CycleContext, Task};
use crate::shm::{
    Command, FDD_BOLT, FDD_GAUGE, FDD_NONE, FddStatus, LaneProfile, Setpoints, Stamp, WriterStatus,
};
use crate::tasks::line::loop_may_close;
use crate::tasks::solver::{Job, SolverLink};
use filmcd_core::control::ControllerKind;
use filmcd_core::fdd::alignment::{Alignment, AlignmentMonitor};
use filmcd_core::fdd::picketing::{PicketRun, PicketingLimits, find_picketing};
use filmcd_core::fdd::{FddDesign, Target};

pub struct ControlSettings {
    pub zones: usize,
    pub lanes: usize,
    pub controller: ControllerKind,
    /// Cycles after posting at which a step's result takes effect.
    pub due_cycles: u64,
    /// Replay and lockstep: wait for the worker at the due cycle, at most this much wall time,
    /// instead of declaring the result late. `None`: live, a late result is held.
    pub wait_for_worker: Option<std::time::Duration>,
    /// Set to end the run when the worker fails (replay, lockstep: the scheduler's stop).
    pub stop_on_failure: Option<Arc<AtomicBool>>,
    /// The fault monitor's design (evaluated on the worker with each step), if any.
    pub fdd: Option<Arc<FddDesign>>,
    /// The picketing detector on each step's setpoints (`[fdd]`).
    pub picketing: PicketingLimits,
    /// The zone-map alignment estimate on each posted traverse, against the line's model.
    pub alignment: Option<AlignmentMonitor>,
    /// The line's recipes, by index: what the control task takes of one when the writer has
    /// loaded it (`WriterStatus::recipe`).
    pub recipes: Vec<RecipeSettings>,
}

/// A recipe's part for the control task.
#[derive(Debug, Clone, PartialEq)]
pub struct RecipeSettings {
    /// The controller to switch to; `None` keeps the one in force.
    pub controller: Option<ControllerKind>,
    /// The lane profile to hold, % deviation per lane (mean zero), `lanes` long.
    pub target_pct: Vec<f64>,
}

pub struct ControlTask {
    s: ControlSettings,
    profile_in: Sub<LaneProfile>,
    writer_in: Sub<WriterStatus>,
    out: Pub<Setpoints>,
    /// Raises `publish-failed` while this task's publishes keep failing.
    publish_watch: crate::ipc::PublishWatch,
    link: SolverLink,
    /// The newest profile, read where it lies in shared memory.
    profile: Latest<LaneProfile>,
    writer: Box<WriterStatus>,
    setpoints: SetpointState,
    have_writer: bool,
    last_profiles: u64,
    /// The job in flight and the cycle it is due.
    pending: Option<(u64, u64)>,
    seq: u64,
    reset_next: bool,
    alarms: u64,
    /// Latched from a worker failure until a good step of the restarted worker.
    controller_failed: bool,
    failures_seen: u64,
    /// The fault monitor's output, with a design.
    fdd_out: Option<Pub<FddStatus>>,
    fdd_msg: Box<FddStatus>,
    /// The target lane profile in force (a recipe's; zero = flat), and the recipe taken + 1.
    target_pct: Vec<f64>,
    recipe: u8,
}

/// What the published setpoints say, kept between cycles and written into each cycle's loaned
/// chunk (the fields of [`Setpoints`] the task owns).
#[derive(Debug, Clone)]
struct SetpointState {
    steps: u64,
    controller: u8,
    held: u8,
    initialised: u8,
    predicted_2sigma_pct: f64,
    /// One per zone.
    target_pct: Vec<f64>,
    /// The last step's picketing run over the zones in auto, if any.
    picket: Option<PicketRun>,
    /// The zone-map alignment estimate.
    alignment: Alignment,
}

impl SetpointState {
    fn new(zones: usize, controller: ControllerKind) -> Self {
        Self {
            steps: 0,
            controller: controller as u8,
            held: 0,
            initialised: 0,
            predicted_2sigma_pct: f64::NAN,
            target_pct: vec![0.0; zones],
            picket: None,
            alignment: Alignment {
                shift_lanes: f64::NAN,
                std_error_lanes: f64::NAN,
                misaligned: false,
            },
        }
    }

    /// Into a zeroed chunk.
    fn write(&self, m: &mut Setpoints, stamp: Stamp) {
        let n = self.target_pct.len();
        m.stamp = stamp;
        m.steps = self.steps;
        m.zones = n as u32;
        m.controller = self.controller;
        m.held = self.held;
        m.initialised = self.initialised;
        m.predicted_2sigma_pct = self.predicted_2sigma_pct;
        m.target_pct[..n].copy_from_slice(&self.target_pct);
        if let Some(r) = self.picket {
            m.picketing = 1;
            // Zones are at most MAX_ZONES (300): they fit.
            m.picket_first_zone = r.first as u16;
            m.picket_last_zone = r.last as u16;
            m.picket_amplitude_pct = r.amplitude_pct;
        }
        m.map_shift_lanes = self.alignment.shift_lanes;
        m.map_shift_std_error_lanes = self.alignment.std_error_lanes;
    }
}

/// The setpoints that stand for the model's u(k) with a traverse: what the writer sends, or an
/// operator's manual value for a manual zone (the controllers' `applied_pct` and the fault
/// monitor's input alike). A zone the writer has not reported yet reads as held at its sent value.
pub fn applied_setpoints(writer: &WriterStatus, zones: usize, out: &mut [f64]) {
    for (z, o) in out.iter_mut().enumerate().take(zones) {
        *o = if ZoneState::from_code(writer.state[z]) == Some(ZoneState::Manual) {
            writer.manual_pct[z]
        } else {
            writer.sent_pct[z]
        };
    }
}

impl ControlTask {
    pub fn new(
        s: ControlSettings,
        profile_in: Sub<LaneProfile>,
        writer_in: Sub<WriterStatus>,
        out: Pub<Setpoints>,
        link: SolverLink,
        fdd_out: Option<Pub<FddStatus>>,
    ) -> Self {
        let setpoints = SetpointState::new(s.zones, s.controller);
        let fdd_msg = fdd_status(s.fdd.as_deref(), s.zones);
        let fdd_out = fdd_out.filter(|_| s.fdd.is_some());
        let target_pct = vec![0.0; s.lanes];
        Self {
            s,
            profile_in,
            writer_in,
            out,
            publish_watch: Default::default(),
            link,
            profile: Latest::new(),
            writer: Box::default(),
            setpoints,
            have_writer: false,
            last_profiles: 0,
            pending: None,
            seq: 0,
            reset_next: true,
            alarms: 0,
            controller_failed: false,
            failures_seen: 0,
            fdd_out,
            fdd_msg,
            target_pct,
            recipe: 0,
        }
    }

    /// Takes the recipe the writer loaded: its target from the next traverse posted (a
    /// traverse boundary), its controller by a bumpless switch.
    fn take_recipe(&mut self) {
        if self.writer.recipe == self.recipe {
            return;
        }
        self.recipe = self.writer.recipe;
        let Some(r) = self.s.recipes.get(usize::from(self.recipe).wrapping_sub(1)) else {
            return;
        };
        if r.target_pct.len() == self.target_pct.len() {
            self.target_pct.copy_from_slice(&r.target_pct);
        }
        if let Some(k) = r.controller
            && k != self.s.controller
        {
            self.s.controller = k;
            self.setpoints.controller = k as u8;
            self.reset_next = true;
        }
    }

    /// Notices a worker failure: latches the alarm, and makes the next job reset the
    /// controller (the restarted worker's controllers start afresh), so the restart is
    /// bumpless.
    fn supervise(&mut self) {
        let failures = self.link.failures();
        if failures == self.failures_seen && !self.link.down() {
            return;
        }
        if !self.controller_failed {
            tracing::error!(
                failures,
                "controller worker failed: holding the last good setpoints"
            );
        }
        self.failures_seen = failures;
        self.controller_failed = true;
        self.reset_next = true;
        if let Some(stop) = &self.s.stop_on_failure {
            stop.store(true, Ordering::Relaxed);
        }
    }

    fn apply_commands(&mut self, cx: &CycleContext) {
        for c in cx.commands {
            if c.kind == Command::SET_CONTROLLER
                && let Some(k) = ControllerKind::from_value(c.value)
                && k != self.s.controller
            {
                self.s.controller = k;
                self.setpoints.controller = k as u8;
                // The new controller starts from the setpoints in force: bumpless switch.
                self.reset_next = true;
            }
        }
    }

    /// The writer's zone state; a zone it has not reported yet is held.
    fn role(&self, zone: usize) -> ZoneState {
        ZoneState::from_code(self.writer.state[zone]).unwrap_or(ZoneState::Unavailable)
    }

    fn fill(&self, job: &mut Job) {
        let (m, n) = (self.s.lanes, self.s.zones);
        job.controller = self.s.controller;
        // The controllers hold their input flat: with a target, that input is the deviation
        // from it.
        for ((j, &p), &t) in job
            .lane_pct
            .iter_mut()
            .zip(&self.profile.lane_pct[..m])
            .zip(&self.target_pct)
        {
            *j = p - t;
        }
        for (v, &f) in job.lane_valid.iter_mut().zip(&self.profile.lane_valid[..m]) {
            *v = f != 0;
        }
        for z in 0..n {
            job.roles[z] = self.role(z);
        }
        applied_setpoints(&self.writer, n, &mut job.applied_pct);
        job.line_speed_m_min = self.writer.line_speed_m_min;
        job.recipe = self.recipe;
    }

    fn post(&mut self, cycle: u64, reset_only: bool) {
        let Some(mut job) = self.link.take_free() else {
            self.alarms |= alarm::SOLVER_FAILURE.bit;
            return;
        };
        self.fill(&mut job);
        if !reset_only {
            self.judge_alignment(&job);
        }
        self.seq += 1;
        job.seq = self.seq;
        job.reset = self.reset_next;
        job.reset_only = reset_only;
        job.status = None;
        job.profiles = self.profile.profiles;
        self.reset_next = false;
        self.pending = Some((self.seq, cycle + self.s.due_cycles));
        self.link.post(job);
    }

    fn collect(&mut self, cycle: u64) {
        let Some((seq, due)) = self.pending else {
            return;
        };
        if cycle < due {
            return;
        }
        let mut waiting_since = None;
        loop {
            match self.link.poll() {
                Some(job) if job.seq == seq => {
                    self.take_result(&job);
                    self.link.give_back(job);
                    self.pending = None;
                    return;
                }
                // A result that came too late for its due cycle: drop it.
                Some(job) => self.link.give_back(job),
                None if !self.link.down()
                    && self.s.wait_for_worker.is_some_and(|limit| {
                        // Wall time bounds the wait only; which cycle takes the result does not
                        // depend on it.
                        let since = *waiting_since.get_or_insert_with(std::time::Instant::now);
                        since.elapsed() < limit
                    }) =>
                {
                    std::thread::yield_now()
                }
                None => {
                    if waiting_since.is_some() {
                        tracing::error!(
                            seq,
                            "controller step not done within the wait limit: held"
                        );
                    }
                    // Late: hold the last targets, raise the alarm, take the result never.
                    self.alarms |= alarm::SOLVER_FAILURE.bit;
                    self.pending = None;
                    return;
                }
            }
        }
    }

    /// The monitor's evaluation of the job's traverse into the published status.
    fn take_fdd(&mut self, job: &Job) {
        let f = &job.fdd;
        if !f.evaluated || self.fdd_out.is_none() {
            return;
        }
        let m = &mut *self.fdd_msg;
        m.evaluations += 1;
        m.traverse = self.profile.traverse;
        m.profiles = job.profiles;
        m.window_traverses = f.window_traverses;
        m.ready = f.ready as u8;
        (m.diagnosis, m.diagnosed_zone) = match f.isolated {
            None => (FDD_NONE, 0),
            Some(Target::Gauge) => (FDD_GAUGE, 0),
            Some(Target::Bolt(z)) => (FDD_BOLT, z as u32),
        };
        let gens = self.s.fdd.as_deref().map_or(&[][..], |d| d.generators());
        for ((g, &v), &q) in gens.iter().zip(&f.values).zip(&f.ratios) {
            let Some(slot) = (match g.target {
                Target::Gauge => Some(&mut m.gauge),
                Target::Bolt(z) => m.bolts.get_mut(z),
            }) else {
                continue;
            };
            slot.value = v;
            slot.ratio = q;
        }
        m.stamp.alarms = if m.diagnosis == FDD_GAUGE {
            alarm::GAUGE_FAULT.bit
        } else {
            0
        };
    }

    fn take_result(&mut self, job: &Job) {
        self.take_fdd(job);
        match job.status {
            Some(StepStatus::Updated)
                if job
                    .out_pct
                    .iter()
                    .all(|v| v.is_finite() && (0.0..=100.0).contains(v)) =>
            {
                self.setpoints.target_pct.copy_from_slice(&job.out_pct);
                self.setpoints.predicted_2sigma_pct = job.predicted_2sigma_pct;
                self.setpoints.held = 0;
                self.setpoints.steps += 1;
                self.judge_picketing();
                self.alarms &= !alarm::SOLVER_FAILURE.bit;
                // A good step proves the worker back, unless it failed again meanwhile.
                self.controller_failed &= self.link.failures() != self.failures_seen;
            }
            // Given back unfinished by a worker that panicked: `controller-failed` says so.
            None => self.hold_targets(),
            // Every zone in manual (open loop, as the operator chose): held, and no failure.
            Some(StepStatus::Held(HoldReason::NoAutoZones)) => {
                self.hold_targets();
                self.alarms &= !alarm::SOLVER_FAILURE.bit;
            }
            _ => {
                self.hold_targets();
                self.alarms |= alarm::SOLVER_FAILURE.bit;
            }
        }
    }

    /// The line is not running (`[line_signals]`): no step, no integration. The targets follow
    /// what the writer holds, the traverses pass unused, and the step that closes the loop again
    /// resets the controller from the setpoints and the profile then in force: bumpless.
    fn open_loop(&mut self) {
        let n = self.s.zones;
        self.setpoints
            .target_pct
            .copy_from_slice(&self.writer.sent_pct[..n]);
        self.last_profiles = self.profile.profiles;
        self.reset_next = true;
        self.hold_targets();
        // The controller moves nothing: what the writer holds is no controller's pattern.
        self.setpoints.picket = None;
        self.alarms &= !alarm::PICKETING.bit;
    }

    /// The picketing detector on the new targets, over the zones in auto; the alarm bit stands
    /// with the run, and its start and end are logged with the zones.
    fn judge_picketing(&mut self) {
        let state = &self.writer.state;
        let auto = |z: usize| ZoneState::from_code(state[z]) == Some(ZoneState::Auto);
        let run = find_picketing(&self.setpoints.target_pct, auto, &self.s.picketing);
        match (self.setpoints.picket, run) {
            (None, Some(r)) => tracing::warn!(
                first_zone = r.first + 1,
                last_zone = r.last + 1,
                amplitude_pct = r.amplitude_pct,
                "picketing: the setpoints alternate zone to zone"
            ),
            (Some(_), None) => tracing::info!("picketing ended"),
            _ => {}
        }
        self.setpoints.picket = run;
        if run.is_some() {
            self.alarms |= alarm::PICKETING.bit;
        } else {
            self.alarms &= !alarm::PICKETING.bit;
        }
    }

    /// The zone-map alignment on the traverse being posted (with the setpoints that stand for
    /// u(k) with it); the alarm bit follows the estimate.
    fn judge_alignment(&mut self, job: &Job) {
        let Some(a) = self.s.alignment.as_mut() else {
            return;
        };
        let (m, n) = (self.s.lanes, self.s.zones);
        // The heaters applied what the writer sent only while every node answers and none is
        // in an emergency; otherwise the film saw something else than the model's input.
        let w = &self.writer;
        let trusted = (0..n).all(|z| w.available[z] == 1 && w.emcy_code[z] == 0);
        a.take(
            self.profile.profiles,
            &job.lane_pct[..m],
            &job.lane_valid[..m],
            &job.applied_pct[..n],
            trusted,
        );
        let e = a.estimate();
        if e.misaligned != self.setpoints.alignment.misaligned {
            tracing::warn!(
                shift_lanes = e.shift_lanes,
                std_error_lanes = e.std_error_lanes,
                misaligned = e.misaligned,
                "zone map alignment"
            );
        }
        self.setpoints.alignment = e;
        if e.misaligned {
            self.alarms |= alarm::MAPPING_MISALIGNED.bit;
        } else {
            self.alarms &= !alarm::MAPPING_MISALIGNED.bit;
        }
    }

    /// The last good targets stay; what the model predicted for them is no longer known to hold.
    fn hold_targets(&mut self) {
        self.setpoints.held = 1;
        self.setpoints.predicted_2sigma_pct = f64::NAN;
    }
}

/// The fault monitor's status before its first evaluation: every generator's threshold set.
fn fdd_status(design: Option<&FddDesign>, zones: usize) -> Box<FddStatus> {
    let mut m = Box::<FddStatus>::default();
    m.zones = zones as u32;
    for g in design.map_or(&[][..], |d| d.generators()) {
        let slot = match g.target {
            Target::Gauge => &mut m.gauge,
            Target::Bolt(z) if z < zones => &mut m.bolts[z],
            Target::Bolt(_) => continue,
        };
        if let Some(t) = g.threshold {
            slot.centre = t.centre;
            slot.limit = t.limit;
        }
    }
    m
}

impl Task for ControlTask {
    fn id(&self) -> TaskId {
        TaskId::Control
    }

    fn run(&mut self, cx: &CycleContext) {
        if self.writer_in.latest(&mut self.writer).unwrap_or(0) > 0 && self.writer.started != 0 {
            self.have_writer = true;
        }
        let _ = self.profile_in.refresh(&mut self.profile);
        self.apply_commands(cx);
        self.take_recipe();
        self.supervise();
        self.collect(cx.cycle);
        self.supervise();

        if self.have_writer && self.setpoints.initialised == 0 {
            // Bumpless start: the first targets are what the writer already sends.
            let n = self.s.zones;
            self.setpoints
                .target_pct
                .copy_from_slice(&self.writer.sent_pct[..n]);
            self.setpoints.initialised = 1;
            self.last_profiles = self.profile.profiles;
        }
        if self.setpoints.initialised != 0 && !loop_may_close(&self.writer) {
            self.open_loop();
        }
        // Nothing is posted to a worker that is down; the restarted one gets the next traverse.
        if self.setpoints.initialised != 0
            && self.pending.is_none()
            && !self.link.down()
            && loop_may_close(&self.writer)
        {
            let new_traverse = self.profile.profiles > self.last_profiles;
            if new_traverse {
                self.last_profiles = self.profile.profiles;
                if self.profile.valid != 0 {
                    self.post(cx.cycle, false);
                }
            } else if self.reset_next {
                self.post(cx.cycle, true);
            }
        }
        let mut alarms = self.alarms;
        if self.controller_failed {
            alarms |= alarm::CONTROLLER_FAILED.bit;
            self.hold_targets();
        }
        let failures = self.out.failures();
        if self.publish_watch.failing(cx.cycle, failures) {
            alarms |= alarm::PUBLISH_FAILED.bit;
        }
        let stamp = Stamp {
            cycle: cx.cycle,
            alarms,
            publish_errors: failures,
        };
        // A lost sample (a failed loan or send) is seen by the writer as a missed heartbeat;
        // the publisher counts it and the next sample carries the count.
        if let Ok(mut m) = self.out.loan() {
            self.setpoints.write(&mut m, stamp);
            let _ = m.send();
        }
        if let Some(out) = &self.fdd_out {
            self.fdd_msg.stamp.cycle = cx.cycle;
            let _ = out.publish(&self.fdd_msg);
        }
    }
}
