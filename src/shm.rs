//! Shared-memory payloads: the one place where the line tasks' messages are laid out in bytes.
//!
//! Every payload is `#[repr(C)]`, fixed-size, `Copy`, and starts with a [`Stamp`] carrying the
//! cycle that produced it. The iceoryx2 type name carries [`SHM_VERSION`], so a runtime and a
//! task process built with different layouts refuse to connect rather than misread each other.
//! Payloads marked [`ZeroValid`] may be loaned as a zeroed chunk and written in place
//! (`ipc::Pub::loan`).
//! Service names are `filmcd/<line id>/v<SHM_VERSION>/<topic>`, so two lines on a host never meet.

use filmcd_core::zone::ZoneMode;
use iceoryx2::prelude::ZeroCopySend;

/// Bump whenever any payload below changes layout or meaning.
pub const SHM_VERSION: u32 = 12;

/// Largest configured lane count (the 1500-lane real-life case fits).
pub const MAX_LANES: usize = 1536;
/// Largest configured zone count.
pub const MAX_ZONES: usize = 320;
/// Gauge samples one ingest cycle can hand on; more wait in the socket for the next cycle.
pub const MAX_GAUGE_SAMPLES: usize = 512;

/// Header of every payload.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct Stamp {
    /// Cycle number of the producing scheduler.
    pub cycle: u64,
    /// Alarm bits raised by the producing task (see [`crate::alarm`]).
    pub alarms: u64,
    /// Publishes of this topic by its producer that failed since it started: a lost sample is
    /// otherwise invisible (the next one that gets through carries the count).
    pub publish_errors: u64,
}

/// One gauge sample as the lane-map task sees it.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct ShmGaugeSample {
    pub t_us: u64,
    pub traverse: u32,
    pub seq: u32,
    pub cd_mm: f32,
    pub value_um: f32,
    pub flags: u16,
    /// 0 = forward (increasing CD position), 1 = reverse.
    pub direction: u8,
    pub _pad: [u8; 5],
}

/// gauge-ingest → lane-map: the samples decoded in one cycle.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("filmcd.GaugeBatch.v2")]
pub struct GaugeBatch {
    pub stamp: Stamp,
    pub count: u32,
    pub _pad: u32,
    /// Frames refused by the decoder since start.
    pub malformed_frames: u64,
    /// Frames accepted since start.
    pub frames: u64,
    /// Cycle of the last accepted sample (for the stale-gauge alarm downstream).
    pub last_sample_cycle: u64,
    /// Datagrams lost on the way, from gaps in the gauge's `frame_seq` since start.
    pub lost_frames: u64,
    /// Frames that came after a later one (reordered) or twice; still used.
    pub late_frames: u64,
    /// Times the gauge's `frame_seq` restarted or jumped (a gauge reboot), not counted as lost.
    pub frame_seq_restarts: u64,
    /// Datagrams from a sender other than `gauge.source`, dropped unread.
    pub foreign_frames: u64,
    pub samples: [ShmGaugeSample; MAX_GAUGE_SAMPLES],
}

/// Per-traverse profile statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct ShmProfileStats {
    pub mean_um: f64,
    pub raw_2sigma_pct: f64,
    pub filtered_2sigma_pct: f64,
    pub range_pct: f64,
    /// Rolling TAPPI-style partition over the last block of traverses, 2σ in % (0 until full).
    pub block_traverses: u64,
    pub total_2sigma_pct: f64,
    pub md_2sigma_pct: f64,
    pub cd_2sigma_pct: f64,
    pub residual_2sigma_pct: f64,
}

/// lane-map → control: the latest mapped profile (re-sent every cycle; `traverse` tells new ones).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("filmcd.LaneProfile.v2")]
pub struct LaneProfile {
    pub stamp: Stamp,
    /// Id of the traverse this profile comes from; 0 before the first.
    pub traverse: u64,
    /// Number of profiles completed since start (a new one arrived when this increases).
    pub profiles: u64,
    /// UTC (ns since the Unix epoch) of the cycle that completed the traverse; 0 before the first.
    pub completed_utc_ns: u64,
    pub lanes: u32,
    pub zones: u32,
    /// 1 when the traverse may be used for control.
    pub valid: u8,
    pub direction: u8,
    pub _pad: [u8; 6],
    pub left_edge_mm: f64,
    pub right_edge_mm: f64,
    pub stats: ShmProfileStats,
    /// Lane profile in % deviation from the mean (thesis Eq. 4.3), filtered.
    pub lane_pct: [f64; MAX_LANES],
    pub lane_valid: [u8; MAX_LANES],
    /// Zone profile: lanes mapped to actuator zones, % deviation.
    pub zone_pct: [f64; MAX_ZONES],
}

/// control → bolt-writer: the target setpoints. Published every cycle the control task runs,
/// so the writer can tell a live control task from a lost one.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("filmcd.Setpoints.v3")]
pub struct Setpoints {
    pub stamp: Stamp,
    /// Count of controller steps taken (increases once per used traverse).
    pub steps: u64,
    pub zones: u32,
    /// `ControllerKind` code: 0 = industrial, 1 = IMC, 2 = observer-based IMC.
    pub controller: u8,
    /// 1 when the last step was held (solver failure, invalid profile).
    pub held: u8,
    /// 1 once the controller has taken its start values from the writer (bumpless start).
    pub initialised: u8,
    /// 1 while the last step's setpoints picket (`fdd::picketing`): the zones below say where.
    pub picketing: u8,
    /// The longest picketing run, 0-based zones inclusive (0, 0 without one).
    pub picket_first_zone: u16,
    pub picket_last_zone: u16,
    pub _pad: [u8; 4],
    /// Its largest |second difference|, % (0 without one).
    pub picket_amplitude_pct: f64,
    /// The zone map's estimated shift against the bolts' true responses (`fdd::alignment`),
    /// lanes, positive to the right, and its standard error; NaN before an estimate.
    pub map_shift_lanes: f64,
    pub map_shift_std_error_lanes: f64,
    /// CD 2σ (%) the controller's model predicts at steady state for `target_pct` (over the
    /// lanes of `ShmProfileStats::filtered_2sigma_pct`): the model's prediction, not a
    /// measurement. NaN when not known (before the first step, a held step, a controller
    /// without a prediction).
    pub predicted_2sigma_pct: f64,
    pub target_pct: [f64; MAX_ZONES],
}

/// The operator's zone modes in `WriterStatus::mode` (codes of [`ZoneMode`]).
pub const ZONE_AUTO: u8 = ZoneMode::Auto.code();
pub const ZONE_MANUAL: u8 = ZoneMode::Manual.code();

/// bolt-writer → everyone: what was sent, what the heaters report, zone modes and availability.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("filmcd.WriterStatus.v5")]
pub struct WriterStatus {
    pub stamp: Stamp,
    pub frames_sent: u64,
    pub frames_received: u64,
    pub malformed_frames: u64,
    pub reconnects: u64,
    /// SocketCAN error frames received, and the times the controller went bus-off.
    pub error_frames: u64,
    pub bus_offs: u64,
    /// Last operator command applied (its id), and the cycle it took effect.
    pub last_command_id: u64,
    pub last_command_cycle: u64,
    /// 0 = applied, otherwise [`Command`] refusal code (see `Command::REFUSED_*`).
    pub last_command_status: u32,
    pub zones: u32,
    /// 1 while all setpoints are frozen (operator hold, safe state, lost control task).
    pub holding: u8,
    /// 1 once the writer has taken its start values from the heaters' status frames.
    pub started: u8,
    /// The local CAN controller's state (`ControllerState::code`: 1 error-active, 2 warning,
    /// 3 error-passive, 4 bus-off; 0 not yet published).
    pub bus_state: u8,
    /// 1 with `[line_signals]` configured; 0: no line signals, the fields below are 0.
    pub line_signals: u8,
    /// The line's state (`LineState::code`; docs/operations.md).
    pub line_state: u8,
    /// The PLC's state bits as last received (`wire::line_plc`: running, sheet break, on sheet).
    pub line_bits: u8,
    /// Valid traverses counted toward closing the loop (in `starting`).
    pub line_engage_count: u8,
    /// The recipe in force: its index in the line's recipes + 1; 0 = none loaded.
    pub recipe: u8,
    /// The PLC's line speed, m/min, and draw; −1 where it has none or nothing was heard.
    pub line_speed_m_min: f64,
    pub line_draw: f64,
    /// The line speed a grade change waits for before the loop closes, m/min; −1 outside one.
    pub line_grade_speed_m_min: f64,
    /// Cycles since the last fresh status message; `u64::MAX` before the first.
    pub line_signal_age_cycles: u64,
    /// Line-state transitions since the writer started.
    pub line_transitions: u64,
    /// The PLC's status messages taken, and those refused (bad length, undefined bits).
    pub line_frames: u64,
    pub line_malformed: u64,
    /// The operating setpoint limits in force (the recipe's, else the hard limits), %.
    pub limit_min_pct: f64,
    pub limit_max_pct: f64,
    pub sent_pct: [f64; MAX_ZONES],
    pub applied_pct: [f64; MAX_ZONES],
    /// What the operator asked (codes of `ZoneMode`), kept while a stronger fact holds.
    pub mode: [u8; MAX_ZONES],
    pub manual_pct: [f64; MAX_ZONES],
    pub available: [u8; MAX_ZONES],
    /// Each zone's `ZoneState` code, derived by the writer: the one answer controllers, the
    /// socket and every view use. 0 (not yet published) is no state: treat the zone as held.
    pub state: [u8; MAX_ZONES],
    /// Per zone, the CiA 301 error code of the emergency its heater node reported and has not
    /// reset (0: none); the zone is unavailable while it stands (`heater-emcy`).
    pub emcy_code: [u16; MAX_ZONES],
    /// Per zone, the node's error register (object 0x1001) with that emergency.
    pub emcy_register: [u8; MAX_ZONES],
    /// Per zone, the heater's output as last reported, %; −1 before its first status.
    pub output_pct: [f64; MAX_ZONES],
    /// Per zone, the fault bits of the heater's last status (`wire::diebolt::FaultBits`).
    pub status_faults: [u8; MAX_ZONES],
    /// Per zone, the device diagnostics' standing conditions (`fdd::device::READBACK`,
    /// `SATURATED`): `actuator-readback` and `actuator-saturated`.
    pub device: [u8; MAX_ZONES],
}

/// Operator commands, applied at the start of the cycle that receives them.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("filmcd.Command.v1")]
pub struct Command {
    /// Id chosen by the sender, echoed in [`WriterStatus::last_command_id`].
    pub id: u64,
    pub kind: u32,
    /// First and last zone (0-based, inclusive) for zone commands.
    pub zone_first: u32,
    pub zone_last: u32,
    pub _pad: u32,
    /// Setpoint for `SET_MANUAL_SETPOINT`, controller for `SET_CONTROLLER`, recipe index for
    /// `LOAD_RECIPE`.
    pub value: f64,
}

impl Command {
    pub const SET_MANUAL: u32 = 1;
    pub const SET_AUTO: u32 = 2;
    pub const SET_MANUAL_SETPOINT: u32 = 3;
    pub const SET_CONTROLLER: u32 = 4;
    pub const HOLD: u32 = 5;
    pub const RESUME: u32 = 6;
    /// Load the recipe whose index (in the line's recipes) is `value`.
    pub const LOAD_RECIPE: u32 = 7;

    /// Refusal codes reported in [`WriterStatus::last_command_status`].
    pub const REFUSED_UNKNOWN: u32 = 1;
    pub const REFUSED_ZONE_RANGE: u32 = 2;
    pub const REFUSED_VALUE: u32 = 3;
    pub const REFUSED_NOT_MANUAL: u32 = 4;
    /// The zone's state refuses operator requests (a disabled zone).
    pub const REFUSED_ZONE_STATE: u32 = 5;
    /// A recipe whose setpoint limits a manual zone's setpoint lies outside.
    pub const REFUSED_CONSTRAINT: u32 = 6;
}

/// One residual generator's latest result (`FddStatus`).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct ShmResidual {
    /// r(k) of thesis Eq. 6.9.
    pub value: f64,
    /// The threshold: the generator exceeds when |value − centre| > limit.
    pub centre: f64,
    pub limit: f64,
    /// |value − centre| / limit.
    pub ratio: f64,
}

/// What `FddStatus::diagnosis` names.
pub const FDD_NONE: u8 = 0;
pub const FDD_GAUGE: u8 = 1;
pub const FDD_BOLT: u8 = 2;

/// control → writer and observers: the fault monitor's latest evaluation (thesis ch. 6),
/// published every cycle the control task runs with a design. A new evaluation arrived when
/// `evaluations` increases.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("filmcd.FddStatus.v1")]
pub struct FddStatus {
    pub stamp: Stamp,
    /// Traverses evaluated since start.
    pub evaluations: u64,
    /// The gauge's id of the latest evaluated traverse, and the lane map's count of it.
    pub traverse: u64,
    pub profiles: u64,
    /// Traverses in the parity window since it last restarted.
    pub window_traverses: u64,
    pub zones: u32,
    /// 1 once the window is full: residuals are meaningful.
    pub ready: u8,
    /// `FDD_NONE`, `FDD_GAUGE` or `FDD_BOLT` (§6.4: the exceeding generator with the largest
    /// ratio names the fault).
    pub diagnosis: u8,
    pub _pad: [u8; 2],
    /// The bolt's zone (0-based) when `diagnosis` is `FDD_BOLT`.
    pub diagnosed_zone: u32,
    pub _pad2: u32,
    pub gauge: ShmResidual,
    /// One per zone's bolt generator.
    pub bolts: [ShmResidual; MAX_ZONES],
}

/// Upper bounds of the timing histograms' buckets, ns; [`TimingSummary::bucket_counts`] has
/// one more bucket for everything above the last bound. Fixed, so a metrics scrape can turn
/// them into a Prometheus histogram without the cycle walking its HDR histograms.
pub const TIMING_BUCKET_BOUNDS_NS: [u64; 15] = [
    5_000,
    10_000,
    20_000,
    50_000,
    100_000,
    200_000,
    500_000,
    1_000_000,
    2_000_000,
    5_000_000,
    10_000_000,
    20_000_000,
    50_000_000,
    100_000_000,
    500_000_000,
];
pub const TIMING_BUCKETS: usize = TIMING_BUCKET_BOUNDS_NS.len() + 1;

/// Timing of one task or of the whole cycle, in microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct TimingSummary {
    pub samples: u64,
    pub min_us: f64,
    pub mean_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// Samples per bucket of [`TIMING_BUCKET_BOUNDS_NS`] (not cumulative), since start.
    pub bucket_counts: [u64; TIMING_BUCKETS],
}

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct TaskTiming {
    /// Latency of the task's start behind the cycle's nominal start.
    pub start_latency: TimingSummary,
    pub execution: TimingSummary,
    /// Runs that took longer than the task's budget.
    pub budget_overruns: u64,
    pub runs: u64,
}

/// scheduler → observers: timing statistics, republished every `stats_publish_every` cycles.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("filmcd.Stats.v2")]
pub struct Stats {
    pub stamp: Stamp,
    pub period_us: f64,
    pub cycles: u64,
    pub overruns: u64,
    pub consecutive_overruns: u64,
    pub max_consecutive_overruns: u64,
    /// 1 while the runtime is in its safe state (too many consecutive overruns).
    pub safe_state: u8,
    pub _pad: [u8; 7],
    pub cycle_start_latency: TimingSummary,
    pub cycle_execution: TimingSummary,
    /// Indexed by [`crate::ids::TaskId::index`].
    pub tasks: [TaskTiming; 4],
}

/// Topic names, appended to `filmcd/<line>/v<SHM_VERSION>/`.
pub mod topic {
    pub const GAUGE_BATCH: &str = "gauge-batch";
    pub const LANE_PROFILE: &str = "lane-profile";
    pub const SETPOINTS: &str = "setpoints";
    pub const WRITER_STATUS: &str = "writer-status";
    pub const COMMANDS: &str = "commands";
    pub const STATS: &str = "stats";
    pub const FDD: &str = "fdd";
}

/// Full service name for a topic on a line.
pub fn service_name(line_id: &str, topic: &str) -> String {
    format!("filmcd/{line_id}/v{SHM_VERSION}/{topic}")
}

macro_rules! zeroed_default {
    ($($t:ty),*) => {$(
        impl Default for $t {
            fn default() -> Self {
                // SAFETY: plain-old-data of integers and floats; all-zero is a valid value.
                unsafe { core::mem::zeroed() }
            }
        }
    )*};
}
zeroed_default!(GaugeBatch, LaneProfile, Setpoints, WriterStatus, FddStatus);

/// A payload type whose all-zero bytes are a valid value.
///
/// # Safety
/// Every byte pattern of zeros must be a valid `Self`: only integers, floats and arrays or
/// `repr(C)` structs of them (no `bool`, no enum without a zero variant, no reference, no
/// `NonZero`). Each implementation states why its type qualifies.
pub unsafe trait ZeroValid: Sized {
    /// A zeroed value on the heap, built in place (never on the stack: a payload is up to 16 KB).
    fn boxed_zeroed() -> Box<Self> {
        let layout = std::alloc::Layout::new::<Self>();
        if layout.size() == 0 {
            // SAFETY: a zero-sized value has no bytes; the trait's contract covers it anyway.
            return Box::new(unsafe { core::mem::zeroed() });
        }
        // SAFETY: `layout` is `Self`'s and not zero-sized; the memory comes zeroed, which is a
        // valid `Self` (the trait's contract), and `Box` frees it with the same layout.
        // (`Box::new_zeroed` says this in one call, but only from Rust 1.92.)
        unsafe {
            let p = std::alloc::alloc_zeroed(layout).cast::<Self>();
            if p.is_null() {
                std::alloc::handle_alloc_error(layout);
            }
            Box::from_raw(p)
        }
    }
}

// SAFETY: `Stamp`, u64/u32 counters and `ShmGaugeSample` (u64, u32, f32, u16, u8 fields).
unsafe impl ZeroValid for GaugeBatch {}
// SAFETY: `Stamp`, u64/u32/u8 fields, f64 edges, `ShmProfileStats` (f64, u64) and f64/u8
// arrays.
unsafe impl ZeroValid for LaneProfile {}
// SAFETY: `Stamp`, u64/u32/u8 fields and f64 values.
unsafe impl ZeroValid for Setpoints {}
// SAFETY: `Stamp`, f64/u64/u8 fields and `TimingSummary`/`TaskTiming` (u64, f64 and arrays).
unsafe impl ZeroValid for Stats {}

#[cfg(test)]
mod tests {
    use super::*;

    /// Payloads are dumped and compared byte for byte: no implicit padding may hide
    /// uninitialised bytes, so every struct's size must be a multiple of 8 with explicit pads.
    #[test]
    fn payloads_have_no_implicit_padding() {
        use core::mem::size_of;
        const STAMP: usize = 24;
        assert_eq!(size_of::<Stamp>(), STAMP);
        assert_eq!(
            size_of::<WriterStatus>(),
            STAMP + 8 * 8 + 4 + 4 + 2 + 6 + 9 * 8 + MAX_ZONES * (8 * 4 + 3 + 2 + 1 + 2)
        );
        assert_eq!(
            size_of::<Setpoints>(),
            STAMP + 8 + 4 + 4 + 2 + 2 + 4 + 8 + 8 + 8 + 8 + MAX_ZONES * 8
        );
        assert_eq!(
            size_of::<LaneProfile>(),
            STAMP
                + 8
                + 8
                + 8
                + 4
                + 4
                + 8
                + 16
                + size_of::<ShmProfileStats>()
                + MAX_LANES * 9
                + MAX_ZONES * 8
        );
        assert_eq!(size_of::<ShmGaugeSample>(), 32);
        assert_eq!(
            size_of::<FddStatus>(),
            STAMP + 4 * 8 + 4 + 4 + 8 + 32 + MAX_ZONES * 32
        );
        assert_eq!(
            size_of::<GaugeBatch>(),
            STAMP + 8 + 56 + MAX_GAUGE_SAMPLES * 32
        );
    }

    #[test]
    fn payload_sizes_stay_bounded() {
        // A guard on accidental growth: these cross shared memory every cycle.
        assert!(core::mem::size_of::<LaneProfile>() < 20_000);
        assert!(core::mem::size_of::<WriterStatus>() < 16_000);
        assert!(core::mem::size_of::<GaugeBatch>() < 24_000);
    }
}
