//! Replays the saved fuzz corpus (`fuzz/corpus/decode`, grown by `cargo fuzz run decode` and
//! minimised with `cargo fuzz cmin`) through the same check the fuzz target runs, so every input
//! the fuzzer found interesting stays a regression test under plain `cargo test`.

#[path = "../fuzz/check.rs"]
mod fuzz_check;

/// Inputs in the saved corpus (the files git tracks under `fuzz/corpus/decode`). A replay that
/// finds another number lost inputs or gained untracked ones: update this after `cargo fuzz cmin`.
const CORPUS_INPUTS: usize = 174;

#[test]
fn saved_fuzz_corpus_replays_clean() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/decode");
    let mut count = 0;
    let mut total = fuzz_check::Reached::default();
    let mut with_snapshot = 0;
    for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.expect("corpus entry").path();
        let data = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let reached = std::panic::catch_unwind(|| fuzz_check::check(&data))
            .unwrap_or_else(|_| panic!("corpus input {} fails the check", path.display()));
        total.frames += reached.frames;
        total.decoded += reached.decoded;
        total.snapshots += reached.snapshots;
        with_snapshot += usize::from(reached.snapshots > 0);
        count += 1;
    }
    println!(
        "fuzz corpus: {count} inputs, {} frames, {} decoded, {} snapshots checked ({with_snapshot} inputs reach the snapshot check)",
        total.frames, total.decoded, total.snapshots
    );
    assert_eq!(
        count,
        CORPUS_INPUTS,
        "corpus at {} has {count} inputs, {CORPUS_INPUTS} are tracked",
        dir.display()
    );
    assert!(total.decoded > 0, "no corpus frame decoded");
    assert!(
        with_snapshot > 0,
        "no corpus input reaches the snapshot check ({} frames)",
        total.frames
    );
}
