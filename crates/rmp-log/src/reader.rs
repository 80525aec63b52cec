//! Reading rmp logs back, leniently: a file without its summary and footer (a run cut short by
//! `kill -9` or power loss) reads up to the last complete chunk, and the reader says where and
//! why it stopped instead of failing. A damaged record, chunk or message is skipped and
//! reported ([`LogReader::damage`]: its bytes and the time range lost), and everything else is
//! given back.
//!
//! Built on the damage-tolerant [`scan`](super::scan) of the data section (streaming, bounded
//! memory, end magic not required, chunk CRCs checked before any message of the chunk is
//! used).

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::Record;
use serde::Deserialize;

use super::error::LogError;
use super::meta::{LOG_STATS_METADATA_NAME, RUN_METADATA_NAME, RunMetadata};
use super::record::{
    CanFrameRecord, CommandRecord, EventLevel, PoseRecord, SimTruthRecord, StatusRecord,
    TimingRecord, de_f64,
};
use super::scan::{Damage, Scanned, Scanner};
use super::schema;

/// Longest record the reader accepts (a damaged length field must not make it allocate
/// gigabytes); far above the writer's 1 MiB chunks.
pub(crate) const RECORD_LENGTH_LIMIT: usize = 256 * 1024 * 1024;

/// Controller signals read back from `/control/<controller>`.
#[derive(Clone, Debug, PartialEq)]
pub struct SignalsEntry {
    /// Executor cycle.
    pub cycle: u64,
    /// Log time, ns since the start of the run.
    pub t_ns: u64,
    /// Controller name (from the topic).
    pub controller: String,
    /// Signals, sorted by name.
    pub signals: Vec<(String, f64)>,
}

impl SignalsEntry {
    /// The value of signal `name`.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.signals
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| *v)
    }

    /// The tracked reference `(x, y, theta)` of this cycle, from the signals named
    /// `x_ref_m`/`y_ref_m`/`theta_ref_rad` or, failing those, `x_d_m`/`y_d_m`/`theta_d_rad`
    /// (the trackers' desired posture).
    pub fn reference(&self) -> (Option<f64>, Option<f64>, Option<f64>) {
        let pick = |a: &str, b: &str| self.get(a).or_else(|| self.get(b));
        (
            pick("x_ref_m", "x_d_m"),
            pick("y_ref_m", "y_d_m"),
            pick("theta_ref_rad", "theta_d_rad"),
        )
    }
}

/// An event read back from `/events`.
#[derive(Clone, Debug, PartialEq)]
pub struct EventEntry {
    /// Executor cycle.
    pub cycle: u64,
    /// Log time, ns since the start of the run.
    pub t_ns: u64,
    /// Severity.
    pub level: EventLevel,
    /// Kind (e.g. `safe-stop`).
    pub kind: String,
    /// Message, with the detail appended after `": "` when there is one.
    pub message: String,
    /// Detail text.
    pub detail: String,
    /// Numeric values.
    pub values: Vec<f64>,
}

/// The writer's counters read back from `/log/stats` or the final `rmp.log` metadata.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WriterCounters {
    /// Records queued by the loop.
    pub sent: u64,
    /// Records dropped because the queue was full.
    pub dropped: u64,
    /// Records written.
    pub written: u64,
}

/// One decoded item of a log, in file order.
#[derive(Clone, Debug, PartialEq)]
pub enum LogEntry {
    /// `/can/rx`.
    CanRx(CanFrameRecord),
    /// `/can/tx`.
    CanTx(CanFrameRecord),
    /// `/rmp/status`.
    Status(StatusRecord),
    /// `/rmp/pose`.
    Pose(PoseRecord),
    /// `/rmp/command`.
    Command(CommandRecord),
    /// `/control/<name>`.
    Signals(SignalsEntry),
    /// `/executor/timing`.
    Timing(TimingRecord),
    /// `/events`.
    Event(EventEntry),
    /// `/sim/truth`.
    SimTruth(SimTruthRecord),
    /// `/log/stats`.
    LogStats(WriterCounters),
    /// An MCAP metadata record.
    Metadata {
        /// Record name (`rmp.run`, `rmp.log`, …).
        name: String,
        /// Its key/value pairs.
        entries: BTreeMap<String, String>,
    },
    /// A message on a channel this reader does not know (kept countable, not decoded).
    Other {
        /// Channel topic.
        topic: String,
    },
}

#[derive(Deserialize)]
struct FrameIn {
    t_ns: u64,
    id: u16,
    dlc: u8,
    data: Vec<u8>,
}

#[derive(Deserialize)]
struct CanIn {
    cycle: u64,
    frames: Vec<FrameIn>,
}

#[derive(Deserialize)]
struct EventIn {
    #[serde(default)]
    cycle: u64,
    level: u8,
    #[serde(default)]
    message: String,
    #[serde(default)]
    kind: String,
    #[serde(default)]
    detail: String,
    #[serde(default)]
    values: Vec<Option<f64>>,
}

#[derive(Deserialize)]
struct StatsIn {
    sent: u64,
    dropped: u64,
    written: u64,
}

#[derive(Deserialize)]
struct SignalsIn {
    #[serde(default)]
    cycle: u64,
    #[serde(flatten)]
    rest: serde_json::Map<String, serde_json::Value>,
}

/// A streaming, lenient reader of an rmp log.
pub struct LogReader<R> {
    path: PathBuf,
    scanner: Scanner<R>,
    topics: HashMap<u16, String>,
    /// What each channel's messages are: its message encoding and schema.
    channels: HashMap<u16, ChannelCodec>,
    /// Schema records seen: id → (name, encoding, data).
    schemas: HashMap<u16, SchemaRecord>,
    /// Channel ids whose topic came from the summary section.
    trusted: std::collections::HashSet<u16>,
    /// Per-topic message counts.
    counts: BTreeMap<String, u64>,
    data_end_seen: bool,
    done: bool,
    /// Messages that did not decode (the scanner's damage is kept by the scanner).
    bad_messages: Vec<Damage>,
    /// Entries decoded from one message and not yet returned (a `/can/*` message holds
    /// several frames).
    pending: VecDeque<LogEntry>,
}

impl LogReader<File> {
    /// Opens a log file for reading. The channels of a finished file's summary section (when
    /// its CRC checks out) are known from the start, so a message whose channel record in the
    /// data section was damaged still reads.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, LogError> {
        let path = path.as_ref().to_path_buf();
        let io = |source| LogError::Io {
            path: path.clone(),
            source,
        };
        let mut file = crate::files::open_regular(&path, crate::files::LOG).map_err(io)?;
        let summary = summary_channels(&mut file).unwrap_or_default();
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        Ok(Self::with_known_channels(path, file, summary))
    }
}

/// A schema record: name, encoding, data.
#[derive(Clone, Debug, Default)]
struct SchemaRecord {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

/// How a channel's messages decode.
#[derive(Clone, Debug, Default)]
struct ChannelCodec {
    /// `protobuf` (this version's logs) or `json` (the logs of rmp before it).
    protobuf: bool,
    schema_id: u16,
    /// A `/control/*` channel's field number → signal name, once read from its schema.
    signal_fields: Option<Vec<(u32, String)>>,
}

/// What the summary section tells about channels: id → topic and codec, and the schemas.
#[derive(Default)]
struct Summary {
    channels: HashMap<u16, (String, ChannelCodec)>,
    schemas: HashMap<u16, SchemaRecord>,
}

fn codec_of(ch: &mcap::records::Channel) -> ChannelCodec {
    ChannelCodec {
        protobuf: ch.message_encoding == crate::proto::schema::MESSAGE_ENCODING,
        schema_id: ch.schema_id,
        signal_fields: None,
    }
}

/// Channels and schemas from the summary section of a finished MCAP file, when the footer is
/// there and the summary's CRC (if written) matches; None otherwise.
fn summary_channels(file: &mut File) -> Option<Summary> {
    const FOOTER: u64 = 1 + 8 + 8 + 8 + 4;
    let len = file.metadata().ok()?.len();
    let magic = mcap::MAGIC.len() as u64;
    let footer_at = len.checked_sub(FOOTER + magic)?;
    let mut tail = vec![0u8; (FOOTER + magic) as usize];
    file.seek(SeekFrom::Start(footer_at)).ok()?;
    file.read_exact(&mut tail).ok()?;
    if tail[0] != 0x02 || &tail[FOOTER as usize..] != mcap::MAGIC {
        return None;
    }
    let le8 = |b: &[u8]| u64::from_le_bytes(b.try_into().unwrap_or([0; 8]));
    let summary_start = le8(&tail[9..17]);
    let crc = u32::from_le_bytes(tail[25..29].try_into().ok()?);
    if summary_start == 0 || summary_start >= footer_at {
        return None;
    }
    let size = usize::try_from(footer_at - summary_start).ok()?;
    if size > RECORD_LENGTH_LIMIT {
        return None;
    }
    let mut summary = vec![0u8; size];
    file.seek(SeekFrom::Start(summary_start)).ok()?;
    file.read_exact(&mut summary).ok()?;
    if crc != 0 {
        // The summary CRC covers the summary and offset sections and the footer up to itself.
        let mut h = crc32fast::Hasher::new();
        h.update(&summary);
        h.update(&tail[..25]);
        if h.finalize() != crc {
            return None;
        }
    }
    let mut out = Summary::default();
    let mut at = 0usize;
    while at + 9 <= summary.len() {
        let opcode = summary[at];
        let n = usize::try_from(le8(&summary[at + 1..at + 9])).ok()?;
        let body = summary.get(at + 9..at.checked_add(9 + n)?)?;
        match mcap::parse_record(opcode, body) {
            Ok(Record::Channel(ch)) => {
                out.channels
                    .insert(ch.id, (ch.topic.clone(), codec_of(&ch)));
            }
            Ok(Record::Schema { header, data }) => {
                out.schemas.insert(
                    header.id,
                    SchemaRecord {
                        name: header.name.clone(),
                        encoding: header.encoding.clone(),
                        data: data.into_owned(),
                    },
                );
            }
            _ => {}
        }
        at += 9 + n;
    }
    Some(out)
}

impl<R: Read> LogReader<R> {
    /// Reads a log from any byte source; `path` only names it in errors.
    pub fn new(path: impl Into<PathBuf>, source: R) -> Self {
        Self::with_known_channels(path.into(), source, Summary::default())
    }

    /// A reader that knows `channels` (id → topic, trusted over the data section's records)
    /// from the start.
    fn with_known_channels(path: PathBuf, source: R, summary: Summary) -> Self {
        let mut topics = HashMap::new();
        let mut channels = HashMap::new();
        for (id, (topic, codec)) in summary.channels {
            topics.insert(id, topic);
            channels.insert(id, codec);
        }
        Self {
            path,
            scanner: Scanner::new(source).with_channels(topics.keys().copied()),
            trusted: topics.keys().copied().collect(),
            topics,
            channels,
            schemas: summary.schemas,
            counts: BTreeMap::new(),
            data_end_seen: false,
            done: false,
            bad_messages: Vec::new(),
            pending: VecDeque::new(),
        }
    }

    /// True when the data section ended properly (the writer finished the file).
    pub fn finished(&self) -> bool {
        self.data_end_seen
    }

    /// Why reading stopped before the end of the data section, if it did (e.g. a truncated
    /// chunk after `kill -9`). Everything before that point was read.
    pub fn stop_reason(&self) -> Option<&str> {
        self.scanner.stop_reason()
    }

    /// The damaged stretches and messages skipped so far, in file order: what was wrong, its
    /// bytes, and the time range of the messages lost.
    pub fn damage(&self) -> Vec<Damage> {
        let mut all: Vec<Damage> = self.scanner.damage().to_vec();
        all.extend(self.bad_messages.iter().cloned());
        all.sort_by_key(|d| (d.from_byte, d.to_byte));
        all
    }

    /// Messages read per topic so far (a `/can/*` message carries the frames of one cycle).
    pub fn channel_counts(&self) -> &BTreeMap<String, u64> {
        &self.counts
    }

    /// Bytes consumed from the source so far.
    pub fn bytes_read(&self) -> u64 {
        self.scanner.bytes_read()
    }

    fn bad(&self, topic: &str, log_time_ns: u64, source: serde_json::Error) -> LogError {
        LogError::BadMessage {
            path: self.path.clone(),
            topic: topic.to_string(),
            log_time_ns,
            source,
        }
    }

    fn bad_proto(&self, topic: &str, log_time_ns: u64, e: crate::proto::pb::Malformed) -> LogError {
        LogError::BadProtobuf {
            path: self.path.clone(),
            topic: topic.to_string(),
            log_time_ns,
            source: e,
        }
    }

    /// Decodes one message of `channel` into `self.pending`.
    fn decode(
        &mut self,
        channel: u16,
        topic: &str,
        t_ns: u64,
        data: &[u8],
    ) -> Result<(), LogError> {
        let protobuf = self.channels.get(&channel).is_some_and(|c| c.protobuf);
        if protobuf {
            return self.decode_protobuf(channel, topic, t_ns, data);
        }
        if topic == schema::TOPIC_CAN_RX || topic == schema::TOPIC_CAN_TX {
            let c: CanIn = serde_json::from_slice(data).map_err(|e| self.bad(topic, t_ns, e))?;
            for f in c.frames {
                let rec = CanFrameRecord::new(c.cycle, f.t_ns, f.id, f.dlc, &f.data);
                self.pending.push_back(if topic == schema::TOPIC_CAN_RX {
                    LogEntry::CanRx(rec)
                } else {
                    LogEntry::CanTx(rec)
                });
            }
            return Ok(());
        }
        let entry = self.decode_one(topic, t_ns, data)?;
        self.pending.push_back(entry);
        Ok(())
    }

    fn decode_one(&self, topic: &str, t_ns: u64, data: &[u8]) -> Result<LogEntry, LogError> {
        let bad = |e| self.bad(topic, t_ns, e);
        Ok(match topic {
            schema::TOPIC_STATUS => {
                let mut r: StatusRecord = serde_json::from_slice(data).map_err(bad)?;
                r.t_ns = t_ns;
                LogEntry::Status(r)
            }
            schema::TOPIC_POSE => {
                let mut r: PoseRecord = serde_json::from_slice(data).map_err(bad)?;
                r.t_ns = t_ns;
                LogEntry::Pose(r)
            }
            schema::TOPIC_COMMAND => {
                let mut r: CommandRecord = serde_json::from_slice(data).map_err(bad)?;
                r.t_ns = t_ns;
                LogEntry::Command(r)
            }
            schema::TOPIC_TIMING => {
                let mut r: TimingRecord = serde_json::from_slice(data).map_err(bad)?;
                r.t_ns = t_ns;
                LogEntry::Timing(r)
            }
            schema::TOPIC_SIM_TRUTH => {
                let mut r: SimTruthRecord = serde_json::from_slice(data).map_err(bad)?;
                r.t_ns = t_ns;
                LogEntry::SimTruth(r)
            }
            schema::TOPIC_EVENTS => {
                let e: EventIn = serde_json::from_slice(data).map_err(bad)?;
                LogEntry::Event(EventEntry {
                    cycle: e.cycle,
                    t_ns,
                    level: EventLevel::from_foxglove(e.level),
                    kind: e.kind,
                    message: e.message,
                    detail: e.detail,
                    values: e
                        .values
                        .into_iter()
                        .map(|v| v.unwrap_or(f64::NAN))
                        .collect(),
                })
            }
            schema::TOPIC_LOG_STATS => {
                let s: StatsIn = serde_json::from_slice(data).map_err(bad)?;
                LogEntry::LogStats(WriterCounters {
                    sent: s.sent,
                    dropped: s.dropped,
                    written: s.written,
                })
            }
            t if t.starts_with(schema::TOPIC_CONTROL_PREFIX) => {
                let s: SignalsIn = serde_json::from_slice(data).map_err(bad)?;
                let mut signals = Vec::with_capacity(s.rest.len());
                for (k, v) in s.rest {
                    if k == "t_s" {
                        continue;
                    }
                    let value = match v {
                        serde_json::Value::Null => f64::NAN,
                        other => f64_of(other).map_err(bad)?,
                    };
                    signals.push((k, value));
                }
                LogEntry::Signals(SignalsEntry {
                    cycle: s.cycle,
                    t_ns,
                    controller: t[schema::TOPIC_CONTROL_PREFIX.len()..].to_string(),
                    signals,
                })
            }
            other => LogEntry::Other {
                topic: other.to_string(),
            },
        })
    }

    /// The field number → signal name table of a protobuf `/control/*` channel (from its
    /// schema, read once).
    fn signal_fields(
        &mut self,
        channel: u16,
    ) -> Result<&[(u32, String)], crate::proto::pb::Malformed> {
        let schema_id = self.channels.get(&channel).map_or(0, |c| c.schema_id);
        let needs = self
            .channels
            .get(&channel)
            .is_some_and(|c| c.signal_fields.is_none());
        if needs {
            let fields = match self.schemas.get(&schema_id) {
                Some(s) if s.encoding == crate::proto::schema::SCHEMA_ENCODING => {
                    crate::proto::schema::control_fields(&s.name, &s.data)?
                }
                _ => Vec::new(),
            };
            if let Some(c) = self.channels.get_mut(&channel) {
                c.signal_fields = Some(fields);
            }
        }
        Ok(self
            .channels
            .get(&channel)
            .and_then(|c| c.signal_fields.as_deref())
            .unwrap_or(&[]))
    }

    /// Decodes one protobuf message (this version's logs) into `self.pending`.
    fn decode_protobuf(
        &mut self,
        channel: u16,
        topic: &str,
        t_ns: u64,
        data: &[u8],
    ) -> Result<(), LogError> {
        use crate::proto::decode as d;
        let r = match topic {
            schema::TOPIC_CAN_RX | schema::TOPIC_CAN_TX => {
                let rx = topic == schema::TOPIC_CAN_RX;
                let pending = &mut self.pending;
                d::can_frames(t_ns, data, |f| {
                    pending.push_back(if rx {
                        LogEntry::CanRx(f)
                    } else {
                        LogEntry::CanTx(f)
                    });
                })
                .map(|()| None)
            }
            schema::TOPIC_STATUS => d::status(t_ns, data).map(|r| Some(LogEntry::Status(r))),
            schema::TOPIC_POSE => d::pose(t_ns, data).map(|r| Some(LogEntry::Pose(r))),
            schema::TOPIC_COMMAND => d::command(t_ns, data).map(|r| Some(LogEntry::Command(r))),
            schema::TOPIC_TIMING => d::timing(t_ns, data).map(|r| Some(LogEntry::Timing(r))),
            schema::TOPIC_SIM_TRUTH => {
                d::sim_truth(t_ns, data).map(|r| Some(LogEntry::SimTruth(r)))
            }
            schema::TOPIC_EVENTS => d::event(data).map(|e| {
                Some(LogEntry::Event(EventEntry {
                    cycle: e.cycle,
                    t_ns,
                    level: e.level,
                    kind: e.kind,
                    message: e.message,
                    detail: e.detail,
                    values: e.values,
                }))
            }),
            schema::TOPIC_LOG_STATS => d::log_stats(data).map(|(sent, dropped, written)| {
                Some(LogEntry::LogStats(WriterCounters {
                    sent,
                    dropped,
                    written,
                }))
            }),
            t if t.starts_with(schema::TOPIC_CONTROL_PREFIX) => {
                let controller = t[schema::TOPIC_CONTROL_PREFIX.len()..].to_string();
                self.signal_fields(channel)
                    .and_then(|fields| d::signals(data, fields))
                    .map(|(cycle, mut signals)| {
                        // Sorted by name, as the JSON reader gives them.
                        signals.sort_by(|a, b| a.0.cmp(&b.0));
                        Some(LogEntry::Signals(SignalsEntry {
                            cycle,
                            t_ns,
                            controller,
                            signals,
                        }))
                    })
            }
            other => Ok(Some(LogEntry::Other {
                topic: other.to_string(),
            })),
        };
        match r {
            Ok(Some(entry)) => {
                self.pending.push_back(entry);
                Ok(())
            }
            Ok(None) => Ok(()),
            Err(e) => Err(self.bad_proto(topic, t_ns, e)),
        }
    }

    /// Notes a message that could not be used and goes on.
    fn skip_message(&mut self, at: u64, t_ns: u64, reason: String) {
        self.bad_messages.push(Damage {
            from_byte: at,
            to_byte: at,
            reason,
            after_ns: Some(t_ns),
            before_ns: Some(t_ns),
        });
    }
}

fn f64_of(v: serde_json::Value) -> Result<f64, serde_json::Error> {
    #[derive(Deserialize)]
    struct W(#[serde(deserialize_with = "de_f64")] f64);
    serde_json::from_value::<W>(v).map(|w| w.0)
}

impl<R: Read> Iterator for LogReader<R> {
    type Item = Result<LogEntry, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(entry) = self.pending.pop_front() {
                return Some(Ok(entry));
            }
            if self.done {
                return None;
            }
            let (record, at) = match self.scanner.next() {
                None => {
                    self.done = true;
                    return None;
                }
                Some(Scanned::NotMcap(reason)) => {
                    self.done = true;
                    return Some(Err(LogError::NotMcap {
                        path: self.path.clone(),
                        reason,
                    }));
                }
                Some(Scanned::Io(source)) => {
                    self.done = true;
                    return Some(Err(LogError::Io {
                        path: self.path.clone(),
                        source,
                    }));
                }
                Some(Scanned::Record(record, at)) => (record, at),
            };
            match record {
                // The summary's channels (checked by its CRC) win over a data-section record
                // that may be damaged.
                Record::Channel(ch) if !self.trusted.contains(&ch.id) => {
                    self.channels.insert(ch.id, codec_of(&ch));
                    self.topics.insert(ch.id, ch.topic);
                }
                Record::Schema { header, data } => {
                    self.schemas
                        .entry(header.id)
                        .or_insert_with(|| SchemaRecord {
                            name: header.name,
                            encoding: header.encoding,
                            data: data.into_owned(),
                        });
                }
                Record::Message { header, data } => {
                    let Some(topic) = self.topics.get(&header.channel_id).cloned() else {
                        self.skip_message(
                            at,
                            header.log_time,
                            format!("message on unknown channel {}", header.channel_id),
                        );
                        continue;
                    };
                    let before = self.pending.len();
                    if let Err(e) = self.decode(header.channel_id, &topic, header.log_time, &data) {
                        self.pending.truncate(before);
                        self.skip_message(at, header.log_time, e.to_string());
                        continue;
                    }
                    *self.counts.entry(topic).or_insert(0) += 1;
                }
                Record::Metadata(m) => {
                    return Some(Ok(LogEntry::Metadata {
                        name: m.name,
                        entries: m.metadata,
                    }));
                }
                Record::DataEnd(_) | Record::Footer(_) => {
                    self.data_end_seen = true;
                    self.done = true;
                    return None;
                }
                _ => {}
            }
        }
    }
}

/// Everything in a log, collected by kind (the tools' view of a run).
#[derive(Clone, Debug, Default)]
pub struct LogData {
    /// The file (of a split run read with [`read_run`]: its first part).
    pub path: PathBuf,
    /// The files read, in order: `path` alone, or every part of a split run.
    pub parts: Vec<PathBuf>,
    /// Part numbers missing between the first and last part read (deleted by hand).
    pub missing_parts: Vec<u32>,
    /// File size in bytes (of a split run: all parts).
    pub bytes: u64,
    /// Run metadata (`rmp.run`), if present.
    pub run: Option<RunMetadata>,
    /// Writer counters: from the final `rmp.log` metadata when the file was finished,
    /// otherwise the last `/log/stats` message.
    pub writer: Option<WriterCounters>,
    /// The data section ended properly.
    pub finished: bool,
    /// Why reading stopped early, if it did.
    pub stop_reason: Option<String>,
    /// Damaged stretches and messages skipped (everything else was read).
    pub damage: Vec<Damage>,
    /// Messages per topic.
    pub channel_counts: BTreeMap<String, u64>,
    /// `/can/rx`.
    pub can_rx: Vec<CanFrameRecord>,
    /// `/can/tx`.
    pub can_tx: Vec<CanFrameRecord>,
    /// `/rmp/status`.
    pub status: Vec<StatusRecord>,
    /// `/rmp/pose`.
    pub pose: Vec<PoseRecord>,
    /// `/rmp/command`.
    pub command: Vec<CommandRecord>,
    /// `/control/*`.
    pub signals: Vec<SignalsEntry>,
    /// `/executor/timing`.
    pub timing: Vec<TimingRecord>,
    /// `/events`.
    pub events: Vec<EventEntry>,
    /// `/sim/truth`.
    pub sim_truth: Vec<SimTruthRecord>,
}

fn counters_from_map(m: &BTreeMap<String, String>) -> WriterCounters {
    let get = |k: &str| m.get(k).and_then(|v| v.parse().ok()).unwrap_or(0);
    WriterCounters {
        sent: get("sent"),
        dropped: get("dropped"),
        written: get("written"),
    }
}

/// Reads a whole log into memory, leniently (see [`LogReader`]).
pub fn read_log(path: impl AsRef<Path>) -> Result<LogData, LogError> {
    let path = path.as_ref();
    let mut reader = LogReader::open(path)?;
    let mut data = LogData {
        path: path.to_path_buf(),
        parts: vec![path.to_path_buf()],
        bytes: std::fs::metadata(path).map(|m| m.len()).unwrap_or(0),
        ..LogData::default()
    };
    let mut final_counters = None;
    let mut last_stats = None;
    for entry in reader.by_ref() {
        match entry? {
            LogEntry::CanRx(r) => data.can_rx.push(r),
            LogEntry::CanTx(r) => data.can_tx.push(r),
            LogEntry::Status(r) => data.status.push(r),
            LogEntry::Pose(r) => data.pose.push(r),
            LogEntry::Command(r) => data.command.push(r),
            LogEntry::Signals(r) => data.signals.push(r),
            LogEntry::Timing(r) => data.timing.push(r),
            LogEntry::Event(r) => data.events.push(r),
            LogEntry::SimTruth(r) => data.sim_truth.push(r),
            LogEntry::LogStats(c) => last_stats = Some(c),
            LogEntry::Metadata { name, entries } => {
                if name == RUN_METADATA_NAME {
                    data.run = Some(RunMetadata::from_map(&entries));
                } else if name == LOG_STATS_METADATA_NAME {
                    final_counters = Some(counters_from_map(&entries));
                }
            }
            LogEntry::Other { .. } => {}
        }
    }
    data.finished = reader.finished();
    data.stop_reason = reader.stop_reason().map(str::to_string);
    data.damage = reader.damage();
    data.channel_counts = reader.channel_counts().clone();
    data.writer = final_counters.or(last_stats);
    let rmp_channels = data.channel_counts.keys().any(|t| schema::is_rmp_topic(t));
    if data.run.is_none() && !rmp_channels {
        return Err(LogError::Missing {
            path: path.to_path_buf(),
            what: "not an rmp log: no rmp.run metadata and no message on an rmp channel".into(),
        });
    }
    Ok(data)
}

/// Reads a whole run into memory: every part of a split run in order, as one (the rule of
/// [`crate::parts::run_parts`]: `path` may be any part, or the run's name), or `path` alone.
///
/// The parts' records are joined in order (each record is in exactly one part: a part ends
/// at a cycle boundary); the run metadata is the first part's, the writer's counters the
/// last part's (they count the whole run); a damaged stretch or a part cut short is reported
/// with the part's file name in front of its reason.
pub fn read_run(path: impl AsRef<Path>) -> Result<LogData, LogError> {
    let parts = crate::parts::run_parts(path.as_ref())?;
    let [first, ..] = parts.as_slice() else {
        return read_log(path);
    };
    if parts.len() == 1 {
        return read_log(first);
    }
    let mut all = LogData {
        path: first.clone(),
        parts: parts.clone(),
        missing_parts: crate::parts::missing_parts(&parts),
        finished: true,
        ..LogData::default()
    };
    let mut stops = Vec::new();
    for (i, p) in parts.iter().enumerate() {
        let d = read_log(p)?;
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        all.bytes += d.bytes;
        if all.run.is_none() {
            all.run = d.run;
        }
        if i + 1 == parts.len() {
            all.writer = d.writer;
        }
        all.finished &= d.finished;
        if let Some(r) = d.stop_reason {
            stops.push(format!("{name}: {r}"));
        }
        all.damage.extend(d.damage.into_iter().map(|mut x| {
            x.reason = format!("{name}: {}", x.reason);
            x
        }));
        for (topic, n) in d.channel_counts {
            *all.channel_counts.entry(topic).or_insert(0) += n;
        }
        all.can_rx.extend(d.can_rx);
        all.can_tx.extend(d.can_tx);
        all.status.extend(d.status);
        all.pose.extend(d.pose);
        all.command.extend(d.command);
        all.signals.extend(d.signals);
        all.timing.extend(d.timing);
        all.events.extend(d.events);
        all.sim_truth.extend(d.sim_truth);
    }
    if !stops.is_empty() {
        all.stop_reason = Some(stops.join("; "));
    }
    Ok(all)
}
