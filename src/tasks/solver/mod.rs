//! The controller worker: the controllers' steps (the IMC's QP above all) run on a thread of
//! their own, not on the cycle thread. A QP can take longer than a cycle, and the solver may
//! allocate; the cycle thread only hands over and collects fixed, preallocated jobs through
//! lock-free rings. A job is due a fixed number of cycles after it was posted, so the cycle in
//! which its result takes effect does not depend on how fast the solver happened to be. The
//! worker is supervised (`worker`): a panic is caught, reported through [`Health`], and the
//! worker restarts with backoff.

mod worker;

use std::sync::Arc;
use std::thread::{JoinHandle, Thread};

use filmcd_core::control::{
    ControlModel, ControllerKind, ImcTuning, IndustrialTuning, ModelSchedule, Observer,
    ObserverModel, StepStatus, ZoneState,
};
use filmcd_core::fdd::{FddDesign, Target};
use nalgebra::DMatrix;

use worker::Recipe;
pub use worker::{BACKOFF_MAX, BACKOFF_MIN, Fault, Health};

/// One controller step's input and, when done, its output. Allocated once, reused forever.
pub struct Job {
    pub seq: u64,
    pub controller: ControllerKind,
    /// Reset the controller to `applied_pct` before stepping (start, switch).
    pub reset: bool,
    /// Only reset, do not step (a switch between traverses).
    pub reset_only: bool,
    pub lane_pct: Vec<f64>,
    pub lane_valid: Vec<bool>,
    pub applied_pct: Vec<f64>,
    pub roles: Vec<ZoneState>,
    pub out_pct: Vec<f64>,
    /// `None` on a job the worker gave back unfinished (it panicked).
    pub status: Option<StepStatus>,
    /// The stepped controller's predicted steady-state CD 2σ for `out_pct`, %; NaN when it
    /// has none (held, reset only, no prediction).
    pub predicted_2sigma_pct: f64,
    /// The lane map's count of this traverse (the fault monitor's window holds consecutive
    /// ones only).
    pub profiles: u64,
    /// The fault monitor's result for this traverse (with a design; not on `reset_only`).
    pub fdd: FddOut,
    /// The line speed the PLC reports, m/min (negative: none), for the speed schedule.
    pub line_speed_m_min: f64,
    /// The product recipe in force, its index + 1 (0: none), for its controller settings.
    pub recipe: u8,
}

/// The fault monitor's result for one traverse, sized once from the design.
#[derive(Debug, Clone, Default)]
pub struct FddOut {
    /// The monitor took this traverse (false: no design, a reset-only job, refused values).
    pub evaluated: bool,
    /// The window is full: the residuals are meaningful.
    pub ready: bool,
    pub window_traverses: u64,
    /// §6.4: the target of the exceeding generator with the largest ratio.
    pub isolated: Option<Target>,
    /// r(k) and |r − centre| / limit per generator, in the design's order.
    pub values: Vec<f64>,
    pub ratios: Vec<f64>,
}

impl Job {
    fn new(zones: usize, lanes: usize, generators: usize) -> Box<Self> {
        Box::new(Self {
            seq: 0,
            controller: ControllerKind::Imc,
            reset: false,
            reset_only: false,
            lane_pct: vec![0.0; lanes],
            lane_valid: vec![false; lanes],
            applied_pct: vec![0.0; zones],
            roles: vec![ZoneState::Auto; zones],
            out_pct: vec![0.0; zones],
            status: None,
            predicted_2sigma_pct: f64::NAN,
            profiles: 0,
            fdd: FddOut {
                values: vec![0.0; generators],
                ratios: vec![0.0; generators],
                ..FddOut::default()
            },
            line_speed_m_min: -1.0,
            recipe: 0,
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    #[error("industrial controller: {0}")]
    Industrial(String),
    #[error("IMC controller: {0}")]
    Imc(String),
    #[error("observer controller: {0}")]
    Observer(String),
    #[error("cannot start the controller thread: {0}")]
    Spawn(std::io::Error),
}

/// What the observer-based controller is built from (and rebuilt from after a worker panic,
/// without designing again): the realised modal model, one designed gain per mode, and β of its
/// G_c; the rest of its tuning is the IMC's.
#[derive(Clone)]
pub struct ObserverRecipe {
    pub model: Arc<ObserverModel>,
    pub gains: Arc<Vec<DMatrix<f64>>>,
    pub beta: f64,
}

impl ObserverRecipe {
    fn build(&self, owner: &ControlModel, imc: ImcTuning) -> Result<Observer, WorkerError> {
        let tuning = ImcTuning {
            filter_beta: self.beta,
            ..imc
        };
        Observer::new(
            (*self.model).clone(),
            (*self.gains).clone(),
            owner.clone(),
            tuning,
        )
        .map_err(|e| WorkerError::Observer(e.to_string()))
    }
}

/// What the industrial controller and the IMC run on: the line's config, or a product recipe's
/// (its model file, tuning, operating mean and schedule over the line's).
#[derive(Debug, Clone, PartialEq)]
pub struct GradeControl {
    pub model: ControlModel,
    pub industrial: IndustrialTuning,
    pub imc: ImcTuning,
    /// The speed schedule of `model`'s delay and centre table, if any.
    pub schedule: Option<Arc<ModelSchedule>>,
}

/// The cycle-side handle of the worker.
pub struct SolverLink {
    free: rtrb::Consumer<Box<Job>>,
    recycle: rtrb::Producer<Box<Job>>,
    jobs: rtrb::Producer<Box<Job>>,
    results: rtrb::Consumer<Box<Job>>,
    worker: Thread,
    handle: JoinHandle<()>,
    health: Arc<Health>,
}

const POOL: usize = 4;

impl SolverLink {
    /// Starts the worker; a test build takes a fault to inject from the environment
    /// ([`Fault::from_env`]).
    /// `fdd`: the fault monitor's design, evaluated on every stepped traverse beside the
    /// controller (ARCHITECTURE.md: why on this worker).
    pub fn start(
        base: GradeControl,
        observer: ObserverRecipe,
        fdd: Option<Arc<FddDesign>>,
        grades: Vec<Option<GradeControl>>,
    ) -> Result<Self, WorkerError> {
        Self::start_with(base, observer, fdd, grades, Fault::from_env())
    }

    /// `base`: the line's model, tuning and schedule; `grades`: the product recipes' own, by
    /// recipe index (`None`: the recipe changes nothing of the controllers).
    pub fn start_with(
        base: GradeControl,
        observer: ObserverRecipe,
        fdd: Option<Arc<FddDesign>>,
        grades: Vec<Option<GradeControl>>,
        fault: Fault,
    ) -> Result<Self, WorkerError> {
        let (zones, lanes) = (base.model.zones, base.model.lanes);
        let generators = fdd.as_ref().map_or(0, |d| d.generators().len());
        let recipe = Recipe {
            base,
            grades,
            observer,
            fdd,
        };
        // Built here first, so a bad model or tuning fails the start, not the thread.
        let first = recipe.build()?;
        let (mut free_tx, free) = rtrb::RingBuffer::new(POOL);
        let (recycle, recycle_rx) = rtrb::RingBuffer::<Box<Job>>::new(POOL);
        let (jobs, jobs_rx) = rtrb::RingBuffer::<Box<Job>>::new(POOL);
        let (results_tx, results) = rtrb::RingBuffer::new(POOL);
        for _ in 0..POOL {
            let _ = free_tx.push(Job::new(zones, lanes, generators));
        }
        let ends = worker::Ends {
            free_tx,
            recycle_rx,
            jobs_rx,
            results_tx,
            current: None,
        };
        let health = Arc::new(Health::default());
        let h = health.clone();
        let handle = std::thread::Builder::new()
            .name("filmcd-controller".into())
            .spawn(move || worker::run(ends, first, recipe, &h, fault))
            .map_err(WorkerError::Spawn)?;
        Ok(Self {
            free,
            recycle,
            jobs,
            results,
            worker: handle.thread().clone(),
            handle,
            health,
        })
    }

    /// The worker's health, for whoever must know after the run (replay, lockstep).
    pub fn health(&self) -> Arc<Health> {
        self.health.clone()
    }

    /// The worker cannot serve now: between a panic and its restart, or its thread has ended
    /// (which only a bug in the supervision itself could do; it is not restarted from the
    /// cycle thread, where spawning would allocate).
    pub fn down(&self) -> bool {
        self.health.down() || self.handle.is_finished()
    }

    /// Panics caught in the worker since start.
    pub fn failures(&self) -> u64 {
        self.health.failures()
    }

    /// A free job to fill, if one is available (all in flight → none).
    pub fn take_free(&mut self) -> Option<Box<Job>> {
        self.free.pop().ok()
    }

    pub fn post(&mut self, job: Box<Job>) {
        if let Err(rtrb::PushError::Full(job)) = self.jobs.push(job) {
            let _ = self.recycle.push(job);
            return;
        }
        self.worker.unpark();
    }

    /// A finished job, if one is ready.
    pub fn poll(&mut self) -> Option<Box<Job>> {
        self.results.pop().ok()
    }

    /// Gives a job back to the pool.
    pub fn give_back(&mut self, job: Box<Job>) {
        let _ = self.recycle.push(job);
        self.worker.unpark();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn link(fault: Fault) -> SolverLink {
        link_with(fault, None)
    }

    fn link_with(fault: Fault, schedule: Option<Arc<ModelSchedule>>) -> SolverLink {
        link_grades(fault, schedule, Vec::new())
    }

    fn link_grades(
        fault: Fault,
        schedule: Option<Arc<ModelSchedule>>,
        grades: Vec<Option<GradeControl>>,
    ) -> SolverLink {
        let imc = ImcTuning {
            operating_mean_pct: 50.0,
            max_move_pct: Some(5.0),
            bending_limit_pct: None,
            filter_beta: 0.5,
            max_iter: 100,
            time_limit_ms: 1000.0,
        };
        let ind = IndustrialTuning {
            k: 0.5,
            beta: 0.7,
            gamma: 0.05,
            mu: 0.02,
        };
        let model = ControlModel::thesis_49(0.5, 2);
        let om = filmcd_core::model::ModalModel::realise(
            &model,
            filmcd_core::model::ModeSelection::Count(model.zones),
        )
        .unwrap()
        .observer_model();
        // K = 0: the observer is the IMC on the modal model (enough to build and switch).
        let observer = ObserverRecipe {
            gains: Arc::new(
                om.modes
                    .iter()
                    .map(|m| DMatrix::zeros(m.a.nrows(), 1))
                    .collect(),
            ),
            model: Arc::new(om),
            beta: 0.5,
        };
        let base = GradeControl {
            model,
            industrial: ind,
            imc,
            schedule,
        };
        SolverLink::start_with(base, observer, None, grades, fault).unwrap()
    }

    /// Posts one industrial step from 50 % everywhere and waits for its result.
    fn step(l: &mut SolverLink, seq: u64) -> Box<Job> {
        let mut job = l.take_free().expect("a free job");
        job.seq = seq;
        job.controller = ControllerKind::Industrial;
        job.reset = true;
        job.reset_only = false;
        job.applied_pct.fill(50.0);
        job.lane_valid.fill(true);
        job.lane_pct.fill(0.0);
        job.status = None;
        l.post(job);
        let t = Instant::now();
        loop {
            if let Some(j) = l.poll() {
                return j;
            }
            assert!(t.elapsed() < Duration::from_secs(10), "no result");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// One industrial step from 50 % on a tilted profile at `speed`, its targets.
    fn step_at(l: &mut SolverLink, speed: f64) -> Vec<f64> {
        step_with(l, speed, 0)
    }

    /// The same under product recipe `recipe` (index + 1).
    fn step_with(l: &mut SolverLink, speed: f64, recipe: u8) -> Vec<f64> {
        let mut job = l.take_free().expect("a free job");
        job.seq = 1;
        job.controller = ControllerKind::Industrial;
        job.reset = true;
        job.reset_only = false;
        job.applied_pct.fill(50.0);
        job.lane_valid.fill(true);
        let m = job.lane_pct.len();
        for (i, v) in job.lane_pct.iter_mut().enumerate() {
            *v = (i as f64 / m as f64 * 6.0).sin();
        }
        job.line_speed_m_min = speed;
        job.recipe = recipe;
        job.status = None;
        l.post(job);
        let t = Instant::now();
        loop {
            if let Some(j) = l.poll() {
                assert_eq!(j.status, Some(StepStatus::Updated));
                let out = j.out_pct.clone();
                l.give_back(j);
                return out;
            }
            assert!(t.elapsed() < Duration::from_secs(10), "no result");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    #[test]
    fn the_worker_steps_on_the_scheduled_model_at_the_jobs_line_speed() {
        let base = ControlModel::thesis_49(0.5, 2);
        let straight: Vec<f64> = (0..base.zones).map(|n| base.centre_lane(n)).collect();
        // At 120 m/min every zone acts 2 lanes further out from the middle.
        let middle = base.lanes as f64 / 2.0;
        let spread: Vec<f64> = straight
            .iter()
            .map(|c| (c + 2.0 * (c - middle).signum()).clamp(-0.5, base.lanes as f64 - 0.5))
            .collect();
        let point = |speed_m_min, zone_centres| filmcd_core::control::SchedulePoint {
            speed_m_min,
            delay: 2,
            zone_centres,
        };
        let schedule = ModelSchedule::new(
            vec![point(120.0, spread), point(150.0, straight)],
            base.zones,
            base.lanes,
            0.25,
        )
        .unwrap();
        let mut fixed = link(Fault::default());
        let mut scheduled = link_with(Fault::default(), Some(Arc::new(schedule)));
        let at_150 = step_at(&mut scheduled, 150.0);
        assert_eq!(
            at_150,
            step_at(&mut fixed, 150.0),
            "the schedule's 150 m/min is the base"
        );
        let t = Instant::now();
        let at_120 = step_at(&mut scheduled, 120.0);
        let switching = t.elapsed();
        let t = Instant::now();
        assert_eq!(step_at(&mut scheduled, 120.0), at_120);
        // Wall times for docs/operations.md, not asserted (a loaded machine moves them).
        println!(
            "49 zones: a step that switches the model {:.1} ms, one that does not {:.1} ms",
            switching.as_secs_f64() * 1e3,
            t.elapsed().as_secs_f64() * 1e3
        );
        let fixed_120 = step_at(&mut fixed, 120.0);
        assert_eq!(
            fixed_120, at_150,
            "without a schedule the speed changes nothing"
        );
        let moved = at_120
            .iter()
            .zip(&fixed_120)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            moved > 1e-3,
            "the scheduled step equals the fixed one ({moved})"
        );
        // No speed (no PLC): the model in force stays.
        assert_eq!(step_at(&mut scheduled, -1.0), at_120);
    }

    #[test]
    fn a_recipe_with_its_own_model_and_tuning_is_stepped_on_them_and_left_again() {
        let mut slower = ControlModel::thesis_49(0.5, 2);
        slower.delay = 4;
        let grade = |model: ControlModel, k: f64| GradeControl {
            model,
            industrial: IndustrialTuning {
                k,
                beta: 0.7,
                gamma: 0.05,
                mu: 0.02,
            },
            imc: ImcTuning {
                operating_mean_pct: 50.0,
                max_move_pct: Some(5.0),
                bending_limit_pct: None,
                filter_beta: 0.5,
                max_iter: 100,
                time_limit_ms: 1000.0,
            },
            schedule: None,
        };
        // Recipe 1 changes nothing; recipe 2 runs a gentler gain on its own model.
        let mut l = link_grades(
            Fault::default(),
            None,
            vec![None, Some(grade(slower, 0.25))],
        );
        let line = step_with(&mut l, 150.0, 0);
        assert_eq!(
            step_with(&mut l, 150.0, 1),
            line,
            "a recipe without settings"
        );
        let gentler = step_with(&mut l, 150.0, 2);
        let moved = |a: &[f64]| a.iter().map(|v| (v - 50.0).abs()).fold(0.0, f64::max);
        assert!(
            moved(&gentler) < moved(&line) && moved(&gentler) > 0.0,
            "recipe 2 moved {} %, the line's {} %",
            moved(&gentler),
            moved(&line)
        );
        // Back to the line's settings.
        assert_eq!(step_with(&mut l, 150.0, 0), line);
    }

    #[test]
    fn a_panicking_step_is_given_back_unfinished_and_the_worker_restarts_after_backoff() {
        let mut l = link(Fault {
            panic_at_step: Some(2),
        });
        let first = step(&mut l, 1);
        assert_eq!(first.status, Some(StepStatus::Updated));
        l.give_back(first);
        let failed = step(&mut l, 2);
        assert_eq!(failed.seq, 2);
        assert_eq!(failed.status, None, "given back unfinished");
        assert_eq!(l.failures(), 1);
        assert!(l.down(), "down until the backoff has passed");
        l.give_back(failed);
        let t = Instant::now();
        while l.down() {
            assert!(t.elapsed() < BACKOFF_MIN * 20, "never restarted");
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(t.elapsed() + Duration::from_millis(20) >= BACKOFF_MIN);
        let again = step(&mut l, 3);
        assert_eq!(
            again.status,
            Some(StepStatus::Updated),
            "the restarted worker steps"
        );
        assert_eq!(l.failures(), 1);
        assert!(!l.down());
        // Every job is back in the pool: none was lost with the panic.
        l.give_back(again);
        std::thread::sleep(Duration::from_millis(50));
        let mut free = Vec::new();
        while let Some(j) = l.take_free() {
            free.push(j);
        }
        assert_eq!(free.len(), POOL);
    }
}
