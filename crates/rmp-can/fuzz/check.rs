//! The property the fuzz target checks, shared with the corpus-replay test
//! (`tests/fuzz_corpus.rs`) so that a saved input replays under plain `cargo test`.
//!
//! Input layout: a stream of 11-byte records `[id_hi, id_lo, dlc, d0..d7]`; the id is masked to
//! 11 bits and the DLC to 0..=15. Every record is decoded, re-encoded and pushed through a
//! `StatusAssembler`; nothing may panic, every decodable frame must re-encode to itself (up to
//! the two documented normalisations), and every snapshot must be internally consistent.

use rmp_can::{ConfigCommand, Platform, RawFrame, RmpFrame, StatusAssembler, StatusFrames};

/// How far one input got through the check (the corpus replay asserts that the snapshot check
/// was reached, not only that nothing failed).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Reached {
    /// Records fed to the decoders and the assembler.
    pub frames: usize,
    /// Records that decoded and were re-encoded.
    pub decoded: usize,
    /// Status snapshots the assembler produced and the check rebuilt.
    pub snapshots: usize,
}

/// Runs the check on one fuzz input; panics (which the fuzzer reports) on a violation.
pub fn check(data: &[u8]) -> Reached {
    let platform = Platform::rmp100();
    let mut assembler = StatusAssembler::new(platform);
    let mut reached = Reached::default();
    for rec in data.chunks(11) {
        if rec.len() < 3 {
            break;
        }
        let id = u16::from_be_bytes([rec[0], rec[1]]) & 0x7FF;
        let dlc = rec[2] & 0x0F;
        let mut payload = [0u8; 8];
        let n = (rec.len() - 3).min(8);
        payload[..n].copy_from_slice(&rec[3..3 + n]);
        let frame = match RawFrame::with_dlc(id, dlc, payload) {
            Ok(f) => f,
            Err(e) => panic!("in-range id {id:#x} and dlc {dlc} were rejected: {e}"),
        };
        reached.frames += 1;
        if let Ok(decoded) = RmpFrame::try_from(&frame) {
            reached.decoded += 1;
            let again = decoded.to_raw();
            match decoded {
                // The CU ignores a shutdown's payload; it re-encodes as 8 zero bytes.
                RmpFrame::Shutdown(_) => assert_eq!(again.id(), 0x412),
                // Configuration "none" ignores its value; it re-encodes as 0.
                RmpFrame::Command(c) if c.config == ConfigCommand::None => {
                    assert_eq!(&again.payload()[..6], &frame.payload()[..6]);
                    assert_eq!(&again.payload()[6..], &[0, 0]);
                }
                _ => assert_eq!(again, frame, "re-encoding changed the frame"),
            }
            assert_eq!(RmpFrame::try_from(&again), Ok(decoded));
        } else {
            assert!(
                frame.dlc() != 8 || !(0x400..=0x407).contains(&id) && id != 0x680 && id != 0x688,
                "a status frame with DLC 8 must always decode: {frame}"
            );
        }
        if let Some(status) = assembler.push(&frame).status {
            reached.snapshots += 1;
            let rebuilt =
                rmp_can::RmpStatus::with_integrated(&status.raw, status.integrated, &platform);
            assert_eq!(rebuilt, status, "snapshot not built from its own frames");
            let frames: StatusFrames = status.raw;
            for f in frames.to_raw() {
                assert!(RmpFrame::try_from(&f).is_ok());
            }
        }
    }
    let stats = assembler.stats();
    assert_eq!(
        stats.frames as usize,
        data.chunks(11).filter(|r| r.len() >= 3).count()
    );
    reached
}
