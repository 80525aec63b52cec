//! The compact byte form of a [`LogRecord`] in the queue between the loop and the writer.
//!
//! A [`LogRecord`] is a few hundred bytes by value (its largest variant, a signal list, holds
//! 16 names and values), but most records are a CAN frame of ~30 bytes. Copying whole enums
//! through a ring of records cost the loop more than the rest of its logging; in the byte
//! ring each record takes what it needs: a tag byte, a little-endian `u16` payload length,
//! then its fields little-endian in declaration order. Strings (controller and signal names,
//! event texts) go as a length byte and their UTF-8 bytes (cut at a character boundary to
//! at most 255 bytes).
//!
//! Encoding writes into a caller-owned buffer of [`MAX_WIRE_BYTES`] and never allocates;
//! decoding borrows strings from the bytes it reads.

use super::record::{
    CanFrameRecord, CommandRecord, CommandSource, EVENT_VALUE_CAPACITY, EventLevel, EventRecord,
    LogRecord, PoseRecord, SIGNAL_CAPACITY, SignalsRecord, SimTruthRecord, StatusRecord,
    TimingRecord,
};

/// Bytes of the record header: tag, payload length.
pub(crate) const HEADER_BYTES: usize = 3;

/// Longest encoded record (a full signal list with 255-byte names), header included.
pub(crate) const MAX_WIRE_BYTES: usize = HEADER_BYTES + 16 + 256 + 1 + SIGNAL_CAPACITY * (256 + 8);

const TAG_CAN_RX: u8 = 1;
const TAG_CAN_TX: u8 = 2;
const TAG_STATUS: u8 = 3;
const TAG_POSE: u8 = 4;
const TAG_COMMAND: u8 = 5;
const TAG_SIGNALS: u8 = 6;
const TAG_TIMING: u8 = 7;
const TAG_EVENT: u8 = 8;
const TAG_SIM_TRUTH: u8 = 9;

/// Writes fields into a byte buffer; remembers (instead of panicking) when it ran out.
pub(crate) struct Enc<'a> {
    buf: &'a mut [u8],
    pos: usize,
    overflow: bool,
}

impl<'a> Enc<'a> {
    fn new(buf: &'a mut [u8], pos: usize) -> Self {
        Self {
            buf,
            pos,
            overflow: false,
        }
    }

    #[inline]
    fn bytes(&mut self, b: &[u8]) {
        match self.buf.get_mut(self.pos..self.pos + b.len()) {
            Some(dst) => {
                dst.copy_from_slice(b);
                self.pos += b.len();
            }
            None => self.overflow = true,
        }
    }

    fn str(&mut self, s: &str) {
        let mut n = s.len().min(255);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.bytes(&[n as u8]);
        self.bytes(&s.as_bytes()[..n]);
    }
}

/// Reads fields back; `None` when the bytes run out or are not what was written.
pub(crate) struct Dec<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Dec<'a> {
    #[inline]
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let b = self.buf.get(self.pos..self.pos + N)?;
        self.pos += N;
        b.try_into().ok()
    }

    fn str(&mut self) -> Option<&'a str> {
        let [n] = self.take::<1>()?;
        let b = self.buf.get(self.pos..self.pos + usize::from(n))?;
        self.pos += usize::from(n);
        std::str::from_utf8(b).ok()
    }
}

/// A fixed-size field.
trait Field: Sized {
    fn put(&self, e: &mut Enc<'_>);
    fn get(d: &mut Dec<'_>) -> Option<Self>;
}

macro_rules! le_field {
    ($($t:ty),*) => {$(
        impl Field for $t {
            #[inline]
            fn put(&self, e: &mut Enc<'_>) {
                e.bytes(&self.to_le_bytes());
            }
            #[inline]
            fn get(d: &mut Dec<'_>) -> Option<Self> {
                d.take().map(<$t>::from_le_bytes)
            }
        }
    )*};
}
le_field!(u8, u16, i16, u64, f64);

impl Field for [u8; 8] {
    fn put(&self, e: &mut Enc<'_>) {
        e.bytes(self);
    }
    fn get(d: &mut Dec<'_>) -> Option<Self> {
        d.take()
    }
}

impl Field for CommandSource {
    fn put(&self, e: &mut Enc<'_>) {
        let b: u8 = match self {
            CommandSource::Controller => 0,
            CommandSource::Hold => 1,
            CommandSource::Zero => 2,
            CommandSource::Ramp => 3,
        };
        b.put(e);
    }
    fn get(d: &mut Dec<'_>) -> Option<Self> {
        Some(match u8::get(d)? {
            0 => CommandSource::Controller,
            1 => CommandSource::Hold,
            2 => CommandSource::Zero,
            3 => CommandSource::Ramp,
            _ => return None,
        })
    }
}

impl Field for EventLevel {
    fn put(&self, e: &mut Enc<'_>) {
        self.foxglove_level().put(e);
    }
    fn get(d: &mut Dec<'_>) -> Option<Self> {
        Some(EventLevel::from_foxglove(u8::get(d)?))
    }
}

/// Records of plain fixed-size fields, written in the order listed (every field: decoding
/// builds the struct literal, so a field left out does not compile).
macro_rules! plain_record {
    ($($t:ident { $($f:ident),* $(,)? })*) => {$(
        impl Field for $t {
            fn put(&self, e: &mut Enc<'_>) {
                $( Field::put(&self.$f, e); )*
            }
            fn get(d: &mut Dec<'_>) -> Option<Self> {
                Some($t { $( $f: Field::get(d)?, )* })
            }
        }
    )*};
}

plain_record! {
    CanFrameRecord { cycle, t_ns, id, dlc, data }
    StatusRecord {
        cycle, t_ns, pitch_rad, pitch_rate_rad_s, roll_rad, roll_rate_rad_s, left_wheel_m_s,
        right_wheel_m_s, yaw_rate_rad_s, servo_frames, left_wheel_m, right_wheel_m, fore_aft_m,
        yaw_rad, left_torque_nm, right_torque_nm, operational_mode, gain_schedule, ui_battery_v,
        base_battery_v, velocity_echo_m_s, turn_echo_rad_s, cu_mode, status_word1, status_word2,
    }
    PoseRecord { cycle, t_ns, x_m, y_m, theta_rad, pitch_rad, pitch_rate_rad_s, v_m_s, omega_rad_s }
    CommandRecord {
        cycle, t_ns, v_cmd_m_s, omega_cmd_rad_s, v_ctrl_m_s, omega_ctrl_rad_s, velocity_counts,
        turn_counts, config_id, config_value, source,
    }
    TimingRecord {
        cycle, t_ns, period_s, wake_jitter_s, compute_s, latency_s, overruns, missed_cycles,
    }
    SimTruthRecord { cycle, t_ns, x_m, y_m, theta_rad, pitch_rad, pitch_rate_rad_s, v_m_s, omega_rad_s }
}

/// Encodes `record` (header included) at the start of `buf`; returns its length, or `None`
/// when `buf` is too small (it never is with [`MAX_WIRE_BYTES`]).
pub(crate) fn encode(record: &LogRecord, buf: &mut [u8]) -> Option<usize> {
    let mut e = Enc::new(buf, HEADER_BYTES);
    let tag = match record {
        LogRecord::CanRx(f) => {
            f.put(&mut e);
            TAG_CAN_RX
        }
        LogRecord::CanTx(f) => {
            f.put(&mut e);
            TAG_CAN_TX
        }
        LogRecord::Status(s) => {
            s.put(&mut e);
            TAG_STATUS
        }
        LogRecord::Pose(p) => {
            p.put(&mut e);
            TAG_POSE
        }
        LogRecord::Command(c) => {
            c.put(&mut e);
            TAG_COMMAND
        }
        LogRecord::Signals(s) => {
            put_signals(s, &mut e);
            TAG_SIGNALS
        }
        LogRecord::Timing(t) => {
            t.put(&mut e);
            TAG_TIMING
        }
        LogRecord::Event(ev) => {
            put_event(ev, &mut e);
            TAG_EVENT
        }
        LogRecord::SimTruth(s) => {
            s.put(&mut e);
            TAG_SIM_TRUTH
        }
    };
    let len = e.pos;
    if e.overflow || len - HEADER_BYTES > usize::from(u16::MAX) {
        return None;
    }
    let header = buf.get_mut(..HEADER_BYTES)?;
    header[0] = tag;
    header[1..].copy_from_slice(&((len - HEADER_BYTES) as u16).to_le_bytes());
    Some(len)
}

fn put_signals(s: &SignalsRecord, e: &mut Enc<'_>) {
    s.cycle.put(e);
    s.t_ns.put(e);
    e.str(s.controller);
    (s.signals.len() as u8).put(e);
    for (name, value) in s.signals.iter() {
        e.str(name);
        value.put(e);
    }
}

fn put_event(ev: &EventRecord, e: &mut Enc<'_>) {
    ev.cycle.put(e);
    ev.t_ns.put(e);
    ev.level.put(e);
    e.str(ev.kind);
    e.str(ev.message);
    e.str(&ev.detail);
    let values = ev.values();
    (values.len() as u8).put(e);
    for v in values {
        v.put(e);
    }
}

/// A controller-signals record read back, names borrowed from the queue bytes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SignalsView<'a> {
    pub cycle: u64,
    pub t_ns: u64,
    pub controller: &'a str,
    len: usize,
    names: [&'a str; SIGNAL_CAPACITY],
    values: [f64; SIGNAL_CAPACITY],
}

impl<'a> SignalsView<'a> {
    /// The signals in push order.
    pub fn iter(&self) -> impl Iterator<Item = (&'a str, f64)> + '_ {
        self.names[..self.len]
            .iter()
            .copied()
            .zip(self.values[..self.len].iter().copied())
    }
}

/// An event read back, texts borrowed from the queue bytes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct EventView<'a> {
    pub cycle: u64,
    pub t_ns: u64,
    pub level: EventLevel,
    pub kind: &'a str,
    pub message: &'a str,
    pub detail: &'a str,
    n_values: usize,
    values: [f64; EVENT_VALUE_CAPACITY],
}

impl EventView<'_> {
    /// The numeric values carried.
    pub fn values(&self) -> &[f64] {
        &self.values[..self.n_values]
    }
}

/// A record read back from the queue.
// Decoded one at a time on the writer's stack: the size of the signal view costs nothing there,
// and boxing it would allocate per record.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug)]
pub(crate) enum WireRecord<'a> {
    CanRx(CanFrameRecord),
    CanTx(CanFrameRecord),
    Status(StatusRecord),
    Pose(PoseRecord),
    Command(CommandRecord),
    Signals(SignalsView<'a>),
    Timing(TimingRecord),
    Event(EventView<'a>),
    SimTruth(SimTruthRecord),
}

impl WireRecord<'_> {
    /// The record's time, ns since the start of the run.
    pub fn t_ns(&self) -> u64 {
        match self {
            WireRecord::CanRx(r) | WireRecord::CanTx(r) => r.t_ns,
            WireRecord::Status(r) => r.t_ns,
            WireRecord::Pose(r) => r.t_ns,
            WireRecord::Command(r) => r.t_ns,
            WireRecord::Signals(r) => r.t_ns,
            WireRecord::Timing(r) => r.t_ns,
            WireRecord::Event(r) => r.t_ns,
            WireRecord::SimTruth(r) => r.t_ns,
        }
    }
}

/// What [`decode`] found at the start of a buffer.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub(crate) enum Decoded<'a> {
    /// A record and the bytes it took.
    Record(WireRecord<'a>, usize),
    /// The bytes hold only part of a record.
    Incomplete,
    /// A record of this many bytes that does not decode (skip it).
    Invalid(usize),
}

/// Decodes the record at the start of `buf`.
pub(crate) fn decode(buf: &[u8]) -> Decoded<'_> {
    let Some(header) = buf.get(..HEADER_BYTES) else {
        return Decoded::Incomplete;
    };
    let tag = header[0];
    let len = HEADER_BYTES + usize::from(u16::from_le_bytes([header[1], header[2]]));
    let Some(payload) = buf.get(HEADER_BYTES..len) else {
        return Decoded::Incomplete;
    };
    let mut d = Dec {
        buf: payload,
        pos: 0,
    };
    let record = match tag {
        TAG_CAN_RX => Field::get(&mut d).map(WireRecord::CanRx),
        TAG_CAN_TX => Field::get(&mut d).map(WireRecord::CanTx),
        TAG_STATUS => Field::get(&mut d).map(WireRecord::Status),
        TAG_POSE => Field::get(&mut d).map(WireRecord::Pose),
        TAG_COMMAND => Field::get(&mut d).map(WireRecord::Command),
        TAG_SIGNALS => get_signals(&mut d).map(WireRecord::Signals),
        TAG_TIMING => Field::get(&mut d).map(WireRecord::Timing),
        TAG_EVENT => get_event(&mut d).map(WireRecord::Event),
        TAG_SIM_TRUTH => Field::get(&mut d).map(WireRecord::SimTruth),
        _ => None,
    };
    match record {
        Some(r) if d.pos == payload.len() => Decoded::Record(r, len),
        _ => Decoded::Invalid(len),
    }
}

fn get_signals<'a>(d: &mut Dec<'a>) -> Option<SignalsView<'a>> {
    let cycle = u64::get(d)?;
    let t_ns = u64::get(d)?;
    let controller = d.str()?;
    let len = usize::from(u8::get(d)?);
    if len > SIGNAL_CAPACITY {
        return None;
    }
    let mut names = [""; SIGNAL_CAPACITY];
    let mut values = [0.0; SIGNAL_CAPACITY];
    for i in 0..len {
        names[i] = d.str()?;
        values[i] = f64::get(d)?;
    }
    Some(SignalsView {
        cycle,
        t_ns,
        controller,
        len,
        names,
        values,
    })
}

fn get_event<'a>(d: &mut Dec<'a>) -> Option<EventView<'a>> {
    let cycle = u64::get(d)?;
    let t_ns = u64::get(d)?;
    let level = EventLevel::get(d)?;
    let kind = d.str()?;
    let message = d.str()?;
    let detail = d.str()?;
    let n_values = usize::from(u8::get(d)?);
    if n_values > EVENT_VALUE_CAPACITY {
        return None;
    }
    let mut values = [0.0; EVENT_VALUE_CAPACITY];
    for v in values.iter_mut().take(n_values) {
        *v = f64::get(d)?;
    }
    Some(EventView {
        cycle,
        t_ns,
        level,
        kind,
        message,
        detail,
        n_values,
        values,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::record::SignalList;

    fn roundtrip(r: LogRecord) -> Vec<u8> {
        let mut buf = vec![0u8; MAX_WIRE_BYTES];
        let n = encode(&r, &mut buf).expect("fits");
        buf.truncate(n);
        // Every prefix is incomplete, never a record or garbage.
        for cut in 0..n {
            assert!(
                matches!(decode(&buf[..cut]), Decoded::Incomplete),
                "cut {cut}"
            );
        }
        buf
    }

    #[test]
    fn plain_records_round_trip_bit_for_bit() {
        let mut s = StatusRecord::zeroed(7, 70_000_001);
        s.pitch_rad = -0.0;
        s.yaw_rad = f64::NAN;
        s.left_wheel_m = 1.0 / 3.0;
        s.status_word2 = 0xbeef;
        s.gain_schedule = u16::MAX;
        let c = CommandRecord {
            cycle: 9,
            t_ns: 1,
            v_cmd_m_s: 0.1,
            omega_cmd_rad_s: -0.2,
            v_ctrl_m_s: f64::NAN,
            omega_ctrl_rad_s: f64::INFINITY,
            velocity_counts: -32768,
            turn_counts: 32767,
            config_id: 16,
            config_value: 3,
            source: CommandSource::Ramp,
        };
        let f = CanFrameRecord::new(3, 4, 0x7ff, 15, &[9; 8]);
        for r in [
            LogRecord::Status(s),
            LogRecord::Command(c),
            LogRecord::CanRx(f),
            LogRecord::CanTx(f),
        ] {
            let bytes = roundtrip(r);
            let Decoded::Record(back, n) = decode(&bytes) else {
                panic!("{r:?} does not decode");
            };
            assert_eq!(n, bytes.len());
            match (r, back) {
                (LogRecord::Status(a), WireRecord::Status(b)) => {
                    assert_eq!(format!("{a:?}"), format!("{b:?}"));
                    assert_eq!(a.pitch_rad.to_bits(), b.pitch_rad.to_bits());
                    assert!(b.yaw_rad.is_nan());
                }
                (LogRecord::Command(a), WireRecord::Command(b)) => {
                    assert_eq!(format!("{a:?}"), format!("{b:?}"))
                }
                (LogRecord::CanRx(a), WireRecord::CanRx(b))
                | (LogRecord::CanTx(a), WireRecord::CanTx(b)) => assert_eq!(a, b),
                (a, b) => panic!("{a:?} came back as {b:?}"),
            }
        }
        // A CAN frame takes 30 bytes instead of a whole record's size.
        assert_eq!(roundtrip(LogRecord::CanRx(f)).len(), HEADER_BYTES + 27);
    }

    #[test]
    fn signals_and_events_keep_their_texts() {
        let long = "ü".repeat(200);
        let leaked: &'static str = Box::leak(long.into_boxed_str());
        let mut list = SignalList::from_pairs(&[("x_ref_m", 1.5), ("xi", f64::NAN)]);
        list.push(leaked, -2.0);
        let s = SignalsRecord {
            cycle: 5,
            t_ns: 50,
            controller: "oriolo-tracker",
            signals: list,
        };
        let bytes = roundtrip(LogRecord::Signals(s));
        let Decoded::Record(WireRecord::Signals(v), _) = decode(&bytes) else {
            panic!("signals");
        };
        assert_eq!(v.controller, "oriolo-tracker");
        let got: Vec<_> = v.iter().collect();
        assert_eq!(got[0], ("x_ref_m", 1.5));
        assert!(got[1].0 == "xi" && got[1].1.is_nan());
        // A 400-byte name is cut to whole characters within 255 bytes.
        assert_eq!(got[2].0, "ü".repeat(127));

        let e = EventRecord::new(8, 80, EventLevel::Error, "safe-stop", "pitch \"limit\"")
            .with_detail(format_args!("frame 0x{:03x}", 0x401))
            .with_value(0.5)
            .with_value(-1.0);
        let bytes = roundtrip(LogRecord::Event(e));
        let Decoded::Record(WireRecord::Event(v), _) = decode(&bytes) else {
            panic!("event");
        };
        assert_eq!(
            (v.cycle, v.t_ns, v.level, v.kind, v.message, v.detail),
            (
                8,
                80,
                EventLevel::Error,
                "safe-stop",
                "pitch \"limit\"",
                "frame 0x401"
            )
        );
        assert_eq!(v.values(), &[0.5, -1.0]);
    }

    #[test]
    fn garbage_is_skipped_not_trusted() {
        // Unknown tag, declared length 2.
        assert!(matches!(decode(&[0xee, 2, 0, 1, 2]), Decoded::Invalid(5)));
        // A status tag with too short a payload.
        assert!(matches!(
            decode(&[TAG_STATUS, 1, 0, 0]),
            Decoded::Invalid(4)
        ));
        // The largest record fits the scratch buffer.
        let names: Vec<&'static str> = (0..SIGNAL_CAPACITY)
            .map(|i| &*Box::leak(format!("{i:0>300}").into_boxed_str()))
            .collect();
        let mut list = SignalList::new();
        for n in &names {
            list.push(n, 1.0);
        }
        let s = SignalsRecord {
            cycle: 0,
            t_ns: 0,
            controller: names[0],
            signals: list,
        };
        let mut buf = vec![0u8; MAX_WIRE_BYTES];
        assert_eq!(
            encode(&LogRecord::Signals(s), &mut buf),
            Some(MAX_WIRE_BYTES)
        );
        assert_eq!(encode(&LogRecord::Signals(s), &mut buf[..100]), None);
    }
}
