//! Which lanes take part in the fit, and the CD 2σ figure of merit.

use super::config::ControlModel;
use super::{HoldReason, ZoneState};

/// Zone whose response peaks nearest to lane `lane` (0-based), from
/// [`ControlModel::centre_lane`]; a lane half-way between two centres goes to the upper zone.
pub fn owner_zone(model: &ControlModel, lane: usize) -> usize {
    let x = lane as f64;
    if let Some(c) = model.zone_centres.as_deref().filter(|c| !c.is_empty()) {
        // First centre at or beyond the lane; the nearer of it and the one before.
        let i = c.partition_point(|&v| v < x);
        return match i {
            0 => 0,
            i if i >= c.len() => c.len() - 1,
            i if x - c[i - 1] < c[i] - x => i - 1,
            i => i,
        };
    }
    let n = (x + 1.0 - model.centre_offset) / model.lanes_per_zone - 1.0;
    let n = n.round();
    if n <= 0.0 {
        0
    } else {
        (n as usize).min(model.zones - 1)
    }
}

/// Marks the controlled lanes: those not owned by an edge zone (the trimmed film edges are left
/// open-loop, as in thesis §5.3). `out` has one entry per lane.
pub fn controlled_lanes(model: &ControlModel, roles: &[ZoneState], out: &mut [bool]) {
    for (lane, o) in out.iter_mut().enumerate() {
        *o = roles
            .get(owner_zone(model, lane))
            .is_some_and(|r| *r != ZoneState::Edge);
    }
}

/// Fit weight per lane: 1 for a controlled, valid lane with a finite value, else 0.
/// Returns (usable lanes, controlled lanes).
pub(crate) fn lane_weights(
    model: &ControlModel,
    roles: &[ZoneState],
    profile: &[f64],
    valid: &[bool],
    weights: &mut [f64],
) -> (usize, usize) {
    let (mut usable, mut controlled) = (0, 0);
    for (lane, w) in weights.iter_mut().enumerate() {
        let is_controlled = roles[owner_zone(model, lane)] != ZoneState::Edge;
        let ok = is_controlled && valid[lane] && profile[lane].is_finite();
        controlled += usize::from(is_controlled);
        usable += usize::from(ok);
        *w = if ok { 1.0 } else { 0.0 };
    }
    (usable, controlled)
}

/// The fit weights of a controller step ([`lane_weights`]), or why the step must hold: no zone
/// is automatic, or fewer than half of the controlled lanes (rounded up, at least one) are
/// usable.
pub(crate) fn step_weights(
    model: &ControlModel,
    roles: &[ZoneState],
    profile: &[f64],
    valid: &[bool],
    weights: &mut [f64],
) -> Result<(), HoldReason> {
    if roles.iter().all(|r| r.is_held()) {
        return Err(HoldReason::NoAutoZones);
    }
    let (usable, controlled) = lane_weights(model, roles, profile, valid, weights);
    let needed = controlled.div_ceil(2).max(1);
    if usable < needed {
        return Err(HoldReason::TooFewValidLanes {
            valid: usable,
            controlled,
            needed,
        });
    }
    Ok(())
}

/// CD 2σ: twice the standard deviation (about their own mean) of the masked lanes, or `None`
/// when fewer than two lanes are selected or a selected value is not finite.
pub fn two_sigma(profile: &[f64], mask: &[bool]) -> Option<f64> {
    let selected = || {
        profile
            .iter()
            .zip(mask)
            .filter(|(_, m)| **m)
            .map(|(v, _)| *v)
    };
    let n = selected().count();
    if n < 2 || selected().any(|v| !v.is_finite()) {
        return None;
    }
    let mean = selected().sum::<f64>() / n as f64;
    let var = selected().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n as f64 - 1.0);
    Some(2.0 * var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_zone_owns_its_block_of_lanes() {
        let m = ControlModel::thesis_49(0.5, 2);
        // Zones are centred on their own 5 lanes: zone 0 owns lanes 0..5, zone 48 owns 240..245.
        assert_eq!(owner_zone(&m, 0), 0);
        assert_eq!(owner_zone(&m, 4), 0);
        assert_eq!(owner_zone(&m, 5), 1);
        assert_eq!(owner_zone(&m, 244), 48);
    }

    #[test]
    fn with_a_centre_table_each_lane_belongs_to_the_nearest_centre() {
        let line = ControlModel::thesis_49(0.5, 2);
        let mut table: Vec<f64> = (0..49).map(|n| line.centre_lane(n)).collect();
        let straight = ControlModel {
            zone_centres: Some(table.clone()),
            ..line.clone()
        };
        for lane in 0..245 {
            assert_eq!(
                owner_zone(&straight, lane),
                owner_zone(&line, lane),
                "lane {lane}"
            );
        }
        // Necked in: zone 0 at lane 4, zone 1 at 9.5 (zone 2 stays at 12): lane 6 is nearer zone 0,
        // 7 and 10 zone 1, 11 zone 2.
        table[0] = 4.0;
        table[1] = 9.5;
        let bent = ControlModel {
            zone_centres: Some(table),
            ..line
        };
        assert_eq!(owner_zone(&bent, 0), 0);
        assert_eq!(owner_zone(&bent, 6), 0);
        assert_eq!(owner_zone(&bent, 7), 1);
        assert_eq!(owner_zone(&bent, 10), 1);
        assert_eq!(owner_zone(&bent, 11), 2);
        assert_eq!(owner_zone(&bent, 244), 48);
        // Half-way between two centres goes to the upper zone, as the straight line rounds.
        let mut tie = bent.clone();
        if let Some(c) = tie.zone_centres.as_mut() {
            c[0] = 4.0;
            c[1] = 8.0;
        }
        assert_eq!(owner_zone(&tie, 6), 1);
        assert_eq!(owner_zone(&tie, 5), 0);
    }

    #[test]
    fn edge_zones_remove_their_lanes_from_control() {
        let m = ControlModel::thesis_49(0.5, 2);
        let mut roles = vec![ZoneState::Auto; 49];
        roles[0] = ZoneState::Edge;
        roles[48] = ZoneState::Edge;
        let mut mask = vec![false; 245];
        controlled_lanes(&m, &roles, &mut mask);
        assert_eq!(mask.iter().filter(|c| **c).count(), 245 - 10);
        assert!(!mask[4] && mask[5] && mask[239] && !mask[240]);
    }

    #[test]
    fn two_sigma_of_plus_minus_one_is_about_two() {
        let p: Vec<f64> = (0..100)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let s = two_sigma(&p, &[true; 100]).unwrap();
        assert!((s - 2.0 * (100.0f64 / 99.0).sqrt()).abs() < 1e-12);
        let mut q = p.clone();
        q[3] = f64::NAN;
        assert_eq!(two_sigma(&q, &[true; 100]), None);
    }
}
