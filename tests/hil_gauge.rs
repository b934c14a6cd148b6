//! HIL tests of the gauge path: the plant's scanning gauge sends UDP frames to the runtime.

mod common;

use std::process::Command as Proc;
use std::time::{Duration, Instant};

use common::*;
use filmcd::alarm;
use filmcd::ipc::{Ipc, Sub};
use filmcd::shm::{GaugeBatch, LaneProfile, Setpoints, topic};
use filmcd_core::wire::gauge::{Direction, GaugeSample, MAX_FRAME_LEN, SampleFlags, encode_frame};

fn ctl_alarms(hil: &Hil) -> serde_json::Value {
    ctl(hil, "alarms")
}

fn ctl(hil: &Hil, cmd: &str) -> serde_json::Value {
    let out = Proc::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .args(["--json", cmd])
        .output()
        .unwrap();
    serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null)
}

/// Waits until the lane map has published `n` profiles; returns the latest.
fn profiles(hil: &Hil, sub: &Sub<LaneProfile>, lp: &mut LaneProfile, n: u64) {
    wait_for(Duration::from_secs(20), || {
        sub.latest(lp).unwrap();
        (lp.profiles >= n).then_some(())
    })
    .unwrap_or_else(|| panic!("{n} profiles not reached: {}", hil.read("runtime.err")));
}

/// One CRC-valid frame of `samples` on-sheet samples of traverse `traverse`.
fn frame(frame_seq: u32, traverse: u32, samples: u32) -> Vec<u8> {
    let s: Vec<GaugeSample> = (0..samples)
        .map(|i| GaugeSample {
            traverse,
            direction: Direction::Forward,
            seq: i,
            cd_mm: 500.0 + i as f32,
            timestamp_us: 1_000_000 + u64::from(i),
            value_um: 50.0,
            flags: SampleFlags::NONE,
        })
        .collect();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode_frame(frame_seq, &s, &mut buf).unwrap();
    buf[..n].to_vec()
}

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
    // Each batch counted before the next is sent, so the kernel's receive buffer never holds
    // more than four: on a loaded machine (the runtime descheduled for a few hundred ms) a
    // fixed pace overflowed it, and the kernel, not the runtime, dropped datagrams.
    let before = g.malformed_frames;
    for batch in 1..=50u64 {
        for j in junk {
            sock.send_to(j, to).unwrap();
        }
        let counted = wait_for(Duration::from_secs(5), || {
            gsub.latest(&mut g).unwrap();
            (g.malformed_frames >= before + 4 * batch).then_some(())
        });
        assert!(
            counted.is_some(),
            "batch {batch}: malformed frames counted {} of {}",
            g.malformed_frames - before,
            4 * batch
        );
    }
    let (frames_before, cycle_before) = (g.frames, g.stamp.cycle);
    assert!(
        g.stamp.alarms & alarm::GAUGE_MALFORMED_FRAMES.bit != 0,
        "200 malformed frames, more than 10 in each 2 s, raise gauge-malformed-frames"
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

#[test]
fn gauge_reboot_resynchronises_the_lane_map_and_raises_gauge_traverse_reset() {
    let mut hil = Hil::new("reboot", 10.0, 100.0);
    // The reboot is at 300 process seconds (3 s wall at 100×); a traverse takes about 0.1 s
    // wall, so ten resync traverses keep the lane map without a profile for about a second.
    set(&mut hil.rt, "gauge.traverse_resync_count", 10i64);
    set(&mut hil.rt, "gauge.no_traverse_timeout_s", 0.5);
    hil.write();
    let scenario = repo().join("runtime-config/scenarios/gauge-reboot.toml");
    let _plant = hil.start_plant(&["--scenario", scenario.to_str().unwrap()]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let lsub = ipc.subscriber::<LaneProfile>(topic::LANE_PROFILE).unwrap();
    let gsub = ipc.subscriber::<GaugeBatch>(topic::GAUGE_BATCH).unwrap();
    let (mut lp, mut g) = (Box::<LaneProfile>::default(), Box::<GaugeBatch>::default());
    profiles(&hil, &lsub, &mut lp, 5);
    let reset = alarm::GAUGE_TRAVERSE_RESET.bit;
    let no_new = alarm::NO_NEW_TRAVERSE.bit;
    assert_eq!(lp.stamp.alarms & (reset | no_new), 0, "before the reboot");
    let (mut seen_reset, mut seen_no_new) = (false, false);
    let mut before = 0;
    // Watch the reboot through: both alarms come, then a profile of the new sequence.
    let resumed = wait_for(Duration::from_secs(30), || {
        lsub.latest(&mut lp).unwrap();
        seen_reset |= lp.stamp.alarms & reset != 0;
        seen_no_new |= lp.stamp.alarms & no_new != 0;
        if !seen_reset {
            before = before.max(lp.traverse);
        }
        (seen_reset && lp.traverse < before && lp.valid == 1).then_some(lp.traverse)
    });
    assert!(seen_reset, "gauge-traverse-reset never raised");
    let resumed = resumed.unwrap_or_else(|| {
        panic!(
            "no profile of the new sequence (before: traverse {before}, now {}): {}",
            lp.traverse,
            hil.read("runtime.err")
        )
    });
    assert!(
        seen_no_new,
        "no-new-traverse never raised while resynchronising"
    );
    assert!(
        resumed >= 10,
        "adopted only after 10 traverses, got {resumed}"
    );
    // Both clear once profiles flow again, and stay listed for the operator.
    wait_for(Duration::from_secs(5), || {
        lsub.latest(&mut lp).unwrap();
        (lp.stamp.alarms & (reset | no_new) == 0).then_some(())
    })
    .expect("alarms cleared after the resync");
    gsub.latest(&mut g).unwrap();
    assert_eq!(
        g.frame_seq_restarts, 1,
        "the gauge's datagram counter restarted once"
    );
    // A loaded host can starve the runtime long enough for the kernel to drop datagrams, so a
    // few losses are real; a restart miscounted as a sequence gap would be about 2^32 frames.
    assert!(
        g.lost_frames < g.frames / 4,
        "a restart is not counted as lost: {} lost of {} frames",
        g.lost_frames,
        g.frames
    );
    let listed = wait_for(Duration::from_secs(10), || {
        let a = ctl_alarms(&hil).to_string();
        (a.contains("gauge-traverse-reset") && a.contains("no-new-traverse")).then_some(())
    });
    assert!(listed.is_some(), "alarm log: {}", ctl_alarms(&hil));
    let stats = ctl(&hil, "stats");
    assert_eq!(
        stats["gauge"]["frame_seq_restarts"], 1,
        "socket stats: {stats}"
    );
    assert!(
        stats["gauge"]["frames"].as_u64().unwrap_or(0) > 100,
        "{stats}"
    );
}

#[test]
fn one_frame_with_a_huge_traverse_id_is_dropped_and_the_lane_map_carries_on() {
    let hil = Hil::new("jump", 10.0, 100.0);
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let lsub = ipc.subscriber::<LaneProfile>(topic::LANE_PROFILE).unwrap();
    let mut lp = Box::<LaneProfile>::default();
    profiles(&hil, &lsub, &mut lp, 3);
    let to: std::net::SocketAddr = hil.rt["gauge"]["listen"].as_str().unwrap().parse().unwrap();
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.send_to(&frame(7, 4_000_000_000, 52), to).unwrap();
    let (n, t) = (lp.profiles, lp.traverse);
    profiles(&hil, &lsub, &mut lp, n + 5);
    assert!(
        lp.traverse > t && lp.traverse < t + 100,
        "the map follows the gauge, not the stray id: {} after {t}",
        lp.traverse
    );
    assert_eq!(lp.stamp.alarms & alarm::GAUGE_TRAVERSE_RESET.bit, 0);
}

#[test]
fn frames_from_another_sender_than_the_gauge_are_counted_and_dropped() {
    let hil = Hil::new("foreign", 10.0, 100.0);
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let gsub = ipc.subscriber::<GaugeBatch>(topic::GAUGE_BATCH).unwrap();
    let lsub = ipc.subscriber::<LaneProfile>(topic::LANE_PROFILE).unwrap();
    let (mut g, mut lp) = (Box::<GaugeBatch>::default(), Box::<LaneProfile>::default());
    profiles(&hil, &lsub, &mut lp, 2);
    let to: std::net::SocketAddr = hil.rt["gauge"]["listen"].as_str().unwrap().parse().unwrap();
    // Another address on loopback: not gauge.source (127.0.0.1).
    let sock = std::net::UdpSocket::bind("127.0.0.2:0").unwrap();
    for k in 0..20 {
        sock.send_to(&frame(k, 4_000_000_000, 52), to).unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    let counted = wait_for(Duration::from_secs(5), || {
        gsub.latest(&mut g).unwrap();
        (g.foreign_frames >= 20).then_some(())
    });
    assert!(
        counted.is_some(),
        "foreign frames counted: {}",
        g.foreign_frames
    );
    assert_eq!(g.foreign_frames, 20);
    assert_eq!(g.malformed_frames, 0, "dropped unread, not decoded");
    let n = lp.profiles;
    profiles(&hil, &lsub, &mut lp, n + 3);
    assert!(lp.traverse < 1000, "no foreign id reached the map");
}
