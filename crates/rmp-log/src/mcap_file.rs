//! The MCAP file the log writes: magic, header, chunked messages with their message indexes,
//! metadata, and the summary (schemas, channels, statistics, metadata and chunk indexes,
//! summary offsets, footer) — the records of the MCAP specification (<https://mcap.dev/spec>),
//! written at a fixed cost a message.
//!
//! Why not `mcap::Writer`: it writes each message header field by field through three layers of
//! `io::Write` (binrw, a CRC writer, the chunk sink), ~2,300 instructions a message, which was
//! two thirds of the log writer's CPU at nine messages a 10 ms cycle (callgrind: 20.5k of 29.2k
//! instructions a cycle). Here a message is one append of its 31-byte header and payload to the
//! open chunk's buffer and one index entry; the chunk's CRC is one `crc32fast` pass when it
//! closes. The mcap crate still reads every log (`LogReader`, the scanner, `rmp log compress`),
//! and the tests read these files with the Python `mcap` reader with CRC checks.

use std::collections::BTreeMap;
use std::io::{self, Write};

/// The 8 bytes at both ends of an MCAP file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Record opcodes (MCAP specification, "Records").
mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// Bytes of a message record before its payload: opcode, length, channel id, sequence, log
/// time, publish time.
const MESSAGE_HEADER_BYTES: usize = 1 + 8 + 2 + 4 + 8 + 8;

/// Chunk compression (the MCAP "compression" string of each chunk).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChunkCompression {
    /// Chunks stored as written ("").
    None,
    /// LZ4 frame format ("lz4").
    Lz4,
    /// Zstandard ("zstd") at the given level with the given worker threads (0: this thread).
    Zstd {
        /// zstd compression level.
        level: i32,
        /// zstd worker threads.
        threads: u32,
    },
}

/// How the file is written.
#[derive(Clone, Debug)]
pub struct McapFileOptions {
    /// The header's profile (empty: none).
    pub profile: String,
    /// The header's library string.
    pub library: String,
    /// A chunk closes before the message that would find it larger than this (uncompressed).
    pub chunk_size: usize,
    /// Chunk compression.
    pub compression: ChunkCompression,
    /// Compute the chunks' CRCs and the data section's; off, both are 0 ("not computed").
    pub crcs: bool,
}

/// Adds `bytes` to a CRC when CRCs are on.
fn hash(crc: &mut Option<crc32fast::Hasher>, bytes: &[u8]) {
    if let Some(h) = crc {
        h.update(bytes);
    }
}

/// The output with its position and the CRC of the section being written.
struct Out<W: Write> {
    inner: W,
    position: u64,
    crc: Option<crc32fast::Hasher>,
}

impl<W: Write> Out<W> {
    fn write(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.inner.write_all(bytes)?;
        self.position += bytes.len() as u64;
        hash(&mut self.crc, bytes);
        Ok(())
    }

    /// Writes one record (opcode, length, body) from `body`.
    fn record(&mut self, opcode: u8, body: &[u8]) -> io::Result<()> {
        let mut head = [0u8; 9];
        head[0] = opcode;
        head[1..].copy_from_slice(&(body.len() as u64).to_le_bytes());
        self.write(&head)?;
        self.write(body)
    }
}

/// Little-endian record fields into a buffer.
mod put {
    pub fn u16(b: &mut Vec<u8>, v: u16) {
        b.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u32(b: &mut Vec<u8>, v: u32) {
        b.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u64(b: &mut Vec<u8>, v: u64) {
        b.extend_from_slice(&v.to_le_bytes());
    }
    /// A `String` or `Bytes` field: u32 length, then the bytes.
    pub fn bytes(b: &mut Vec<u8>, s: &[u8]) {
        u32(b, s.len() as u32);
        b.extend_from_slice(s);
    }
    /// A `Map<String, String>`: u32 byte length of the entries, then each key and value.
    pub fn string_map(b: &mut Vec<u8>, m: &std::collections::BTreeMap<String, String>) {
        let at = b.len();
        u32(b, 0);
        for (k, v) in m {
            bytes(b, k.as_bytes());
            bytes(b, v.as_bytes());
        }
        let n = (b.len() - at - 4) as u32;
        b[at..at + 4].copy_from_slice(&n.to_le_bytes());
    }
}

/// A registered schema or channel, kept for the summary.
struct Schema {
    id: u16,
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct Channel {
    id: u16,
    schema_id: u16,
    topic: String,
    message_encoding: String,
    metadata: BTreeMap<String, String>,
    messages: u64,
}

/// The chunk being filled: its uncompressed records and each channel's message index.
#[derive(Default)]
struct OpenChunk {
    records: Vec<u8>,
    /// (channel id, entries of (log time, offset in `records`)), in first-use order.
    indexes: Vec<(u16, Vec<(u64, u64)>)>,
    start_ns: u64,
    end_ns: u64,
    messages: u64,
}

impl OpenChunk {
    fn index_of(&mut self, channel: u16) -> &mut Vec<(u64, u64)> {
        let at = match self.indexes.iter().position(|(c, _)| *c == channel) {
            Some(i) => i,
            None => {
                self.indexes.push((channel, Vec::with_capacity(256)));
                self.indexes.len() - 1
            }
        };
        &mut self.indexes[at].1
    }

    fn clear(&mut self) {
        self.records.clear();
        // Each channel keeps its index's allocation for the next chunk.
        for (_, entries) in &mut self.indexes {
            entries.clear();
        }
        self.messages = 0;
    }
}

/// A chunk index (MCAP "Chunk Index" record), kept for the summary.
struct ChunkIndex {
    start_ns: u64,
    end_ns: u64,
    offset: u64,
    length: u64,
    message_index_offsets: Vec<(u16, u64)>,
    message_index_length: u64,
    compression: &'static str,
    compressed_size: u64,
    uncompressed_size: u64,
}

/// An MCAP file being written to `W`. Messages go to the open chunk; [`McapFile::flush`]
/// closes it and writes it through, [`McapFile::finish`] writes the summary and footer.
pub struct McapFile<W: Write> {
    out: Out<W>,
    options: McapFileOptions,
    schemas: Vec<Schema>,
    channels: Vec<Channel>,
    chunk: OpenChunk,
    chunk_indexes: Vec<ChunkIndex>,
    /// (offset, length, name) of each metadata record.
    metadata: Vec<(u64, u64, String)>,
    message_bounds: Option<(u64, u64)>,
    messages: u64,
    compressed: Vec<u8>,
    zstd: Option<zstd::bulk::Compressor<'static>>,
    body: Vec<u8>,
}

impl<W: Write> McapFile<W> {
    /// Starts the file: magic and header.
    pub fn new(inner: W, options: McapFileOptions) -> io::Result<Self> {
        let crc = options.crcs.then(crc32fast::Hasher::new);
        let zstd = match options.compression {
            ChunkCompression::Zstd { level, threads } => {
                let mut z = zstd::bulk::Compressor::new(level)?;
                if threads > 0 {
                    z.multithread(threads)?;
                }
                Some(z)
            }
            _ => None,
        };
        let mut file = Self {
            out: Out {
                inner,
                position: 0,
                crc,
            },
            schemas: Vec::new(),
            channels: Vec::new(),
            chunk: OpenChunk {
                records: Vec::with_capacity(options.chunk_size + 4096),
                ..OpenChunk::default()
            },
            chunk_indexes: Vec::new(),
            metadata: Vec::new(),
            message_bounds: None,
            messages: 0,
            compressed: Vec::new(),
            zstd,
            body: Vec::with_capacity(1024),
            options,
        };
        file.out.write(MAGIC)?;
        let mut body = Vec::new();
        put::bytes(&mut body, file.options.profile.as_bytes());
        put::bytes(&mut body, file.options.library.as_bytes());
        file.out.record(op::HEADER, &body)?;
        Ok(file)
    }

    /// Registers a schema (written into the open chunk, so a file cut short still describes
    /// the messages after it); returns its id (from 1).
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        // The same schema twice (two channels of one message type) is one record.
        if let Some(s) = self
            .schemas
            .iter()
            .find(|s| s.name == name && s.encoding == encoding && s.data == data)
        {
            return Ok(s.id);
        }
        let id = u16::try_from(self.schemas.len() + 1)
            .map_err(|_| io::Error::other("more than 65535 schemas"))?;
        let schema = Schema {
            id,
            name: name.into(),
            encoding: encoding.into(),
            data: data.into(),
        };
        schema_body(&mut self.body, &schema);
        chunk_record(&mut self.chunk.records, op::SCHEMA, &self.body);
        self.schemas.push(schema);
        Ok(id)
    }

    /// Registers a channel of `schema_id` (written into the open chunk); returns its id (from 0).
    pub fn add_channel(
        &mut self,
        schema_id: u16,
        topic: &str,
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> io::Result<u16> {
        let id = u16::try_from(self.channels.len())
            .map_err(|_| io::Error::other("more than 65536 channels"))?;
        let channel = Channel {
            id,
            schema_id,
            topic: topic.into(),
            message_encoding: message_encoding.into(),
            metadata: metadata.clone(),
            messages: 0,
        };
        channel_body(&mut self.body, &channel);
        chunk_record(&mut self.chunk.records, op::CHANNEL, &self.body);
        self.channels.push(channel);
        Ok(id)
    }

    /// Appends one message to the open chunk (closing it first when it is full); returns its
    /// sequence number, its channel's count of messages (from 1).
    pub fn write_message(
        &mut self,
        channel: u16,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> io::Result<u32> {
        let ch = self
            .channels
            .get_mut(usize::from(channel))
            .ok_or_else(|| io::Error::other(format!("message on unknown channel {channel}")))?;
        ch.messages += 1;
        let sequence = ch.messages as u32;
        if self.chunk.records.len() > self.options.chunk_size {
            self.close_chunk()?;
        }
        let c = &mut self.chunk;
        let offset = c.records.len() as u64;
        c.index_of(channel).push((log_time_ns, offset));
        let mut head = [0u8; MESSAGE_HEADER_BYTES];
        head[0] = op::MESSAGE;
        head[1..9].copy_from_slice(&((MESSAGE_HEADER_BYTES - 9 + data.len()) as u64).to_le_bytes());
        head[9..11].copy_from_slice(&channel.to_le_bytes());
        head[11..15].copy_from_slice(&sequence.to_le_bytes());
        head[15..23].copy_from_slice(&log_time_ns.to_le_bytes());
        head[23..31].copy_from_slice(&publish_time_ns.to_le_bytes());
        c.records.extend_from_slice(&head);
        c.records.extend_from_slice(data);
        if c.messages == 0 {
            (c.start_ns, c.end_ns) = (log_time_ns, log_time_ns);
        } else {
            c.start_ns = c.start_ns.min(log_time_ns);
            c.end_ns = c.end_ns.max(log_time_ns);
        }
        c.messages += 1;
        self.messages += 1;
        self.message_bounds = Some(match self.message_bounds {
            None => (log_time_ns, log_time_ns),
            Some((a, b)) => (a.min(log_time_ns), b.max(log_time_ns)),
        });
        Ok(sequence)
    }

    /// Writes a metadata record (outside chunks: the open chunk closes first).
    pub fn write_metadata(
        &mut self,
        name: &str,
        metadata: &BTreeMap<String, String>,
    ) -> io::Result<()> {
        self.close_chunk()?;
        let mut body = std::mem::take(&mut self.body);
        body.clear();
        put::bytes(&mut body, name.as_bytes());
        put::string_map(&mut body, metadata);
        let offset = self.out.position;
        let r = self.out.record(op::METADATA, &body);
        self.metadata
            .push((offset, self.out.position - offset, name.to_string()));
        self.body = body;
        r
    }

    /// Bytes of the file so far: what was written plus the open chunk's uncompressed records
    /// (an upper bound of what the chunk adds; the summary adds a few kB at the end).
    pub fn bytes_so_far(&self) -> u64 {
        self.out.position + self.chunk.records.len() as u64
    }

    /// Closes the open chunk (if it holds anything) and flushes the output.
    pub fn flush(&mut self) -> io::Result<()> {
        self.close_chunk()?;
        self.out.inner.flush()
    }

    /// Writes the open chunk, the data end, the summary and the footer; returns the output.
    pub fn finish(mut self) -> io::Result<W> {
        self.close_chunk()?;
        let data_crc = self.out.crc.take().map_or(0, |h| h.finalize());
        self.out.record(op::DATA_END, &data_crc.to_le_bytes())?;
        self.write_summary()?;
        self.out.inner.flush()?;
        Ok(self.out.inner)
    }

    /// Writes the open chunk as a Chunk record and its Message Index records. A chunk with no
    /// message (schemas and channels only) is written as those records, outside any chunk:
    /// indexed readers take a chunk without message indexes for a damaged index.
    fn close_chunk(&mut self) -> io::Result<()> {
        if self.chunk.records.is_empty() {
            return Ok(());
        }
        if self.chunk.messages == 0 {
            self.out.write(&self.chunk.records)?;
            self.chunk.clear();
            return Ok(());
        }
        let uncompressed = &self.chunk.records;
        let crc = if self.options.crcs {
            crc32fast::hash(uncompressed)
        } else {
            0
        };
        let (name, stored): (&'static str, &[u8]) = match self.options.compression {
            ChunkCompression::None => ("", uncompressed),
            ChunkCompression::Zstd { .. } => {
                let z = self
                    .zstd
                    .as_mut()
                    .ok_or_else(|| io::Error::other("zstd compressor missing"))?;
                self.compressed.clear();
                self.compressed
                    .reserve(zstd::zstd_safe::compress_bound(uncompressed.len()));
                z.compress_to_buffer(uncompressed, &mut self.compressed)?;
                ("zstd", &self.compressed)
            }
            ChunkCompression::Lz4 => {
                self.compressed.clear();
                let mut e = lz4::EncoderBuilder::new().build(&mut self.compressed)?;
                e.write_all(uncompressed)?;
                let (_, r) = e.finish();
                r?;
                ("lz4", &self.compressed)
            }
        };
        let mut head = Vec::with_capacity(48);
        put::u64(&mut head, self.chunk.start_ns);
        put::u64(&mut head, self.chunk.end_ns);
        put::u64(&mut head, uncompressed.len() as u64);
        put::u32(&mut head, crc);
        put::bytes(&mut head, name.as_bytes());
        put::u64(&mut head, stored.len() as u64);
        let offset = self.out.position;
        let mut rec = [0u8; 9];
        rec[0] = op::CHUNK;
        rec[1..].copy_from_slice(&((head.len() + stored.len()) as u64).to_le_bytes());
        self.out.write(&rec)?;
        self.out.write(&head)?;
        self.out.write(stored)?;
        let length = self.out.position - offset;
        let (compressed_size, uncompressed_size) = (stored.len() as u64, uncompressed.len() as u64);

        let index_start = self.out.position;
        let mut offsets = Vec::with_capacity(self.chunk.indexes.len());
        let mut indexes = std::mem::take(&mut self.chunk.indexes);
        indexes.sort_by_key(|(c, _)| *c);
        let mut body = std::mem::take(&mut self.body);
        for (channel, entries) in indexes.iter().filter(|(_, e)| !e.is_empty()) {
            body.clear();
            put::u16(&mut body, *channel);
            put::u32(&mut body, (entries.len() * 16) as u32);
            for (t, at) in entries {
                put::u64(&mut body, *t);
                put::u64(&mut body, *at);
            }
            offsets.push((*channel, self.out.position));
            self.out.record(op::MESSAGE_INDEX, &body)?;
        }
        self.body = body;
        self.chunk_indexes.push(ChunkIndex {
            start_ns: self.chunk.start_ns,
            end_ns: self.chunk.end_ns,
            offset,
            length,
            message_index_offsets: offsets,
            message_index_length: self.out.position - index_start,
            compression: name,
            compressed_size,
            uncompressed_size,
        });
        self.chunk.indexes = indexes;
        self.chunk.clear();
        Ok(())
    }

    /// The summary section (its CRC in the footer), the summary offsets, footer and magic.
    fn write_summary(&mut self) -> io::Result<()> {
        let summary_start = self.out.position;
        self.out.crc = Some(crc32fast::Hasher::new());
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        let mut body = Vec::with_capacity(1024);
        let group = |out: &mut Out<W>, groups: &mut Vec<(u8, u64, u64)>, opcode, start| {
            if out.position > start {
                groups.push((opcode, start, out.position - start));
            }
        };
        let start = self.out.position;
        for s in &self.schemas {
            schema_body(&mut body, s);
            self.out.record(op::SCHEMA, &body)?;
        }
        group(&mut self.out, &mut groups, op::SCHEMA, start);
        let start = self.out.position;
        for c in &self.channels {
            channel_body(&mut body, c);
            self.out.record(op::CHANNEL, &body)?;
        }
        group(&mut self.out, &mut groups, op::CHANNEL, start);
        let start = self.out.position;
        self.statistics_body(&mut body);
        self.out.record(op::STATISTICS, &body)?;
        group(&mut self.out, &mut groups, op::STATISTICS, start);
        let start = self.out.position;
        for (offset, length, name) in &self.metadata {
            body.clear();
            put::u64(&mut body, *offset);
            put::u64(&mut body, *length);
            put::bytes(&mut body, name.as_bytes());
            self.out.record(op::METADATA_INDEX, &body)?;
        }
        group(&mut self.out, &mut groups, op::METADATA_INDEX, start);
        let start = self.out.position;
        for c in &self.chunk_indexes {
            chunk_index_body(&mut body, c);
            self.out.record(op::CHUNK_INDEX, &body)?;
        }
        group(&mut self.out, &mut groups, op::CHUNK_INDEX, start);
        let offsets_start = self.out.position;
        for (opcode, start, length) in &groups {
            body.clear();
            body.push(*opcode);
            put::u64(&mut body, *start);
            put::u64(&mut body, *length);
            self.out.record(op::SUMMARY_OFFSET, &body)?;
        }
        // The footer's CRC covers the summary up to and including the footer's own fields
        // before it.
        body.clear();
        body.push(op::FOOTER);
        put::u64(&mut body, 8 + 8 + 4);
        put::u64(&mut body, summary_start);
        put::u64(&mut body, offsets_start);
        self.out.write(&body)?;
        let crc = self.out.crc.take().map_or(0, |h| h.finalize());
        self.out.write(&crc.to_le_bytes())?;
        self.out.write(MAGIC)
    }

    fn statistics_body(&self, body: &mut Vec<u8>) {
        body.clear();
        let (start, end) = self.message_bounds.unwrap_or((0, 0));
        put::u64(body, self.messages);
        put::u16(body, self.schemas.len() as u16);
        put::u32(body, self.channels.len() as u32);
        put::u32(body, 0); // attachments
        put::u32(body, self.metadata.len() as u32);
        put::u32(body, self.chunk_indexes.len() as u32);
        put::u64(body, start);
        put::u64(body, end);
        let counted: Vec<_> = self.channels.iter().filter(|c| c.messages > 0).collect();
        put::u32(body, (counted.len() * 10) as u32);
        for c in counted {
            put::u16(body, c.id);
            put::u64(body, c.messages);
        }
    }
}

/// Appends a whole record (opcode, length, body) to a chunk's records.
fn chunk_record(records: &mut Vec<u8>, opcode: u8, body: &[u8]) {
    records.push(opcode);
    records.extend_from_slice(&(body.len() as u64).to_le_bytes());
    records.extend_from_slice(body);
}

fn schema_body(body: &mut Vec<u8>, s: &Schema) {
    body.clear();
    put::u16(body, s.id);
    put::bytes(body, s.name.as_bytes());
    put::bytes(body, s.encoding.as_bytes());
    put::bytes(body, &s.data);
}

fn channel_body(body: &mut Vec<u8>, c: &Channel) {
    body.clear();
    put::u16(body, c.id);
    put::u16(body, c.schema_id);
    put::bytes(body, c.topic.as_bytes());
    put::bytes(body, c.message_encoding.as_bytes());
    put::string_map(body, &c.metadata);
}

fn chunk_index_body(body: &mut Vec<u8>, c: &ChunkIndex) {
    body.clear();
    put::u64(body, c.start_ns);
    put::u64(body, c.end_ns);
    put::u64(body, c.offset);
    put::u64(body, c.length);
    put::u32(body, (c.message_index_offsets.len() * 10) as u32);
    for (channel, offset) in &c.message_index_offsets {
        put::u16(body, *channel);
        put::u64(body, *offset);
    }
    put::u64(body, c.message_index_length);
    put::bytes(body, c.compression.as_bytes());
    put::u64(body, c.compressed_size);
    put::u64(body, c.uncompressed_size);
}

#[cfg(test)]
mod tests {
    //! Files written here, read back by the `mcap` crate's readers (linear, indexed, summary)
    //! and checked against the specification's CRC definitions.
    use super::*;

    /// (channel, sequence, log time, payload) of every message written.
    type Written = Vec<(u16, u32, u64, Vec<u8>)>;

    fn write(compression: ChunkCompression, crcs: bool) -> (Vec<u8>, Written) {
        let options = McapFileOptions {
            profile: "rmp-test".into(),
            library: "rmp test".into(),
            chunk_size: 4096,
            compression,
            crcs,
        };
        let mut f = McapFile::new(Vec::new(), options).expect("start");
        let s1 = f
            .add_schema("rmp.A", "protobuf", b"schema a")
            .expect("schema");
        let s2 = f
            .add_schema("rmp.B", "protobuf", b"schema b")
            .expect("schema");
        assert_eq!(
            f.add_schema("rmp.A", "protobuf", b"schema a").ok(),
            Some(s1)
        );
        let mut meta = BTreeMap::new();
        meta.insert("key".to_string(), "value".to_string());
        let a = f.add_channel(s1, "/a", "protobuf", &meta).expect("channel");
        let b = f
            .add_channel(s1, "/b", "protobuf", &BTreeMap::new())
            .expect("channel");
        f.write_metadata("first", &meta).expect("metadata");
        let mut written = Vec::new();
        let mut c = None;
        for i in 0..3000u32 {
            if i == 1000 {
                c = Some(
                    f.add_channel(s2, "/c", "protobuf", &BTreeMap::new())
                        .expect("c"),
                );
            }
            let ch = match (i % 3, c) {
                (0, _) => a,
                (1, _) => b,
                (_, Some(c)) => c,
                (_, None) => a,
            };
            let t = 1_000_000 * u64::from(i) + u64::from(i % 7);
            let data: Vec<u8> = (0..(i % 97)).map(|k| (k as u8) ^ (i as u8)).collect();
            let seq = f.write_message(ch, t, t, &data).expect("message");
            written.push((ch, seq, t, data));
            if i == 2500 {
                f.flush().expect("flush");
            }
        }
        f.write_metadata("last", &BTreeMap::new())
            .expect("metadata");
        (f.finish().expect("finish"), written)
    }

    fn every_compression() -> [ChunkCompression; 3] {
        [
            ChunkCompression::None,
            ChunkCompression::Lz4,
            ChunkCompression::Zstd {
                level: 1,
                threads: 0,
            },
        ]
    }

    #[test]
    fn the_mcap_crate_reads_every_message_back_in_order() {
        for compression in every_compression() {
            for crcs in [true, false] {
                let (bytes, written) = write(compression, crcs);
                let options = mcap::read::Options::ValidateChunkCrcs.into();
                let got: Written = mcap::MessageStream::new_with_options(&bytes, options)
                    .expect("stream")
                    .map(|m| {
                        let m = m.expect("message");
                        (m.channel.id, m.sequence, m.log_time, m.data.into_owned())
                    })
                    .collect();
                assert_eq!(got, written, "{compression:?} crcs {crcs}");
            }
        }
    }

    #[test]
    fn the_summary_indexes_every_chunk_message_and_metadata_record() {
        for compression in every_compression() {
            let (bytes, written) = write(compression, true);
            let summary = mcap::Summary::read(&bytes)
                .expect("summary")
                .expect("present");
            let stats = summary.stats.as_ref().expect("statistics");
            assert_eq!(stats.message_count, written.len() as u64);
            assert_eq!((stats.schema_count, stats.channel_count), (2, 3));
            assert_eq!(stats.metadata_count, 2);
            assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
            assert!(
                summary.chunk_indexes.len() > 10,
                "{compression:?}: small chunks"
            );
            assert_eq!(stats.message_start_time, written[0].2);
            assert_eq!(stats.message_end_time, written[written.len() - 1].2);
            let on_c = written.iter().filter(|w| w.0 == 2).count() as u64;
            assert_eq!(stats.channel_message_counts.get(&2), Some(&on_c));
            assert_eq!(
                summary.channels[&0].metadata.get("key").map(String::as_str),
                Some("value")
            );

            let mut indexed = Vec::new();
            for chunk in &summary.chunk_indexes {
                let indexes = summary
                    .read_message_indexes(&bytes, chunk)
                    .expect("indexes");
                for (channel, entries) in indexes {
                    for e in entries {
                        let m = summary.seek_message(&bytes, chunk, &e).expect("seek");
                        assert_eq!((m.channel.id, m.log_time), (channel.id, e.log_time));
                        indexed.push((m.channel.id, m.sequence, m.log_time, m.data.into_owned()));
                    }
                }
            }
            indexed.sort_by_key(|m| m.2);
            assert_eq!(indexed, written, "{compression:?}");

            let names: Vec<String> = summary
                .metadata_indexes
                .iter()
                .map(|i| mcap::read::metadata(&bytes, i).expect("metadata").name)
                .collect();
            assert_eq!(names, ["first", "last"]);
        }
    }

    #[test]
    fn the_crcs_are_the_specifications() {
        let (bytes, _) = write(ChunkCompression::None, true);
        let footer = mcap::read::footer(&bytes).expect("footer");
        let end = bytes.len() - MAGIC.len() - 4;
        let crc = u32::from_le_bytes(bytes[end..end + 4].try_into().expect("4 bytes"));
        assert_eq!(
            crc,
            crc32fast::hash(&bytes[footer.summary_start as usize..end])
        );
        // DataEnd (opcode, length 4, crc) ends where the summary starts; its CRC covers every
        // byte before it, the leading magic included.
        let data_end = footer.summary_start as usize - 13;
        assert_eq!(bytes[data_end], op::DATA_END);
        let crc = u32::from_le_bytes(bytes[data_end + 9..data_end + 13].try_into().expect("4"));
        assert_eq!(crc, crc32fast::hash(&bytes[..data_end]));
        // Off, both are 0 ("not computed").
        let (bytes, _) = write(ChunkCompression::None, false);
        let footer = mcap::read::footer(&bytes).expect("footer");
        let data_end = footer.summary_start as usize - 13;
        assert_eq!(&bytes[data_end + 9..data_end + 13], &[0; 4]);
    }

    #[test]
    fn a_flipped_bit_in_a_chunk_fails_its_crc() {
        let (mut bytes, _) = write(ChunkCompression::None, true);
        let summary = mcap::Summary::read(&bytes)
            .expect("summary")
            .expect("present");
        let chunk = &summary.chunk_indexes[3];
        let at = (chunk.chunk_start_offset + chunk.chunk_length) as usize - 10;
        bytes[at] ^= 0x10;
        let options = mcap::read::Options::ValidateChunkCrcs.into();
        let failed = mcap::MessageStream::new_with_options(&bytes, options)
            .expect("stream")
            .any(|m| m.is_err());
        assert!(failed, "a damaged chunk must not read as good");
    }

    #[test]
    fn a_message_on_an_unregistered_channel_is_an_error() {
        let options = McapFileOptions {
            profile: String::new(),
            library: String::new(),
            chunk_size: 4096,
            compression: ChunkCompression::None,
            crcs: true,
        };
        let mut f = McapFile::new(Vec::new(), options).expect("start");
        let e = f.write_message(3, 0, 0, b"x").expect_err("unknown channel");
        assert!(e.to_string().contains("unknown channel 3"), "{e}");
    }
}
