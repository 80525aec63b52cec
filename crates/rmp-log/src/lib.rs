//! The MCAP run log: what the 100 Hz loop records, how it reaches the disk without ever
//! blocking the loop, and how the tools read it back.
//!
//! ```text
//!  control loop ──try_send(LogRecord)──▶ rtrb ring of records ──▶ publisher thread ("rmp-log")
//!  (a fixed-size Copy record: no          (pages touched up front;    │ every record, in order,
//!   encoding, no alloc, no syscall;        full: drop + count)        │ to every Sink:
//!   full ring: drop + count)                                          ├─▶ MCAP sink → run.mcap
//!                                                                     ├─▶ LiveTap → live server
//!                                                                     ├─▶ Ros2Sink → ROS 2 bridge
//!                                                                     └─▶ a user's Sink
//! ```
//!
//! The loop hands typed records ([`LogRecord`]: per cycle the status set, the pose estimate,
//! the command with the supervisor's decision ([`CommandSource`]) and state
//! ([`SupervisorState`]), the controller's signals, the timing; events as an [`EventKind`]
//! with their detail and values) to one ring. One publisher thread ([`LogWriter::create`], or
//! [`LogSender::detached`] without a file) calls every [`Sink`]; each sink encodes its own
//! format: the MCAP sink JSON ([`encode_message`], the one place the file's encoding is
//! chosen), the live tap the same JSON into its own ring, the ROS 2 bridge (crate
//! `rmp-ros2`) ROS messages from the records themselves. No sink reads another's bytes.
//!
//! Chunks are zstd level 1 when a real clock paces the run and uncompressed in virtual time
//! (`run.log_compression = "auto"`, see [`LogCompressionSetting`]): there zstd would cost the
//! writer ~7 µs a cycle and cap the run below 1000× real time. [`compress::compress_log`]
//! (`rmp log compress`) makes the small copy afterwards.
//!
//! The JSON is encoded on the publisher thread, off the control thread: the loop's share of
//! logging is one ~450-byte copy per record; the status, pose and signal records are sent
//! after the cycle's command is written, so none of it lies between a status set and its
//! command.
//!
//! The file opens in Foxglove without plugins: every channel is protobuf, its schema the
//! serialized `FileDescriptorSet` of its message ([`proto`]); `/rmp/pose` is a
//! `foxglove.PoseInFrame` and `/events` a `foxglove.Log` (Foxglove's fields, rmp's alongside
//! from field 1001), the field names are the JSON log's. Logs of the versions before, JSON
//! with `jsonschema` schemas, still read: the reader decodes each channel by its message
//! encoding. Channels:
//! `/can/rx`, `/can/tx`, `/rmp/status`, `/rmp/pose`, `/rmp/command`, `/control/<controller>`,
//! `/executor/timing`, `/events`, `/sim/truth`, the writer's own `/log/stats`, and for the 3D
//! panel `/tf` (`foxglove.FrameTransforms`) and `/scene` (`foxglove.SceneUpdate`), which the
//! writer makes from the pose and status messages ([`tf`]). The run's
//! metadata (version, commit, full config, platform profile) is the MCAP metadata record
//! `rmp.run`.
//!
//! Every record carries the executor `cycle`, so one cycle's records join by cycle index.
//!
//! A long run's log may be split into parts at cycle boundaries ([`LogSplit`]: by size and
//! by time), each a complete MCAP file, read back as one by [`read_run`] ([`parts`] names
//! them); [`retention`] deletes rmp's oldest runs to a quota and an age.
//!
//! This crate never touches the bus or the clock of the loop; it owns the file only.

#![warn(missing_docs)]

pub mod compress;
mod error;
pub mod export;
pub mod files;
pub mod json;
mod mcap_file;
mod meta;
pub mod output;
pub mod parts;
pub mod proto;
mod publish;
pub mod quantile;
mod queue;
mod reader;
mod record;
pub mod retention;
mod scan;
pub mod schema;
mod sink;
pub mod summary;
mod tap;
pub mod tf;
pub mod wire;
mod writer;

pub use error::LogError;
pub use meta::{GIT_COMMIT, LOG_STATS_METADATA_NAME, RMP_VERSION, RUN_METADATA_NAME, RunMetadata};
pub use queue::{DEFAULT_QUEUE_CAPACITY, LogSender};
pub use reader::{
    EventEntry, LogData, LogEntry, LogReader, SignalsEntry, WriterCounters, read_log, read_run,
};
pub use record::{
    CanFrameRecord, CommandRecord, CommandSource, EVENT_DETAIL_CAPACITY, EVENT_VALUE_CAPACITY,
    EventKind, EventLevel, EventRecord, LogRecord, NS_PER_S, Origin, PoseRecord, SIGNAL_CAPACITY,
    SignalList, SignalsRecord, SimTruthRecord, StatusRecord, SupervisorState, TimingRecord,
    ns_to_s,
};
pub use scan::Damage;
pub use sink::Sink;
pub use tap::{LiveTap, TAP_CHUNK_BYTES, TapCounters, TapReader};
pub use writer::{
    LogCompression, LogCompressionSetting, LogHandle, LogOptions, LogSplit, LogStats, LogWriter,
    RETENTION_EVENT_KIND, encode_message, thread_cpu_ns,
};
