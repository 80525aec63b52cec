//! The MCAP sink: typed records (on the publisher thread) → their protobuf
//! ([`encode_message`], see [`crate::proto`]) → MCAP messages (a cycle's CAN frames joined
//! into one) → chunked, optionally compressed MCAP file.
//!
//! The file is chunked and flushed (chunk closed, written through, and by default
//! `fdatasync`ed) at least every [`LogOptions::flush_interval`] (default 0.5 s), so a run cut
//! short by `kill -9` or power loss loses at most that much, and what was written reads back
//! with [`LogReader`](super::LogReader) even without the MCAP footer.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::error::LogError;
use super::mcap_file::{ChunkCompression, McapFile, McapFileOptions};
use super::meta::{LOG_STATS_METADATA_NAME, RUN_METADATA_NAME, RunMetadata};
use super::parts::{PART_METADATA_NAME, part_metadata, part_path, run_stem};
use super::proto::{encode as pb, schema as proto_schema};
use super::publish::{Publisher, PublisherOptions};
use super::queue::{DEFAULT_QUEUE_CAPACITY, LogSender, QueueCounters, log_queue};
use super::record::{CanFrameRecord, LogRecord, SignalsRecord};
use super::retention::{self, Retention};
use super::schema;
use super::sink::Sink;
use super::tf::{self, RobotGeometry};

/// The message bytes (protobuf, appended to `out`) of a `record` with a fixed layout on its
/// channel in the log file: the one place the file's encoding of a record is chosen (a CAN
/// frame joins its cycle's `/can/*` message, and a controller's signals need their channel's
/// field table: see [`crate::proto::encode`] for those). Returns false for those two.
pub fn encode_message(record: &LogRecord, out: &mut Vec<u8>) -> bool {
    match record {
        LogRecord::Status(r) => pb::status(out, r),
        LogRecord::Pose(r) => pb::pose(out, r),
        LogRecord::Command(r) => pb::command(out, r),
        LogRecord::Timing(r) => pb::timing(out, r),
        LogRecord::SimTruth(r) => pb::sim_truth(out, r),
        LogRecord::Event(e) => pb::event(
            out,
            &pb::EventFields {
                t_ns: e.t_ns,
                cycle: e.cycle,
                level: e.level.foxglove_level(),
                message: e.message,
                detail: &e.detail,
                kind: e.kind.as_str(),
                values: e.values(),
            },
        ),
        LogRecord::CanRx(_) | LogRecord::CanTx(_) | LogRecord::Signals(_) => return false,
    }
    true
}

/// Chunk compression of the log file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LogCompression {
    /// No compression (largest files, least CPU).
    None,
    /// LZ4 (fast).
    Lz4,
    /// Zstandard (smallest files; the default).
    #[default]
    Zstd,
}

impl LogCompression {
    /// Its name in the config, the run metadata and reports (`none`, `lz4`, `zstd`; MCAP chunk
    /// records carry `""` for none).
    pub fn as_str(self) -> &'static str {
        match self {
            LogCompression::None => "none",
            LogCompression::Lz4 => "lz4",
            LogCompression::Zstd => "zstd",
        }
    }
}

/// The configured chunk compression of run logs (`run.log_compression`).
///
/// `auto` compresses with zstd when the run is paced by a real clock (on the robot, `--bus`,
/// `--realtime`: the writer is idle 99.9 % of the time) and writes uncompressed chunks in
/// virtual time, where the run is bounded by the CPU: zstd level 1 through mcap 0.26 (its
/// per-field writes into the stream included) costs the writer thread ~7 µs a cycle and
/// pushes it past the ~9.8 µs two cores allow for 1000× real time (~880× measured; ~1340×
/// uncompressed; with the protobuf log zstd costs ~6 µs a cycle, 12.9 against 6.7–8.0 µs,
/// measured on a loaded machine). Uncompressed protobuf logs are ~2.6× larger (8.8 MB a
/// minute against 3.4);
/// `rmp log compress` or `log_compression = "zstd"` gives the small file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum LogCompressionSetting {
    /// zstd in real time, none in virtual time.
    #[default]
    Auto,
    /// Always zstd (level 1).
    Zstd,
    /// Always LZ4.
    Lz4,
    /// Never compress.
    None,
}

impl LogCompressionSetting {
    /// The compression a run uses: `virtual_time` is true for a lockstep simulated run.
    pub fn resolve(self, virtual_time: bool) -> LogCompression {
        match self {
            LogCompressionSetting::Auto if virtual_time => LogCompression::None,
            LogCompressionSetting::Auto | LogCompressionSetting::Zstd => LogCompression::Zstd,
            LogCompressionSetting::Lz4 => LogCompression::Lz4,
            LogCompressionSetting::None => LogCompression::None,
        }
    }
}

/// How the log is written. Build with [`LogOptions::new`] and the `with_*` methods.
#[derive(Clone, Debug)]
pub struct LogOptions {
    /// Queue capacity in records between the loop and the writer thread.
    pub queue_capacity: usize,
    /// Longest time between two flushes of the file (at most 1 s is what the log promises).
    pub flush_interval: Duration,
    /// Also `fdatasync` the file at every flush, so a power loss keeps what was flushed.
    pub sync_on_flush: bool,
    /// Target uncompressed chunk size in bytes (chunks also close at every flush).
    pub chunk_size: u64,
    /// Chunk compression.
    pub compression: LogCompression,
    /// zstd worker threads (0: compress in the writer thread).
    pub compression_threads: u32,
    /// Compute each chunk's CRC of its uncompressed bytes (on by default: see
    /// [`LogOptions::with_chunk_crcs`]).
    pub chunk_crcs: bool,
    /// How long the writer thread first sleeps (parked) on an empty queue; each further empty
    /// wake-up doubles it, up to 2 ms. A sender in
    /// [`LogSender::send_or_wait`] wakes it early once the queue is an eighth full, and
    /// [`LogHandle::finish`] wakes it to end; [`LogSender::try_send`] (the real-time loop)
    /// never does, so the writer polls at this interval there.
    pub poll_interval: Duration,
    /// Replace an existing log file at the path (`rmp run --overwrite`); off, an existing
    /// file is refused.
    pub overwrite: bool,
    /// What produced the run.
    pub metadata: RunMetadata,
    /// The robot drawn on `/tf` and `/scene` (see [`super::tf`]); None: neither channel.
    pub geometry: Option<RobotGeometry>,
    /// When the log starts a new part (off by default: one file).
    pub split: LogSplit,
    /// Which old runs in the log's directory are deleted, at the start and at every new part
    /// (off by default; see [`crate::retention`]).
    pub retention: Retention,
}

/// When a run's log starts a new part (`run.log_split_mb`, `run.log_split_minutes`; zero
/// turns a limit off, both zero: one file). The part closes at the first cycle boundary after
/// either limit is reached, so no cycle's records are split between two parts; see
/// [`crate::parts`] for the names.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LogSplit {
    /// A part closes once it holds this many bytes (0: no size limit).
    pub max_bytes: u64,
    /// A part closes once its records span this much log time, ns (0: no time limit).
    pub max_duration_ns: u64,
}

impl LogSplit {
    /// True when either limit is set.
    pub fn is_on(&self) -> bool {
        self.max_bytes > 0 || self.max_duration_ns > 0
    }
}

impl Default for LogOptions {
    fn default() -> Self {
        Self {
            queue_capacity: DEFAULT_QUEUE_CAPACITY,
            flush_interval: Duration::from_millis(500),
            sync_on_flush: true,
            chunk_size: 1024 * 1024,
            compression: LogCompression::default(),
            compression_threads: 0,
            chunk_crcs: true,
            poll_interval: Duration::from_millis(1),
            overwrite: false,
            metadata: RunMetadata::for_this_build(),
            geometry: Some(RobotGeometry::default()),
            split: LogSplit::default(),
            retention: Retention::default(),
        }
    }
}

impl LogOptions {
    /// Defaults: 8192-record queue, flush every 0.5 s with `fdatasync`, 1 MiB zstd chunks,
    /// metadata with this build's version and commit.
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the queue capacity (records).
    pub fn with_queue_capacity(mut self, capacity: usize) -> Self {
        self.queue_capacity = capacity.max(1);
        self
    }

    /// Sets the flush interval (clamped to 1 ms ..= 1 s).
    pub fn with_flush_interval(mut self, interval: Duration) -> Self {
        self.flush_interval = interval.clamp(Duration::from_millis(1), Duration::from_secs(1));
        self
    }

    /// Turns the `fdatasync` at every flush on or off.
    pub fn with_sync_on_flush(mut self, sync: bool) -> Self {
        self.sync_on_flush = sync;
        self
    }

    /// Sets the chunk compression.
    pub fn with_compression(mut self, compression: LogCompression) -> Self {
        self.compression = compression;
        self
    }

    /// Sets the number of zstd worker threads (0: the writer thread compresses).
    pub fn with_compression_threads(mut self, threads: u32) -> Self {
        self.compression_threads = threads;
        self
    }

    /// Turns the per-chunk CRC of the uncompressed data on or off. On by default: it is what
    /// lets a reader tell a damaged chunk (a flipped bit in an uncompressed message, a changed
    /// literal in a zstd block) from a good one, and skip exactly that chunk. It costs the
    /// writer thread 1–2 µs a cycle (mcap updates it once per message field), which the
    /// writer has to spare in virtual time (the loop bounds the run). Off, chunks carry 0 ("not
    /// computed") and so does the data-section CRC (mcap 0.26 would leave the chunks out of it).
    pub fn with_chunk_crcs(mut self, on: bool) -> Self {
        self.chunk_crcs = on;
        self
    }

    /// Allows replacing an existing regular file at the log's path (off by default).
    pub fn with_overwrite(mut self, overwrite: bool) -> Self {
        self.overwrite = overwrite;
        self
    }

    /// Sets the target chunk size in bytes.
    pub fn with_chunk_size(mut self, bytes: u64) -> Self {
        self.chunk_size = bytes.max(1024);
        self
    }

    /// Splits the log into parts (see [`LogSplit`]).
    pub fn with_split(mut self, split: LogSplit) -> Self {
        self.split = split;
        self
    }

    /// Deletes old runs in the log's directory (see [`crate::retention`]).
    pub fn with_retention(mut self, retention: Retention) -> Self {
        self.retention = retention;
        self
    }

    /// Sets the robot drawn on `/tf` and `/scene` (None: no such channels).
    pub fn with_geometry(mut self, geometry: Option<RobotGeometry>) -> Self {
        self.geometry = geometry;
        self
    }

    /// Sets the run metadata (version and commit are kept from this build when left empty).
    pub fn with_metadata(mut self, metadata: RunMetadata) -> Self {
        let build = RunMetadata::for_this_build();
        self.metadata = RunMetadata {
            rmp_version: if metadata.rmp_version.is_empty() {
                build.rmp_version
            } else {
                metadata.rmp_version.clone()
            },
            git_commit: if metadata.git_commit.is_empty() {
                build.git_commit
            } else {
                metadata.git_commit.clone()
            },
            ..metadata
        };
        self
    }
}

/// Counters of a finished log.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LogStats {
    /// Records the loop queued.
    pub sent: u64,
    /// Records the loop dropped because the queue was full.
    pub dropped: u64,
    /// Records written to the file.
    pub written: u64,
    /// MCAP messages written (a record is one message).
    pub messages: u64,
    /// Flushes done.
    pub flushes: u64,
    /// File size in bytes.
    pub bytes: u64,
    /// Wall time [`LogWriter::create`] took (file, header, metadata, first flush and sync), ns.
    pub open_ns: u64,
    /// Wall time of closing the file once the queue was drained (last messages, summary
    /// section, footer, final sync), ns.
    pub finish_ns: u64,
    /// CPU time the publisher thread used, ns (its whole life: every sink's encoding, MCAP
    /// framing, compression, I/O).
    pub writer_cpu_ns: u64,
    /// Chunk compression of the file.
    pub compression: LogCompression,
    /// Files written: 1 unsplit, else the number of parts.
    pub parts: u32,
    /// Longest wall time the writer spent starting a new part (closing the old one: summary,
    /// footer, sync; opening the next: file, lock, header, metadata, retention), ns.
    pub split_ns_max: u64,
    /// Files retention deleted during the run.
    pub deleted_files: u64,
    /// Bytes of those files.
    pub deleted_bytes: u64,
}

/// CPU time of the calling thread, ns (0 if the clock is unavailable).
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
    let r = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if r != 0 {
        return 0;
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

/// Entry point: creates a log file and its writer thread.
pub struct LogWriter;

/// Why an existing log path is refused.
const EXISTS: &str =
    "the file exists; rmp never overwrites it without --overwrite (or choose another --log)";
/// Why a missing directory is not made.
const NO_DIRS: &str = "rmp creates only its default log directory, run.log_dir";

/// Before a split run named `stem` starts: parts of an earlier run of that name would be
/// read as this run's, so they are refused, or with `overwrite` removed (unless a writer
/// still holds one).
fn clear_old_parts(stem: &Path, overwrite: bool) -> Result<(), LogError> {
    for (_, p) in super::parts::parts_of_run(stem)? {
        let refused = |why: &str| LogError::Refused {
            path: p.clone(),
            why: why.into(),
        };
        if !overwrite {
            return Err(refused(
                "a part of an earlier run of this name exists; rmp never overwrites it without --overwrite (or choose another --log)",
            ));
        }
        if retention::is_locked(&p) {
            return Err(refused(
                "another rmp run is writing this log (the file is locked); choose another --log",
            ));
        }
        std::fs::remove_file(&p).map_err(|source| LogError::Io {
            path: p.clone(),
            source,
        })?;
    }
    Ok(())
}

/// Opens `path` ([`open_locked`]) buffered, with a second handle for `fdatasync` when `sync`.
fn open_output(
    path: &Path,
    overwrite: bool,
    sync: bool,
) -> Result<(BufWriter<File>, Option<File>), LogError> {
    let file = open_locked(path, overwrite)?;
    let sync_file = if sync {
        Some(file.try_clone().map_err(|source| LogError::Io {
            path: path.to_path_buf(),
            source,
        })?)
    } else {
        None
    };
    Ok((BufWriter::new(file), sync_file))
}

/// Opens `path` for a new log: a new file, or with `overwrite` an existing regular file, and
/// takes its exclusive lock before anything is truncated.
fn open_locked(path: &Path, overwrite: bool) -> Result<File, LogError> {
    use std::os::fd::AsRawFd as _;
    let io_err = |source| LogError::Io {
        path: path.to_path_buf(),
        source,
    };
    let refused = |why: String| LogError::Refused {
        path: path.to_path_buf(),
        why,
    };
    let mut open = std::fs::OpenOptions::new();
    open.write(true);
    if overwrite {
        super::output::check_output_target(path)?;
        open.create(true);
    } else {
        open.create_new(true);
    }
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty());
    let file = open.open(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::AlreadyExists => refused(EXISTS.into()),
        std::io::ErrorKind::NotFound if parent.is_some_and(|p| !p.is_dir()) => {
            let dir = parent.map(|p| p.display().to_string()).unwrap_or_default();
            refused(format!("directory {dir} does not exist ({NO_DIRS})"))
        }
        _ => io_err(e),
    })?;
    // SAFETY: flock on a descriptor this function owns; no memory is passed.
    let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if r != 0 {
        let e = std::io::Error::last_os_error();
        return Err(if e.kind() == std::io::ErrorKind::WouldBlock {
            refused(
                "another rmp run is writing this log (the file is locked); choose another --log"
                    .into(),
            )
        } else {
            io_err(e)
        });
    }
    if !file.metadata().map_err(io_err)?.is_file() {
        return Err(refused("not a regular file".into()));
    }
    file.set_len(0).map_err(io_err)?;
    Ok(file)
}

impl LogWriter {
    /// Creates `path`, locks it, writes the header and the run metadata, and starts the
    /// writer thread. Returns the loop's sender and the handle that finishes the file.
    ///
    /// An existing `path` is refused unless [`LogOptions::overwrite`] is set, and then only
    /// if it is a regular file that no other writer holds: the file is locked (`flock`,
    /// exclusive) for the writer's life, so a second run on the same path is refused instead
    /// of corrupting both logs. Parent directories are not created.
    pub fn create(
        path: impl AsRef<Path>,
        options: LogOptions,
    ) -> Result<(LogSender, LogHandle), LogError> {
        let started = Instant::now();
        let given = path.as_ref().to_path_buf();
        // Split: the first part's name is fixed from the start (`<run>-0001.mcap`).
        let stem = run_stem(&given);
        let path = if options.split.is_on() {
            clear_old_parts(&stem, options.overwrite)?;
            part_path(&stem, 1)
        } else {
            given
        };
        let io_err = |source| LogError::Io {
            path: path.clone(),
            source,
        };
        let (out, sync_file) = open_output(&path, options.overwrite, options.sync_on_flush)?;
        let (mut sender, receiver) = log_queue(options.queue_capacity);
        let (done, result) = mpsc::channel();
        let mut encoder = Encoder::new(
            path.clone(),
            stem,
            out,
            sync_file,
            &options,
            Arc::clone(&receiver.counters),
            done,
        )?;
        encoder.start_file()?;
        encoder.apply_retention()?;

        let stop = Arc::new(AtomicBool::new(false));
        let thread_stop = Arc::clone(&stop);
        let publisher = Publisher::new(
            receiver,
            vec![Box::new(encoder)],
            PublisherOptions {
                poll: options.poll_interval,
                max_sleep: options.flush_interval,
            },
        );
        let thread = std::thread::Builder::new()
            .name("rmp-log".into())
            .spawn(move || publisher.run(&thread_stop))
            .map_err(io_err)?;
        sender.set_publisher(thread.thread().clone());
        Ok((
            sender,
            LogHandle {
                thread: Some(thread),
                result,
                stop,
                path,
                open_ns: started.elapsed().as_nanos() as u64,
            },
        ))
    }
}

/// Owns the writer thread. [`LogHandle::finish`] (or dropping the handle) drains the queue,
/// writes the summary and footer, and closes the file.
pub struct LogHandle {
    thread: Option<JoinHandle<()>>,
    /// What the MCAP sink's `finish` reported.
    result: mpsc::Receiver<Result<LogStats, LogError>>,
    stop: Arc<AtomicBool>,
    path: PathBuf,
    open_ns: u64,
}

impl std::fmt::Debug for LogHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogHandle")
            .field("path", &self.path)
            .finish()
    }
}

impl LogHandle {
    /// The log file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// True once the writer thread has ended (finished, or failed on an I/O error).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Writes what is queued, then the summary and footer, and waits for the file to be
    /// closed. Records sent after this call are dropped and counted.
    pub fn finish(mut self) -> Result<LogStats, LogError> {
        self.join()
    }

    fn join(&mut self) -> Result<LogStats, LogError> {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
        let open_ns = self.open_ns;
        let Some(t) = self.thread.take() else {
            return Ok(LogStats::default());
        };
        let panicked = || LogError::WriterPanicked {
            path: self.path.clone(),
        };
        t.join().map_err(|_| panicked())?;
        self.result
            .try_recv()
            .map_err(|_| panicked())?
            .map(|s| LogStats { open_ns, ..s })
    }
}

impl Drop for LogHandle {
    fn drop(&mut self) {
        let _ = self.join();
    }
}

type McapWriter = McapFile<BufWriter<File>>;

/// Lazily registered channel ids.
#[derive(Default)]
struct Channels {
    can_rx: Option<u16>,
    can_tx: Option<u16>,
    status: Option<u16>,
    pose: Option<u16>,
    command: Option<u16>,
    timing: Option<u16>,
    events: Option<u16>,
    sim_truth: Option<u16>,
    log_stats: Option<u16>,
    tf: Option<u16>,
    scene: Option<u16>,
    control: Vec<ControlChannel>,
}

/// A `/control/<controller>` channel: its id and the signal names its schema numbers.
struct ControlChannel {
    controller: &'static str,
    id: u16,
    names: Vec<&'static str>,
}

/// `/tf` and `/scene` made from the pose and status records (see [`super::tf`]).
struct LogRobot {
    robot: tf::Robot3d,
    json: Vec<u8>,
    /// Log time of the last `/tf` with the wheels (see [`WHEEL_TF_INTERVAL_NS`]).
    last_wheels_ns: Option<u64>,
}

/// The wheels' transforms are logged at 20 Hz, the body's (`odom` → `base_link`) with every
/// pose: the wheels' angles are in every `/rmp/status` at 100 Hz, and on `/tf` they only turn
/// the wheels in Foxglove's 3D view (robot_state_publisher's default rate in ROS is 20 Hz too).
/// Two of the three transforms at 100 Hz were 136 bytes a cycle, 0.8 MB a minute.
const WHEEL_TF_INTERVAL_NS: u64 = 50_000_000;

/// Turns records into MCAP messages: the log file's [`Sink`], on the publisher thread.
struct Encoder {
    path: PathBuf,
    counters: Arc<QueueCounters>,
    /// Where `finish` reports the file's stats or the first error.
    done: mpsc::Sender<Result<LogStats, LogError>>,
    /// The first write error; the sink is closed from then on.
    error: Option<LogError>,
    flush_interval: Duration,
    last_flush: Instant,
    /// The bytes of the message being written.
    msg: Vec<u8>,
    writer: Option<McapWriter>,
    sync_file: Option<File>,
    channels: Channels,
    /// The writer's own `/log/stats` messages.
    buf: Vec<u8>,
    stats: LogStats,
    last_t_ns: u64,
    batch: FrameBatch,
    robot: Option<LogRobot>,
    /// The run's name (the log path without `.mcap`): parts are numbered from it.
    stem: PathBuf,
    split: LogSplit,
    retention: Retention,
    overwrite: bool,
    file_options: McapFileOptions,
    /// `rmp.run`, written into every part.
    run_meta: BTreeMap<String, String>,
    /// The part being written (from 1), 0 when the log is not split.
    part: u32,
    /// Log time of the first record of the part being written.
    part_start_ns: Option<u64>,
    /// Cycle of the last record written (a new cycle is where a part may end).
    last_cycle: Option<u64>,
    /// Bytes of the parts closed so far.
    closed_bytes: u64,
}

/// The kind of the writer's own `/events` messages: retention's deletions and warnings.
pub const RETENTION_EVENT_KIND: &str = "log-retention";

/// Most frames batched into one `/can/*` message.
const MAX_FRAMES_PER_MESSAGE: usize = 64;

/// Frames of one cycle and direction waiting to be written as one message: the message's
/// protobuf so far (its `t_s` and `cycle`, then one `frames` field a frame).
#[derive(Default)]
struct FrameBatch {
    tx: bool,
    cycle: u64,
    t_ns: u64,
    frames: usize,
    json: Vec<u8>,
}

impl Encoder {
    #[allow(clippy::too_many_arguments)]
    fn new(
        path: PathBuf,
        stem: PathBuf,
        out: BufWriter<File>,
        sync_file: Option<File>,
        options: &LogOptions,
        counters: Arc<QueueCounters>,
        done: mpsc::Sender<Result<LogStats, LogError>>,
    ) -> Result<Self, LogError> {
        let compression = match options.compression {
            LogCompression::None => ChunkCompression::None,
            LogCompression::Lz4 => ChunkCompression::Lz4,
            // zstd level 1: about twice the speed of the default level 3, and on the JSON logs
            // even smaller (3.2 MB against 3.5 MB for a default 60 s run). By default the
            // writer thread compresses itself: on 2 cores a zstd worker thread competes with
            // the loop and measured slower (virtual time ~460× vs ~550×).
            LogCompression::Zstd => ChunkCompression::Zstd {
                level: 1,
                threads: options.compression_threads,
            },
        };
        let file_options = McapFileOptions {
            profile: String::new(),
            library: format!(
                "{}{}",
                super::parts::LIBRARY_PREFIX,
                super::meta::RMP_VERSION
            ),
            chunk_size: usize::try_from(options.chunk_size).unwrap_or(usize::MAX),
            compression,
            crcs: options.chunk_crcs,
        };
        let writer = McapFile::new(out, file_options.clone()).map_err(|source| LogError::Io {
            path: path.clone(),
            source,
        })?;
        Ok(Self {
            path,
            counters,
            done,
            error: None,
            flush_interval: options.flush_interval,
            last_flush: Instant::now(),
            msg: Vec::with_capacity(4096),
            writer: Some(writer),
            sync_file,
            channels: Channels::default(),
            buf: Vec::with_capacity(4096),
            stats: LogStats {
                compression: options.compression,
                parts: 1,
                ..LogStats::default()
            },
            last_t_ns: 0,
            batch: FrameBatch {
                json: Vec::with_capacity(MAX_FRAMES_PER_MESSAGE * 96),
                ..FrameBatch::default()
            },
            robot: options.geometry.map(|geometry| LogRobot {
                robot: tf::Robot3d::new(geometry),
                json: Vec::with_capacity(2048),
                last_wheels_ns: None,
            }),
            stem,
            split: options.split,
            retention: options.retention,
            overwrite: options.overwrite,
            file_options,
            run_meta: options.metadata.to_map(),
            part: u32::from(options.split.is_on()),
            part_start_ns: None,
            last_cycle: None,
            closed_bytes: 0,
        })
    }

    fn io_err(&self, source: std::io::Error) -> LogError {
        LogError::Io {
            path: self.path.clone(),
            source,
        }
    }

    fn writer(&mut self) -> Result<&mut McapWriter, LogError> {
        match self.writer.as_mut() {
            Some(w) => Ok(w),
            None => Err(LogError::Io {
                path: self.path.clone(),
                source: std::io::Error::other("log already finished"),
            }),
        }
    }

    /// The start of a file after its header: a part's `rmp.part` record (first, so a reader
    /// finds it in the file's first bytes), the run metadata, and a flush.
    fn start_file(&mut self) -> Result<(), LogError> {
        if self.part > 0 {
            let run = self.stem.file_name().unwrap_or_default().to_string_lossy();
            let m = part_metadata(&run, self.part);
            let r = self.writer()?.write_metadata(PART_METADATA_NAME, &m);
            r.map_err(|e| self.io_err(e))?;
        }
        let meta = std::mem::take(&mut self.run_meta);
        let r = self.writer()?.write_metadata(RUN_METADATA_NAME, &meta);
        self.run_meta = meta;
        r.map_err(|e| self.io_err(e))?;
        self.flush()
    }

    /// Starts the next part at a cycle boundary once the part being written is over a limit.
    fn split_if_due(&mut self, r: &LogRecord) -> Result<(), LogError> {
        let (cycle, t_ns) = (r.cycle(), r.t_ns());
        let start_ns = *self.part_start_ns.get_or_insert(t_ns);
        let new_cycle = self.last_cycle.is_some_and(|c| c != cycle);
        self.last_cycle = Some(cycle);
        if !new_cycle {
            return Ok(());
        }
        let bytes = self.writer.as_ref().map_or(0, McapFile::bytes_so_far);
        let size_due = self.split.max_bytes > 0 && bytes >= self.split.max_bytes;
        let time_due = self.split.max_duration_ns > 0
            && t_ns.saturating_sub(start_ns) >= self.split.max_duration_ns;
        if size_due || time_due {
            self.next_part()?;
            self.part_start_ns = Some(t_ns);
        }
        Ok(())
    }

    /// Closes the part being written (a complete file: summary, footer, sync) and opens the
    /// next, with the run's metadata; then retention. Never inlined: the cold path of a split,
    /// and what `examples/split_cost.rs` measures under callgrind by this name.
    #[inline(never)]
    fn next_part(&mut self) -> Result<(), LogError> {
        let started = Instant::now();
        self.close_file()?;
        self.part += 1;
        let path = part_path(&self.stem, self.part);
        let (out, sync_file) = open_output(&path, self.overwrite, self.sync_file.is_some())?;
        self.sync_file = sync_file;
        self.path = path;
        let w = McapFile::new(out, self.file_options.clone()).map_err(|e| self.io_err(e))?;
        self.writer = Some(w);
        // Each part registers its channels and schemas again, so it reads alone.
        self.channels = Channels::default();
        self.start_file()?;
        self.apply_retention()?;
        self.last_flush = Instant::now();
        self.stats.parts = self.part;
        let ns = started.elapsed().as_nanos() as u64;
        self.stats.split_ns_max = self.stats.split_ns_max.max(ns);
        Ok(())
    }

    /// Deletes old runs in the log's directory (see [`crate::retention`]); each deletion is
    /// an `/events` message (`log-retention`) and a line on stderr.
    fn apply_retention(&mut self) -> Result<(), LogError> {
        if !self.retention.is_on() {
            return Ok(());
        }
        let dir = match self.stem.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let current = self
            .stem
            .file_name()
            .map(|n| n.to_string_lossy().into_owned());
        let results = match retention::apply(&dir, current.as_deref(), &self.retention) {
            Ok(r) => r,
            Err(e) => {
                let detail = format!("{}: {e}", dir.display());
                eprintln!("rmp: log retention: cannot list {detail}");
                return self.write_event(
                    3,
                    "log retention could not list the log directory",
                    &detail,
                    &[],
                );
            }
        };
        for r in results {
            match r {
                Ok(d) => {
                    self.stats.deleted_files += 1;
                    self.stats.deleted_bytes += d.bytes;
                    let what = if d.current_run {
                        "deleted a closed part of the run being written"
                    } else {
                        "deleted an old run's log"
                    };
                    let detail = format!("{} ({})", d.path.display(), d.why.as_str());
                    eprintln!(
                        "rmp: log retention: {what}: {} ({:.1} MB, {})",
                        d.path.display(),
                        d.bytes as f64 / 1e6,
                        match d.why {
                            retention::Why::Quota => "over run.log_keep_gb",
                            retention::Why::Age => "older than run.log_keep_days",
                        }
                    );
                    self.write_event(2, what, &detail, &[d.bytes as f64])?;
                }
                Err((p, e)) => {
                    let detail = format!("{}: {e}", p.display());
                    eprintln!("rmp: log retention: cannot delete {detail}");
                    self.write_event(3, "log retention could not delete a file", &detail, &[])?;
                }
            }
        }
        // Still over after that: said in every part (each part reads alone).
        let quota = self.retention.keep_bytes;
        if quota > 0 {
            let own = retention::own_bytes(&dir);
            if own > quota {
                let detail = format!(
                    "{:.2} GB of rmp logs in {} over run.log_keep_gb = {:.2}: nothing left to delete but the part being written (and runs being written by others)",
                    own as f64 / retention::GB,
                    dir.display(),
                    quota as f64 / retention::GB
                );
                eprintln!("rmp: log retention: warning: {detail}");
                self.write_event(3, "log directory over its quota", &detail, &[own as f64])?;
            }
        }
        Ok(())
    }

    /// The writer's own event on `/events` (`log-retention`), at the last log time.
    fn write_event(
        &mut self,
        level: u8,
        message: &str,
        detail: &str,
        values: &[f64],
    ) -> Result<(), LogError> {
        let ch = self.channel(
            |c| &mut c.events,
            schema::TOPIC_EVENTS,
            proto_schema::events,
        )?;
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        pb::event(
            &mut buf,
            &pb::EventFields {
                t_ns: self.last_t_ns,
                cycle: self.last_cycle.unwrap_or(0),
                level,
                message,
                detail,
                kind: RETENTION_EVENT_KIND,
                values,
            },
        );
        let t = self.last_t_ns;
        let r = self.emit(ch, t, &buf);
        self.buf = buf;
        r
    }

    /// Registers a protobuf channel: its schema (a serialized `FileDescriptorSet`) and the
    /// channel.
    fn add_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        data: &[u8],
    ) -> Result<u16, LogError> {
        let w = self.writer()?;
        let r = w
            .add_schema(schema_name, proto_schema::SCHEMA_ENCODING, data)
            .and_then(|sid| {
                w.add_channel(sid, topic, proto_schema::MESSAGE_ENCODING, &BTreeMap::new())
            });
        r.map_err(|e| self.io_err(e))
    }

    /// Writes `data` as one message on `channel`.
    fn emit(&mut self, channel: u16, t_ns: u64, data: &[u8]) -> Result<(), LogError> {
        let r = match self.writer.as_mut() {
            Some(w) => w.write_message(channel, t_ns, t_ns, data),
            None => return Ok(()),
        };
        r.map_err(|e| self.io_err(e))?;
        self.stats.messages += 1;
        self.last_t_ns = self.last_t_ns.max(t_ns);
        Ok(())
    }

    fn channel(
        &mut self,
        pick: fn(&mut Channels) -> &mut Option<u16>,
        topic: &str,
        make: fn() -> (&'static str, Vec<u8>),
    ) -> Result<u16, LogError> {
        if let Some(id) = *pick(&mut self.channels) {
            return Ok(id);
        }
        let (name, schema) = make();
        let id = self.add_channel(topic, name, &schema)?;
        *pick(&mut self.channels) = Some(id);
        Ok(id)
    }

    /// Writes the pending frame batch as one message.
    fn flush_frames(&mut self) -> Result<(), LogError> {
        if self.batch.frames == 0 {
            return Ok(());
        }
        let ch = if self.batch.tx {
            self.channel(
                |c| &mut c.can_tx,
                schema::TOPIC_CAN_TX,
                proto_schema::can_frames,
            )?
        } else {
            self.channel(
                |c| &mut c.can_rx,
                schema::TOPIC_CAN_RX,
                proto_schema::can_frames,
            )?
        };
        let mut json = std::mem::take(&mut self.batch.json);
        let r = self.emit(ch, self.batch.t_ns, &json);
        json.clear();
        self.batch.json = json;
        self.batch.frames = 0;
        r
    }

    /// Adds a frame to its cycle's `/can/*` message: the mcap layer's cost is per message,
    /// and a status set is nine frames.
    fn add_frame(&mut self, f: &CanFrameRecord, tx: bool) -> Result<(), LogError> {
        let b = &self.batch;
        if b.frames > 0 && (b.cycle != f.cycle || b.tx != tx || b.frames >= MAX_FRAMES_PER_MESSAGE)
        {
            self.flush_frames()?;
        }
        let b = &mut self.batch;
        if b.frames == 0 {
            b.tx = tx;
            b.cycle = f.cycle;
            b.t_ns = f.t_ns;
            pb::can_batch_open(&mut b.json, f.cycle);
        }
        pb::can_frame(&mut b.json, f, b.t_ns);
        b.frames += 1;
        self.stats.written += 1;
        Ok(())
    }

    fn write_record(&mut self, r: &LogRecord) -> Result<(), LogError> {
        if self.split.is_on() {
            self.split_if_due(r)?;
        }
        let ch = match r {
            LogRecord::CanRx(f) => return self.add_frame(f, false),
            LogRecord::CanTx(f) => return self.add_frame(f, true),
            LogRecord::Status(_) => {
                self.flush_frames()?;
                self.channel(
                    |c| &mut c.status,
                    schema::TOPIC_STATUS,
                    proto_schema::status,
                )?
            }
            LogRecord::Pose(_) => {
                self.flush_frames()?;
                self.channel(|c| &mut c.pose, schema::TOPIC_POSE, proto_schema::pose)?
            }
            LogRecord::Command(_) => {
                self.flush_frames()?;
                self.channel(
                    |c| &mut c.command,
                    schema::TOPIC_COMMAND,
                    proto_schema::command,
                )?
            }
            LogRecord::Signals(s) => {
                self.flush_frames()?;
                return self.write_signals(s);
            }
            LogRecord::Timing(_) => {
                self.flush_frames()?;
                self.channel(
                    |c| &mut c.timing,
                    schema::TOPIC_TIMING,
                    proto_schema::timing,
                )?
            }
            LogRecord::Event(_) => {
                self.flush_frames()?;
                self.channel(
                    |c| &mut c.events,
                    schema::TOPIC_EVENTS,
                    proto_schema::events,
                )?
            }
            LogRecord::SimTruth(_) => {
                self.flush_frames()?;
                self.channel(
                    |c| &mut c.sim_truth,
                    schema::TOPIC_SIM_TRUTH,
                    proto_schema::sim_truth,
                )?
            }
        };
        let mut msg = std::mem::take(&mut self.msg);
        msg.clear();
        encode_message(r, &mut msg);
        let result = self.emit(ch, r.t_ns(), &msg);
        self.msg = msg;
        result?;
        self.stats.written += 1;
        if matches!(r, LogRecord::Pose(_) | LogRecord::Status(_)) {
            self.write_robot_3d(r)?;
        }
        Ok(())
    }

    /// After a pose: its `/tf`, and a `/scene` once a second.
    fn write_robot_3d(&mut self, r: &LogRecord) -> Result<(), LogError> {
        let Some(mut robot) = self.robot.take() else {
            return Ok(());
        };
        let t_ns = r.t_ns();
        let mut result = Ok(());
        if let Some(scene_due) = robot.robot.observe(r) {
            robot.json.clear();
            let frames = robot.robot.state.frames(&robot.robot.geometry);
            let wheels_due = robot
                .last_wheels_ns
                .is_none_or(|t| t_ns >= t.saturating_add(WHEEL_TF_INTERVAL_NS));
            let n = if wheels_due {
                robot.last_wheels_ns = Some(t_ns);
                frames.len()
            } else {
                1
            };
            pb::frame_transforms(&mut robot.json, t_ns, &frames[..n]);
            result = self
                .channel(|c| &mut c.tf, tf::TOPIC_TF, proto_schema::frame_transforms)
                .and_then(|ch| self.emit(ch, t_ns, &robot.json));
            if result.is_ok() && scene_due {
                robot.json.clear();
                let entities = tf::scene_entities(&robot.robot.geometry);
                pb::scene_update(&mut robot.json, t_ns, &entities);
                result = self
                    .channel(
                        |c| &mut c.scene,
                        tf::TOPIC_SCENE,
                        proto_schema::scene_update,
                    )
                    .and_then(|ch| self.emit(ch, t_ns, &robot.json));
            }
        }
        self.robot = Some(robot);
        result
    }

    /// A controller's signals on `/control/<controller>`, numbered by its channel's schema.
    fn write_signals(&mut self, s: &SignalsRecord) -> Result<(), LogError> {
        let mut msg = std::mem::take(&mut self.msg);
        let mut at = self.control_channel(s, false)?;
        msg.clear();
        let names = &self.channels.control[at].names;
        if !pb::signals(&mut msg, s.cycle, names, s.signals.iter()) {
            // A signal the schema does not name: a new schema with every name so far.
            at = self.control_channel(s, true)?;
            msg.clear();
            let names = &self.channels.control[at].names;
            pb::signals(&mut msg, s.cycle, names, s.signals.iter());
        }
        let id = self.channels.control[at].id;
        let result = self.emit(id, s.t_ns, &msg);
        self.msg = msg;
        result?;
        self.stats.written += 1;
        Ok(())
    }

    /// The index of the `/control/<controller>` channel in `channels.control`, registered at
    /// the controller's first message with a schema numbering the signals that message
    /// carries; `renew` registers a new one (same topic) that also numbers this message's new
    /// names.
    fn control_channel(&mut self, s: &SignalsRecord, renew: bool) -> Result<usize, LogError> {
        let controller = s.controller;
        let known = self
            .channels
            .control
            .iter()
            .position(|c| c.controller == controller);
        if let (Some(i), false) = (known, renew) {
            return Ok(i);
        }
        let mut names: Vec<&'static str> = known
            .map(|i| self.channels.control[i].names.clone())
            .unwrap_or_default();
        for (n, _) in s.signals.iter() {
            if !names.contains(&n) {
                names.push(n);
            }
        }
        let topic = format!("{}{}", schema::TOPIC_CONTROL_PREFIX, controller);
        let (name, data) = proto_schema::control(controller, names.iter().copied());
        let id = self.add_channel(&topic, &name, &data)?;
        let ch = ControlChannel {
            controller,
            id,
            names,
        };
        Ok(match known {
            Some(i) => {
                self.channels.control[i] = ch;
                i
            }
            None => {
                self.channels.control.push(ch);
                self.channels.control.len() - 1
            }
        })
    }

    fn write_log_stats(&mut self) -> Result<(), LogError> {
        let ch = self.channel(
            |c| &mut c.log_stats,
            schema::TOPIC_LOG_STATS,
            proto_schema::log_stats,
        )?;
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        pb::log_stats(&mut buf, &self.stats, self.stats.flushes + 1);
        let t = self.last_t_ns;
        let r = self.emit(ch, t, &buf);
        self.buf = buf;
        r
    }

    fn flush(&mut self) -> Result<(), LogError> {
        let r = self.writer()?.flush();
        r.map_err(|e| self.io_err(e))?;
        if let Some(f) = &self.sync_file {
            f.sync_data().map_err(|source| LogError::Io {
                path: self.path.clone(),
                source,
            })?;
        }
        self.stats.flushes += 1;
        Ok(())
    }

    fn update_counters(&mut self) {
        self.stats.sent = self.counters.sent.load(Ordering::Relaxed);
        self.stats.dropped = self.counters.dropped.load(Ordering::Relaxed);
    }

    /// The stats line and a flush when the flush interval has passed. A pending frame batch
    /// stays open: it is the frames of the cycle being received (the cycle's next record
    /// closes it), and writing it now would split that cycle's `/can/*` message in two.
    fn flush_if_due(&mut self) -> Result<(), LogError> {
        if self.last_flush.elapsed() < self.flush_interval {
            return Ok(());
        }
        self.write_log_stats()?;
        self.flush()?;
        self.last_flush = Instant::now();
        Ok(())
    }

    fn finish_file(&mut self) -> Result<LogStats, LogError> {
        let started = Instant::now();
        if self.writer.is_none() {
            return Ok(self.stats);
        }
        self.close_file()?;
        self.stats.bytes = self.closed_bytes;
        self.stats.writer_cpu_ns = thread_cpu_ns();
        self.stats.finish_ns = started.elapsed().as_nanos() as u64;
        Ok(self.stats)
    }

    /// Writes the last messages, the `rmp.log` counters (the run's so far), the summary and
    /// footer of the file being written, and syncs and closes it.
    fn close_file(&mut self) -> Result<(), LogError> {
        self.flush_frames()?;
        self.write_log_stats()?;
        let mut meta = BTreeMap::new();
        let s = self.stats;
        for (k, v) in [
            ("sent", s.sent),
            ("dropped", s.dropped),
            ("written", s.written),
            ("messages", s.messages),
            ("flushes", s.flushes + 1),
        ] {
            meta.insert(k.to_string(), v.to_string());
        }
        let mut writer = match self.writer.take() {
            Some(w) => w,
            None => return Ok(()),
        };
        let mut out = writer
            .write_metadata(LOG_STATS_METADATA_NAME, &meta)
            .and_then(|()| writer.finish())
            .map_err(|e| self.io_err(e))?;
        let io = |source| LogError::Io {
            path: self.path.clone(),
            source,
        };
        out.flush().map_err(io)?;
        let file = out.into_inner().map_err(|e| io(e.into_error()))?;
        if self.sync_file.is_some() {
            file.sync_all().map_err(io)?;
        }
        self.stats.flushes += 1;
        self.closed_bytes += file.metadata().map(|m| m.len()).unwrap_or(0);
        Ok(())
    }
}

impl Sink for Encoder {
    fn record(&mut self, record: &LogRecord) {
        if self.error.is_none()
            && let Err(e) = self.write_record(record)
        {
            self.error = Some(e);
        }
    }

    fn flush(&mut self) {
        self.update_counters();
        if self.error.is_none()
            && let Err(e) = self.flush_if_due()
        {
            self.error = Some(e);
        }
    }

    fn finish(&mut self) {
        let result = match self.error.take() {
            Some(e) => Err(e),
            None => self.finish_file(),
        };
        // The handle may be gone (dropped without finish): nobody to tell.
        let _ = self.done.send(result);
    }

    fn is_closed(&self) -> bool {
        self.error.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::{LogCompression, LogCompressionSetting};

    #[test]
    fn auto_compresses_only_runs_paced_by_a_real_clock() {
        use LogCompressionSetting as S;
        assert_eq!(S::default(), S::Auto);
        assert_eq!(S::Auto.resolve(true), LogCompression::None);
        assert_eq!(S::Auto.resolve(false), LogCompression::Zstd);
        for virtual_time in [true, false] {
            assert_eq!(S::Zstd.resolve(virtual_time), LogCompression::Zstd);
            assert_eq!(S::Lz4.resolve(virtual_time), LogCompression::Lz4);
            assert_eq!(S::None.resolve(virtual_time), LogCompression::None);
        }
    }

    #[test]
    fn the_setting_reads_from_lowercase_names() {
        #[derive(serde::Deserialize)]
        struct T {
            c: LogCompressionSetting,
        }
        for (text, want) in [
            ("auto", LogCompressionSetting::Auto),
            ("zstd", LogCompressionSetting::Zstd),
            ("lz4", LogCompressionSetting::Lz4),
            ("none", LogCompressionSetting::None),
        ] {
            let t: T = toml::from_str(&format!("c = \"{text}\"")).expect(text);
            assert_eq!(t.c, want);
        }
        assert!(toml::from_str::<T>("c = \"gzip\"").is_err());
    }
}
