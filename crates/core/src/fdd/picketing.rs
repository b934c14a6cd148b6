//! Picketing: the setpoint profile alternating zone to zone (high, low, high, …), the pattern a
//! CD controller makes when it tries to correct what its actuators cannot resolve — a zone map
//! misaligned with the bolts' true responses, a model narrower than the line's. The film gains
//! nothing from it and the bolts wear; operators know it by the picket-fence look of the bar
//! chart.
//!
//! The measure is the second difference of the setpoints, dᵢ = uᵢ − (uᵢ₋₁ + uᵢ₊₁)/2, on zones
//! whose both neighbours are judged too (a zone at an edge or beside one held off control has
//! none). Picketing is a run of at least `min_zones` consecutive zones whose dᵢ alternate in sign
//! with |dᵢ| ≥ `amplitude_pct`: a smooth bow or a single step has runs of one or two. Pure and
//! allocation-free.

/// When a run counts as picketing (`[fdd] picketing_amplitude_pct`, `picketing_min_zones`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PicketingLimits {
    /// Smallest |second difference| of a zone in the run, % of output.
    pub amplitude_pct: f64,
    /// Fewest consecutive alternating zones.
    pub min_zones: usize,
}

/// The longest picketing run (0-based zones, inclusive) and its largest |dᵢ|.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PicketRun {
    pub first: usize,
    pub last: usize,
    pub amplitude_pct: f64,
}

/// The longest run of alternating second differences in `setpoints_pct` (ties: the larger
/// amplitude), over the zones `judged` says are; `None` below the limits. Non-finite
/// setpoints break a run.
pub fn find_picketing(
    setpoints_pct: &[f64],
    judged: impl Fn(usize) -> bool,
    limits: &PicketingLimits,
) -> Option<PicketRun> {
    let n = setpoints_pct.len();
    let second_difference = |i: usize| -> Option<f64> {
        if i == 0 || i + 1 >= n || !(judged(i - 1) && judged(i) && judged(i + 1)) {
            return None;
        }
        let u = setpoints_pct;
        let d = u[i] - 0.5 * (u[i - 1] + u[i + 1]);
        (d.is_finite() && d.abs() >= limits.amplitude_pct).then_some(d)
    };
    let mut best: Option<PicketRun> = None;
    let mut run: Option<(PicketRun, f64)> = None;
    let close = |run: Option<(PicketRun, f64)>, best: &mut Option<PicketRun>| {
        if let Some((r, _)) = run {
            let len = r.last - r.first + 1;
            let better = best.is_none_or(|b| {
                let bl = b.last - b.first + 1;
                len > bl || (len == bl && r.amplitude_pct > b.amplitude_pct)
            });
            if len >= limits.min_zones.max(1) && better {
                *best = Some(r);
            }
        }
    };
    for i in 0..n {
        let Some(d) = second_difference(i) else {
            close(run.take(), &mut best);
            continue;
        };
        run = match run {
            Some((mut r, prev)) if prev * d < 0.0 => {
                r.last = i;
                r.amplitude_pct = r.amplitude_pct.max(d.abs());
                Some((r, d))
            }
            other => {
                close(other, &mut best);
                Some((
                    PicketRun {
                        first: i,
                        last: i,
                        amplitude_pct: d.abs(),
                    },
                    d,
                ))
            }
        };
    }
    close(run, &mut best);
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: PicketingLimits = PicketingLimits {
        amplitude_pct: 2.0,
        min_zones: 4,
    };

    fn all(_: usize) -> bool {
        true
    }

    #[test]
    fn an_alternating_stretch_is_found_with_its_zones_and_amplitude() {
        // Smooth, then zones 5..=11 alternate by ±3 %, then smooth.
        let mut u: Vec<f64> = (0..16).map(|i| 50.0 + 0.3 * i as f64).collect();
        for (k, z) in (5..=11).enumerate() {
            u[z] += if k % 2 == 0 { 3.0 } else { -3.0 };
        }
        let r = find_picketing(&u, all, &LIMITS).expect("picketing");
        assert_eq!((r.first, r.last), (5, 11));
        assert!((r.amplitude_pct - 6.0).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn a_bow_a_step_and_small_ripple_are_not_picketing() {
        let bow: Vec<f64> = (0..49)
            .map(|i| 50.0 + 8.0 * ((i as f64 - 24.0) / 24.0).powi(2))
            .collect();
        assert_eq!(find_picketing(&bow, all, &LIMITS), None);
        let step: Vec<f64> = (0..49).map(|i| if i < 20 { 45.0 } else { 55.0 }).collect();
        assert_eq!(
            find_picketing(&step, all, &LIMITS),
            None,
            "a step has a run of two"
        );
        let ripple: Vec<f64> = (0..49)
            .map(|i| 50.0 + if i % 2 == 0 { 0.9 } else { -0.9 })
            .collect();
        assert_eq!(find_picketing(&ripple, all, &LIMITS), None, "|d| 1.8 < 2");
    }

    #[test]
    fn zones_not_judged_break_a_run_and_too_short_runs_are_ignored() {
        let u: Vec<f64> = (0..12)
            .map(|i| 50.0 + if i % 2 == 0 { 2.0 } else { -2.0 })
            .collect();
        assert_eq!(
            find_picketing(&u, all, &LIMITS).map(|r| (r.first, r.last)),
            Some((1, 10))
        );
        // Zone 5 held off control: the runs either side are 1..=3 and 7..=10.
        let r = find_picketing(&u, |z| z != 5, &LIMITS).expect("the right run");
        assert_eq!((r.first, r.last), (7, 10));
        let five = PicketingLimits {
            min_zones: 5,
            ..LIMITS
        };
        assert_eq!(find_picketing(&u, |z| z != 5, &five), None);
        let mut nan = u.clone();
        nan[6] = f64::NAN;
        assert_eq!(
            find_picketing(&nan, all, &LIMITS).map(|r| (r.first, r.last)),
            Some((1, 4)),
            "a NaN breaks the run around it"
        );
    }
}
