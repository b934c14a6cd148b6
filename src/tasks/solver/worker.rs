//! The controller worker thread and its supervision. The thread serves jobs inside
//! `catch_unwind`: a panic in a controller step (a solver bug, a failed assertion) does not end
//! the thread. The job in hand goes back unfinished, the controllers — whose state after a
//! panic is not trusted — are rebuilt from the model after a backoff (doubling per failure in a
//! row, reset by a good step), and [`Health`] tells the cycle side, which raises
//! `controller-failed` and holds. Rebuilding allocates; it happens here, never on the cycle
//! thread.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use filmcd_core::control::{
    CdController, ControlInput, ControlModel, ControllerKind, Imc, Industrial, Observer, StepStatus,
};

use super::{FddOut, GradeControl, Job, ObserverRecipe, WorkerError};
use crate::tasks::fdd::TraverseMonitor;
use filmcd_core::fdd::FddDesign;
use std::sync::Arc;

/// What the worker tells the cycle side; read with plain atomic loads (no lock, no allocation).
#[derive(Debug, Default)]
pub struct Health {
    failures: AtomicU64,
    /// Set from a panic until the controllers are rebuilt and the worker serves again.
    down: AtomicBool,
}

impl Health {
    /// Panics caught since start.
    pub fn failures(&self) -> u64 {
        self.failures.load(Ordering::Acquire)
    }

    /// The worker is between a panic and its restart.
    pub fn down(&self) -> bool {
        self.down.load(Ordering::Acquire)
    }
}

/// First wait before a restart; doubled per failure in a row up to [`BACKOFF_MAX`].
pub const BACKOFF_MIN: Duration = Duration::from_millis(100);
pub const BACKOFF_MAX: Duration = Duration::from_secs(10);

/// Fault injection for tests: panic in the worker's `n`-th controller step (1-based, counted
/// over the worker's life), once. It must not be reachable on a deployed line by accident, so
/// it is compiled only into debug builds (the deployed binary is a release build,
/// docs/deployment.md: `cargo build --release`), and even there it is off unless the
/// environment variable below is set to a number. An env variable rather than a cargo
/// feature: the HIL tests start the ordinary `filmcd` binary, which `cargo test` builds without
/// extra features.
#[derive(Debug, Clone, Copy, Default)]
pub struct Fault {
    pub panic_at_step: Option<u64>,
}

impl Fault {
    pub const ENV: &'static str = "FILMCD_TEST_CONTROLLER_PANIC_AT_STEP";

    #[cfg(debug_assertions)]
    pub fn from_env() -> Self {
        let panic_at_step = std::env::var(Self::ENV).ok().and_then(|v| v.parse().ok());
        if let Some(n) = panic_at_step {
            tracing::warn!(
                step = n,
                "fault injection: the controller worker will panic"
            );
        }
        Self { panic_at_step }
    }

    #[cfg(not(debug_assertions))]
    pub fn from_env() -> Self {
        Self::default()
    }
}

/// The controllers and what rebuilds them.
pub(super) struct Controllers {
    ind: Industrial,
    imc: Imc,
    obs: Observer,
    /// The fault monitor; rebuilt with the controllers (its window starts afresh).
    fdd: Option<TraverseMonitor>,
    /// The model the industrial controller and the IMC run on (the schedule's at the latest
    /// speed, or the configured one), and the recipe (index + 1) whose settings they have.
    model: ControlModel,
    grade: u8,
}

#[derive(Clone)]
pub(super) struct Recipe {
    /// The line's settings, and the product recipes' by index (`None`: the line's).
    pub base: GradeControl,
    pub grades: Vec<Option<GradeControl>>,
    pub observer: ObserverRecipe,
    pub fdd: Option<Arc<FddDesign>>,
}

impl Recipe {
    pub(super) fn build(&self) -> Result<Controllers, WorkerError> {
        let b = &self.base;
        Ok(Controllers {
            ind: Industrial::new(b.model.clone(), b.industrial)
                .map_err(|e| WorkerError::Industrial(e.to_string()))?,
            imc: Imc::new(b.model.clone(), b.imc).map_err(|e| WorkerError::Imc(e.to_string()))?,
            obs: self.observer.build(&b.model, b.imc)?,
            fdd: self.fdd.as_deref().map(TraverseMonitor::new),
            model: b.model.clone(),
            grade: 0,
        })
    }

    /// The settings of product recipe `grade` (index + 1; 0 or a recipe without its own: the
    /// line's).
    fn settings(&self, grade: u8) -> &GradeControl {
        self.grades
            .get(usize::from(grade).wrapping_sub(1))
            .and_then(Option::as_ref)
            .unwrap_or(&self.base)
    }

    /// The industrial controller and the IMC rebuilt on what the job's recipe and line speed
    /// ask for, when that differs from what is in force: another recipe's settings, or the
    /// schedule's model moved past its threshold. True when they were, so the job resets them
    /// from the setpoints in force and its traverse (the bumpless path of a controller switch).
    /// The observer keeps its designed model (its gains were designed for it), the fault
    /// monitor its design.
    pub(super) fn retune(&self, c: &mut Controllers, grade: u8, speed_m_min: f64) -> bool {
        let want = self.settings(grade);
        let in_force = self.settings(c.grade);
        let next = want
            .schedule
            .as_deref()
            .and_then(|s| s.model_at(&want.model, speed_m_min))
            .unwrap_or_else(|| {
                if want == in_force {
                    c.model.clone()
                } else {
                    want.model.clone()
                }
            });
        let switch = if want == in_force {
            want.schedule
                .as_deref()
                .is_some_and(|s| s.should_switch(&c.model, &next))
        } else {
            true
        };
        if !switch {
            c.grade = grade;
            return false;
        }
        let built = Industrial::new(next.clone(), want.industrial)
            .map_err(|e| e.to_string())
            .and_then(|ind| {
                Imc::new(next.clone(), want.imc)
                    .map(|imc| (ind, imc))
                    .map_err(|e| e.to_string())
            });
        match built {
            Ok((ind, imc)) => {
                let moved = (0..next.zones)
                    .map(|n| (next.centre_lane(n) - c.model.centre_lane(n)).abs())
                    .fold(0.0, f64::max);
                if want == in_force {
                    tracing::info!(
                        speed_m_min,
                        delay = next.delay,
                        centres_moved_lanes = moved,
                        "speed schedule: the controllers take the model at this speed"
                    );
                } else {
                    tracing::info!(
                        recipe = grade,
                        speed_m_min,
                        delay = next.delay,
                        centres_moved_lanes = moved,
                        "recipe: the controllers take its model and tuning"
                    );
                }
                c.ind = ind;
                c.imc = imc;
                c.model = next;
                c.grade = grade;
                true
            }
            Err(e) => {
                tracing::error!(recipe = grade, speed_m_min, error = %e, "the controllers' model for this recipe and speed does not build; keeping the one in force");
                false
            }
        }
    }
}

/// The worker's ends of the rings, and the job in hand (kept here so a panic does not lose it).
pub(super) struct Ends {
    pub free_tx: rtrb::Producer<Box<Job>>,
    pub recycle_rx: rtrb::Consumer<Box<Job>>,
    pub jobs_rx: rtrb::Consumer<Box<Job>>,
    pub results_tx: rtrb::Producer<Box<Job>>,
    pub current: Option<Box<Job>>,
}

/// How serving ended.
enum Served {
    /// The cycle side has gone: the thread ends.
    Abandoned,
}

/// The thread body: serve, and after a panic, back off, rebuild and serve again.
pub(super) fn run(
    mut ends: Ends,
    first: Controllers,
    recipe: Recipe,
    health: &Health,
    mut fault: Fault,
) {
    let mut controllers = Some(first);
    let mut backoff = BACKOFF_MIN;
    let mut steps = 0u64;
    loop {
        let mut c = match controllers.take() {
            Some(c) => c,
            None => match recipe.build() {
                Ok(c) => c,
                Err(e) => {
                    tracing::error!(error = %e, "controller worker: rebuild failed; retrying");
                    if wait(&ends, &mut backoff) {
                        return;
                    }
                    continue;
                }
            },
        };
        health.down.store(false, Ordering::Release);
        let served = catch_unwind(AssertUnwindSafe(|| {
            serve(
                &mut ends,
                &mut c,
                &recipe,
                &mut steps,
                &mut fault,
                &mut backoff,
            )
        }));
        match served {
            Ok(Served::Abandoned) => return,
            Err(payload) => {
                let why = payload
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "non-text panic".into());
                health.down.store(true, Ordering::Release);
                health.failures.fetch_add(1, Ordering::AcqRel);
                tracing::error!(panic = %why, retry_in_ms = backoff.as_millis() as u64, "controller worker panicked; restarting");
                // The job in hand goes back without a status: the cycle side holds.
                if let Some(mut job) = ends.current.take() {
                    job.status = None;
                    let _ = ends.results_tx.push(job);
                }
                drop(c);
                if wait(&ends, &mut backoff) {
                    return;
                }
            }
        }
    }
}

/// Sleeps the backoff (doubling it for next time); true if the cycle side has gone meanwhile.
fn wait(ends: &Ends, backoff: &mut Duration) -> bool {
    std::thread::sleep(*backoff);
    *backoff = (*backoff * 2).min(BACKOFF_MAX);
    ends.jobs_rx.is_abandoned()
}

/// The fault monitor on the job's traverse: the lane profile and the setpoints applied with it.
fn monitor_step(m: &mut TraverseMonitor, job: &mut Job) {
    let out: &mut FddOut = &mut job.fdd;
    let Some(r) = m.take(job.profiles, &job.lane_pct, &job.applied_pct) else {
        return;
    };
    out.evaluated = true;
    out.ready = r.ready;
    out.window_traverses = r.traverses;
    out.isolated = r.isolated;
    for ((v, q), g) in out
        .values
        .iter_mut()
        .zip(&mut out.ratios)
        .zip(&r.generators)
    {
        *v = g.value;
        *q = g.ratio;
    }
}

fn serve(
    ends: &mut Ends,
    c: &mut Controllers,
    recipe: &Recipe,
    steps: &mut u64,
    fault: &mut Fault,
    backoff: &mut Duration,
) -> Served {
    loop {
        while let Ok(job) = ends.recycle_rx.pop() {
            let _ = ends.free_tx.push(job);
        }
        let Ok(job) = ends.jobs_rx.pop() else {
            if ends.jobs_rx.is_abandoned() {
                return Served::Abandoned;
            }
            std::thread::park_timeout(Duration::from_millis(5));
            continue;
        };
        let job = ends.current.insert(job);
        job.fdd.evaluated = false;
        if recipe.retune(c, job.recipe, job.line_speed_m_min) {
            job.reset = true;
        }
        if !job.reset_only
            && let Some(m) = &mut c.fdd
        {
            monitor_step(m, job);
        }
        let ctl: &mut dyn CdController = match job.controller {
            ControllerKind::Industrial => &mut c.ind,
            ControllerKind::Imc => &mut c.imc,
            ControllerKind::Observer => &mut c.obs,
        };
        if job.reset {
            // From the setpoints in force and the latest traverse (a controller switch or a
            // restart): the observer takes its disturbance state from the profile.
            ctl.reset_to_measured(&ControlInput {
                lane_profile_pct: &job.lane_pct,
                lane_valid: &job.lane_valid,
                applied_pct: &job.applied_pct,
                roles: &job.roles,
            });
        }
        job.predicted_2sigma_pct = f64::NAN;
        job.status = if job.reset_only {
            job.out_pct.copy_from_slice(&job.applied_pct);
            Some(StepStatus::Updated)
        } else {
            *steps += 1;
            if fault.panic_at_step == Some(*steps) {
                fault.panic_at_step = None;
                panic!("injected fault: controller step {steps}");
            }
            let input = ControlInput {
                lane_profile_pct: &job.lane_pct,
                lane_valid: &job.lane_valid,
                applied_pct: &job.applied_pct,
                roles: &job.roles,
            };
            let mut out = std::mem::take(&mut job.out_pct);
            let s = ctl.step(&input, &mut out);
            job.out_pct = out;
            job.predicted_2sigma_pct = ctl.predicted_two_sigma_pct().unwrap_or(f64::NAN);
            *backoff = BACKOFF_MIN;
            Some(s)
        };
        if let Some(job) = ends.current.take()
            && ends.results_tx.push(job).is_err()
        {
            // Cannot happen: the pool holds POOL jobs and each ring holds POOL.
            tracing::error!("controller result ring full");
        }
    }
}
