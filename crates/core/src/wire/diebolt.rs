//! Die-bolt heater messages on CAN, following CANopen CiA 301 predefined connection set
//! conventions. The byte layout of a line is written as DBC by `super::dbc` (`filmcd dbc`; the
//! shipped `runtime-config/diebolt.dbc` is its output for the shipped line, and
//! `tests/can_dbc.rs` decodes it with a DBC parser against this module); this module is the
//! runtime's encoder/decoder of that layout.
//!
//! Zones are the die bolts (the actuators u of thesis Ch. 4, Eq. 4.2). They are split over
//! heater nodes, `zones_per_node` each (1..=16), starting at `first_node_id`:
//! - RPDO1..4 (COB-ID 0x200/0x300/0x400/0x500 + node, DLC 8): four setpoints each, u16
//!   little-endian, 0.01 % per bit (0..=10000). Slots past the node's last zone carry 0xFFFF.
//! - TPDO1 (0x180 + node, DLC 6), multiplexed by byte 0 = zone index within the node:
//!   applied setpoint u16 (0.01 %), heater output u16 (0.01 %), fault bits u8.
//! - Heartbeat (0x700 + node, DLC 1): NMT state.
//! - NMT command (0x000, DLC 2): command, node id; the writer is the NMT master and sends
//!   Start to a node that reports boot-up or pre-operational.
//! - EMCY (0x080 + node, DLC 8, CiA 301 §7.2.7): error code u16, error register u8 (object
//!   0x1001), then the manufacturer-specific field, of which byte 3 names the zone index
//!   within the node (0xFF: the node as a whole) and bytes 4..8 are reserved (sent 0, ignored).
//!   Error code 0x0000 is the "error reset" of that zone (or of the node).
//!
//! With 16 zones per node a line of up to 127 × 16 = 2032 zones fits in the node-id range.

use super::can::CanFrame;
use std::ops::Range;
use thiserror::Error;

/// Version of this message layout (bump with the DBC `VERSION`).
pub const DIEBOLT_WIRE_VERSION: u16 = 2;
pub const ZONES_PER_RPDO: usize = 4;
pub const MAX_ZONES_PER_NODE: usize = 16;
pub const MAX_NODE_ID: u8 = 127;
/// COB-ID bases of RPDO1..4 (CiA 301 predefined connection set).
pub const RPDO_COB_BASE: [u32; 4] = [0x200, 0x300, 0x400, 0x500];
pub const TPDO1_COB_BASE: u32 = 0x180;
pub const HEARTBEAT_COB_BASE: u32 = 0x700;
/// Raw counts per percent: 0.01 % resolution.
pub const COUNTS_PER_PCT: f64 = 100.0;
pub const SETPOINT_RAW_MAX: u16 = 10_000;
/// Raw value of an RPDO slot with no zone behind it.
pub const SETPOINT_UNUSED: u16 = 0xFFFF;
pub const RPDO_DLC: u8 = 8;
pub const STATUS_DLC: u8 = 6;
pub const HEARTBEAT_DLC: u8 = 1;
/// COB-ID of the NMT master's commands (CiA 301).
pub const NMT_COB_ID: u32 = 0x000;
pub const NMT_DLC: u8 = 2;
/// COB-ID base of the emergency objects (CiA 301 predefined connection set).
pub const EMCY_COB_BASE: u32 = 0x080;
pub const EMCY_DLC: u8 = 8;
/// EMCY byte 3 for an error of the node as a whole rather than one of its zones.
pub const EMCY_WHOLE_NODE: u8 = 0xFF;

/// A CiA 301 emergency error code (the EMCY frame's bytes 0..2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct EmcyCode(pub u16);

impl EmcyCode {
    /// "Error reset or no error": the error the frame names is gone.
    pub const ERROR_RESET: EmcyCode = EmcyCode(0x0000);
    /// Current, device output side: no current flows through the heater (open circuit).
    pub const OPEN_HEATER_CIRCUIT: EmcyCode = EmcyCode(0x2300);
    /// Device temperature: the heater is over its temperature limit.
    pub const OVER_TEMPERATURE: EmcyCode = EmcyCode(0x4200);

    pub fn is_reset(self) -> bool {
        self.0 == 0
    }

    /// What the code means: the heaters' own codes by name, any other by its CiA 301 class.
    pub fn meaning(self) -> &'static str {
        match self {
            Self::ERROR_RESET => "error reset",
            Self::OPEN_HEATER_CIRCUIT => "open heater circuit",
            Self::OVER_TEMPERATURE => "heater over-temperature",
            EmcyCode(c) => match c >> 12 {
                0x1 => "generic error",
                0x2 => "current",
                0x3 => "voltage",
                0x4 => "temperature",
                0x5 => "device hardware",
                0x6 => "device software",
                0x7 => "additional modules",
                0x8 => "monitoring",
                0x9 => "external error",
                0xF if c >> 8 == 0xFF => "device specific",
                0xF => "additional functions",
                _ => "unknown",
            },
        }
    }
}

/// Bits of the CiA 301 error register (object 0x1001), EMCY byte 2.
pub mod error_register {
    pub const GENERIC: u8 = 0x01;
    pub const CURRENT: u8 = 0x02;
    pub const VOLTAGE: u8 = 0x04;
    pub const TEMPERATURE: u8 = 0x08;
    pub const COMMUNICATION: u8 = 0x10;
    pub const DEVICE_PROFILE: u8 = 0x20;
    pub const MANUFACTURER: u8 = 0x80;
}

/// What an emergency message is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmcyTarget {
    /// One zone (0-based over the line).
    Zone(usize),
    /// The node as a whole: every zone it drives.
    Node,
}

/// A heater node's emergency message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emergency {
    pub node: u8,
    pub code: EmcyCode,
    /// The node's error register after this event (0 once every error is gone).
    pub register: u8,
    pub target: EmcyTarget,
}

/// NMT master commands (CiA 301), byte 0 of an NMT frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtCommand {
    Start,
    Stop,
    EnterPreOperational,
    ResetNode,
    ResetCommunication,
}

impl NmtCommand {
    pub const ALL: [NmtCommand; 5] = [
        NmtCommand::Start,
        NmtCommand::Stop,
        NmtCommand::EnterPreOperational,
        NmtCommand::ResetNode,
        NmtCommand::ResetCommunication,
    ];

    pub fn code(self) -> u8 {
        match self {
            NmtCommand::Start => 0x01,
            NmtCommand::Stop => 0x02,
            NmtCommand::EnterPreOperational => 0x80,
            NmtCommand::ResetNode => 0x81,
            NmtCommand::ResetCommunication => 0x82,
        }
    }

    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.code() == code)
    }
}

/// CANopen NMT state as carried in the heartbeat byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtState {
    BootUp,
    Stopped,
    Operational,
    PreOperational,
}

impl NmtState {
    pub fn code(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }

    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0x00 => Some(NmtState::BootUp),
            0x04 => Some(NmtState::Stopped),
            0x05 => Some(NmtState::Operational),
            0x7F => Some(NmtState::PreOperational),
            _ => None,
        }
    }
}

/// Heater fault bits of the status TPDO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FaultBits(pub u8);

impl FaultBits {
    /// The heater does not follow its setpoint.
    pub const STUCK: u8 = 0x01;
    pub const OVER_TEMPERATURE: u8 = 0x02;
    pub const SENSOR_FAULT: u8 = 0x04;
    pub const OPEN_CIRCUIT: u8 = 0x08;

    pub fn any(self) -> bool {
        self.0 != 0
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ZoneMapError {
    #[error("zones: must be at least 1, got {0}")]
    NoZones(usize),
    #[error("zones_per_node: must be 1..=16, got {0}")]
    ZonesPerNode(usize),
    #[error("first_node_id: must be 1..=127, got {0}")]
    FirstNodeId(u8),
    #[error("zones: {zones} zones need node ids up to {last}, above the CANopen limit 127")]
    TooManyNodes { zones: usize, last: usize },
}

impl ZoneMapError {
    /// The setting at fault, as named in the message.
    pub fn key(&self) -> &'static str {
        match self {
            Self::NoZones(_) | Self::TooManyNodes { .. } => "zones",
            Self::ZonesPerNode(_) => "zones_per_node",
            Self::FirstNodeId(_) => "first_node_id",
        }
    }

    /// The message without its leading key, for errors that name the key themselves.
    pub fn reason(&self) -> String {
        let text = self.to_string();
        match text.split_once(": ") {
            Some((_, reason)) => reason.to_owned(),
            None => text,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum EncodeError {
    #[error("expected {expected} setpoints, got {got}")]
    SetpointCount { expected: usize, got: usize },
    #[error("output has room for {room} frames, {needed} needed")]
    OutputTooSmall { room: usize, needed: usize },
    #[error("zone {zone}: value must be a number in 0..=100 %, got {value}")]
    OutOfRange { zone: usize, value: f64 },
    #[error("zone {zone} is not in the zone map")]
    NoSuchZone { zone: usize },
    #[error("node {node} is not in the zone map")]
    NoSuchNode { node: u8 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// Not a die-bolt message of this map (another node, another protocol): ignore it.
    #[error("CAN id word {0:#010X} is not a die-bolt message of this zone map")]
    Foreign(u32),
    #[error("CAN id {id:#05X}: expected DLC {expected}, got {got}")]
    BadLength { id: u32, expected: u8, got: u8 },
    #[error("CAN id {id:#05X}: zone index {index} is past the node's zones")]
    NoSuchZone { id: u32, index: u8 },
    #[error("CAN id {id:#05X}: raw value {raw} is above 10000 (100 %)")]
    RawOutOfRange { id: u32, raw: u16 },
    #[error("CAN id {id:#05X}: unknown NMT state {code:#04X}")]
    UnknownNmtState { id: u32, code: u8 },
}

/// A decoded die-bolt message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DieBoltMessage {
    /// One RPDO: setpoints of zones `first_zone..first_zone + count` in `pct[..count]`
    /// (slots past `count` are 0).
    Setpoints {
        first_zone: usize,
        count: usize,
        pct: [f64; ZONES_PER_RPDO],
    },
    Status(ZoneStatus),
    Heartbeat {
        node: u8,
        state: NmtState,
    },
    Emergency(Emergency),
}

/// The status a heater node reports for one zone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZoneStatus {
    pub zone: usize,
    pub applied_pct: f64,
    pub output_pct: f64,
    pub faults: FaultBits,
}

/// Validated assignment of zones to heater nodes and PDOs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ZoneMap {
    zones: usize,
    zones_per_node: usize,
    first_node_id: u8,
}

fn to_raw(zone: usize, pct: f64) -> Result<u16, EncodeError> {
    // NaN fails both comparisons' negation, so it is rejected here too.
    if !(0.0..=100.0).contains(&pct) {
        return Err(EncodeError::OutOfRange { zone, value: pct });
    }
    // In range by the check above, so the cast cannot saturate.
    Ok((pct * COUNTS_PER_PCT).round() as u16)
}

fn from_raw(id: u32, raw: u16) -> Result<f64, DecodeError> {
    if raw > SETPOINT_RAW_MAX {
        return Err(DecodeError::RawOutOfRange { id, raw });
    }
    Ok(f64::from(raw) / COUNTS_PER_PCT)
}

impl ZoneMap {
    pub fn new(
        zones: usize,
        zones_per_node: usize,
        first_node_id: u8,
    ) -> Result<Self, ZoneMapError> {
        if zones == 0 {
            return Err(ZoneMapError::NoZones(zones));
        }
        if !(1..=MAX_ZONES_PER_NODE).contains(&zones_per_node) {
            return Err(ZoneMapError::ZonesPerNode(zones_per_node));
        }
        if !(1..=MAX_NODE_ID).contains(&first_node_id) {
            return Err(ZoneMapError::FirstNodeId(first_node_id));
        }
        let last = usize::from(first_node_id) + zones.div_ceil(zones_per_node) - 1;
        if last > usize::from(MAX_NODE_ID) {
            return Err(ZoneMapError::TooManyNodes { zones, last });
        }
        Ok(Self {
            zones,
            zones_per_node,
            first_node_id,
        })
    }

    pub fn zones(&self) -> usize {
        self.zones
    }

    pub fn zones_per_node(&self) -> usize {
        self.zones_per_node
    }

    pub fn first_node_id(&self) -> u8 {
        self.first_node_id
    }

    pub fn node_count(&self) -> usize {
        self.zones.div_ceil(self.zones_per_node)
    }

    /// Node ids in use, `first_node_id..first_node_id + node_count`.
    pub fn node_ids(&self) -> Range<u8> {
        // Fits in u8: validated against MAX_NODE_ID in `new`.
        self.first_node_id..self.first_node_id + self.node_count() as u8
    }

    pub fn node_of_zone(&self, zone: usize) -> Option<u8> {
        (zone < self.zones).then(|| self.first_node_id + (zone / self.zones_per_node) as u8)
    }

    /// Zones of `node` (empty if the node is not in the map).
    pub fn zones_of_node(&self, node: u8) -> Range<usize> {
        if !self.node_ids().contains(&node) {
            return 0..0;
        }
        let start = usize::from(node - self.first_node_id) * self.zones_per_node;
        start..(start + self.zones_per_node).min(self.zones)
    }

    /// Number of RPDO frames that carry all setpoints once.
    pub fn setpoint_frame_count(&self) -> usize {
        self.node_ids()
            .map(|n| self.zones_of_node(n).len().div_ceil(ZONES_PER_RPDO))
            .sum()
    }

    /// Encodes all zone setpoints (percent) into `out`, returning the number of frames.
    /// Every value is checked first: on error nothing is half-written that could be sent.
    pub fn encode_setpoints(
        &self,
        pct: &[f64],
        out: &mut [CanFrame],
    ) -> Result<usize, EncodeError> {
        if pct.len() != self.zones {
            return Err(EncodeError::SetpointCount {
                expected: self.zones,
                got: pct.len(),
            });
        }
        let needed = self.setpoint_frame_count();
        if out.len() < needed {
            return Err(EncodeError::OutputTooSmall {
                room: out.len(),
                needed,
            });
        }
        for (zone, &v) in pct.iter().enumerate() {
            to_raw(zone, v)?;
        }
        let mut k = 0;
        for node in self.node_ids() {
            let zones = self.zones_of_node(node);
            for (rpdo, first) in zones.clone().step_by(ZONES_PER_RPDO).enumerate() {
                let mut data = [0u8; 8];
                for slot in 0..ZONES_PER_RPDO {
                    let zone = first + slot;
                    let raw = if zone < zones.end {
                        to_raw(zone, pct[zone])?
                    } else {
                        SETPOINT_UNUSED
                    };
                    data[2 * slot..2 * slot + 2].copy_from_slice(&raw.to_le_bytes());
                }
                let id = RPDO_COB_BASE[rpdo] + u32::from(node);
                out[k] = CanFrame::new_standard(id, &data)
                    .map_err(|_| EncodeError::NoSuchNode { node })?;
                k += 1;
            }
        }
        Ok(k)
    }

    /// The status TPDO of one zone (the heater node's side).
    pub fn encode_status(&self, status: &ZoneStatus) -> Result<CanFrame, EncodeError> {
        let zone = status.zone;
        let node = self
            .node_of_zone(zone)
            .ok_or(EncodeError::NoSuchZone { zone })?;
        let applied = to_raw(zone, status.applied_pct)?;
        let output = to_raw(zone, status.output_pct)?;
        let index = (zone % self.zones_per_node) as u8;
        let mut data = [0u8; STATUS_DLC as usize];
        data[0] = index;
        data[1..3].copy_from_slice(&applied.to_le_bytes());
        data[3..5].copy_from_slice(&output.to_le_bytes());
        data[5] = status.faults.0;
        CanFrame::new_standard(TPDO1_COB_BASE + u32::from(node), &data)
            .map_err(|_| EncodeError::NoSuchNode { node })
    }

    /// The heartbeat of one node (the heater node's side).
    pub fn encode_heartbeat(&self, node: u8, state: NmtState) -> Result<CanFrame, EncodeError> {
        if !self.node_ids().contains(&node) {
            return Err(EncodeError::NoSuchNode { node });
        }
        CanFrame::new_standard(HEARTBEAT_COB_BASE + u32::from(node), &[state.code()])
            .map_err(|_| EncodeError::NoSuchNode { node })
    }

    /// The NMT command `cmd` for `node` (one of this map's nodes; CiA 301's "all nodes", 0, is
    /// never sent: other masters' nodes may share the bus).
    pub fn encode_nmt(&self, cmd: NmtCommand, node: u8) -> Result<CanFrame, EncodeError> {
        if !self.node_ids().contains(&node) {
            return Err(EncodeError::NoSuchNode { node });
        }
        CanFrame::new_standard(NMT_COB_ID, &[cmd.code(), node])
            .map_err(|_| EncodeError::NoSuchNode { node })
    }

    /// The EMCY frame of `e` (the heater node's side); a zone must be one of the node's.
    pub fn encode_emcy(&self, e: &Emergency) -> Result<CanFrame, EncodeError> {
        let node = e.node;
        if !self.node_ids().contains(&node) {
            return Err(EncodeError::NoSuchNode { node });
        }
        let index = match e.target {
            EmcyTarget::Node => EMCY_WHOLE_NODE,
            EmcyTarget::Zone(zone) => {
                if self.node_of_zone(zone) != Some(node) {
                    return Err(EncodeError::NoSuchZone { zone });
                }
                // Below zones_per_node <= 16, so it fits.
                (zone % self.zones_per_node) as u8
            }
        };
        let mut data = [0u8; EMCY_DLC as usize];
        data[0..2].copy_from_slice(&e.code.0.to_le_bytes());
        data[2] = e.register;
        data[3] = index;
        CanFrame::new_standard(EMCY_COB_BASE + u32::from(node), &data)
            .map_err(|_| EncodeError::NoSuchNode { node })
    }

    /// Decodes any die-bolt frame of this map. Never panics; frames of other nodes or other
    /// protocols are [`DecodeError::Foreign`].
    pub fn decode(&self, frame: &CanFrame) -> Result<DieBoltMessage, DecodeError> {
        let word = frame.id_word();
        if frame.is_extended() || frame.is_remote() || frame.is_error() {
            return Err(DecodeError::Foreign(word));
        }
        let id = frame.id();
        let function = id & 0x780;
        let node_raw = id & 0x7F;
        // node_raw <= 0x7F, so the cast is exact.
        let node = node_raw as u8;
        if !self.node_ids().contains(&node) {
            return Err(DecodeError::Foreign(word));
        }
        let check_len = |expected: u8| {
            if frame.len() == expected {
                Ok(())
            } else {
                Err(DecodeError::BadLength {
                    id,
                    expected,
                    got: frame.len(),
                })
            }
        };
        let d = frame.data();
        let zones = self.zones_of_node(node);
        match function {
            TPDO1_COB_BASE => {
                check_len(STATUS_DLC)?;
                let index = d[0];
                let zone = zones.start + usize::from(index);
                if usize::from(index) >= self.zones_per_node || zone >= zones.end {
                    return Err(DecodeError::NoSuchZone { id, index });
                }
                let applied = from_raw(id, u16::from_le_bytes([d[1], d[2]]))?;
                let output = from_raw(id, u16::from_le_bytes([d[3], d[4]]))?;
                Ok(DieBoltMessage::Status(ZoneStatus {
                    zone,
                    applied_pct: applied,
                    output_pct: output,
                    faults: FaultBits(d[5]),
                }))
            }
            EMCY_COB_BASE => {
                check_len(EMCY_DLC)?;
                let index = d[3];
                let target = if index == EMCY_WHOLE_NODE {
                    EmcyTarget::Node
                } else {
                    let zone = zones.start + usize::from(index);
                    if zone >= zones.end {
                        return Err(DecodeError::NoSuchZone { id, index });
                    }
                    EmcyTarget::Zone(zone)
                };
                Ok(DieBoltMessage::Emergency(Emergency {
                    node,
                    code: EmcyCode(u16::from_le_bytes([d[0], d[1]])),
                    register: d[2],
                    target,
                }))
            }
            HEARTBEAT_COB_BASE => {
                check_len(HEARTBEAT_DLC)?;
                let state = NmtState::from_code(d[0])
                    .ok_or(DecodeError::UnknownNmtState { id, code: d[0] })?;
                Ok(DieBoltMessage::Heartbeat { node, state })
            }
            _ => {
                let Some(rpdo) = RPDO_COB_BASE.iter().position(|&b| b == function) else {
                    return Err(DecodeError::Foreign(word));
                };
                let first_zone = zones.start + rpdo * ZONES_PER_RPDO;
                if first_zone >= zones.end {
                    return Err(DecodeError::Foreign(word));
                }
                check_len(RPDO_DLC)?;
                let count = (zones.end - first_zone).min(ZONES_PER_RPDO);
                let mut pct = [0.0; ZONES_PER_RPDO];
                for (slot, v) in pct.iter_mut().enumerate().take(count) {
                    *v = from_raw(id, u16::from_le_bytes([d[2 * slot], d[2 * slot + 1]]))?;
                }
                Ok(DieBoltMessage::Setpoints {
                    first_zone,
                    count,
                    pct,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode_setpoints(map: &ZoneMap, frames: &[CanFrame]) -> Vec<f64> {
        let mut got = vec![-1.0; map.zones()];
        for f in frames {
            match map.decode(f).unwrap() {
                DieBoltMessage::Setpoints {
                    first_zone,
                    count,
                    pct,
                } => {
                    got[first_zone..first_zone + count].copy_from_slice(&pct[..count]);
                }
                other => panic!("not a setpoint frame: {other:?}"),
            }
        }
        got
    }

    #[test]
    fn zone_map_rejects_bad_shapes() {
        assert_eq!(ZoneMap::new(0, 4, 1), Err(ZoneMapError::NoZones(0)));
        assert_eq!(ZoneMap::new(8, 17, 1), Err(ZoneMapError::ZonesPerNode(17)));
        assert_eq!(ZoneMap::new(8, 4, 0), Err(ZoneMapError::FirstNodeId(0)));
        assert_eq!(ZoneMap::new(8, 4, 128), Err(ZoneMapError::FirstNodeId(128)));
        assert!(ZoneMap::new(2032, 16, 1).is_ok());
        assert_eq!(
            ZoneMap::new(2033, 16, 1),
            Err(ZoneMapError::TooManyNodes {
                zones: 2033,
                last: 128
            })
        );
    }

    #[test]
    fn more_zones_than_node_ids_fit_with_16_zones_per_node() {
        let map = ZoneMap::new(300, 16, 1).unwrap();
        assert_eq!(map.node_count(), 19);
        assert_eq!(map.setpoint_frame_count(), 18 * 4 + 3);
        assert_eq!(map.node_of_zone(299), Some(19));
        assert_eq!(map.zones_of_node(19), 288..300);
    }

    #[test]
    fn setpoints_round_trip_at_0_01_pct_resolution() {
        let map = ZoneMap::new(49, 6, 3).unwrap();
        let pct: Vec<f64> = (0..49)
            .map(|z| f64::from(z as u32) * 2.0371 % 100.0)
            .collect();
        let mut frames = vec![CanFrame::new_standard(0, &[]).unwrap(); map.setpoint_frame_count()];
        let n = map.encode_setpoints(&pct, &mut frames).unwrap();
        assert_eq!(n, 8 * 2 + 1); // the ninth node holds zone 48 alone
        let got = decode_setpoints(&map, &frames[..n]);
        for (a, b) in pct.iter().zip(&got) {
            assert!((a - b).abs() <= 0.005 + 1e-12, "{a} vs {b}");
        }
        // Node 3 carries zones 0..6: RPDO1 = zones 0..4, RPDO2 = zones 4..6 + two unused.
        assert_eq!(frames[0].id(), 0x203);
        assert_eq!(frames[1].id(), 0x303);
        assert_eq!(&frames[1].data()[4..8], &[0xFF; 4]);
    }

    #[test]
    fn nan_or_out_of_range_setpoint_is_never_encoded() {
        let map = ZoneMap::new(4, 4, 1).unwrap();
        let mut frames = [CanFrame::new_standard(0, &[]).unwrap(); 1];
        for bad in [f64::NAN, f64::INFINITY, -0.01, 100.01] {
            let err = map
                .encode_setpoints(&[1.0, 2.0, bad, 3.0], &mut frames)
                .unwrap_err();
            assert!(
                matches!(err, EncodeError::OutOfRange { zone: 2, .. }),
                "{bad}"
            );
        }
    }

    #[test]
    fn status_and_heartbeat_round_trip() {
        let map = ZoneMap::new(20, 8, 10).unwrap();
        let s = ZoneStatus {
            zone: 13,
            applied_pct: 42.17,
            output_pct: 99.99,
            faults: FaultBits(5),
        };
        let f = map.encode_status(&s).unwrap();
        assert_eq!(f.id(), 0x180 + 11);
        assert_eq!(map.decode(&f).unwrap(), DieBoltMessage::Status(s));
        let hb = map.encode_heartbeat(12, NmtState::Operational).unwrap();
        assert_eq!((hb.id(), hb.data()), (0x70C, &[0x05u8][..]));
        assert_eq!(
            map.decode(&hb).unwrap(),
            DieBoltMessage::Heartbeat {
                node: 12,
                state: NmtState::Operational
            }
        );
    }

    #[test]
    fn malformed_frames_are_typed_errors() {
        let map = ZoneMap::new(20, 8, 10).unwrap();
        let short = CanFrame::new_standard(0x18A, &[0, 1, 2]).unwrap();
        assert_eq!(
            map.decode(&short),
            Err(DecodeError::BadLength {
                id: 0x18A,
                expected: 6,
                got: 3
            })
        );
        let past_end = CanFrame::new_standard(0x18C, &[4, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(
            map.decode(&past_end),
            Err(DecodeError::NoSuchZone {
                id: 0x18C,
                index: 4
            })
        );
        let raw_high = CanFrame::new_standard(0x18A, &[0, 0x11, 0x27, 0, 0, 0]).unwrap();
        assert_eq!(
            map.decode(&raw_high),
            Err(DecodeError::RawOutOfRange {
                id: 0x18A,
                raw: 10001
            })
        );
        let bad_nmt = CanFrame::new_standard(0x70A, &[0x42]).unwrap();
        assert_eq!(
            map.decode(&bad_nmt),
            Err(DecodeError::UnknownNmtState {
                id: 0x70A,
                code: 0x42
            })
        );
    }

    #[test]
    fn nmt_commands_are_addressed_to_one_node_of_the_map() {
        let map = ZoneMap::new(20, 8, 10).unwrap();
        let f = map.encode_nmt(NmtCommand::Start, 11).unwrap();
        assert_eq!(f.id(), NMT_COB_ID);
        assert_eq!(f.data(), &[0x01, 11]);
        assert_eq!(
            map.encode_nmt(NmtCommand::Start, 0),
            Err(EncodeError::NoSuchNode { node: 0 })
        );
        assert_eq!(
            map.encode_nmt(NmtCommand::Start, 13),
            Err(EncodeError::NoSuchNode { node: 13 })
        );
        for c in NmtCommand::ALL {
            assert_eq!(NmtCommand::from_code(c.code()), Some(c));
        }
        // An NMT frame is the master's, never a die-bolt message to decode.
        assert!(matches!(map.decode(&f), Err(DecodeError::Foreign(_))));
    }

    #[test]
    fn emergency_messages_round_trip_and_name_their_zone_or_node() {
        let map = ZoneMap::new(20, 8, 10).unwrap();
        let e = Emergency {
            node: 11,
            code: EmcyCode::OVER_TEMPERATURE,
            register: error_register::GENERIC | error_register::TEMPERATURE,
            target: EmcyTarget::Zone(13),
        };
        let f = map.encode_emcy(&e).unwrap();
        assert_eq!(f.id(), 0x08B);
        assert_eq!(f.data(), &[0x00, 0x42, 0x09, 5, 0, 0, 0, 0]);
        assert_eq!(map.decode(&f), Ok(DieBoltMessage::Emergency(e)));
        let reset = Emergency {
            node: 12,
            code: EmcyCode::ERROR_RESET,
            register: 0,
            target: EmcyTarget::Node,
        };
        let f = map.encode_emcy(&reset).unwrap();
        assert_eq!(f.data()[3], EMCY_WHOLE_NODE);
        assert_eq!(map.decode(&f), Ok(DieBoltMessage::Emergency(reset)));
        // Zone 13 is node 11's: not node 10's to report.
        assert_eq!(
            map.encode_emcy(&Emergency { node: 10, ..e }),
            Err(EncodeError::NoSuchZone { zone: 13 })
        );
        // Node 12 drives 4 zones: index 4 is past them; an EMCY is always 8 bytes.
        let past = CanFrame::new_standard(0x08C, &[0x00, 0x42, 0x09, 4, 0, 0, 0, 0]).unwrap();
        assert_eq!(
            map.decode(&past),
            Err(DecodeError::NoSuchZone {
                id: 0x08C,
                index: 4
            })
        );
        let short = CanFrame::new_standard(0x08C, &[0x00, 0x42]).unwrap();
        assert!(matches!(
            map.decode(&short),
            Err(DecodeError::BadLength { expected: 8, .. })
        ));
        assert_eq!(EmcyCode(0x8120).meaning(), "monitoring");
        assert_eq!(EmcyCode(0xFF01).meaning(), "device specific");
        assert_eq!(
            EmcyCode::OPEN_HEATER_CIRCUIT.meaning(),
            "open heater circuit"
        );
    }

    #[test]
    fn other_nodes_and_protocols_are_foreign() {
        let map = ZoneMap::new(20, 8, 10).unwrap();
        for id in [0x000, 0x080, 0x089, 0x08D, 0x189, 0x70D, 0x60A, 0x7E5] {
            let f = CanFrame::new_standard(id, &[0; 8]).unwrap();
            assert_eq!(map.decode(&f), Err(DecodeError::Foreign(id)), "{id:#X}");
        }
        // Node 12 has 4 zones: RPDO2 carries nothing for it.
        let f = CanFrame::new_standard(0x30C, &[0; 8]).unwrap();
        assert_eq!(map.decode(&f), Err(DecodeError::Foreign(0x30C)));
        let ext = CanFrame::new_extended(0x18A, &[0; 6]).unwrap();
        assert!(matches!(map.decode(&ext), Err(DecodeError::Foreign(_))));
    }
}
