//! The controller worker is supervised: a panic in a controller step raises
//! `controller-failed`, the writer holds the last good setpoints, the worker restarts with
//! backoff and control resumes; a replay, which needs every result, ends with an error.
//! The panic is injected through the debug build's fault hook (`tasks::solver::Fault`).

mod common;

use std::process::Command as Proc;
use std::time::{Duration, Instant};

use common::*;
use filmcd::alarm;
use filmcd::ipc::Ipc;
use filmcd::shm::{Setpoints, WriterStatus, topic};
use filmcd::tasks::solver::Fault;

#[test]
fn controller_panic_raises_controller_failed_holds_the_writer_and_the_worker_restarts() {
    let hil = Hil::new("ctlpanic", 10.0, 100.0);
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime_env(&["run"], "runtime", &[(Fault::ENV, "3")]);
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let ssub = ipc.subscriber::<Setpoints>(topic::SETPOINTS).unwrap();
    let wsub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let (mut sp, mut ws) = (Box::<Setpoints>::default(), Box::<WriterStatus>::default());
    let failed = alarm::CONTROLLER_FAILED.bit;
    let at_failure = wait_for(Duration::from_secs(30), || {
        ssub.latest(&mut sp).unwrap();
        (sp.stamp.alarms & failed != 0).then_some((sp.steps, sp.target_pct))
    })
    .unwrap_or_else(|| {
        panic!(
            "controller-failed never raised: {}",
            hil.read("runtime.err")
        )
    });
    assert!(
        at_failure.0 >= 2,
        "good steps before the injected panic in the third"
    );
    assert_eq!(sp.held, 1);
    wait_for(Duration::from_secs(5), || {
        wsub.latest(&mut ws).unwrap();
        (ws.holding == 1 && ws.stamp.alarms & alarm::CONTROL_TASK_LOST.bit == 0).then_some(())
    })
    .expect("the writer holds while the controller has failed");
    // The worker restarts and steps again: the alarm clears, targets move on, the writer
    // takes them again.
    let resumed = wait_for(Duration::from_secs(30), || {
        ssub.latest(&mut sp).unwrap();
        if sp.stamp.alarms & failed != 0 {
            assert_eq!(sp.target_pct, at_failure.1, "targets held while failed");
            return None;
        }
        (sp.steps > at_failure.0).then_some(sp.steps)
    });
    assert!(
        resumed.is_some(),
        "no step after the restart: {}",
        hil.read("runtime.err")
    );
    wait_for(Duration::from_secs(5), || {
        wsub.latest(&mut ws).unwrap();
        (ws.holding == 0).then_some(())
    })
    .expect("the writer follows the controller again");
    let log = hil.read("runtime.log") + &hil.read("runtime.err");
    assert!(log.contains("controller worker panicked"), "{log}");
}

#[test]
fn replay_ends_with_an_error_when_the_controller_worker_fails() {
    let hil = Hil::new("ctlreplay", 10.0, 100.0);
    let _plant = hil.start_plant(&[]);
    let rec = hil.path("inputs.rec");
    let mut rt = hil.start_runtime(
        &[
            "run",
            "--max-cycles",
            "600",
            "--record",
            rec.to_str().unwrap(),
        ],
        "runtime",
    );
    let t = Instant::now();
    while rt.alive() && t.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(!rt.alive(), "recording run did not end");
    let replay = |env: Option<&str>| {
        let mut c = Proc::new(filmcd_bin());
        c.args(["replay", rec.to_str().unwrap(), "--dump"])
            .arg(hil.path("r.dump"))
            .arg("--config")
            .arg(&hil.runtime_cfg);
        if let Some(v) = env {
            c.env(Fault::ENV, v);
        }
        let t = Instant::now();
        let o = c.output().unwrap();
        (o, t.elapsed())
    };
    let (ok, _) = replay(None);
    assert!(
        ok.status.success(),
        "the recording replays without the fault: {}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let (o, took) = replay(Some("2"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "replay succeeded despite the failed worker"
    );
    assert!(err.contains("controller worker failed"), "{err}");
    // It ends at the failure, not after waiting out the lockstep/replay wait limit (30 s).
    assert!(took < Duration::from_secs(20), "took {took:?}");
}
