//! The committed fuzz corpus (`fuzz/corpus/<target>/`, seeds and every input that once crashed)
//! through every target's code, as in `cargo fuzz run`, so CI keeps the targets and their fixes
//! honest without fuzzing.

#[path = "../fuzz/harness.rs"]
mod harness;

use std::path::Path;

#[test]
fn every_corpus_input_goes_through_its_target_without_a_panic() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    for (name, target) in harness::TARGETS {
        let dir = root.join(name);
        let mut inputs: Vec<_> = std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())).map(|e| e.expect("corpus entry").path()).collect();
        inputs.sort();
        assert!(!inputs.is_empty(), "{}: no corpus", dir.display());
        for input in inputs {
            let bytes = std::fs::read(&input).expect("corpus file");
            if std::panic::catch_unwind(|| target(&bytes)).is_err() {
                panic!("{name}: {} panicked", input.display());
            }
        }
    }
}
