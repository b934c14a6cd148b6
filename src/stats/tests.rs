use super::*;

fn filled(values_ns: impl Iterator<Item = u64>) -> Timing {
    let mut t = Timing::new();
    for v in values_ns {
        t.record(v);
    }
    t
}

#[test]
fn summary_reports_min_mean_p99_max() {
    let mut t = filled((1..=100u64).map(|i| i * 1000));
    t.refresh_p99();
    let s = t.summary();
    assert_eq!(s.samples, 100);
    assert_eq!(s.min_us, 1.0);
    assert_eq!(s.max_us, 100.0);
    assert_eq!(s.mean_us, 50.5);
    assert!((s.p99_us - 99.0).abs() < 1.0, "p99 {}", s.p99_us);
}

#[test]
fn p99_is_as_of_the_last_refresh_while_the_other_figures_are_current() {
    let mut t = filled(std::iter::repeat_n(1_000, 100));
    t.refresh_p99();
    for _ in 0..100 {
        t.record(50_000);
    }
    let s = t.summary();
    assert_eq!(s.samples, 200);
    assert_eq!(s.max_us, 50.0);
    assert_eq!(s.mean_us, 25.5);
    assert!((s.p99_us - 1.0).abs() < 0.02, "stale p99 {}", s.p99_us);
    t.refresh_p99();
    assert!((t.summary().p99_us - 50.0).abs() < 0.5);
}

#[test]
fn p99_stays_within_min_and_max_despite_bucket_rounding() {
    // 100_001 ns rounds up to its bucket's upper edge in a 2-digit histogram.
    let mut t = filled(std::iter::repeat_n(100_001, 10));
    t.refresh_p99();
    let s = t.summary();
    assert_eq!((s.min_us, s.p99_us, s.max_us), (100.001, 100.001, 100.001));
}

#[test]
fn an_empty_timing_summarises_to_zeros() {
    let mut t = Timing::new();
    t.refresh_p99();
    assert_eq!(t.summary(), TimingSummary::default());
    t.record(5);
    t.reset();
    assert_eq!(t.summary(), TimingSummary::default());
}

/// Over `every` cycles, which cycle counts refresh which histogram.
fn schedule(every: u64, cycles: std::ops::RangeInclusive<u64>) -> Vec<(u64, usize)> {
    cycles
        .filter_map(|c| p99_refresh_due(c, every).map(|h| (c, h)))
        .collect()
}

#[test]
fn each_histogram_is_refreshed_once_in_the_cycles_ending_at_a_publication() {
    for every in [10u64, 11, 100, 1000] {
        for publication in [every, 5 * every] {
            let due = schedule(every, publication - every + 1..=publication);
            let mut seen: Vec<usize> = due.iter().map(|&(_, h)| h).collect();
            seen.sort_unstable();
            assert_eq!(seen, (0..HISTOGRAMS).collect::<Vec<_>>(), "every {every}");
            let first = publication - HISTOGRAMS as u64 + 1;
            assert!(due.iter().all(|&(c, _)| (first..=publication).contains(&c)));
            assert_eq!(due.last().map(|&(c, _)| c), Some(publication));
        }
    }
}

#[test]
fn with_close_publications_the_histograms_take_turns_every_cycle() {
    for every in [1u64, 3, 9] {
        let due = schedule(every, 1..=2 * HISTOGRAMS as u64);
        assert_eq!(due.len(), 2 * HISTOGRAMS, "one refresh every cycle");
        for window in due.windows(HISTOGRAMS) {
            let mut seen: Vec<usize> = window.iter().map(|&(_, h)| h).collect();
            seen.sort_unstable();
            assert_eq!(seen, (0..HISTOGRAMS).collect::<Vec<_>>());
        }
    }
}
