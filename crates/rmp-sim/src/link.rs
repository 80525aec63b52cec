//! Byte-level faults of the USB link: what a noisy or stalling serial line does to the bytes
//! between the robot and the host, applied to the simulator's outgoing USB frames.
//!
//! These are faults of the link, not of the robot, so they live apart from [`crate::fault`]
//! and are parsed separately; the text form is the same (`kind@start[+duration][=value]`,
//! seconds of the simulator's time):
//!
//! | fault | duration | value | effect |
//! |---|---|---|---|
//! | `usb-garbage` | optional (forever) | rate, Hz (default 1000) | bursts of 1–16 seeded random bytes between frames |
//! | `usb-bad-frame` | optional (forever) | rate, Hz (default 1000) | extra 18-byte frames with a wrong checksum between frames (no frame lost) |
//! | `usb-checksum` | optional (one event) | rate, Hz (default: one) | real frames go out with a wrong checksum (those frames are lost) |
//! | `usb-drop-byte` | optional (one event) | rate, Hz (default: one) | one byte of a real frame is lost |
//! | `usb-stall` | required | — | nothing is written for `duration`; the bytes are held and then sent at once |
//!
//! Events of a rate fault fall at `start + k / rate`; a fault without a rate acts once, on the
//! first frame at or after `start`. Pure and clock-free: the caller says what time it is.

use core::fmt;

use rmp_can::usb::FRAME_LEN;

use crate::fault::NS_PER_S;

/// One kind of link fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkFaultKind {
    /// Random bytes between frames.
    Garbage,
    /// Whole frames with a wrong checksum between frames.
    BadFrame,
    /// Real frames with a wrong checksum.
    Checksum,
    /// One byte of a real frame lost.
    DropByte,
    /// The link writes nothing for a while, then everything at once.
    Stall,
}

impl LinkFaultKind {
    const ALL: [(&'static str, LinkFaultKind); 5] = [
        ("usb-garbage", LinkFaultKind::Garbage),
        ("usb-bad-frame", LinkFaultKind::BadFrame),
        ("usb-checksum", LinkFaultKind::Checksum),
        ("usb-drop-byte", LinkFaultKind::DropByte),
        ("usb-stall", LinkFaultKind::Stall),
    ];

    /// The grammar's name.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(_, k)| *k == self)
            .map_or("usb-?", |(n, _)| n)
    }

    /// `true` for the kinds that insert events at a rate by default (1 kHz).
    fn rate_by_default(self) -> bool {
        matches!(self, LinkFaultKind::Garbage | LinkFaultKind::BadFrame)
    }
}

/// One link fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkFault {
    /// What it does.
    pub kind: LinkFaultKind,
    /// When it starts, ns of simulator time.
    pub start_ns: u64,
    /// How long it lasts, ns (`None`: forever, or once for the one-shot kinds).
    pub duration_ns: Option<u64>,
    /// Events per second (`None`: once).
    pub rate_hz: Option<f64>,
}

impl fmt::Display for LinkFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}@{}", self.kind.name(), self.start_ns as f64 / 1e9)?;
        if let Some(d) = self.duration_ns {
            write!(f, "+{}", d as f64 / 1e9)?;
        }
        if let Some(r) = self.rate_hz {
            write!(f, "={r}")?;
        }
        Ok(())
    }
}

/// Why a link fault spec does not parse.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("link fault {spec:?}: {reason}")]
pub struct LinkFaultError {
    /// The spec as given.
    pub spec: String,
    /// What is wrong.
    pub reason: String,
}

/// `true` if `spec` names a link fault (its kind starts with `usb-`), so a caller can route it
/// here instead of to [`crate::fault`].
pub fn is_link_fault(spec: &str) -> bool {
    spec.trim_start().starts_with("usb-")
}

impl core::str::FromStr for LinkFault {
    type Err = LinkFaultError;
    fn from_str(spec: &str) -> Result<Self, LinkFaultError> {
        let err = |reason: String| LinkFaultError {
            spec: spec.to_string(),
            reason,
        };
        let s = spec.trim();
        let (kind_text, rest) = s
            .split_once('@')
            .ok_or_else(|| err("missing '@start'".into()))?;
        let kind = LinkFaultKind::ALL
            .iter()
            .find(|(n, _)| *n == kind_text)
            .map(|(_, k)| *k)
            .ok_or_else(|| {
                err(format!(
                    "unknown kind {kind_text:?} (usb-garbage, usb-bad-frame, usb-checksum, usb-drop-byte, usb-stall)"
                ))
            })?;
        let (times, value) = match rest.split_once('=') {
            Some((t, v)) => (t, Some(v)),
            None => (rest, None),
        };
        let (start, duration) = match times.split_once('+') {
            Some((a, d)) => (a, Some(d)),
            None => (times, None),
        };
        let secs = |what: &str, t: &str| -> Result<u64, LinkFaultError> {
            let v: f64 = t
                .trim()
                .parse()
                .map_err(|_| err(format!("{what} {t:?} is not a number of seconds")))?;
            if !v.is_finite() || !(0.0..=1e6).contains(&v) {
                return Err(err(format!("{what} {v} s is outside 0..=1e6 s")));
            }
            Ok((v * NS_PER_S as f64).round() as u64)
        };
        let start_ns = secs("start", start)?;
        let duration_ns = duration.map(|d| secs("duration", d)).transpose()?;
        let rate_hz = match value {
            Some(v) => {
                if kind == LinkFaultKind::Stall {
                    return Err(err("usb-stall takes no value".into()));
                }
                let r: f64 = v
                    .trim()
                    .parse()
                    .map_err(|_| err(format!("rate {v:?} is not a number")))?;
                if !r.is_finite() || !(0.001..=100_000.0).contains(&r) {
                    return Err(err(format!("rate {r} Hz is outside 0.001..=100000 Hz")));
                }
                Some(r)
            }
            None if kind.rate_by_default() => Some(1000.0),
            None => None,
        };
        if kind == LinkFaultKind::Stall && duration_ns.is_none() {
            return Err(err("usb-stall needs a duration (usb-stall@T+D)".into()));
        }
        Ok(LinkFault {
            kind,
            start_ns,
            duration_ns,
            rate_hz,
        })
    }
}

impl LinkFault {
    fn end_ns(&self) -> u64 {
        self.duration_ns
            .map_or(u64::MAX, |d| self.start_ns.saturating_add(d))
    }

    /// Events due in `[start, min(now, end)]`, counted from the start (one-shot: 0 or 1).
    fn due_by(&self, now_ns: u64) -> u64 {
        if now_ns < self.start_ns {
            return 0;
        }
        match self.rate_hz {
            None => 1,
            Some(r) => {
                let t = now_ns.min(self.end_ns()) - self.start_ns;
                (t as f64 * 1e-9 * r).floor() as u64 + 1
            }
        }
    }
}

/// Counters of what the link faults did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkFaultStats {
    /// Garbage bursts written.
    pub garbage_bursts: u64,
    /// Garbage bytes written.
    pub garbage_bytes: u64,
    /// Bad frames inserted.
    pub bad_frames: u64,
    /// Real frames sent with a wrong checksum.
    pub corrupted_frames: u64,
    /// Bytes of real frames dropped.
    pub dropped_bytes: u64,
    /// Stalls begun.
    pub stalls: u64,
}

/// The link faults of a run, and how far each has acted. Apply it to every frame the robot
/// writes ([`LinkFaults::frame`]) and, between frames, to the passing time
/// ([`LinkFaults::idle`]); it appends the bytes the line carries to `out`.
#[derive(Debug, Clone)]
pub struct LinkFaults {
    faults: Vec<LinkFault>,
    done: Vec<u64>,
    rng: u64,
    held: Vec<u8>,
    in_stall: bool,
    stats: LinkFaultStats,
}

/// Most bytes a stall holds (a real FTDI chip holds a few hundred; beyond this, bytes are lost).
const STALL_HOLD_MAX: usize = 1 << 16;

impl LinkFaults {
    /// A plan of link faults; `seed` seeds the garbage.
    pub fn new(faults: Vec<LinkFault>, seed: u64) -> Self {
        Self {
            done: vec![0; faults.len()],
            faults,
            rng: seed ^ 0x9E37_79B9_7F4A_7C15 | 1,
            held: Vec::new(),
            in_stall: false,
            stats: LinkFaultStats::default(),
        }
    }

    /// Parses every spec (each in this module's grammar).
    pub fn parse(specs: &[&str], seed: u64) -> Result<Self, LinkFaultError> {
        let faults = specs
            .iter()
            .map(|s| s.parse())
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self::new(faults, seed))
    }

    /// `true` when there is no fault.
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// What the faults did so far.
    pub fn stats(&self) -> &LinkFaultStats {
        &self.stats
    }

    /// `true` while a stall holds the line at `now_ns`.
    pub fn stalled(&self, now_ns: u64) -> bool {
        self.faults
            .iter()
            .any(|f| f.kind == LinkFaultKind::Stall && (f.start_ns..f.end_ns()).contains(&now_ns))
    }

    /// The bytes that reach the line when the robot writes `frame` at `now_ns`, appended to
    /// `out`: inserted garbage and bad frames first, then the frame as the faults leave it.
    pub fn frame(&mut self, now_ns: u64, frame: &[u8; FRAME_LEN], out: &mut Vec<u8>) {
        let mut bytes = *frame;
        let mut len = FRAME_LEN;
        let mut line = Vec::with_capacity(64);
        self.insertions(now_ns, frame, &mut line);
        for i in 0..self.faults.len() {
            let f = self.faults[i];
            let due = f.due_by(now_ns);
            if self.done[i] >= due {
                continue;
            }
            match f.kind {
                LinkFaultKind::Checksum => {
                    self.done[i] = due;
                    bytes[FRAME_LEN - 1] ^= 0x5A;
                    self.stats.corrupted_frames += 1;
                }
                LinkFaultKind::DropByte => {
                    self.done[i] = due;
                    let at = 2 + (self.next_random() % (FRAME_LEN as u64 - 2)) as usize;
                    bytes.copy_within(at + 1.., at);
                    len -= 1;
                    self.stats.dropped_bytes += 1;
                }
                _ => {}
            }
        }
        line.extend_from_slice(&bytes[..len]);
        self.emit(now_ns, &line, out);
    }

    /// The bytes that reach the line at `now_ns` with no frame to write (garbage due, bytes a
    /// stall held), appended to `out`.
    pub fn idle(&mut self, now_ns: u64, out: &mut Vec<u8>) {
        let mut line = Vec::new();
        self.insertions(now_ns, &[0; FRAME_LEN], &mut line);
        self.emit(now_ns, &line, out);
    }

    fn emit(&mut self, now_ns: u64, line: &[u8], out: &mut Vec<u8>) {
        let stalled = self.stalled(now_ns);
        if stalled && !self.in_stall {
            self.stats.stalls += 1;
        }
        self.in_stall = stalled;
        if stalled {
            let room = STALL_HOLD_MAX.saturating_sub(self.held.len());
            self.held.extend_from_slice(&line[..line.len().min(room)]);
            return;
        }
        out.append(&mut self.held);
        out.extend_from_slice(line);
    }

    /// Garbage bursts and bad frames due by `now_ns` (a bad frame is a copy of `template`
    /// with its checksum wrong).
    fn insertions(&mut self, now_ns: u64, template: &[u8; FRAME_LEN], line: &mut Vec<u8>) {
        for i in 0..self.faults.len() {
            let f = self.faults[i];
            let due = f.due_by(now_ns);
            while self.done[i] < due {
                match f.kind {
                    LinkFaultKind::Garbage => {
                        let n = 1 + (self.next_random() % 16) as usize;
                        for _ in 0..n {
                            let b = self.next_random() as u8;
                            line.push(b);
                        }
                        self.stats.garbage_bursts += 1;
                        self.stats.garbage_bytes += n as u64;
                    }
                    LinkFaultKind::BadFrame => {
                        let mut bad = *template;
                        bad[..2].copy_from_slice(&rmp_can::usb::SYNC);
                        bad[FRAME_LEN - 1] =
                            rmp_can::usb::checksum(&core::array::from_fn(|k| bad[k]))
                                .wrapping_add(1 + (self.next_random() % 255) as u8);
                        line.extend_from_slice(&bad);
                        self.stats.bad_frames += 1;
                    }
                    _ => break,
                }
                self.done[i] += 1;
            }
        }
    }

    /// xorshift64: seeded, reproducible garbage.
    fn next_random(&mut self) -> u64 {
        let mut x = self.rng;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.rng = x;
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rmp_can::{Deframed, Deframer, RawFrame, UsbFrame};

    fn frame(v: u8) -> [u8; FRAME_LEN] {
        *UsbFrame::from_robot(
            &RawFrame::new(0x401, &[v, 0, 0, 0, 0, 0, 0, 0]).unwrap(),
            rmp_can::Origin::BoardA,
        )
        .unwrap()
        .bytes()
    }

    fn frames(bytes: &[u8]) -> usize {
        Deframer::new()
            .feed(bytes)
            .filter(|e| matches!(e, Deframed::Frame(_)))
            .count()
    }

    #[test]
    fn grammar_parses_and_prints_back() {
        for s in [
            "usb-garbage@1+2=1000",
            "usb-bad-frame@0.5",
            "usb-checksum@3",
            "usb-drop-byte@2+1=10",
            "usb-stall@4+0.2",
        ] {
            let f: LinkFault = s.parse().unwrap();
            let again: LinkFault = f.to_string().parse().unwrap();
            assert_eq!(f, again, "{s}");
        }
        assert_eq!(
            "usb-garbage@1".parse::<LinkFault>().unwrap().rate_hz,
            Some(1000.0)
        );
        for bad in [
            "usb-stall@4",
            "usb-stall@4+1=3",
            "usb-noise@1",
            "usb-garbage",
            "usb-garbage@x",
            "usb-garbage@1=0",
            "usb-garbage@-1",
        ] {
            let e = bad.parse::<LinkFault>().unwrap_err();
            assert!(e.to_string().contains(bad), "{e}");
        }
        assert!(is_link_fault("usb-stall@1+1") && !is_link_fault("bus-off@1"));
    }

    #[test]
    fn garbage_and_bad_frames_cost_no_frame() {
        let mut lf = LinkFaults::parse(&["usb-garbage@0=1000", "usb-bad-frame@0=1000"], 7).unwrap();
        let mut out = Vec::new();
        for k in 0..100u64 {
            lf.frame(k * 1_000_000, &frame(k as u8), &mut out);
        }
        assert_eq!(frames(&out), 100);
        assert_eq!(lf.stats().garbage_bursts, 100);
        assert_eq!(lf.stats().bad_frames, 100);
    }

    #[test]
    fn checksum_and_dropped_byte_cost_their_frame_only() {
        let mut lf =
            LinkFaults::parse(&["usb-checksum@0.0105", "usb-drop-byte@0.0505"], 1).unwrap();
        let mut out = Vec::new();
        for k in 0..10u64 {
            lf.frame(k * 10_000_000, &frame(k as u8), &mut out);
        }
        assert_eq!(frames(&out), 8);
        assert_eq!(out.len(), 10 * FRAME_LEN - 1);
    }

    #[test]
    fn a_stall_holds_then_releases() {
        let mut lf = LinkFaults::parse(&["usb-stall@0.01+0.02"], 1).unwrap();
        let mut out = Vec::new();
        lf.frame(0, &frame(0), &mut out);
        lf.frame(15_000_000, &frame(1), &mut out);
        lf.frame(25_000_000, &frame(2), &mut out);
        assert_eq!(out.len(), FRAME_LEN);
        lf.idle(30_000_000, &mut out);
        assert_eq!(frames(&out), 3);
        assert_eq!(lf.stats().stalls, 1);
    }
}
