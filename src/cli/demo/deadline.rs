//! Whether the controller's step meets its deadline at the requested time scale, checked before
//! the demo starts anything: the demo shortens `control.solve_deadline_ms` to a quarter of a
//! traverse of wall time (`mod.rs`), so a high `--time-scale` leaves the step less time than
//! it takes, and every late step is held and raised as `solver-failure` in a run with no fault.
//!
//! The check is measured, not assumed: the run's own controllers (the config the runtime will
//! load, the controllers the run will use) on the controller worker the runtime runs them on,
//! a few steps on a CD profile of the plant's kind, wall time from posting to taking each
//! result (the worker's hand-off included). The worst step times [`STEP_MARGIN`] (the host's
//! load varies over a run) must fit the deadline, and so must one cycle (a result is taken at a
//! cycle boundary, so a deadline under one cycle is in effect a cycle longer than a quarter
//! traverse).
//!
//! The gauge is the other limit: sped up, its samples arrive `--time-scale` times faster, and the
//! ingest task takes at most one batch ([`MAX_GAUGE_SAMPLES`], less a frame) per cycle; what a
//! cycle does not take waits in the gauge socket's (default) receive buffer. Past the batch's
//! rate the backlog only grows, the socket overflows and the lost datagrams leave traverses
//! without enough lanes: `profile-invalid`. So one cycle's samples must fit a batch
//! [`GAUGE_MARGIN`] times over (cycles a loaded host skips leave theirs to the next).

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use filmcd::config::RuntimeConfig;
use filmcd::shm::MAX_GAUGE_SAMPLES;
use filmcd::tasks::solver::{GradeControl, Job, SolverLink};
use filmcd_core::control::{ControllerKind, StepStatus, ZoneState};
use filmcd_core::wire::gauge::MAX_SAMPLES_PER_FRAME;
use serde::Serialize;

/// The worst measured step times this must fit the deadline: a loaded host (the suite beside
/// other builds, load up to 10 on 2 cores) has been seen to stretch a step's wall time about
/// threefold against the same step measured at start.
pub const STEP_MARGIN: f64 = 4.0;
/// One cycle's gauge samples at the time scale must fit the ingest's batch this many times over:
/// the headroom that drains a backlog left by cycles a loaded host starts late or skips before
/// the socket's default buffer (about 90 datagrams) overflows. On the 2-core test host at load
/// 4–6 frames were lost from 135× up (9 of 12 510; 33 and a `profile-invalid` at 150×) and none
/// at 120×: 1.9 caps the shipped gauge (2 samples a 10 ms cycle at 1×) at 121×.
pub const GAUGE_MARGIN: f64 = 1.9;
/// Steps timed per controller, after [`WARM_UP_STEPS`] not timed (the first solves build the
/// solver's workspace).
const TIMED_STEPS: usize = 8;
const WARM_UP_STEPS: usize = 2;
/// A step that takes longer than this is not waited for: the check has its answer.
const STEP_WAIT_LIMIT: Duration = Duration::from_secs(30);

/// What the check measured and decided (in the summary as `controller_step`).
#[derive(Debug, Clone, Serialize)]
pub struct StepCheck {
    /// The slowest timed step over the run's controllers, wall ms.
    pub worst_step_ms: f64,
    /// What a step must be given: `STEP_MARGIN` × the worst step, at least one cycle, ms.
    pub required_ms: f64,
    /// The deadline at the requested scale, ms.
    pub deadline_ms: f64,
    /// The largest `--time-scale` whose deadline still gives a step `required_ms` and whose
    /// gauge samples fit a cycle's batch (`None`: not even the configured deadline does).
    pub largest_scale: Option<f64>,
    /// The gauge's side of it.
    pub gauge: GaugeRate,
}

/// The gauge's samples per cycle at a time scale against one cycle's batch.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct GaugeRate {
    /// Samples the gauge sends per cycle at the requested scale.
    pub samples_per_cycle: f64,
    /// Samples one cycle takes at most (a batch less a frame: the ingest stops while a full
    /// frame might not fit).
    pub batch_samples: usize,
    /// The largest `--time-scale` at which a cycle's samples fit the batch `GAUGE_MARGIN` times.
    pub largest_scale: f64,
}

/// The gauge's rate at `scale`: `sample_rate_hz` process samples per process second, cycles of
/// `period_ms` of wall time.
pub fn gauge_rate(sample_rate_hz: f64, period_ms: f64, scale: f64) -> GaugeRate {
    let batch_samples = MAX_GAUGE_SAMPLES - MAX_SAMPLES_PER_FRAME;
    let per_cycle_at_1 = sample_rate_hz * period_ms / 1e3;
    GaugeRate {
        samples_per_cycle: per_cycle_at_1 * scale,
        batch_samples,
        largest_scale: batch_samples as f64 / (GAUGE_MARGIN * per_cycle_at_1),
    }
}

/// The deadline at a time scale: the configured one, at most a quarter of a traverse of wall
/// time (a step not done by then would make the loop skip traverses its model counts).
pub fn deadline_ms(configured_ms: f64, traverse_s: f64, scale: f64) -> f64 {
    configured_ms.min(traverse_s / scale * 1e3 / 4.0)
}

/// Decides the check on a measured worst step and the gauge's rate; refuses with the scale, the
/// step time or the gauge's samples, the deadline or the batch, and the largest scale that fits.
pub fn decide(
    worst_step_ms: f64,
    period_ms: f64,
    configured_ms: f64,
    traverse_s: f64,
    scale: f64,
    gauge: GaugeRate,
) -> anyhow::Result<StepCheck> {
    let required_ms = (STEP_MARGIN * worst_step_ms).max(period_ms);
    let deadline = deadline_ms(configured_ms, traverse_s, scale);
    // deadline_ms(s) >= required ⇔ configured >= required and s <= traverse/(4·required).
    let largest_scale = (configured_ms >= required_ms)
        .then(|| (traverse_s * 1e3 / (4.0 * required_ms)).min(gauge.largest_scale));
    let check = StepCheck {
        worst_step_ms,
        required_ms,
        deadline_ms: deadline,
        largest_scale,
        gauge,
    };
    if deadline < required_ms {
        let fits = match largest_scale {
            Some(s) => format!("the largest time scale that fits is {s:.1}"),
            None => format!(
                "no time scale fits: control.solve_deadline_ms ({configured_ms} ms) is shorter"
            ),
        };
        bail!(
            "--time-scale {scale}: the controller's step cannot meet its deadline — measured \
             {worst_step_ms:.2} ms at worst, {required_ms:.1} ms needed ({STEP_MARGIN}× the step, at \
             least one {period_ms} ms cycle), but a quarter traverse ({traverse_s:.1} s of line \
             time) leaves a deadline of {deadline:.2} ms; {fits}"
        );
    }
    if scale > gauge.largest_scale {
        let fits = largest_scale.unwrap_or(gauge.largest_scale);
        bail!(
            "--time-scale {scale}: the gauge's samples cannot all be taken — {:.0} per {period_ms} \
             ms cycle at this scale, and a cycle takes at most {} ({GAUGE_MARGIN}× the samples \
             needed: late cycles leave theirs to the next, and datagrams the socket cannot hold \
             are lost, leaving traverses invalid); the largest time scale that fits is {fits:.1}",
            gauge.samples_per_cycle,
            gauge.batch_samples
        );
    }
    Ok(check)
}

/// Times the run's controllers on the runtime's config: the worst step over `kinds`, wall ms.
pub fn measure(cfg: &RuntimeConfig, kinds: &[ControllerKind]) -> anyhow::Result<f64> {
    let c = &cfg.control;
    let observer = filmcd::runtime::observer::recipe(c).map_err(|e| anyhow::anyhow!("{e}"))?;
    // Timed on the configured model: a scheduled or a recipe's one has the same size.
    let base = GradeControl {
        model: c.model.clone(),
        industrial: c.industrial,
        imc: c.imc,
        schedule: None,
    };
    let mut link = SolverLink::start(base, observer, cfg.fdd.design.clone(), Vec::new())
        .context("starting the controller worker to time its step")?;
    let mut worst = 0.0f64;
    let mut seq = 0;
    for &kind in kinds {
        for i in 0..WARM_UP_STEPS + TIMED_STEPS {
            seq += 1;
            let ms = step(&mut link, cfg, kind, seq, i)?;
            if i >= WARM_UP_STEPS {
                worst = worst.max(ms);
            }
        }
    }
    Ok(worst)
}

/// One step of `kind` (the first a reset from 50 %), its wall time in ms.
fn step(
    link: &mut SolverLink,
    cfg: &RuntimeConfig,
    kind: ControllerKind,
    seq: u64,
    i: usize,
) -> anyhow::Result<f64> {
    let mut job = link
        .take_free()
        .context("no free controller job while timing")?;
    fill(&mut job, cfg, kind, seq, i);
    let t = Instant::now();
    link.post(job);
    loop {
        if let Some(job) = link.poll() {
            let ms = t.elapsed().as_secs_f64() * 1e3;
            let status = job.status;
            link.give_back(job);
            return match status {
                Some(StepStatus::Updated) | Some(StepStatus::Held(_)) => Ok(ms),
                None => bail!(
                    "the {} controller failed while timing its step",
                    kind.name()
                ),
            };
        }
        if t.elapsed() > STEP_WAIT_LIMIT {
            bail!(
                "the {} controller took more than {} s for one step",
                kind.name(),
                STEP_WAIT_LIMIT.as_secs()
            );
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

/// A CD profile of the plant's kind (a few smooth modes, 2σ ≈ 2 %, thicker edges), shifted each
/// step so the QP meets a new problem; every zone in auto but the configured edges and
/// disabled zones.
fn fill(job: &mut Job, cfg: &RuntimeConfig, kind: ControllerKind, seq: u64, i: usize) {
    let (m, n) = (cfg.lanes, cfg.zones);
    job.seq = seq;
    job.controller = kind;
    job.reset = i == 0;
    job.reset_only = false;
    job.status = None;
    job.profiles = seq;
    let phase = i as f64 * 0.7;
    for (l, v) in job.lane_pct.iter_mut().enumerate() {
        let x = l as f64 / (m.max(2) - 1) as f64;
        let edge = (-(x.min(1.0 - x)) * 40.0).exp() * 1.5;
        *v = (1..=4)
            .map(|k| (std::f64::consts::PI * k as f64 * x + phase * k as f64).cos() / k as f64)
            .sum::<f64>()
            * 0.9
            + edge;
    }
    job.lane_valid.fill(true);
    job.applied_pct.fill(50.0);
    let edge = cfg.control.edge_zones;
    for (z, r) in job.roles.iter_mut().enumerate().take(n) {
        *r = if z < edge || z + edge >= n {
            ZoneState::Edge
        } else if cfg.control.disabled_zones.contains(&z) {
            ZoneState::Disabled
        } else {
            ZoneState::Auto
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped 49-zone demo line: a 21.4 s traverse, 500 ms configured, 10 ms cycles.
    const TRAVERSE_S: f64 = 21.4;

    /// A gauge that limits no scale here.
    fn slow_gauge() -> GaugeRate {
        gauge_rate(1e-3, 10.0, 1.0)
    }

    #[test]
    fn a_step_that_fits_a_quarter_traverse_is_accepted_and_the_largest_scale_is_exact() {
        // 2 ms steps: 8 ms needed, less than a cycle, so one cycle (10 ms) is what counts.
        let c = decide(2.0, 10.0, 500.0, TRAVERSE_S, 30.0, slow_gauge()).unwrap();
        assert_eq!(c.required_ms, 10.0);
        assert!((c.deadline_ms - 21_400.0 / 30.0 / 4.0).abs() < 1e-9);
        let largest = c.largest_scale.unwrap();
        assert!((largest - 535.0).abs() < 1e-9, "{largest}");
        // At the largest scale it fits, just above it it does not.
        assert!(decide(2.0, 10.0, 500.0, TRAVERSE_S, largest * 0.999, slow_gauge()).is_ok());
        assert!(decide(2.0, 10.0, 500.0, TRAVERSE_S, largest * 1.001, slow_gauge()).is_err());
    }

    #[test]
    fn a_scale_whose_deadline_is_shorter_than_the_step_is_refused_naming_every_figure() {
        let e = decide(3.0, 10.0, 500.0, TRAVERSE_S, 1000.0, slow_gauge())
            .unwrap_err()
            .to_string();
        for part in [
            "--time-scale 1000",
            "3.00 ms",
            "12.0 ms needed",
            "deadline of 5.35 ms",
            "largest time scale that fits is 445.8",
        ] {
            assert!(e.contains(part), "{part:?} missing from: {e}");
        }
    }

    #[test]
    fn a_step_longer_than_the_configured_deadline_fits_no_scale() {
        let e = decide(200.0, 10.0, 500.0, TRAVERSE_S, 1.0, slow_gauge())
            .unwrap_err()
            .to_string();
        assert!(e.contains("no time scale fits"), "{e}");
        assert!(decide(100.0, 10.0, 500.0, TRAVERSE_S, 1.0, slow_gauge()).is_ok());
    }

    #[test]
    fn a_scale_whose_gauge_samples_overflow_a_cycles_batch_is_refused_and_caps_the_largest() {
        // The shipped gauge: 200 samples per process second, 10 ms cycles: 2 a cycle at 1×.
        let g = gauge_rate(200.0, 10.0, 200.0);
        assert_eq!(g.batch_samples, MAX_GAUGE_SAMPLES - MAX_SAMPLES_PER_FRAME);
        assert!((g.samples_per_cycle - 400.0).abs() < 1e-9);
        let cap = g.batch_samples as f64 / (GAUGE_MARGIN * 2.0);
        assert!((g.largest_scale - cap).abs() < 1e-9, "{}", g.largest_scale);
        // A 2 ms step fits up to 535× by its deadline: the gauge's cap is what is named.
        let e = decide(2.0, 10.0, 500.0, TRAVERSE_S, 200.0, g)
            .unwrap_err()
            .to_string();
        for part in [
            "--time-scale 200",
            "gauge's samples cannot all be taken",
            "400 per 10 ms cycle",
            &format!("at most {}", g.batch_samples),
            &format!("largest time scale that fits is {cap:.1}"),
        ] {
            assert!(e.contains(part), "{part:?} missing from: {e}");
        }
        let ok = decide(
            2.0,
            10.0,
            500.0,
            TRAVERSE_S,
            cap * 0.999,
            gauge_rate(200.0, 10.0, cap * 0.999),
        )
        .unwrap();
        assert_eq!(ok.largest_scale, Some(cap));
        // A step's limit below the gauge's is the one named.
        let step_bound = decide(20.0, 10.0, 500.0, TRAVERSE_S, 30.0, g).unwrap();
        assert!(step_bound.largest_scale.unwrap() < cap);
    }
}
