//! What the benches of `filmcd` and `filmcd-core` share: one quantile rule, so every table in
//! BENCHMARKS.md (and `benches/run-core-benches.sh`'s awk over cyclictest) means the same by p99.

/// Nearest-rank quantile of ascending `sorted` values: the smallest value with at least `q` of
/// the samples at or below it (rank ⌈q·n⌉, at least 1). `q` = 1 gives the maximum. NaN for
/// no samples.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// Nanosecond timings as ascending microseconds, ready for [`quantile`].
pub fn sorted_us(ns: &[u64]) -> Vec<f64> {
    let mut us: Vec<f64> = ns.iter().map(|&n| n as f64 / 1e3).collect();
    us.sort_by(f64::total_cmp);
    us
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v, 0.999), 100.0);
        assert_eq!(quantile(&v, 1.0), 100.0);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&[7.0, 9.0, 10.0], 0.5), 9.0);
        assert!(quantile(&[], 0.5).is_nan());
    }

    #[test]
    fn microseconds_sorted() {
        assert_eq!(sorted_us(&[3000, 1000, 2500]), vec![1.0, 2.5, 3.0]);
    }
}
