//! The live view's sink: a byte ring of encoded entries (see the `wire` module: a small
//! header and the message JSON) from the publisher thread to the live server's feed thread.
//!
//! The publisher's end ([`LiveTap`], a [`Sink`]) encodes each record and never blocks; the
//! reader's end ([`TapReader`]) takes the bytes off the ring and hands its consumer the whole
//! entries, keeping a partly read one for the next read.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use super::record::LogRecord;
use super::sink::Sink;
use super::tf::{self, Robot3d, RobotGeometry};

use super::wire::{self, Decoded, Entry, MAX_WIRE_BYTES};

/// Most bytes a tap's reader takes from the ring at once, as its consumers read (its buffer
/// holds this much plus one partly read entry, so a read never allocates).
pub const TAP_CHUNK_BYTES: usize = 256 * 1024;

/// The sink of the live view: encodes every record as an entry (its message JSON, the same
/// bytes the log file writes) into the ring its [`TapReader`] drains. Never blocks: a full
/// ring drops the entry and counts it, whatever the clock (the log itself may wait in virtual
/// time, the tap never does).
pub struct LiveTap {
    producer: rtrb::Producer<u8>,
    scratch: Vec<u8>,
    counters: TapCounters,
    robot: Option<TapRobot>,
}

/// `/tf` and `/scene` made from the typed pose and status records (the feed only forwards
/// them: it reads no record's JSON back).
struct TapRobot {
    robot: Robot3d,
    json: Vec<u8>,
}

/// The entries a [`LiveTap`] was offered and dropped, readable from any thread.
#[derive(Clone, Debug, Default)]
pub struct TapCounters(Arc<[AtomicU64; 2]>);

impl TapCounters {
    /// Entries offered.
    pub fn offered(&self) -> u64 {
        self.0[0].load(Ordering::Relaxed)
    }

    /// Entries dropped because the reader's ring was full (or the reader had gone).
    pub fn dropped(&self) -> u64 {
        self.0[1].load(Ordering::Relaxed)
    }

    fn add(&self, which: usize) {
        self.0[which].fetch_add(1, Ordering::Relaxed);
    }
}

impl std::fmt::Debug for LiveTap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveTap")
            .field("offered", &self.offered())
            .field("dropped", &self.dropped())
            .finish()
    }
}

impl Sink for LiveTap {
    fn record(&mut self, record: &LogRecord) {
        if wire::encode(record, &mut self.scratch) {
            self.offer_scratch();
        } else {
            self.counters.add(0);
            self.counters.add(1);
        }
        if matches!(record, LogRecord::Pose(_) | LogRecord::Status(_)) {
            self.robot_3d(record);
        }
    }
}

/// A byte ring of `bytes` whose pages were written once, empty again: the loop never takes a
/// page fault on it later.
pub(super) fn prefaulted_ring(bytes: usize) -> (rtrb::Producer<u8>, rtrb::Consumer<u8>) {
    let (mut producer, mut consumer) = rtrb::RingBuffer::new(bytes);
    if let Ok(mut chunk) = producer.write_chunk(bytes) {
        let (a, b) = chunk.as_mut_slices();
        a.fill(0);
        b.fill(0);
        chunk.commit_all();
    }
    if let Ok(chunk) = consumer.read_chunk(bytes) {
        chunk.commit_all();
    }
    (producer, consumer)
}

impl LiveTap {
    /// A tap and the reader of its ring of `bytes` (at least one largest entry); the ring's
    /// pages are touched here.
    pub fn new(bytes: usize) -> (Self, TapReader) {
        let (producer, consumer) = prefaulted_ring(bytes.max(MAX_WIRE_BYTES));
        (
            Self {
                producer,
                scratch: Vec::with_capacity(MAX_WIRE_BYTES),
                counters: TapCounters::default(),
                robot: None,
            },
            TapReader {
                consumer,
                pending: Vec::with_capacity(TAP_CHUNK_BYTES + MAX_WIRE_BYTES),
            },
        )
    }

    /// Also sends `/tf` after every pose and `/scene` once a second, drawn with `geometry`.
    pub fn with_geometry(mut self, geometry: RobotGeometry) -> Self {
        self.robot = Some(TapRobot {
            robot: Robot3d::new(geometry),
            json: Vec::with_capacity(4096),
        });
        self
    }

    /// Offers the entry in `scratch`.
    fn offer_scratch(&mut self) {
        let entry = std::mem::take(&mut self.scratch);
        self.offer(&entry);
        self.scratch = entry;
    }

    /// The `/tf` a pose makes (and `/scene` when one is due), from the typed record.
    fn robot_3d(&mut self, record: &LogRecord) {
        let Some(mut robot) = self.robot.take() else {
            return;
        };
        if let Some(scene_due) = robot.robot.observe(record) {
            let (t_ns, cycle) = (record.t_ns(), record.cycle());
            let r = &mut robot;
            let g = &r.robot.geometry;
            r.robot.state.transforms(g, t_ns, &mut r.json);
            let json = &r.json;
            if wire::encode_json(wire::Kind::Tf, t_ns, cycle, &mut self.scratch, |b| {
                b.extend_from_slice(json)
            }) {
                self.offer_scratch();
            }
            if scene_due {
                tf::scene(&r.robot.geometry, t_ns, &mut r.json);
                let json = &r.json;
                if wire::encode_json(wire::Kind::Scene, t_ns, cycle, &mut self.scratch, |b| {
                    b.extend_from_slice(json)
                }) {
                    self.offer_scratch();
                }
            }
        }
        self.robot = Some(robot);
    }

    /// Copies one encoded entry into the ring, or counts it dropped when it does not fit.
    #[inline]
    pub(super) fn offer(&mut self, entry: &[u8]) {
        self.counters.add(0);
        if self.producer.push_entire_slice(entry).is_err() {
            self.counters.add(1);
        }
    }

    /// Entries offered.
    pub fn offered(&self) -> u64 {
        self.counters.offered()
    }

    /// Entries dropped because the live server's ring was full (or it had gone).
    pub fn dropped(&self) -> u64 {
        self.counters.dropped()
    }

    /// The counters, to read after the tap moved to the publisher thread.
    pub fn counters(&self) -> TapCounters {
        self.counters.clone()
    }
}

/// The reader's end of a tap: takes bytes off the ring and decodes them into entries,
/// keeping the incomplete tail of the last read for the next one.
pub struct TapReader {
    consumer: rtrb::Consumer<u8>,
    /// Bytes taken off the ring and not yet decoded (at most a partly read entry between
    /// reads).
    pending: Vec<u8>,
}

impl std::fmt::Debug for TapReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TapReader")
            .field("queued", &self.consumer.slots())
            .field("pending", &self.pending.len())
            .finish()
    }
}

impl TapReader {
    /// Takes up to `max_bytes` from the ring and calls `each` with every whole entry they
    /// complete, in order; skips entries that do not decode. Returns the bytes taken (0: the
    /// ring was empty and nothing was decoded).
    pub fn read(&mut self, max_bytes: usize, mut each: impl FnMut(&Entry<'_>)) -> usize {
        let n = self.consumer.slots().min(max_bytes);
        if n == 0 {
            return 0;
        }
        if let Ok(chunk) = self.consumer.read_chunk(n) {
            let (a, b) = chunk.as_slices();
            self.pending.extend_from_slice(a);
            self.pending.extend_from_slice(b);
            chunk.commit_all();
        }
        let mut at = 0;
        while at < self.pending.len() {
            match wire::decode(&self.pending[at..]) {
                Decoded::Entry(e, len) => {
                    at += len;
                    each(&e);
                }
                Decoded::Invalid(len) => at += len,
                Decoded::Incomplete => break,
            }
        }
        self.pending.drain(..at);
        n
    }

    /// True once the tap is gone (its sender dropped) and the ring is empty: no entry will
    /// come any more.
    pub fn is_finished(&self) -> bool {
        self.consumer.is_abandoned() && self.consumer.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{EventKind, EventLevel, EventRecord, LogRecord};

    fn entry(cycle: u64) -> Vec<u8> {
        let mut buf = Vec::with_capacity(MAX_WIRE_BYTES);
        let r = EventRecord::new(
            cycle,
            cycle,
            EventLevel::Info,
            EventKind::Custom("test"),
            "tap",
        );
        assert!(wire::encode(&LogRecord::Event(r), &mut buf));
        buf
    }

    /// The cycles of the entries one read delivers, and the bytes it took.
    fn cycles(reader: &mut TapReader, max_bytes: usize) -> (Vec<u64>, usize) {
        let mut got = Vec::new();
        let n = reader.read(max_bytes, |e| got.push(e.cycle));
        (got, n)
    }

    #[test]
    fn an_entry_split_across_reads_is_delivered_once_whole() {
        let (mut tap, mut reader) = LiveTap::new(MAX_WIRE_BYTES);
        let e = entry(7);
        let half = e.len() / 2;
        tap.offer(&e);
        assert_eq!(cycles(&mut reader, half), (vec![], half));
        assert_eq!(cycles(&mut reader, usize::MAX), (vec![7], e.len() - half));
        assert_eq!(cycles(&mut reader, usize::MAX), (vec![], 0));
        assert!(reader.pending.is_empty());
    }

    #[test]
    fn an_invalid_entry_is_skipped_and_the_next_delivered() {
        let (mut tap, mut reader) = LiveTap::new(MAX_WIRE_BYTES);
        let mut bad = entry(1);
        bad[0] = 0xff; // no such kind; the length still tells where the next entry starts
        tap.offer(&bad);
        tap.offer(&entry(2));
        assert_eq!(
            cycles(&mut reader, usize::MAX),
            (vec![2], bad.len() + entry(2).len())
        );
    }

    #[test]
    fn finished_only_when_the_tap_is_gone_and_the_ring_drained() {
        let (mut tap, mut reader) = LiveTap::new(MAX_WIRE_BYTES);
        tap.offer(&entry(1));
        assert!(!reader.is_finished());
        drop(tap);
        assert!(!reader.is_finished(), "an entry is still queued");
        assert_eq!(cycles(&mut reader, usize::MAX).0, vec![1]);
        assert!(reader.is_finished());
        assert_eq!(cycles(&mut reader, usize::MAX), (vec![], 0));
    }

    /// The pose of cycle `k` at 10 ms a cycle, driving +x at 1 m/s.
    fn pose(k: u64) -> LogRecord {
        LogRecord::Pose(crate::record::PoseRecord {
            cycle: k,
            t_ns: k * 10_000_000,
            x_m: 0.01 * k as f64,
            y_m: 0.0,
            theta_rad: 0.0,
            pitch_rad: 0.0,
            pitch_rate_rad_s: 0.0,
            v_m_s: 1.0,
            omega_rad_s: 0.0,
        })
    }

    #[test]
    fn a_tap_with_geometry_sends_tf_after_each_pose_and_a_scene_a_second() {
        let (tap, mut reader) = LiveTap::new(1 << 20);
        let mut tap = tap.with_geometry(RobotGeometry::default());
        for k in 0..250u64 {
            tap.record(&pose(k));
        }
        let mut kinds = Vec::new();
        let mut last_tf = Vec::new();
        reader.read(usize::MAX, |e| {
            kinds.push((e.kind, e.cycle));
            if e.kind == wire::Kind::Tf {
                last_tf = e.json.to_vec();
            }
        });
        let count = |k| kinds.iter().filter(|(x, _)| *x == k).count();
        assert_eq!(count(wire::Kind::Pose), 250);
        assert_eq!(count(wire::Kind::Tf), 250);
        let scenes: Vec<u64> = kinds
            .iter()
            .filter(|(k, _)| *k == wire::Kind::Scene)
            .map(|(_, c)| *c)
            .collect();
        assert_eq!(scenes, [0, 100, 200]);
        let v: serde_json::Value = serde_json::from_slice(&last_tf).expect("tf json");
        assert_eq!(v["transforms"][0]["translation"]["x"], 2.49);
        // Without geometry: the records only.
        let (mut plain, mut reader) = LiveTap::new(1 << 16);
        plain.record(&pose(0));
        let mut n = 0;
        reader.read(usize::MAX, |_| n += 1);
        assert_eq!(n, 1);
    }

    #[test]
    fn a_read_takes_at_most_max_bytes() {
        let (mut tap, mut reader) = LiveTap::new(MAX_WIRE_BYTES);
        let entries: Vec<Vec<u8>> = (0..3).map(entry).collect();
        for e in &entries {
            tap.offer(e);
        }
        let [a, b, c] = [0, 1, 2].map(|i| entries[i].len());
        // The first entry and half the second: the first delivered, the half kept.
        assert_eq!(cycles(&mut reader, a + b / 2), (vec![0], a + b / 2));
        // The second's rest and half the third.
        let n = b - b / 2 + c / 2;
        assert_eq!(cycles(&mut reader, n), (vec![1], n));
        assert_eq!(cycles(&mut reader, usize::MAX), (vec![2], c - c / 2));
        assert_eq!((tap.offered(), tap.dropped()), (3, 0));
    }
}
