//! The line PLC's status message on the die-bolt bus, version 1 (docs/can.md, "Line signals").
//!
//! The line's PLC is a CANopen node like the heaters; its TPDO1 (COB-ID 0x180 + node, DLC 8)
//! carries what the CD controller must know of the line, sent every 100 ms or so:
//!
//! | bytes | signal | encoding |
//! |---|---|---|
//! | 0..2 | line speed | u16 LE, 0.1 m/min per bit; 0xFFFF = not available |
//! | 2..4 | draw (fast-nip / slow-nip speed) | u16 LE, 0.001 per bit; 0xFFFF = not available |
//! | 4 | state bits | bit 0 running, bit 1 sheet break, bit 2 gauge on sheet; others 0 |
//! | 5 | alive counter | u8, +1 per message, wrapping |
//! | 6..8 | reserved | 0 |
//!
//! Why one message for all of it: the PLC holds the line's interlocks (drives, the sheet-break
//! detector, the scanner's on-sheet contact wired to it), so one frame gives one consistent
//! picture, and its alive counter proves the PLC program runs, not only its CAN stack.

use thiserror::Error;

use super::can::CanFrame;

/// Version of this message's layout (in the DBC's comment and docs/can.md).
pub const LINE_PLC_WIRE_VERSION: u16 = 1;
/// The PLC node's TPDO1 COB-ID base (CiA 301 predefined connection set).
pub const LINE_STATUS_COB_BASE: u32 = 0x180;
pub const LINE_STATUS_DLC: u8 = 8;
/// Raw value of a signal the PLC does not have.
pub const NOT_AVAILABLE: u16 = 0xFFFF;
/// Speed resolution, m/min per bit.
pub const SPEED_M_MIN_PER_BIT: f64 = 0.1;
/// Draw resolution per bit.
pub const DRAW_PER_BIT: f64 = 0.001;

/// State bit: the line runs (drives on, film moving).
pub const RUNNING: u8 = 0x01;
/// State bit: the sheet-break detector has tripped.
pub const SHEET_BREAK: u8 = 0x02;
/// State bit: the scanner's head is on the sheet and measuring.
pub const GAUGE_ON_SHEET: u8 = 0x04;
const DEFINED_BITS: u8 = RUNNING | SHEET_BREAK | GAUGE_ON_SHEET;

/// What the PLC says of the line in one message.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LineStatus {
    /// Line speed, m/min (0 ..= 6553.4); `None` where the PLC has no speed.
    pub speed_m_min: Option<f64>,
    /// Draw ratio (0 ..= 65.534); `None` where the PLC has none.
    pub draw: Option<f64>,
    pub running: bool,
    pub sheet_break: bool,
    pub gauge_on_sheet: bool,
    pub counter: u8,
}

#[derive(Debug, Clone, PartialEq, Error)]
pub enum LineStatusError {
    #[error("line status {id:#05x}: DLC {got}, expected {LINE_STATUS_DLC}")]
    BadLength { id: u32, got: u8 },
    #[error("line status {id:#05x}: undefined state bits {bits:#04x} or reserved bytes set")]
    ReservedBits { id: u32, bits: u8 },
    #[error("line status: {what} {value} is outside its range")]
    OutOfRange { what: &'static str, value: f64 },
    #[error("line PLC node id {0} is not 1..=127")]
    BadNodeId(u8),
}

/// The line PLC's message on a bus: its node id fixes the COB-ID.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinePlc {
    node_id: u8,
}

fn to_raw(what: &'static str, v: Option<f64>, per_bit: f64) -> Result<u16, LineStatusError> {
    let Some(v) = v else {
        return Ok(NOT_AVAILABLE);
    };
    let raw = (v / per_bit).round();
    // NaN fails both comparisons' complement: `contains` is false for it.
    if !(0.0..f64::from(NOT_AVAILABLE)).contains(&raw) {
        return Err(LineStatusError::OutOfRange { what, value: v });
    }
    Ok(raw as u16)
}

fn from_raw(raw: u16, per_bit: f64) -> Option<f64> {
    (raw != NOT_AVAILABLE).then(|| f64::from(raw) * per_bit)
}

impl LinePlc {
    pub fn new(node_id: u8) -> Result<Self, LineStatusError> {
        if !(1..=127).contains(&node_id) {
            return Err(LineStatusError::BadNodeId(node_id));
        }
        Ok(Self { node_id })
    }

    pub fn node_id(&self) -> u8 {
        self.node_id
    }

    pub fn cob_id(&self) -> u32 {
        LINE_STATUS_COB_BASE + u32::from(self.node_id)
    }

    /// Whether `frame` is this PLC's status message (by identifier; its content unchecked).
    pub fn is_status(&self, frame: &CanFrame) -> bool {
        !frame.is_extended()
            && !frame.is_remote()
            && !frame.is_error()
            && frame.id() == self.cob_id()
    }

    pub fn encode(&self, s: &LineStatus) -> Result<CanFrame, LineStatusError> {
        let speed = to_raw("speed_m_min", s.speed_m_min, SPEED_M_MIN_PER_BIT)?;
        let draw = to_raw("draw", s.draw, DRAW_PER_BIT)?;
        let bits =
            u8::from(s.running) | u8::from(s.sheet_break) << 1 | u8::from(s.gauge_on_sheet) << 2;
        let [s0, s1] = speed.to_le_bytes();
        let [d0, d1] = draw.to_le_bytes();
        let data = [s0, s1, d0, d1, bits, s.counter, 0, 0];
        // An 8-byte payload on an 11-bit id is always a valid frame.
        CanFrame::new_standard(self.cob_id(), &data).map_err(|_| LineStatusError::BadLength {
            id: self.cob_id(),
            got: LINE_STATUS_DLC,
        })
    }

    /// Decodes this PLC's status message; call only where [`Self::is_status`] holds. Never
    /// panics: a wrong length or a bit this version does not define is an error.
    pub fn decode(&self, frame: &CanFrame) -> Result<LineStatus, LineStatusError> {
        let id = frame.id();
        if frame.len() != LINE_STATUS_DLC {
            return Err(LineStatusError::BadLength {
                id,
                got: frame.len(),
            });
        }
        let d = frame.data();
        if d[4] & !DEFINED_BITS != 0 || d[6] != 0 || d[7] != 0 {
            return Err(LineStatusError::ReservedBits { id, bits: d[4] });
        }
        Ok(LineStatus {
            speed_m_min: from_raw(u16::from_le_bytes([d[0], d[1]]), SPEED_M_MIN_PER_BIT),
            draw: from_raw(u16::from_le_bytes([d[2], d[3]]), DRAW_PER_BIT),
            running: d[4] & RUNNING != 0,
            sheet_break: d[4] & SHEET_BREAK != 0,
            gauge_on_sheet: d[4] & GAUGE_ON_SHEET != 0,
            counter: d[5],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plc() -> LinePlc {
        LinePlc::new(0x70).unwrap()
    }

    #[test]
    fn status_round_trips_at_the_wire_resolution() {
        let s = LineStatus {
            speed_m_min: Some(182.3),
            draw: Some(3.25),
            running: true,
            sheet_break: false,
            gauge_on_sheet: true,
            counter: 200,
        };
        let f = plc().encode(&s).unwrap();
        assert_eq!(f.id(), 0x1F0);
        assert!(plc().is_status(&f));
        let back = plc().decode(&f).unwrap();
        assert!((back.speed_m_min.unwrap() - 182.3).abs() < 0.051);
        assert!((back.draw.unwrap() - 3.25).abs() < 0.0006);
        assert_eq!(
            (back.running, back.sheet_break, back.gauge_on_sheet),
            (true, false, true)
        );
        assert_eq!(back.counter, 200);
        let none = LineStatus::default();
        let back = plc().decode(&plc().encode(&none).unwrap()).unwrap();
        assert_eq!(back, none);
    }

    #[test]
    fn nan_negative_and_too_large_values_are_refused_by_the_encoder() {
        for v in [f64::NAN, f64::INFINITY, -1.0, 6553.5, 1e9] {
            let s = LineStatus {
                speed_m_min: Some(v),
                ..LineStatus::default()
            };
            assert!(matches!(
                plc().encode(&s),
                Err(LineStatusError::OutOfRange {
                    what: "speed_m_min",
                    ..
                })
            ));
        }
    }

    #[test]
    fn undefined_bits_and_bad_lengths_are_refused() {
        let mut data = [0u8; 8];
        data[4] = 0x08;
        let f = CanFrame::new_standard(0x1F0, &data).unwrap();
        assert!(matches!(
            plc().decode(&f),
            Err(LineStatusError::ReservedBits { .. })
        ));
        data[4] = 0;
        data[7] = 1;
        let f = CanFrame::new_standard(0x1F0, &data).unwrap();
        assert!(plc().decode(&f).is_err());
        let f = CanFrame::new_standard(0x1F0, &data[..6]).unwrap();
        assert!(matches!(
            plc().decode(&f),
            Err(LineStatusError::BadLength { got: 6, .. })
        ));
        assert!(LinePlc::new(0).is_err() && LinePlc::new(128).is_err());
    }
}
