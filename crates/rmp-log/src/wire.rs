//! The live tap's entries: a record's channel, time and message JSON (or a message the tap
//! makes from the typed records: `/tf`, `/scene`) in a byte ring from the publisher thread to
//! the live server's feed thread (see [`LiveTap`](super::LiveTap)).
//!
//! An entry: kind (`u8`), entry length (`u32`, header included), log time `t_ns` (`u64`),
//! `cycle` (`u64`), for `/control/*` the controller name (length byte, UTF-8), then the JSON
//! (the bytes [`json::message`] writes, which the log file writes too). A CAN frame travels as
//! its fields — id (`u16`), DLC (`u8`), 8 data bytes — and the feed writes its JSON while it
//! joins the frames of one cycle and direction into one `/can/*` message.

use super::json;
use super::record::{CanFrameRecord, LogRecord};

/// Bytes of an entry's header.
pub const HEADER_BYTES: usize = 1 + 4 + 8 + 8;

/// Longest entry (a signal list of 16 names of [`json::MAX_TEXT_BYTES`], every byte escaped
/// as `\u00XX`, is ~25 kB; an event with three such texts ~8 kB): the sender's buffer holds
/// this much and never grows.
pub const MAX_WIRE_BYTES: usize = 32 * 1024;

/// Which channel an entry goes to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// `/can/rx`: a frame the robot sent.
    CanRx = 1,
    /// `/can/tx`: a frame rmp sent.
    CanTx = 2,
    /// `/rmp/status`: a complete status set in SI units.
    Status = 3,
    /// `/rmp/pose`: the pose estimate.
    Pose = 4,
    /// `/rmp/command`: the command after the safety filter and the supervisor.
    Command = 5,
    /// `/control/<controller>`: the controller's signals.
    Signals = 6,
    /// `/executor/timing`: the cycle's times.
    Timing = 7,
    /// `/events`: something that happened.
    Event = 8,
    /// `/sim/truth`: the simulator's true state.
    SimTruth = 9,
    /// `/tf`: the robot's frames, made by the tap from the pose and status records.
    Tf = 10,
    /// `/scene`: the robot's body and wheels (once a second of log time).
    Scene = 11,
}

impl Kind {
    fn from_u8(b: u8) -> Option<Self> {
        Some(match b {
            1 => Kind::CanRx,
            2 => Kind::CanTx,
            3 => Kind::Status,
            4 => Kind::Pose,
            5 => Kind::Command,
            6 => Kind::Signals,
            7 => Kind::Timing,
            8 => Kind::Event,
            9 => Kind::SimTruth,
            10 => Kind::Tf,
            11 => Kind::Scene,
            _ => return None,
        })
    }
}

/// Encodes `record` as one entry into `buf` (cleared first). Returns false (leaving `buf`
/// unusable) only if the entry would not fit [`MAX_WIRE_BYTES`], which the bounds above
/// rule out; it never grows `buf` past its capacity when that is at least
/// [`MAX_WIRE_BYTES`].
pub fn encode(record: &LogRecord, buf: &mut Vec<u8>) -> bool {
    buf.clear();
    let (kind, t_ns, cycle) = match record {
        LogRecord::CanRx(f) => (Kind::CanRx, f.t_ns, f.cycle),
        LogRecord::CanTx(f) => (Kind::CanTx, f.t_ns, f.cycle),
        LogRecord::Status(r) => (Kind::Status, r.t_ns, r.cycle),
        LogRecord::Pose(r) => (Kind::Pose, r.t_ns, r.cycle),
        LogRecord::Command(r) => (Kind::Command, r.t_ns, r.cycle),
        LogRecord::Signals(r) => (Kind::Signals, r.t_ns, r.cycle),
        LogRecord::Timing(r) => (Kind::Timing, r.t_ns, r.cycle),
        LogRecord::Event(r) => (Kind::Event, r.t_ns, r.cycle),
        LogRecord::SimTruth(r) => (Kind::SimTruth, r.t_ns, r.cycle),
    };
    buf.push(kind as u8);
    buf.extend_from_slice(&[0; 4]);
    buf.extend_from_slice(&t_ns.to_le_bytes());
    buf.extend_from_slice(&cycle.to_le_bytes());
    match record {
        LogRecord::CanRx(f) | LogRecord::CanTx(f) => {
            buf.extend_from_slice(&f.id.to_le_bytes());
            buf.push(f.dlc);
            buf.extend_from_slice(&f.data);
        }
        LogRecord::Signals(r) => {
            let mut n = r.controller.len().min(255);
            while !r.controller.is_char_boundary(n) {
                n -= 1;
            }
            buf.push(n as u8);
            buf.extend_from_slice(&r.controller.as_bytes()[..n]);
            json::message(buf, record);
        }
        _ => json::message(buf, record),
    }
    let len = buf.len();
    if len > MAX_WIRE_BYTES {
        return false;
    }
    buf[1..5].copy_from_slice(&(len as u32).to_le_bytes());
    true
}

/// Encodes an entry of `kind` whose JSON `write` appends (a message no record has: `/tf`,
/// `/scene`) into `buf` (cleared first). False as for [`encode`].
pub fn encode_json(
    kind: Kind,
    t_ns: u64,
    cycle: u64,
    buf: &mut Vec<u8>,
    write: impl FnOnce(&mut Vec<u8>),
) -> bool {
    buf.clear();
    buf.push(kind as u8);
    buf.extend_from_slice(&[0; 4]);
    buf.extend_from_slice(&t_ns.to_le_bytes());
    buf.extend_from_slice(&cycle.to_le_bytes());
    write(buf);
    let len = buf.len();
    if len > MAX_WIRE_BYTES {
        return false;
    }
    buf[1..5].copy_from_slice(&(len as u32).to_le_bytes());
    true
}

/// One entry read back from the queue bytes.
#[derive(Clone, Copy, Debug)]
pub struct Entry<'a> {
    /// The channel.
    pub kind: Kind,
    /// Log time, ns since the run's start.
    pub t_ns: u64,
    /// Executor cycle.
    pub cycle: u64,
    /// The controller of a `/control/*` entry (empty otherwise).
    pub controller: &'a str,
    /// The message JSON; for a CAN frame its fields (see [`Entry::can_frame`]).
    pub json: &'a [u8],
}

/// Bytes of a CAN frame entry's body: id, DLC, data.
const CAN_BODY_BYTES: usize = 2 + 1 + 8;

impl Entry<'_> {
    /// The frame of a `/can/*` entry (None for other kinds or a body of the wrong size).
    pub fn can_frame(&self) -> Option<CanFrameRecord> {
        if !matches!(self.kind, Kind::CanRx | Kind::CanTx) {
            return None;
        }
        let b: &[u8; CAN_BODY_BYTES] = self.json.try_into().ok()?;
        let mut data = [0u8; 8];
        data.copy_from_slice(&b[3..]);
        Some(CanFrameRecord {
            cycle: self.cycle,
            t_ns: self.t_ns,
            id: u16::from_le_bytes([b[0], b[1]]),
            dlc: b[2],
            data,
        })
    }
}

/// What [`decode`] found at the start of a buffer.
#[derive(Debug)]
pub enum Decoded<'a> {
    /// An entry and the bytes it took.
    Entry(Entry<'a>, usize),
    /// The bytes hold only part of an entry.
    Incomplete,
    /// An entry of this many bytes that does not decode (skip it).
    Invalid(usize),
}

/// Decodes the entry at the start of `buf`.
pub fn decode(buf: &[u8]) -> Decoded<'_> {
    let Some(header) = buf.get(..HEADER_BYTES) else {
        return Decoded::Incomplete;
    };
    let le8 = |at: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&header[at..at + 8]);
        u64::from_le_bytes(b)
    };
    let len = u32::from_le_bytes([header[1], header[2], header[3], header[4]]) as usize;
    if len < HEADER_BYTES {
        // Cannot be skipped reliably: treat the rest as garbage.
        return Decoded::Invalid(buf.len());
    }
    let Some(entry) = buf.get(..len) else {
        return Decoded::Incomplete;
    };
    let Some(kind) = Kind::from_u8(header[0]) else {
        return Decoded::Invalid(len);
    };
    let mut json = &entry[HEADER_BYTES..];
    let mut controller = "";
    if kind == Kind::Signals {
        let Some((&n, rest)) = json.split_first() else {
            return Decoded::Invalid(len);
        };
        let n = usize::from(n);
        let Some(name) = rest.get(..n).and_then(|b| std::str::from_utf8(b).ok()) else {
            return Decoded::Invalid(len);
        };
        controller = name;
        json = &rest[n..];
    }
    Decoded::Entry(
        Entry {
            kind,
            t_ns: le8(5),
            cycle: le8(13),
            controller,
            json,
        },
        len,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{
        CanFrameRecord, EventKind, EventLevel, EventRecord, SIGNAL_CAPACITY, SignalList,
        SignalsRecord, StatusRecord,
    };

    fn entry_of(r: LogRecord) -> (Vec<u8>, Kind, u64, u64, String, String) {
        let mut buf = Vec::with_capacity(MAX_WIRE_BYTES);
        assert!(encode(&r, &mut buf));
        // Every prefix is incomplete, never an entry or garbage.
        for cut in 0..buf.len() {
            assert!(
                matches!(decode(&buf[..cut]), Decoded::Incomplete),
                "cut {cut}"
            );
        }
        let Decoded::Entry(e, n) = decode(&buf) else {
            panic!("{r:?} does not decode");
        };
        assert_eq!(n, buf.len());
        let json = String::from_utf8(e.json.to_vec()).expect("utf-8");
        (
            buf.clone(),
            e.kind,
            e.t_ns,
            e.cycle,
            e.controller.to_string(),
            json,
        )
    }

    #[test]
    fn entries_carry_time_cycle_and_the_json() {
        let mut s = StatusRecord::zeroed(7, 70_000_001);
        s.pitch_rad = -0.25;
        let (_, kind, t, c, name, json) = entry_of(LogRecord::Status(s));
        assert_eq!(
            (kind, t, c, name.as_str()),
            (Kind::Status, 70_000_001, 7, "")
        );
        let mut want = Vec::new();
        json::status(&mut want, &s);
        assert_eq!(json.as_bytes(), &want[..]);

        // A CAN frame travels as its fields and comes back whole, a short or over-long DLC
        // included.
        for f in [
            CanFrameRecord::new(3, 4, 0x401, 8, &[1, 2, 3, 4, 5, 6, 7, 255]),
            CanFrameRecord::new(9, 99, 0x7ff, 3, &[0xaa, 0xbb, 0xcc]),
            CanFrameRecord::new(1, 2, 0x680, 15, &[9; 8]),
            CanFrameRecord::new(0, 0, 0, 0, &[]),
        ] {
            for r in [LogRecord::CanTx(f), LogRecord::CanRx(f)] {
                let mut buf = Vec::with_capacity(MAX_WIRE_BYTES);
                assert!(encode(&r, &mut buf));
                assert_eq!(buf.len(), HEADER_BYTES + CAN_BODY_BYTES);
                let Decoded::Entry(e, _) = decode(&buf) else {
                    panic!("{r:?}");
                };
                assert_eq!(e.can_frame(), Some(f));
            }
        }
        let (_, kind, ..) = entry_of(LogRecord::CanTx(CanFrameRecord::new(3, 4, 1, 0, &[])));
        assert_eq!(kind, Kind::CanTx);

        let sig = SignalsRecord {
            cycle: 5,
            t_ns: 50,
            controller: "oriolo-tracker",
            signals: SignalList::from_pairs(&[("x_ref_m", 1.5), ("xi", f64::NAN)]),
        };
        let (_, kind, _, _, name, json) = entry_of(LogRecord::Signals(sig));
        assert_eq!((kind, name.as_str()), (Kind::Signals, "oriolo-tracker"));
        assert_eq!(
            json,
            "{\"t_s\":5e-8,\"cycle\":5,\"x_ref_m\":1.5,\"xi\":null}"
        );

        let e = EventRecord::new(8, 80, EventLevel::Error, EventKind::SafeStop, "pitch limit")
            .with_value(0.5);
        let (_, kind, ..) = entry_of(LogRecord::Event(e));
        assert_eq!(kind, Kind::Event);
    }

    #[test]
    fn the_largest_entry_fits_without_growing_the_buffer() {
        // Sixteen 300-byte names of control characters (each escaped to six bytes).
        let names: Vec<&'static str> = (0..SIGNAL_CAPACITY)
            .map(|_| &*Box::leak("\u{1}".repeat(300).into_boxed_str()))
            .collect();
        let mut list = SignalList::new();
        for n in &names {
            list.push(n, -1.234_567_890_123_456_7e-300);
        }
        let s = SignalsRecord {
            cycle: u64::MAX,
            t_ns: u64::MAX,
            controller: names[0],
            signals: list,
        };
        let mut buf = Vec::with_capacity(MAX_WIRE_BYTES);
        let cap = buf.capacity();
        assert!(encode(&LogRecord::Signals(s), &mut buf));
        assert_eq!(buf.capacity(), cap, "grew to {} bytes", buf.len());
        let text = "\u{1}".repeat(300);
        let leaked: &'static str = Box::leak(text.into_boxed_str());
        let e = EventRecord::new(0, 0, EventLevel::Fatal, EventKind::Custom(leaked), leaked)
            .with_detail(format_args!("{leaked}"));
        assert!(encode(&LogRecord::Event(e), &mut buf));
        assert_eq!(buf.capacity(), cap);
    }

    #[test]
    fn garbage_is_skipped_not_trusted() {
        let mut bad = vec![0xee, 30, 0, 0, 0];
        bad.resize(30, 0);
        assert!(matches!(decode(&bad), Decoded::Invalid(30)));
        // A length shorter than the header cannot be skipped by length.
        let mut short = vec![3, 2, 0, 0, 0];
        short.resize(40, 0);
        assert!(matches!(decode(&short), Decoded::Invalid(40)));
    }
}
