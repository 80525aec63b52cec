//! Replays the saved fuzz corpus (`fuzz/corpus/decode`, grown by `cargo fuzz run decode` and
//! minimised with `cargo fuzz cmin`) through the same check the fuzz target runs, so every input
//! the fuzzer found interesting stays a regression test under plain `cargo test`.

#[path = "../fuzz/check.rs"]
mod fuzz_check;

#[test]
fn saved_fuzz_corpus_replays_clean() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/decode");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.expect("corpus entry").path();
        let data = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let result = std::panic::catch_unwind(|| fuzz_check::check(&data));
        assert!(
            result.is_ok(),
            "corpus input {} fails the check",
            path.display()
        );
        count += 1;
    }
    assert!(
        count >= 4,
        "corpus at {} has only {count} inputs",
        dir.display()
    );
}
