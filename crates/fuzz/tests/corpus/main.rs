//! Every fuzz-target body over its committed corpus (`fuzz/corpus/<target>/`): the seeds and
//! every input that ever failed. A body panics on a finding, so this fails with the file named.

mod seeds;

use filmcd_fuzz::{TARGETS, corpus_dir};

#[test]
fn every_target_passes_its_corpus() {
    let mut total = 0;
    for (name, body) in TARGETS {
        let dir = corpus_dir(name);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "{}: no seeds", dir.display());
        for f in files {
            let data = std::fs::read(&f).unwrap();
            let run = std::panic::catch_unwind(|| body(&data));
            assert!(run.is_ok(), "{name}: {} fails", f.display());
            total += 1;
        }
    }
    assert!(total >= 2 * TARGETS.len(), "{total} inputs");
}

/// Empty, tiny and all-ones inputs: each body's decoder refuses them with its typed error.
#[test]
fn bodies_take_degenerate_inputs_quietly() {
    for (name, body) in TARGETS {
        for data in [&b""[..], b"\0", b"{}", b"[[event]]", &[0xFF; 64]] {
            assert!(
                std::panic::catch_unwind(|| body(data)).is_ok(),
                "{name} on {data:?}"
            );
        }
    }
}
