//! The array columns' byte layout (docs/historian.md "Arrays"): a BLOB is the values one after
//! the other, little-endian, no header — `lane_pct` as f32 (4 bytes a lane; the profile's
//! resolution is far coarser than f32's 7 digits), setpoints and the zone profile as f64
//! (8 bytes a zone, exactly what was sent), modes, states and validity as one byte each. The
//! element count is the row's `lanes` or `zones`.

/// f64 values stored as f32 little-endian.
pub fn f32_le(v: &[f64]) -> Vec<u8> {
    let mut out = Vec::with_capacity(v.len() * 4);
    for x in v {
        out.extend_from_slice(&(*x as f32).to_le_bytes());
    }
    out
}

pub fn f64_le(v: &[f64]) -> Vec<u8> {
    let mut out = Vec::with_capacity(v.len() * 8);
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

/// Decodes an f32 BLOB; `None` when its length is not a whole number of values.
pub fn read_f32(b: &[u8]) -> Option<Vec<f32>> {
    if !b.len().is_multiple_of(4) {
        return None;
    }
    Some(
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
    )
}

/// Decodes an f64 BLOB; `None` when its length is not a whole number of values.
pub fn read_f64(b: &[u8]) -> Option<Vec<f64>> {
    if !b.len().is_multiple_of(8) {
        return None;
    }
    Some(
        b.chunks_exact(8)
            .map(|c| {
                let mut a = [0u8; 8];
                a.copy_from_slice(c);
                f64::from_le_bytes(a)
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_round_trip_little_endian() {
        let v = [1.5, -0.25, 1e-3];
        let b = f64_le(&v);
        assert_eq!(&b[..8], &1.5f64.to_le_bytes());
        assert_eq!(read_f64(&b).unwrap(), v);
        let b = f32_le(&v);
        assert_eq!(b.len(), 12);
        assert_eq!(&b[4..8], &(-0.25f32).to_le_bytes());
        assert_eq!(read_f32(&b).unwrap(), [1.5f32, -0.25, 1e-3]);
        assert_eq!(read_f64(&b[..7]), None, "a torn array is refused");
    }
}
