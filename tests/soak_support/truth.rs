//! The CD 2σ of the plant's true profile, from its truth log (one log per plant incarnation),
//! over the controlled lanes (not the open-loop edge zones'), as `filmcd demo` judges it.

use std::path::Path;

use filmcd_core::control::{ControlModel, ZoneState, controlled_lanes, two_sigma};
use filmcd_core::truth::{TruthHeader, TruthRecord};

/// (process time s, CD 2σ %) per record. A plant killed mid-write leaves a torn last line:
/// records that do not parse at the end are left out, anywhere else they fail.
pub fn two_sigma_series(
    log: &Path,
    model: &ControlModel,
    edge_zones: usize,
) -> Result<Vec<(f64, f64)>, String> {
    let text = std::fs::read_to_string(log).map_err(|e| format!("{}: {e}", log.display()))?;
    let mut lines = text.lines();
    let head: TruthHeader = serde_json::from_str(lines.next().unwrap_or_default())
        .map_err(|e| format!("{}: header: {e}", log.display()))?;
    let n = head.zones;
    let roles: Vec<ZoneState> = (0..n)
        .map(|z| {
            if z < edge_zones || z + edge_zones >= n {
                ZoneState::Edge
            } else {
                ZoneState::Auto
            }
        })
        .collect();
    let mut mask = vec![false; head.lanes];
    controlled_lanes(model, &roles, &mut mask);
    let lines: Vec<&str> = lines.collect();
    let mut out = Vec::with_capacity(lines.len());
    for (i, l) in lines.iter().enumerate() {
        match serde_json::from_str::<TruthRecord>(l) {
            Ok(r) => {
                if let Some(s) = two_sigma(&r.lane_pct, &mask) {
                    out.push((r.t_s, s));
                }
            }
            Err(_) if i + 1 == lines.len() => {}
            Err(e) => return Err(format!("{}: line {}: {e}", log.display(), i + 2)),
        }
    }
    Ok(out)
}

/// The median of `v` (NaN when empty).
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
