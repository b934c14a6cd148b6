//! The controller worker: the controllers' steps (the IMC's QP above all) run on a thread of
//! their own, not on the cycle thread. A QP can take longer than a cycle, and the solver may
//! allocate; the cycle thread only hands over and collects fixed, preallocated jobs through
//! lock-free rings. A job is due a fixed number of cycles after it was posted, so the cycle in
//! which its result takes effect does not depend on how fast the solver happened to be.

use std::thread::{JoinHandle, Thread};

use filmcd_core::control::{
    CdController, ControlInput, ControlModel, ControllerKind, Imc, ImcTuning, Industrial,
    IndustrialTuning, StepStatus, ZoneState,
};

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
    pub status: Option<StepStatus>,
}

impl Job {
    fn new(zones: usize, lanes: usize) -> Box<Self> {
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
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    #[error("industrial controller: {0}")]
    Industrial(String),
    #[error("IMC controller: {0}")]
    Imc(String),
    #[error("cannot start the controller thread: {0}")]
    Spawn(std::io::Error),
}

/// The cycle-side handle of the worker.
pub struct SolverLink {
    free: rtrb::Consumer<Box<Job>>,
    recycle: rtrb::Producer<Box<Job>>,
    jobs: rtrb::Producer<Box<Job>>,
    results: rtrb::Consumer<Box<Job>>,
    worker: Thread,
    _handle: JoinHandle<()>,
}

const POOL: usize = 4;

impl SolverLink {
    pub fn start(
        model: ControlModel,
        industrial: IndustrialTuning,
        imc: ImcTuning,
    ) -> Result<Self, WorkerError> {
        let (zones, lanes) = (model.zones, model.lanes);
        let mut ind = Industrial::new(model.clone(), industrial)
            .map_err(|e| WorkerError::Industrial(e.to_string()))?;
        let mut imcc = Imc::new(model, imc).map_err(|e| WorkerError::Imc(e.to_string()))?;
        let (mut free_tx, free) = rtrb::RingBuffer::new(POOL);
        let (recycle, mut recycle_rx) = rtrb::RingBuffer::<Box<Job>>::new(POOL);
        let (jobs, mut jobs_rx) = rtrb::RingBuffer::<Box<Job>>::new(POOL);
        let (mut results_tx, results) = rtrb::RingBuffer::new(POOL);
        for _ in 0..POOL {
            let _ = free_tx.push(Job::new(zones, lanes));
        }
        let handle = std::thread::Builder::new()
            .name("filmcd-controller".into())
            .spawn(move || {
                loop {
                    while let Ok(job) = recycle_rx.pop() {
                        let _ = free_tx.push(job);
                    }
                    match jobs_rx.pop() {
                        Ok(mut job) => {
                            let c: &mut dyn CdController = match job.controller {
                                ControllerKind::Industrial => &mut ind,
                                ControllerKind::Imc => &mut imcc,
                            };
                            if job.reset {
                                c.reset_to(&job.applied_pct);
                            }
                            job.status = if job.reset_only {
                                job.out_pct.copy_from_slice(&job.applied_pct);
                                Some(StepStatus::Updated)
                            } else {
                                let valid = &job.lane_valid;
                                let input = ControlInput {
                                    lane_profile_pct: &job.lane_pct,
                                    lane_valid: valid,
                                    applied_pct: &job.applied_pct,
                                    roles: &job.roles,
                                };
                                let mut out = std::mem::take(&mut job.out_pct);
                                let s = c.step(&input, &mut out);
                                job.out_pct = out;
                                Some(s)
                            };
                            if results_tx.push(job).is_err() {
                                // Cannot happen: the pool holds POOL jobs and each ring holds POOL.
                                tracing::error!("controller result ring full");
                            }
                        }
                        Err(_) => {
                            if jobs_rx.is_abandoned() {
                                return;
                            }
                            std::thread::park_timeout(std::time::Duration::from_millis(5));
                        }
                    }
                }
            })
            .map_err(WorkerError::Spawn)?;
        Ok(Self {
            free,
            recycle,
            jobs,
            results,
            worker: handle.thread().clone(),
            _handle: handle,
        })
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
