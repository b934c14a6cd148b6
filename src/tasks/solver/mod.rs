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
    ControlModel, ControllerKind, ImcTuning, IndustrialTuning, Observer, ObserverModel, StepStatus,
    ZoneState,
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
        model: ControlModel,
        industrial: IndustrialTuning,
        imc: ImcTuning,
        observer: ObserverRecipe,
        fdd: Option<Arc<FddDesign>>,
    ) -> Result<Self, WorkerError> {
        Self::start_with(model, industrial, imc, observer, fdd, Fault::from_env())
    }

    pub fn start_with(
        model: ControlModel,
        industrial: IndustrialTuning,
        imc: ImcTuning,
        observer: ObserverRecipe,
        fdd: Option<Arc<FddDesign>>,
        fault: Fault,
    ) -> Result<Self, WorkerError> {
        let (zones, lanes) = (model.zones, model.lanes);
        let generators = fdd.as_ref().map_or(0, |d| d.generators().len());
        let recipe = Recipe {
            model,
            industrial,
            imc,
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
        SolverLink::start_with(model, ind, imc, observer, None, fault).unwrap()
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
