//! The first-principles line's own steady-state response to each zone, found on the line model
//! itself: the plant's truth for judging a loop (the truth log's header), not a model of it.

use super::state::FirstPrinciplesLine;

/// Step of the central differences, % of heater output: large enough that the settled profile's
/// change stands far above its round-off, small enough that the line's curvature (the
/// viscosity's exponential law, the draws) stays below 1 % of the response (tests below).
pub const RESPONSE_STEP_PCT: f64 = 1.0;

impl FirstPrinciplesLine {
    /// The settled final profile's response (% of mean per lane) to 1 % on each zone around the
    /// reference outputs, under the current inputs: for zone j, the line settled with
    /// u_ref ± `step_pct` on j and u_ref elsewhere, differenced and divided by 2·`step_pct`.
    /// One column per zone, each one value per lane. Takes 2N settles of a copy of the line;
    /// the line itself is not changed.
    pub fn steady_state_response(&self, step_pct: f64) -> Vec<Vec<f64>> {
        let reference = self.p.die.reference_pct;
        let mut line = self.clone();
        let mut settled_pct = |u: &dyn Fn(usize) -> f64| -> Vec<f64> {
            for (j, x) in line.bolts.lagged_mut().iter_mut().enumerate() {
                *x = u(j);
            }
            line.settle();
            (0..line.p.lanes).map(|l| line.profile_pct(l)).collect()
        };
        (0..self.p.zones)
            .map(|zone| {
                let at =
                    |delta: f64| move |j: usize| reference + if j == zone { delta } else { 0.0 };
                let up = settled_pct(&at(step_pct));
                let down = settled_pct(&at(-step_pct));
                up.iter()
                    .zip(&down)
                    .map(|(a, b)| (a - b) / (2.0 * step_pct))
                    .collect()
            })
            .collect()
    }
}

impl FirstPrinciplesLine {
    /// Each zone's response peak (`peak_lane` of `steady_state_response`) as the gauge's lane
    /// map sees it: lanes there are equal parts of the sheet between its edges, while the
    /// line's lanes are material strips whose widths the neck-in and the draws have changed.
    /// The zone → lane centre table a bump test on the line would measure at these inputs.
    pub fn gauge_zone_centres(&self, step_pct: f64) -> Vec<f64> {
        self.steady_state_response(step_pct)
            .iter()
            .map(|c| self.gauge_lane(peak_lane(c)))
            .collect()
    }

    /// A fractional material lane's position as a gauge lane (0-based, lane i centred at i).
    fn gauge_lane(&self, lane: f64) -> f64 {
        let e = self.edges_mm();
        let lanes = self.p.lanes;
        let centre = |j: usize| 0.5 * (e[j] + e[j + 1]);
        let j = (lane.floor().max(0.0) as usize).min(lanes - 1);
        let next = (j + 1).min(lanes - 1);
        let pos = centre(j) + (lane - j as f64) * (centre(next) - centre(j));
        let width = e[lanes];
        pos / width * lanes as f64 - 0.5
    }
}

/// Lane (0-based, fractional) at which a response column peaks: its largest entry, refined by
/// the parabola through it and its two neighbours.
pub fn peak_lane(column: &[f64]) -> f64 {
    let Some((i, _)) = column.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) else {
        return 0.0;
    };
    if i == 0 || i + 1 >= column.len() {
        return i as f64;
    }
    let (l, c, r) = (column[i - 1], column[i], column[i + 1]);
    let curvature = l - 2.0 * c + r;
    if curvature < 0.0 {
        i as f64 + 0.5 * (l - r) / curvature
    } else {
        i as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::line::fp::FpParams;

    #[test]
    fn peak_lane_is_refined_between_lanes() {
        assert_eq!(peak_lane(&[0.0, 1.0, 0.0]), 1.0);
        // Samples of −(x − 1.25)²: the parabola's vertex.
        let col: Vec<f64> = (0..4).map(|x| -(x as f64 - 1.25).powi(2)).collect();
        assert!((peak_lane(&col) - 1.25).abs() < 1e-12);
        assert_eq!(peak_lane(&[3.0, 1.0]), 0.0);
    }

    /// The line settled at `u`, % of mean per lane.
    fn settled_pct(line: &FirstPrinciplesLine, u: &[f64]) -> Vec<f64> {
        let mut l = line.clone();
        l.bolts.lagged_mut().copy_from_slice(u);
        l.settle();
        (0..l.p.lanes).map(|j| l.profile_pct(j)).collect()
    }

    #[test]
    fn finite_difference_response_predicts_the_settled_change_of_a_small_step() {
        let (zones, lanes) = (12, 60);
        let line = FirstPrinciplesLine::new(FpParams::sc1(zones, lanes), 0.3, 5).unwrap();
        let gain = line.steady_state_response(RESPONSE_STEP_PCT);
        assert_eq!((gain.len(), gain[0].len()), (zones, lanes));
        let reference = line.p.die.reference_pct;
        let base = settled_pct(&line, &vec![reference; zones]);
        let predict = |du: &[f64]| -> Vec<f64> {
            (0..lanes)
                .map(|l| (0..zones).map(|j| gain[j][l] * du[j]).sum())
                .collect()
        };
        let worst = |du: &[f64]| {
            let u: Vec<f64> = du.iter().map(|d| reference + d).collect();
            let moved = settled_pct(&line, &u);
            let actual: Vec<f64> = moved.iter().zip(&base).map(|(a, b)| a - b).collect();
            let peak = actual.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let err = actual
                .iter()
                .zip(predict(du))
                .fold(0.0f64, |m, (a, p)| m.max((a - p).abs()));
            (err / peak, peak)
        };
        // One zone +2 % (not the differences' step): its own column, to 1 % of the peak.
        let mut du = vec![0.0; zones];
        du[5] = 2.0;
        let (rel, peak) = worst(&du);
        assert!(peak > 0.05, "a 2 % step moves the profile by {peak} %");
        assert!(rel < 0.01, "single zone: error {rel:.4} of the peak");
        // Every zone moved at once (±3 %): superposition of the columns holds too.
        let du: Vec<f64> = (0..zones).map(|j| 3.0 * ((j as f64) * 1.7).sin()).collect();
        let (rel, _) = worst(&du);
        assert!(rel < 0.03, "all zones: error {rel:.4} of the peak");
        // The column peaks at the zone's lanes, a little inward of the straight line (neck-in).
        let centre = peak_lane(&gain[5]);
        let straight = (5.0 + 0.5) * lanes as f64 / zones as f64 - 0.5;
        assert!(
            (centre - straight).abs() < 3.0,
            "centre {centre} vs {straight}"
        );
    }
}
