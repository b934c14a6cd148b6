//! Property tests of every decoder and parser of outside data and of their encoders: no panic
//! on any input, only the documented errors, and round trips. Bounded and reproducible: each
//! property runs a fixed number of cases from a fixed seed and writes no failure files (a
//! failing case is printed; add it to the corpus or as a named test).

mod inputs;
mod wire;

use proptest::test_runner::{Config, RngSeed};

/// `cases` cases from the suite's fixed seed.
pub fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x0018_2026),
        failure_persistence: None,
        ..Config::default()
    }
}
