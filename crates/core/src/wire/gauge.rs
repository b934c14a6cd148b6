//! Scanning-gauge sample frames (UDP datagrams), version 1. Byte layout: `docs/gauge-protocol.md`.
//!
//! One datagram carries one frame: a 16-byte header and up to [`MAX_SAMPLES_PER_FRAME`] samples of
//! 28 bytes. A lost datagram is a loss of whole samples; there is no stream to resynchronise. The
//! decoder checks everything (length, magic, version, CRC-32, every field) and never panics; a bad
//! frame is a typed error for the caller to count and drop.

use thiserror::Error;

/// `b"FCDG"`: filmcd gauge.
pub const MAGIC: [u8; 4] = *b"FCDG";
/// Wire version written by [`encode_frame`] and the only one [`decode_frame`] accepts.
pub const VERSION: u16 = 1;
/// Header bytes before the first sample.
pub const HEADER_LEN: usize = 16;
/// Bytes per sample.
pub const SAMPLE_LEN: usize = 28;
/// Largest sample count: keeps a frame within one unfragmented Ethernet datagram
/// (1500 MTU − 20 IPv4 − 8 UDP = 1472 bytes; 16 + 52·28 = 1472).
pub const MAX_SAMPLES_PER_FRAME: usize = 52;
/// Largest frame in bytes.
pub const MAX_FRAME_LEN: usize = HEADER_LEN + MAX_SAMPLES_PER_FRAME * SAMPLE_LEN;

/// Direction of the head along the CD for the traverse a sample belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub enum Direction {
    /// Increasing CD position.
    #[default]
    Forward,
    /// Decreasing CD position.
    Reverse,
}

impl Direction {
    /// +1 for forward, −1 for reverse: the sign that maps lane order onto time order.
    pub fn sign(self) -> f64 {
        match self {
            Direction::Forward => 1.0,
            Direction::Reverse => -1.0,
        }
    }
}

/// Per-sample status bits. Bits not defined here are rejected by the v1 decoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct SampleFlags(u8);

impl SampleFlags {
    /// No flag set: a good on-sheet sample.
    pub const NONE: Self = Self(0);
    /// The head's spot is off the sheet (gauge's own sheet detector).
    pub const NO_SHEET: Self = Self(1);
    /// The gauge reports this measurement as unusable.
    pub const GAUGE_FAULT: Self = Self(2);
    /// Last sample of its traverse; lets the receiver complete the traverse without waiting.
    pub const END_OF_TRAVERSE: Self = Self(4);
    const DEFINED: u8 = 0b111;

    /// Flags from raw bits; `None` if an undefined bit is set.
    pub fn from_bits(bits: u8) -> Option<Self> {
        (bits & !Self::DEFINED == 0).then_some(Self(bits))
    }
    /// Raw bits.
    pub fn bits(self) -> u8 {
        self.0
    }
    /// Whether every bit of `other` is set.
    pub fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }
    /// Union of both sets of flags.
    pub fn with(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
}

/// One gauge measurement.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GaugeSample {
    /// Traverse counter, increasing by one per traverse (wraps are not expected within a run).
    pub traverse: u32,
    /// Direction of this traverse.
    pub direction: Direction,
    /// Sample number within the traverse, from 0, in scan (time) order.
    pub seq: u32,
    /// CD position of the spot centre in the gauge frame, mm.
    pub cd_mm: f32,
    /// Process time of the measurement, µs.
    pub timestamp_us: u64,
    /// Thickness, µm.
    pub value_um: f32,
    /// Status bits.
    pub flags: SampleFlags,
}

/// Why a frame was rejected by [`decode_frame`].
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum GaugeFrameError {
    #[error("frame truncated: {len} bytes, need {need}")]
    Truncated { len: usize, need: usize },
    #[error("bad magic {0:02x?}")]
    BadMagic([u8; 4]),
    #[error("unsupported gauge frame version {0} (this decoder reads {VERSION})")]
    UnsupportedVersion(u16),
    #[error("frame claims {0} samples, at most {MAX_SAMPLES_PER_FRAME} allowed")]
    TooManySamples(usize),
    #[error("frame is {len} bytes but its header implies {expected}")]
    LengthMismatch { len: usize, expected: usize },
    #[error("checksum mismatch: header {header:#010x}, computed {computed:#010x}")]
    ChecksumMismatch { header: u32, computed: u32 },
    #[error("output holds {capacity} samples, frame has {count}")]
    OutputTooSmall { count: usize, capacity: usize },
    #[error("sample {index}: direction byte {value} is not 0 or 1")]
    BadDirection { index: usize, value: u8 },
    #[error("sample {index}: undefined flag or reserved bits set")]
    ReservedBits { index: usize },
    #[error("sample {index}: position or value is not a finite number")]
    NonFinite { index: usize },
}

/// Why [`encode_frame`] refused to write a frame.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum GaugeEncodeError {
    #[error("{0} samples do not fit one frame (at most {MAX_SAMPLES_PER_FRAME})")]
    TooManySamples(usize),
    #[error("buffer holds {capacity} bytes, frame needs {need}")]
    BufferTooSmall { need: usize, capacity: usize },
    #[error("sample {index}: position or value is not a finite number")]
    NonFinite { index: usize },
}

/// Header of a decoded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameInfo {
    /// Sender's datagram counter (gaps mean lost datagrams).
    pub frame_seq: u32,
    /// Samples written to the output slice.
    pub count: usize,
}

/// Encodes `samples` as one frame into `buf`; returns the frame length in bytes.
pub fn encode_frame(
    frame_seq: u32,
    samples: &[GaugeSample],
    buf: &mut [u8],
) -> Result<usize, GaugeEncodeError> {
    if samples.len() > MAX_SAMPLES_PER_FRAME {
        return Err(GaugeEncodeError::TooManySamples(samples.len()));
    }
    let need = HEADER_LEN + samples.len() * SAMPLE_LEN;
    if buf.len() < need {
        return Err(GaugeEncodeError::BufferTooSmall {
            need,
            capacity: buf.len(),
        });
    }
    if let Some(index) = samples
        .iter()
        .position(|s| !s.cd_mm.is_finite() || !s.value_um.is_finite())
    {
        return Err(GaugeEncodeError::NonFinite { index });
    }
    let frame = &mut buf[..need];
    frame[0..4].copy_from_slice(&MAGIC);
    frame[4..6].copy_from_slice(&VERSION.to_le_bytes());
    // Bounded by MAX_SAMPLES_PER_FRAME above, so the cast is exact.
    frame[6..8].copy_from_slice(&(samples.len() as u16).to_le_bytes());
    frame[8..12].copy_from_slice(&frame_seq.to_le_bytes());
    for (s, out) in samples
        .iter()
        .zip(frame[HEADER_LEN..].chunks_exact_mut(SAMPLE_LEN))
    {
        out[0..4].copy_from_slice(&s.traverse.to_le_bytes());
        out[4..8].copy_from_slice(&s.seq.to_le_bytes());
        out[8..16].copy_from_slice(&s.timestamp_us.to_le_bytes());
        out[16..20].copy_from_slice(&s.cd_mm.to_le_bytes());
        out[20..24].copy_from_slice(&s.value_um.to_le_bytes());
        out[24] = match s.direction {
            Direction::Forward => 0,
            Direction::Reverse => 1,
        };
        out[25] = s.flags.bits();
        out[26..28].copy_from_slice(&[0, 0]);
    }
    let crc = frame_crc(frame);
    frame[12..16].copy_from_slice(&crc.to_le_bytes());
    Ok(need)
}

/// Decodes one frame into `out`; returns the number of samples written.
pub fn decode_frame(bytes: &[u8], out: &mut [GaugeSample]) -> Result<usize, GaugeFrameError> {
    decode_frame_info(bytes, out).map(|info| info.count)
}

/// Like [`decode_frame`], also returning the header's frame counter. On error the contents of
/// `out` are unspecified and must be ignored.
pub fn decode_frame_info(
    bytes: &[u8],
    out: &mut [GaugeSample],
) -> Result<FrameInfo, GaugeFrameError> {
    let Some(header) = bytes.first_chunk::<HEADER_LEN>() else {
        return Err(GaugeFrameError::Truncated {
            len: bytes.len(),
            need: HEADER_LEN,
        });
    };
    let magic = [header[0], header[1], header[2], header[3]];
    if magic != MAGIC {
        return Err(GaugeFrameError::BadMagic(magic));
    }
    let version = u16::from_le_bytes([header[4], header[5]]);
    if version != VERSION {
        return Err(GaugeFrameError::UnsupportedVersion(version));
    }
    let count = usize::from(u16::from_le_bytes([header[6], header[7]]));
    if count > MAX_SAMPLES_PER_FRAME {
        return Err(GaugeFrameError::TooManySamples(count));
    }
    let expected = HEADER_LEN + count * SAMPLE_LEN;
    if bytes.len() < expected {
        return Err(GaugeFrameError::Truncated {
            len: bytes.len(),
            need: expected,
        });
    }
    if bytes.len() > expected {
        return Err(GaugeFrameError::LengthMismatch {
            len: bytes.len(),
            expected,
        });
    }
    let frame_seq = u32::from_le_bytes([header[8], header[9], header[10], header[11]]);
    let stated = u32::from_le_bytes([header[12], header[13], header[14], header[15]]);
    let computed = frame_crc(bytes);
    if stated != computed {
        return Err(GaugeFrameError::ChecksumMismatch {
            header: stated,
            computed,
        });
    }
    if out.len() < count {
        return Err(GaugeFrameError::OutputTooSmall {
            count,
            capacity: out.len(),
        });
    }
    for (index, (raw, slot)) in bytes[HEADER_LEN..]
        .chunks_exact(SAMPLE_LEN)
        .zip(out.iter_mut())
        .enumerate()
    {
        *slot = decode_sample(index, raw)?;
    }
    Ok(FrameInfo { frame_seq, count })
}

fn decode_sample(index: usize, raw: &[u8]) -> Result<GaugeSample, GaugeFrameError> {
    let Some(r) = raw.first_chunk::<SAMPLE_LEN>() else {
        return Err(GaugeFrameError::Truncated {
            len: raw.len(),
            need: SAMPLE_LEN,
        });
    };
    let u32_at = |o: usize| u32::from_le_bytes([r[o], r[o + 1], r[o + 2], r[o + 3]]);
    let direction = match r[24] {
        0 => Direction::Forward,
        1 => Direction::Reverse,
        value => return Err(GaugeFrameError::BadDirection { index, value }),
    };
    let flags = SampleFlags::from_bits(r[25]).ok_or(GaugeFrameError::ReservedBits { index })?;
    if r[26] != 0 || r[27] != 0 {
        return Err(GaugeFrameError::ReservedBits { index });
    }
    let cd_mm = f32::from_bits(u32_at(16));
    let value_um = f32::from_bits(u32_at(20));
    if !cd_mm.is_finite() || !value_um.is_finite() {
        return Err(GaugeFrameError::NonFinite { index });
    }
    let mut ts = [0u8; 8];
    ts.copy_from_slice(&r[8..16]);
    Ok(GaugeSample {
        traverse: u32_at(0),
        direction,
        seq: u32_at(4),
        cd_mm,
        timestamp_us: u64::from_le_bytes(ts),
        value_um,
        flags,
    })
}

/// CRC-32 over the frame minus its own checksum field: CRC-32/ISO-HDLC (IEEE 802.3, zlib's:
/// polynomial 0x04C11DB7 reflected, init and xorout 0xFFFFFFFF), which is what crc32fast
/// computes.
fn frame_crc(frame: &[u8]) -> u32 {
    let head = frame.get(..12).unwrap_or(frame);
    let tail = frame.get(HEADER_LEN..).unwrap_or(&[]);
    let mut h = crc32fast::Hasher::new();
    h.update(head);
    h.update(tail);
    h.finalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_matches_the_standard_check_value() {
        // The CRC-32/ISO-HDLC check value of "123456789": the variant the gauge protocol
        // specifies (docs), whatever computes it.
        assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn frame_crc_is_the_documented_one() {
        // The example frame of docs/gauge-protocol.md, whose crc32 field zlib computes.
        let sample = GaugeSample {
            traverse: 7,
            direction: Direction::Forward,
            seq: 0,
            cd_mm: 100.0,
            timestamp_us: 1_000_000,
            value_um: 25.0,
            flags: SampleFlags::NONE,
        };
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode_frame(42, &[sample], &mut buf).unwrap();
        assert_eq!(n, HEADER_LEN + SAMPLE_LEN);
        assert_eq!(buf[12..16], 0xEE77_2C1Eu32.to_le_bytes());
    }

    #[test]
    fn max_frame_fits_one_ethernet_datagram() {
        assert_eq!(MAX_FRAME_LEN, 1472);
    }
}
