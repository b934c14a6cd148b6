//! HIL tests of the gauge path: the plant's scanning gauge sends UDP frames to the runtime.

mod common;

use std::time::{Duration, Instant};

use common::*;
use filmcd::alarm;
use filmcd::ipc::Ipc;
use filmcd::shm::{GaugeBatch, LaneProfile, Setpoints, topic};

#[test]
fn scan_gap_raises_gauge_stale_holds_the_controller_and_clears_when_samples_return() {
    let mut hil = Hil::new("gap", 10.0, 100.0);
    // The gap lasts 300 process seconds = 3 s of wall time at 100×: a 1 s timeout sees it.
    set(&mut hil.rt, "gauge.stale_timeout_s", 1.0);
    hil.write();
    let scenario = repo().join("runtime-config/scenarios/scan-gap.toml");
    let t0 = Instant::now();
    let _plant = hil.start_plant(&["--scenario", scenario.to_str().unwrap()]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let gsub = ipc.subscriber::<GaugeBatch>(topic::GAUGE_BATCH).unwrap();
    let lsub = ipc.subscriber::<LaneProfile>(topic::LANE_PROFILE).unwrap();
    let ssub = ipc.subscriber::<Setpoints>(topic::SETPOINTS).unwrap();
    let (mut g, mut lp, mut sp) = (
        Box::<GaugeBatch>::default(),
        Box::<LaneProfile>::default(),
        Box::<Setpoints>::default(),
    );
    // Samples flow, then the gap (1500–1800 s process = 15–18 s wall at 100×).
    wait_for(Duration::from_secs(20), || {
        gsub.latest(&mut g).unwrap();
        (g.frames > 10 && g.stamp.alarms & alarm::GAUGE_STALE.bit == 0).then_some(())
    })
    .expect("no gauge frames");
    let raised = wait_for(Duration::from_secs(30), || {
        gsub.latest(&mut g).unwrap();
        (g.stamp.alarms & alarm::GAUGE_STALE.bit != 0).then(|| t0.elapsed())
    })
    .expect("gauge-stale never raised");
    assert!(
        raised > Duration::from_secs(15),
        "stale before the gap: {raised:?}"
    );
    // While stale, no new profile and no controller step.
    lsub.latest(&mut lp).unwrap();
    ssub.latest(&mut sp).unwrap();
    let (profiles, steps) = (lp.profiles, sp.steps);
    std::thread::sleep(Duration::from_millis(300));
    lsub.latest(&mut lp).unwrap();
    ssub.latest(&mut sp).unwrap();
    assert_eq!(lp.profiles, profiles, "profiles during the gap");
    assert_eq!(sp.steps, steps, "controller stepped during the gap");
    assert!(
        lp.stamp.alarms & alarm::GAUGE_STALE.bit != 0,
        "lane-map forwards the alarm"
    );
    let cleared = wait_for(Duration::from_secs(30), || {
        gsub.latest(&mut g).unwrap();
        (g.stamp.alarms & alarm::GAUGE_STALE.bit == 0).then(|| t0.elapsed())
    })
    .expect("gauge-stale never cleared");
    assert!(
        cleared > Duration::from_secs(18),
        "cleared before the gap ended: {cleared:?}"
    );
}

#[test]
fn malformed_datagrams_are_counted_and_dropped_without_disturbing_the_cycle() {
    let mut hil = Hil::new("garbage", 10.0, 50.0);
    set(&mut hil.rt, "gauge.malformed_alarm_count", 10i64);
    set(&mut hil.rt, "gauge.malformed_alarm_window_s", 2.0);
    hil.write();
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let gsub = ipc.subscriber::<GaugeBatch>(topic::GAUGE_BATCH).unwrap();
    let mut g = Box::<GaugeBatch>::default();
    wait_for(Duration::from_secs(20), || {
        gsub.latest(&mut g).unwrap();
        (g.frames > 10).then_some(())
    })
    .expect("no gauge frames");
    let to: std::net::SocketAddr = hil.rt["gauge"]["listen"].as_str().unwrap().parse().unwrap();
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let junk: [&[u8]; 4] = [b"", b"FCDG", &[0xff; 1500], b"FCDG\x01\x00\xff\xff garbage"];
    // Paced, so the socket's receive buffer is not what drops them.
    for _ in 0..50 {
        for j in junk {
            sock.send_to(j, to).unwrap();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let (frames_before, cycle_before) = (g.frames, g.stamp.cycle);
    let counted = wait_for(Duration::from_secs(5), || {
        gsub.latest(&mut g).unwrap();
        (g.malformed_frames >= 200).then_some(g.malformed_frames)
    });
    assert!(
        counted.is_some(),
        "malformed frames counted: {}",
        g.malformed_frames
    );
    assert!(
        g.stamp.alarms & alarm::GAUGE_MALFORMED_FRAMES.bit != 0,
        "200 malformed frames within 2 s raise gauge-malformed-frames"
    );
    std::thread::sleep(Duration::from_millis(500));
    gsub.latest(&mut g).unwrap();
    assert!(g.frames > frames_before, "good frames still accepted");
    assert!(g.stamp.cycle > cycle_before + 20, "cycles still advance");
    // Two quiet windows at most, plus slack for a loaded machine.
    wait_for(Duration::from_secs(15), || {
        gsub.latest(&mut g).unwrap();
        (g.stamp.alarms & alarm::GAUGE_MALFORMED_FRAMES.bit == 0).then_some(())
    })
    .expect("gauge-malformed-frames cleared after quiet windows");
}
