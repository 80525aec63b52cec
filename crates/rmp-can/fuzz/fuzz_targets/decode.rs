//! Fuzz target: arbitrary bytes as a stream of frames through every decoder and the status
//! assembler. See `../check.rs` for the checked properties; the saved corpus in
//! `../corpus/decode` replays under plain `cargo test` (`tests/fuzz_corpus.rs`).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../check.rs"]
mod check;

fuzz_target!(|data: &[u8]| {
    check::check(data);
});
