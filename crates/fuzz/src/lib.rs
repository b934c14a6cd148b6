//! Fuzz-target bodies: one plain function per decoder or parser that takes outside data, each
//! taking arbitrary bytes and asserting what the decoder documents — never a panic, only its
//! typed errors, and for what it accepts, agreement with its encoder. `tests/corpus.rs` runs
//! every body over the committed corpus (`fuzz/corpus/<target>/`: seeds and every input that
//! ever failed) on stable in `cargo test`; the cargo-fuzz crate in `fuzz/` drives the same
//! bodies under libFuzzer (docs/fuzzing.md).
//!
//! A body panics only on a finding: that input goes into the corpus with the fix.

mod bodies;

pub use bodies::*;

/// A fuzz-target body.
pub type Body = fn(&[u8]);

/// Every target by its corpus folder's name.
pub const TARGETS: &[(&str, Body)] = &[
    ("gauge_frame", fuzz_gauge_frame),
    ("cannelloni_stream", fuzz_cannelloni_stream),
    ("can_frame", fuzz_can_frame),
    ("control_request", fuzz_control_request),
    ("line_toml", fuzz_line_toml),
    ("control_model_file", fuzz_control_model_file),
    ("state_space_file", fuzz_state_space_file),
    ("fdd_design_file", fuzz_fdd_design_file),
    ("state_file", fuzz_state_file),
    ("scenario_file", fuzz_scenario_file),
];

/// The corpus folder of `target`, from this crate's manifest folder.
pub fn corpus_dir(target: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fuzz/corpus")
        .join(target)
}
