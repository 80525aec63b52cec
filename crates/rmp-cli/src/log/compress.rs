//! `rmp log compress`: a copy of a log with compressed chunks.
//!
//! Virtual-time runs write uncompressed chunks by default (`run.log_compression = "auto"`:
//! compression would cost the run more CPU than the loop itself). This copies every record
//! that matters — schemas, channels, messages (same sequence numbers and times, same bytes),
//! metadata and attachments — into a new file with zstd chunks, streaming: memory stays small
//! whatever the log's size. A log cut short (`kill -9`) is copied up to where it stops being
//! readable, and the report says so.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::error::LogError;
use super::writer::LogCompression;

/// The key of `rmp.run` naming the chunk compression (`RunMetadata::extra["log_compression"]`).
const LOG_COMPRESSION_KEY: &str = "extra.log_compression";

/// Largest record accepted (as the reader's limit).
const RECORD_LENGTH_LIMIT: usize = 1 << 30;

/// What a copy wrote.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CompressReport {
    /// Messages copied.
    pub messages: u64,
    /// Metadata records copied.
    pub metadata: u64,
    /// Attachments copied.
    pub attachments: u64,
    /// Size of the input, bytes.
    pub bytes_in: u64,
    /// Size of the output, bytes.
    pub bytes_out: u64,
    /// The input's data section ended properly (the writer had finished it).
    pub input_finished: bool,
    /// Why reading the input stopped early, if it did; everything before was copied.
    pub stop_reason: Option<String>,
}

/// Copies the log `input` to `output` with `compression` chunks (zstd level 1, 1 MiB chunks)
/// and records the new compression in the `rmp.run` metadata. An `output` that is `input`
/// itself (by any path) is refused before anything is written.
pub fn compress_log(
    input: &Path,
    output: &Path,
    compression: LogCompression,
) -> Result<CompressReport, LogError> {
    let io_in = |source| LogError::Io {
        path: input.to_path_buf(),
        source,
    };
    let io_out = |source| LogError::Io {
        path: output.to_path_buf(),
        source,
    };
    if same_file(input, output) {
        return Err(LogError::Missing {
            path: output.to_path_buf(),
            what: "the output is the input log itself; compress in place instead (no -o)".into(),
        });
    }
    let mut source = File::open(input).map_err(io_in)?;
    let bytes_in = source.metadata().map_err(io_in)?.len();
    let sink = File::create(output).map_err(io_out)?;
    let mcap_out = |source| LogError::Mcap {
        path: output.to_path_buf(),
        source,
    };
    let mut writer = mcap::WriteOptions::new()
        .compression(match compression {
            LogCompression::None => None,
            LogCompression::Lz4 => Some(mcap::Compression::Lz4),
            LogCompression::Zstd => Some(mcap::Compression::Zstd),
        })
        .chunk_size(Some(1024 * 1024))
        .compression_threads(0)
        // Level 1, as the run logs: on this JSON it is also the smallest of levels 1, 3, 6
        // and 9 (3.2 MB against 3.5, 3.3 and 3.3 MB for a default 60 s run) and the fastest.
        .compression_level(1)
        .library(format!("rmp {} (log compress)", super::meta::RMP_VERSION))
        .create(BufWriter::new(sink))
        .map_err(mcap_out)?;

    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(RECORD_LENGTH_LIMIT),
    );
    let mut report = CompressReport {
        bytes_in,
        ..CompressReport::default()
    };
    // Input schema/channel ids → output ids.
    let mut schemas: HashMap<u16, u16> = HashMap::new();
    let mut channels: HashMap<u16, u16> = HashMap::new();
    let mut header_seen = false;
    loop {
        let event = match reader.next_event() {
            None => break,
            Some(Err(e)) => {
                report.stop_reason = Some(match e {
                    mcap::McapError::UnexpectedEof => {
                        "file ends inside a record (cut short)".into()
                    }
                    other => other.to_string(),
                });
                break;
            }
            Some(Ok(ev)) => ev,
        };
        let (opcode, data) = match event {
            LinearReadEvent::ReadRequest(need) => {
                let buf = reader.insert(need);
                let n = loop {
                    match source.read(buf) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        Err(e) => return Err(io_in(e)),
                    }
                };
                reader.notify_read(n);
                continue;
            }
            LinearReadEvent::Record { opcode, data } => (opcode, data),
        };
        let record = match mcap::parse_record(opcode, data) {
            Ok(r) => r,
            Err(e) => {
                report.stop_reason = Some(format!("bad record (opcode {opcode:#04x}): {e}"));
                break;
            }
        };
        match record {
            Record::Header(_) => header_seen = true,
            Record::Schema { header, data } => {
                let id = writer
                    .add_schema(&header.name, &header.encoding, &data)
                    .map_err(mcap_out)?;
                schemas.insert(header.id, id);
            }
            Record::Channel(ch) => {
                // Schema 0 means "no schema" in MCAP.
                let schema = match ch.schema_id {
                    0 => 0,
                    s => match schemas.get(&s) {
                        Some(id) => *id,
                        None => {
                            report.stop_reason = Some(format!(
                                "channel {} ({}) names unknown schema {s}",
                                ch.id, ch.topic
                            ));
                            break;
                        }
                    },
                };
                let id = writer
                    .add_channel(schema, &ch.topic, &ch.message_encoding, &ch.metadata)
                    .map_err(mcap_out)?;
                channels.insert(ch.id, id);
            }
            Record::Message { header, data } => {
                let Some(&channel_id) = channels.get(&header.channel_id) else {
                    report.stop_reason = Some(format!(
                        "message on unknown channel {} at log time {} ns",
                        header.channel_id, header.log_time
                    ));
                    break;
                };
                let header = MessageHeader {
                    channel_id,
                    ..header
                };
                writer
                    .write_to_known_channel(&header, &data)
                    .map_err(mcap_out)?;
                report.messages += 1;
            }
            Record::Metadata(mut m) => {
                if m.name == super::meta::RUN_METADATA_NAME {
                    // The run metadata says how this file's chunks are compressed.
                    m.metadata
                        .insert(LOG_COMPRESSION_KEY.into(), compression.as_str().into());
                }
                writer.write_metadata(&m).map_err(mcap_out)?;
                report.metadata += 1;
            }
            Record::Attachment { header, data, .. } => {
                let attachment = mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                };
                writer.attach(&attachment).map_err(mcap_out)?;
                report.attachments += 1;
            }
            Record::DataEnd(_) | Record::Footer(_) => {
                report.input_finished = true;
                break;
            }
            _ => {}
        }
    }
    if !header_seen {
        let _ = std::fs::remove_file(output);
        return Err(LogError::NotMcap {
            path: input.to_path_buf(),
            reason: report
                .stop_reason
                .unwrap_or_else(|| "no MCAP header record".into()),
        });
    }
    writer.finish().map_err(mcap_out)?;
    let file = writer
        .into_inner()
        .into_inner()
        .map_err(|e| io_out(e.into_error()))?;
    file.sync_all().map_err(io_out)?;
    report.bytes_out = file.metadata().map_err(io_out)?.len();
    Ok(report)
}

/// Compresses `log` in place: a copy next to it, synced, then renamed over it. Refused for a
/// log that was not finished cleanly (its unreadable tail would be gone); copy those with
/// [`compress_log`] to another file.
pub fn compress_log_in_place(
    log: &Path,
    compression: LogCompression,
) -> Result<CompressReport, LogError> {
    let mut tmp_name = log.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".compress-tmp");
    let tmp: PathBuf = log.with_file_name(tmp_name);
    let report = match compress_log(log, &tmp, compression) {
        Ok(r) => r,
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
    };
    if !report.input_finished {
        let _ = std::fs::remove_file(&tmp);
        return Err(LogError::Missing {
            path: log.to_path_buf(),
            what: format!(
                "log not finished cleanly ({}); not replaced: compress it to another file with -o",
                report
                    .stop_reason
                    .as_deref()
                    .unwrap_or("no data-end record")
            ),
        });
    }
    std::fs::rename(&tmp, log).map_err(|source| LogError::Io {
        path: log.to_path_buf(),
        source,
    })?;
    Ok(report)
}

/// True when `a` and `b` name the same existing file (through links and relative paths).
fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}
