//! iceoryx2 lifecycle: what a SIGKILLed runtime leaves in shared memory is cleaned at the next
//! start, two lines on one host do not see each other's services, and our service type
//! (`LineService`, pooled process-local states) keeps the shared-memory layout of iceoryx2's
//! stock `ipc::Service`: a process using either talks to the other.

mod common;

use std::time::Duration;

use common::*;
use filmcd::ipc::Ipc;
use filmcd::shm::{Command, WriterStatus, service_name, topic};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

fn cycles_advance(ipc: &Ipc) -> Option<u64> {
    let sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = Box::<WriterStatus>::default();
    let first = wait_for(Duration::from_secs(20), || {
        (sub.latest(&mut ws).unwrap() > 0).then_some(ws.stamp.cycle)
    })?;
    wait_for(Duration::from_secs(5), || {
        sub.latest(&mut ws).unwrap();
        (ws.stamp.cycle > first + 20).then_some(ws.stamp.cycle)
    })
}

/// Nodes of `line_id` whose process died without removing them (iceoryx2's node list).
fn dead_nodes_of(line_id: &str) -> usize {
    let prefix = format!("filmcd-{line_id}-");
    let mut dead = 0;
    Node::<filmcd::ipc::LineService>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state
            && view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str().starts_with(&prefix))
        {
            dead += 1;
        }
        CallbackProgression::Continue
    })
    .unwrap();
    dead
}

#[test]
fn runtime_killed_with_sigkill_starts_again_and_runs() {
    let hil = Hil::new("life", 10.0, 20.0);
    let _plant = hil.start_plant(&[]);
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let mut rt = hil.start_runtime(&["run"], "runtime1");
    assert!(
        cycles_advance(&ipc).is_some(),
        "first runtime never ran: {}",
        hil.read("runtime1.err")
    );
    rt.kill9();
    let _rt2 = hil.start_runtime(&["run"], "runtime2");
    assert!(
        cycles_advance(&ipc).is_some(),
        "restarted runtime did not run: {}",
        hil.read("runtime2.err")
    );
    // The dead runtime's nodes are gone: the restart's dead-node cleanup (src/ipc/) removed
    // them, or another line's process starting meanwhile did (cleanup covers the whole host, so
    // the suite's concurrent tests may come first: the log line is not this test's to expect).
    assert_eq!(
        dead_nodes_of(&hil.line_id),
        0,
        "dead nodes of the killed runtime left behind: {}",
        hil.read("runtime2.err")
    );
}

#[test]
fn two_lines_on_one_host_do_not_collide() {
    let a = Hil::new("lineA", 10.0, 20.0);
    let b = Hil::new("lineB", 10.0, 20.0);
    let (_pa, _pb) = (a.start_plant(&[]), b.start_plant(&[]));
    let (_ra, _rb) = (
        a.start_runtime(&["run"], "runtime"),
        b.start_runtime(&["run"], "runtime"),
    );
    let ia = Ipc::open(&a.line_id, "test").unwrap();
    let ib = Ipc::open(&b.line_id, "test").unwrap();
    assert!(cycles_advance(&ia).is_some(), "{}", a.read("runtime.err"));
    assert!(cycles_advance(&ib).is_some(), "{}", b.read("runtime.err"));
    // A line that does not run has no publisher: nothing arrives on its services.
    let ic = Ipc::open(&unique("idle"), "test").unwrap();
    let sub = ic.subscriber::<WriterStatus>(topic::WRITER_STATUS).unwrap();
    let mut ws = Box::<WriterStatus>::default();
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(sub.latest(&mut ws).unwrap(), 0);
}

fn command(id: u64) -> Command {
    Command {
        id,
        kind: Command::HOLD,
        zone_first: 1,
        zone_last: 2,
        _pad: 0,
        value: id as f64 * 0.5,
    }
}

#[test]
fn line_service_and_stock_ipc_service_exchange_samples_both_ways() {
    let line = unique("interop");
    let ours = Ipc::open(&line, "test").unwrap();
    let stock = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let name = ServiceName::new(&service_name(&line, topic::COMMANDS)).unwrap();

    // Ours creates the service and publishes; the stock node opens it and receives.
    let our_pub = ours.publisher::<Command>(topic::COMMANDS).unwrap();
    let stock_service = stock
        .service_builder(&name)
        .publish_subscribe::<Command>()
        .open()
        .unwrap();
    let stock_sub = stock_service.subscriber_builder().create().unwrap();
    our_pub.publish(&command(7)).unwrap();
    let got = stock_sub.receive().unwrap().map(|s| *s);
    assert_eq!(got, Some(command(7)));

    // The stock node publishes; ours receives the same bytes.
    let our_sub = ours.subscriber::<Command>(topic::COMMANDS).unwrap();
    let stock_pub = stock_service.publisher_builder().create().unwrap();
    stock_pub
        .loan_uninit()
        .unwrap()
        .write_payload(command(8))
        .send()
        .unwrap();
    let mut c = command(0);
    assert!(our_sub.latest_one(&mut c).unwrap());
    assert_eq!(c, command(8));
}
