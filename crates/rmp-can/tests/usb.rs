//! The USB link's frame, checksum and deframer: known answers worked out by hand from the rule in
//! docs/protocol.md ("USB link"), then properties over arbitrary streams.

use proptest::prelude::*;
use rmp_can::usb::{FRAME_LEN, checksum};
use rmp_can::{Deframed, Deframer, Origin, RawFrame, Resync, UsbError, UsbFrame};

/// Every event of `bytes` fed in one chunk.
fn events(bytes: &[u8]) -> Vec<Deframed> {
    let mut d = Deframer::new();
    d.feed(bytes).collect()
}

fn frames_of(ev: &[Deframed]) -> Vec<UsbFrame> {
    ev.iter()
        .filter_map(|e| match e {
            Deframed::Frame(f) => Some(*f),
            Deframed::Resync(_) => None,
        })
        .collect()
}

// ---- known answers, by hand -------------------------------------------------------------------

/// The command 0x413 with data `00 C9 00 53 00 32 00 0F` (0.5 m/s, −0.2 rad/s, reset all; the
/// crate's README example), host → robot:
///
/// ```text
/// F0 55 00 00 00 00 04 13 00 | 00 C9 00 53 00 32 00 0F | ck
/// sum = F0 + 55 + 04 + 13 + C9 + 53 + 32 + 0F
///     = 240 + 85 + 4 + 19 + 201 + 83 + 50 + 15 = 697 = 0x02B9
/// fold 1: 0xB9 + 0x02 = 0xBB;  fold 2: 0xBB + 0x00 = 0xBB
/// ck = (~0xBB + 1) & 0xFF = 0x100 − 0xBB = 0x45
/// ```
#[test]
fn kat_command_frame() {
    let raw = RawFrame::new(0x413, &[0x00, 0xC9, 0x00, 0x53, 0x00, 0x32, 0x00, 0x0F]).unwrap();
    let usb = UsbFrame::from_host(&raw).unwrap();
    let expected = [
        0xF0, 0x55, 0x00, 0x00, 0x00, 0x00, 0x04, 0x13, 0x00, 0x00, 0xC9, 0x00, 0x53, 0x00, 0x32,
        0x00, 0x0F, 0x45,
    ];
    assert_eq!(usb.bytes(), &expected);
    let back = UsbFrame::from_bytes(&expected).unwrap();
    assert_eq!(back.origin(), Ok(Origin::Host));
    assert_eq!(back.to_raw(), Ok(raw));
}

/// The zero command, the driver template `F0 55 00 00 00 00 04 13 00 …`:
///
/// ```text
/// sum = F0 + 55 + 04 + 13 = 240 + 85 + 4 + 19 = 348 = 0x015C
/// fold 1: 0x5C + 0x01 = 0x5D;  fold 2: 0x5D
/// ck = 0x100 − 0x5D = 0xA3
/// ```
#[test]
fn kat_zero_command() {
    let raw = RawFrame::new(0x413, &[0; 8]).unwrap();
    let b = *UsbFrame::from_host(&raw).unwrap().bytes();
    assert_eq!(&b[..9], &[0xF0, 0x55, 0, 0, 0, 0, 0x04, 0x13, 0]);
    assert_eq!(b[17], 0xA3);
}

/// The pitch/roll frame 0x401 `FF F7 00 4E 80 00 7F FF` from board A:
///
/// ```text
/// id 0x401 = 0b100_0000_0001: b4 = id >> 3 = 0x80, b5 = (id & 7) << 5 = 0x20
/// check: ((0x80 << 3) | (0x20 >> 5)) & 0x7FF = 0x400 | 0x1 = 0x401
/// F0 55 AA 00 80 20 00 00 00 | FF F7 00 4E 80 00 7F FF | ck
/// sum = 240 + 85 + 170 + 128 + 32 + 255 + 247 + 78 + 128 + 127 + 255 = 1745 = 0x06D1
/// fold 1: 0xD1 + 0x06 = 0xD7;  fold 2: 0xD7
/// ck = 0x100 − 0xD7 = 0x29
/// ```
#[test]
fn kat_robot_frame() {
    let raw = RawFrame::new(0x401, &[0xFF, 0xF7, 0x00, 0x4E, 0x80, 0x00, 0x7F, 0xFF]).unwrap();
    let usb = UsbFrame::from_robot(&raw, Origin::BoardA).unwrap();
    let expected = [
        0xF0, 0x55, 0xAA, 0x00, 0x80, 0x20, 0x00, 0x00, 0x00, 0xFF, 0xF7, 0x00, 0x4E, 0x80, 0x00,
        0x7F, 0xFF, 0x29,
    ];
    assert_eq!(usb.bytes(), &expected);
    assert_eq!(UsbFrame::from_bytes(&expected).unwrap().to_raw(), Ok(raw));
}

/// The second fold matters when the first one carries:
///
/// ```text
/// F0 55 BA, then 14 zeros: sum = 240 + 85 + 186 = 511 = 0x01FF
/// fold 1: 0xFF + 0x01 = 0x100;  fold 2: 0x00 + 0x01 = 0x01
/// ck = 0x100 − 0x01 = 0xFF          (one fold only would give 0x100 − 0x00 → 0x00)
///
/// seventeen 0xFF: sum = 17 × 255 = 4335 = 0x10EF
/// fold 1: 0xEF + 0x10 = 0xFF;  fold 2: 0xFF
/// ck = 0x100 − 0xFF = 0x01
/// ```
#[test]
fn kat_checksum_double_fold() {
    let mut b = [0u8; FRAME_LEN - 1];
    b[..3].copy_from_slice(&[0xF0, 0x55, 0xBA]);
    assert_eq!(checksum(&b), 0xFF);
    assert_eq!(checksum(&[0xFF; FRAME_LEN - 1]), 0x01);
}

/// The checksum is an end-around-carry sum: a byte changed 0x00 ↔ 0xFF goes undetected (the
/// sum changes by 255). A documented limit of the link, not of the deframer.
#[test]
fn checksum_blind_spot_00_ff() {
    let raw = RawFrame::new(0x402, &[0, 1, 2, 3, 4, 5, 6, 7]).unwrap();
    let mut b = *UsbFrame::from_robot(&raw, Origin::BoardA).unwrap().bytes();
    b[9] = 0xFF;
    assert!(UsbFrame::from_bytes(&b).is_ok());
}

#[test]
fn rejects_bad_sync_checksum_channel_id_and_dlc() {
    let raw = RawFrame::new(0x413, &[0; 8]).unwrap();
    let good = *UsbFrame::from_host(&raw).unwrap().bytes();
    let mut b = good;
    b[1] = 0x56;
    assert_eq!(UsbFrame::from_bytes(&b), Err(UsbError::BadSync(0xF0, 0x56)));
    let mut b = good;
    b[17] ^= 1;
    assert_eq!(
        UsbFrame::from_bytes(&b),
        Err(UsbError::Checksum {
            received: 0xA2,
            computed: 0xA3
        })
    );
    // channel 0x01: checksum fixed up, the frame is whole but nobody's
    let mut b = good;
    b[2] = 0x01;
    b[17] = checksum(&b[..17].try_into().unwrap());
    let f = UsbFrame::from_bytes(&b).unwrap();
    assert_eq!(f.to_raw(), Err(UsbError::UnknownChannel(0x01)));
    // a host id above 0x7FF
    let mut b = good;
    b[6] = 0x08;
    b[17] = checksum(&b[..17].try_into().unwrap());
    let f = UsbFrame::from_bytes(&b).unwrap();
    assert_eq!(f.to_raw(), Err(UsbError::IdOutOfRange(0x0813)));
    let short = RawFrame::new(0x413, &[1, 2]).unwrap();
    assert_eq!(
        UsbFrame::from_host(&short),
        Err(UsbError::NotEightBytes { id: 0x413, dlc: 2 })
    );
}

// ---- deframer, by hand ------------------------------------------------------------------------

fn cmd(v: u8) -> UsbFrame {
    UsbFrame::from_host(&RawFrame::new(0x413, &[0, v, 0, 0, 0, 0, 0, 0]).unwrap()).unwrap()
}

#[test]
fn frames_split_across_reads_and_several_per_read() {
    let a = cmd(1);
    let b = cmd(2);
    let c = cmd(3);
    let mut stream = Vec::new();
    for f in [a, b, c] {
        stream.extend_from_slice(f.bytes());
    }
    let mut d = Deframer::new();
    let mut got = Vec::new();
    // 5 bytes, then 30 (end of a, b, start of c), then the rest one byte at a time
    got.extend(d.feed(&stream[..5]));
    got.extend(d.feed(&stream[5..35]));
    for byte in &stream[35..] {
        got.extend(d.feed(core::slice::from_ref(byte)));
    }
    assert_eq!(
        got,
        vec![Deframed::Frame(a), Deframed::Frame(b), Deframed::Frame(c)]
    );
    assert_eq!(d.stats().frames, 3);
    assert_eq!(d.stats().discarded_bytes, 0);
}

#[test]
fn garbage_is_skipped_and_counted_when_the_next_frame_starts() {
    let a = cmd(1);
    let mut stream = vec![0x00, 0xF0, 0x12, 0x55, 0xF0];
    stream.extend_from_slice(a.bytes());
    let ev = events(&stream);
    assert_eq!(
        ev,
        vec![
            Deframed::Resync(Resync::Skipped { bytes: 5 }),
            Deframed::Frame(a)
        ]
    );
}

#[test]
fn checksum_error_slides_one_byte_and_finds_the_next_frame() {
    let a = cmd(1);
    let b = cmd(2);
    let mut bad = *a.bytes();
    bad[12] ^= 0x10;
    let mut stream = bad.to_vec();
    stream.extend_from_slice(b.bytes());
    let mut d = Deframer::new();
    let ev: Vec<_> = d.feed(&stream).collect();
    assert!(
        matches!(ev[0], Deframed::Resync(Resync::Checksum { .. })),
        "{ev:?}"
    );
    // the rest of the broken frame (17 bytes) is skipped when b starts
    assert_eq!(ev[1], Deframed::Resync(Resync::Skipped { bytes: 17 }));
    assert_eq!(ev[2], Deframed::Frame(b));
    assert_eq!(ev.len(), 3);
    assert_eq!(d.stats().checksum_errors, 1);
    assert_eq!(d.stats().discarded_bytes, 18);
}

#[test]
fn a_lost_byte_costs_only_its_frame() {
    let a = cmd(1);
    let b = cmd(2);
    let c = cmd(3);
    let mut stream = a.bytes().to_vec();
    let mut broken = b.bytes().to_vec();
    broken.remove(7);
    stream.extend_from_slice(&broken);
    stream.extend_from_slice(c.bytes());
    let ev = events(&stream);
    assert_eq!(frames_of(&ev), vec![a, c]);
    let discarded: u32 = ev
        .iter()
        .map(|e| match e {
            Deframed::Resync(r) => r.discarded_bytes(),
            Deframed::Frame(_) => 0,
        })
        .sum();
    assert_eq!(discarded, 17, "{ev:?}");
}

#[test]
fn a_false_start_in_garbage_does_not_hide_the_frame_it_overlaps() {
    let a = cmd(7);
    let mut stream = vec![0xF0, 0x55, 0x01, 0x02];
    stream.extend_from_slice(a.bytes());
    let ev = events(&stream);
    assert_eq!(frames_of(&ev), vec![a]);
    assert!(matches!(ev[0], Deframed::Resync(Resync::Checksum { .. })));
}

#[test]
fn reset_drops_a_partial_frame() {
    let a = cmd(1);
    let mut d = Deframer::new();
    assert_eq!(d.feed(&a.bytes()[..10]).count(), 0);
    assert_eq!(d.buffered(), 10);
    d.reset();
    assert_eq!(d.buffered(), 0);
    let ev: Vec<_> = d.feed(a.bytes()).collect();
    assert_eq!(
        ev,
        vec![
            Deframed::Resync(Resync::Skipped { bytes: 10 }),
            Deframed::Frame(a)
        ]
    );
}

// ---- properties -------------------------------------------------------------------------------

fn any_frame() -> impl Strategy<Value = UsbFrame> {
    (
        0u16..=0x7FF,
        any::<[u8; 8]>(),
        prop_oneof![
            Just(Origin::Host),
            Just(Origin::BoardA),
            Just(Origin::BoardB)
        ],
    )
        .prop_map(|(id, data, origin)| {
            UsbFrame::from_robot(&RawFrame::new(id, &data).unwrap(), origin).unwrap()
        })
}

/// Garbage rich in the start bytes, so false starts are common.
fn garbage() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(
        prop_oneof![3 => any::<u8>(), 2 => Just(0xF0u8), 2 => Just(0x55u8)],
        0..40,
    )
}

/// What is done to one frame of the stream.
#[derive(Debug, Clone)]
enum Damage {
    None,
    /// Garbage inserted inside the frame at this offset (1..=17).
    Insert(usize, Vec<u8>),
    /// One byte lost.
    Drop(usize),
    /// One byte changed.
    Flip(usize, u8),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        4 => Just(Damage::None),
        1 => (1usize..FRAME_LEN, prop::collection::vec(any::<u8>(), 1..20))
            .prop_map(|(o, g)| Damage::Insert(o, g)),
        1 => (0usize..FRAME_LEN).prop_map(Damage::Drop),
        1 => (0usize..FRAME_LEN, 1u8..=255).prop_map(|(o, x)| Damage::Flip(o, x)),
    ]
}

/// The stream, and the start offsets and frames that were left whole.
fn build(parts: &[(Vec<u8>, UsbFrame, Damage)], tail: &[u8]) -> (Vec<u8>, Vec<(usize, UsbFrame)>) {
    let mut s = Vec::new();
    let mut whole = Vec::new();
    for (g, f, dmg) in parts {
        s.extend_from_slice(g);
        let mut b = f.bytes().to_vec();
        match dmg {
            Damage::None => whole.push((s.len(), *f)),
            Damage::Insert(o, g) => {
                b.splice(*o..*o, g.iter().copied());
            }
            Damage::Drop(o) => {
                b.remove(*o);
            }
            Damage::Flip(o, x) => b[*o] ^= x,
        }
        s.extend_from_slice(&b);
    }
    s.extend_from_slice(tail);
    (s, whole)
}

/// Offsets of every 18-byte window that is a valid frame.
fn valid_windows(s: &[u8]) -> Vec<usize> {
    (0..s.len().saturating_sub(FRAME_LEN - 1))
        .filter(|&i| UsbFrame::from_bytes(s[i..i + FRAME_LEN].try_into().unwrap()).is_ok())
        .collect()
}

/// Feeds `s` in chunks of the given sizes (cycled), collecting every event.
fn feed_chunked(s: &[u8], sizes: &[usize]) -> (Vec<Deframed>, Deframer) {
    let mut d = Deframer::new();
    let mut out = Vec::new();
    let mut rest = s;
    let mut k = 0;
    while !rest.is_empty() {
        let n = sizes[k % sizes.len()].min(rest.len());
        out.extend(d.feed(&rest[..n]));
        rest = &rest[n..];
        k += 1;
    }
    (out, d)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Valid frames with garbage between them and damage inside some: exactly the frames left
    /// whole come out, in order, whatever the read sizes; every byte is accounted for. (Streams
    /// where garbage or damage happens to form another valid 18-byte window — 1 in 256 per false
    /// start, or a 0x00 ↔ 0xFF flip — are set aside: there the link itself cannot tell.)
    #[test]
    fn yields_exactly_the_untouched_frames(
        parts in prop::collection::vec((garbage(), any_frame(), damage()), 0..12),
        tail in garbage(),
        sizes in prop::collection::vec(1usize..64, 1..6),
    ) {
        let (s, whole) = build(&parts, &tail);
        let starts: Vec<usize> = whole.iter().map(|(o, _)| *o).collect();
        prop_assume!(valid_windows(&s) == starts);
        let (ev, d) = feed_chunked(&s, &sizes);
        let expected: Vec<UsbFrame> = whole.iter().map(|(_, f)| *f).collect();
        prop_assert_eq!(frames_of(&ev), expected);
        let st = d.stats();
        prop_assert_eq!(st.bytes, s.len() as u64);
        prop_assert_eq!(
            st.bytes,
            st.frames * FRAME_LEN as u64 + st.discarded_bytes + d.buffered() as u64
        );
        let reported: u64 = ev.iter().map(|e| match e {
            Deframed::Resync(r) => u64::from(r.discarded_bytes()),
            Deframed::Frame(_) => 0,
        }).sum();
        prop_assert_eq!(reported + u64::from(d.pending_skipped()), st.discarded_bytes);
    }

    /// The events do not depend on how the stream was split into reads.
    #[test]
    fn chunking_does_not_matter(
        parts in prop::collection::vec((garbage(), any_frame(), damage()), 0..8),
        sizes in prop::collection::vec(1usize..40, 1..6),
    ) {
        let (s, _) = build(&parts, &[]);
        let (one, _) = feed_chunked(&s, &[usize::MAX]);
        let (split, _) = feed_chunked(&s, &sizes);
        prop_assert_eq!(one, split);
    }

    /// Any bytes at all: no panic, and the byte accounting holds.
    #[test]
    fn arbitrary_bytes_never_panic(s in prop::collection::vec(any::<u8>(), 0..400)) {
        let (_, d) = feed_chunked(&s, &[7]);
        let st = d.stats();
        prop_assert_eq!(
            st.bytes,
            st.frames * FRAME_LEN as u64 + st.discarded_bytes + d.buffered() as u64
        );
    }

    /// UsbFrame ↔ RawFrame round trip for every id, payload and origin.
    #[test]
    fn raw_round_trip(f in any_frame()) {
        let raw = f.to_raw().unwrap();
        let origin = f.origin().unwrap();
        prop_assert_eq!(UsbFrame::from_robot(&raw, origin).unwrap(), f);
        prop_assert_eq!(UsbFrame::from_bytes(f.bytes()).unwrap(), f);
    }
}
