//! The RMP's factory USB link: the 18-byte frame that wraps one CAN frame ([`UsbFrame`]), its
//! checksum ([`checksum`]) and a streaming [`Deframer`] that finds frame boundaries in a byte
//! stream with no gaps (docs/protocol.md, "USB link").
//!
//! Frame layout (offsets in bytes):
//!
//! | bytes  | robot → host (channel 0xAA / 0xBB)        | host → robot (channel 0x00)  |
//! |--------|-------------------------------------------|------------------------------|
//! | 0, 1   | `F0 55` (start of frame)                  | `F0 55`                      |
//! | 2      | channel: 0xAA or 0xBB (controller board)  | 0x00                         |
//! | 4, 5   | id = `((b4 << 3) \| (b5 >> 5)) & 0x7FF`   | 0                            |
//! | 6, 7   | (not used by the open drivers)            | CAN id, big-endian           |
//! | 9..=16 | the 8 CAN data bytes, as on CAN           | the 8 CAN data bytes         |
//! | 17     | checksum of bytes 0..=16                  | checksum                     |
//!
//! Bytes 3 and 8 (and 6–7 robot → host) carry nothing the drivers read; they are written as zero
//! and kept as received (reachable through [`UsbFrame::bytes`]).
//!
//! No allocation, no I/O: the deframer takes whatever byte chunks a serial read returned and
//! yields frames and typed, counted resynchronisation events.

use crate::RawFrame;
use crate::raw::id::MAX_STANDARD;

/// Length of one USB frame, bytes.
pub const FRAME_LEN: usize = 18;
/// The two start-of-frame bytes.
pub const SYNC: [u8; 2] = [0xF0, 0x55];
/// Channel byte of host → robot frames.
pub const CHANNEL_HOST: u8 = 0x00;
/// Channel byte of frames from controller board A (the one the open drivers read).
pub const CHANNEL_BOARD_A: u8 = 0xAA;
/// Channel byte of frames from controller board B (the open drivers ignore them).
pub const CHANNEL_BOARD_B: u8 = 0xBB;

/// The checksum of a USB frame's first 17 bytes (docs/protocol.md): the bytes summed as a 16-bit
/// value, the sum folded twice (`s = (s & 0xFF) + (s >> 8)`), and the two's complement of the
/// folded sum's low byte.
pub fn checksum(bytes: &[u8; FRAME_LEN - 1]) -> u8 {
    let mut s: u16 = bytes
        .iter()
        .fold(0u16, |acc, &b| acc.wrapping_add(u16::from(b)));
    s = (s & 0xFF) + (s >> 8);
    s = (s & 0xFF) + (s >> 8);
    (!s).wrapping_add(1) as u8
}

/// Why 18 bytes are not a USB frame, or a USB frame not a CAN frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum UsbError {
    /// Bytes 0–1 are not `F0 55`.
    #[error("USB frame starts {0:02X} {1:02X}, expected F0 55")]
    BadSync(u8, u8),
    /// Byte 17 does not match the checksum of bytes 0–16.
    #[error("USB frame checksum {received:#04x}, computed {computed:#04x}")]
    Checksum {
        /// Byte 17 as received.
        received: u8,
        /// The checksum of bytes 0–16.
        computed: u8,
    },
    /// Byte 2 is none of 0x00 (host), 0xAA, 0xBB (controller boards).
    #[error("USB frame channel {0:#04x} is neither 0x00 (host) nor 0xAA/0xBB (robot)")]
    UnknownChannel(u8),
    /// A host frame's id (bytes 6–7) is above 0x7FF.
    #[error("USB host frame carries CAN id {0:#06x}, above 0x7FF")]
    IdOutOfRange(u16),
    /// Only frames of 8 data bytes travel over USB (every RMP frame has DLC 8).
    #[error("frame {id:#05x}: DLC {dlc}, a USB frame carries exactly 8 data bytes")]
    NotEightBytes {
        /// The CAN id.
        id: u16,
        /// Its DLC.
        dlc: u8,
    },
}

/// Who sent a USB frame, from its channel byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Origin {
    /// The host (channel 0x00): a command or shutdown to the robot.
    Host,
    /// Controller board A (channel 0xAA).
    BoardA,
    /// Controller board B (channel 0xBB).
    BoardB,
}

impl Origin {
    /// The channel byte.
    pub const fn channel(self) -> u8 {
        match self {
            Origin::Host => CHANNEL_HOST,
            Origin::BoardA => CHANNEL_BOARD_A,
            Origin::BoardB => CHANNEL_BOARD_B,
        }
    }

    /// The origin of a channel byte.
    pub const fn from_channel(c: u8) -> Result<Self, UsbError> {
        match c {
            CHANNEL_HOST => Ok(Origin::Host),
            CHANNEL_BOARD_A => Ok(Origin::BoardA),
            CHANNEL_BOARD_B => Ok(Origin::BoardB),
            other => Err(UsbError::UnknownChannel(other)),
        }
    }
}

/// One 18-byte USB frame whose start bytes and checksum are right (the constructors check).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct UsbFrame {
    bytes: [u8; FRAME_LEN],
}

impl UsbFrame {
    /// Checks the start bytes and the checksum of 18 received bytes.
    pub fn from_bytes(bytes: &[u8; FRAME_LEN]) -> Result<Self, UsbError> {
        if bytes[..2] != SYNC {
            return Err(UsbError::BadSync(bytes[0], bytes[1]));
        }
        let computed = checksum(&body(bytes));
        if computed != bytes[FRAME_LEN - 1] {
            return Err(UsbError::Checksum {
                received: bytes[FRAME_LEN - 1],
                computed,
            });
        }
        Ok(Self { bytes: *bytes })
    }

    /// The host → robot frame for a command or shutdown (channel 0x00, id in bytes 6–7).
    pub fn from_host(frame: &RawFrame) -> Result<Self, UsbError> {
        let data = eight_bytes(frame)?;
        let mut b = [0u8; FRAME_LEN];
        b[2] = CHANNEL_HOST;
        b[6..8].copy_from_slice(&frame.id().to_be_bytes());
        Ok(Self::seal(b, data))
    }

    /// The robot → host frame a controller board sends (channel 0xAA / 0xBB, id packed in
    /// bytes 4–5 as `b4 = id >> 3`, `b5 = (id & 7) << 5`). `Origin::Host` writes a host frame.
    pub fn from_robot(frame: &RawFrame, board: Origin) -> Result<Self, UsbError> {
        if board == Origin::Host {
            return Self::from_host(frame);
        }
        let data = eight_bytes(frame)?;
        let mut b = [0u8; FRAME_LEN];
        b[2] = board.channel();
        let id = frame.id();
        b[4] = (id >> 3) as u8;
        b[5] = ((id & 0x7) << 5) as u8;
        Ok(Self::seal(b, data))
    }

    /// Writes the start bytes, the data and the checksum into a frame whose header is set.
    fn seal(mut b: [u8; FRAME_LEN], data: &[u8; 8]) -> Self {
        b[..2].copy_from_slice(&SYNC);
        b[9..17].copy_from_slice(data);
        b[FRAME_LEN - 1] = checksum(&body(&b));
        Self { bytes: b }
    }

    /// The 18 bytes as they travel.
    pub const fn bytes(&self) -> &[u8; FRAME_LEN] {
        &self.bytes
    }

    /// The channel byte (byte 2).
    pub const fn channel(&self) -> u8 {
        self.bytes[2]
    }

    /// Who sent the frame.
    pub const fn origin(&self) -> Result<Origin, UsbError> {
        Origin::from_channel(self.channel())
    }

    /// The CAN id: bytes 6–7 for a host frame, bytes 4–5 packed for a robot frame.
    pub fn can_id(&self) -> Result<u16, UsbError> {
        match self.origin()? {
            Origin::Host => {
                let id = u16::from_be_bytes([self.bytes[6], self.bytes[7]]);
                if id > MAX_STANDARD {
                    return Err(UsbError::IdOutOfRange(id));
                }
                Ok(id)
            }
            Origin::BoardA | Origin::BoardB => Ok(((u16::from(self.bytes[4]) << 3)
                | (u16::from(self.bytes[5]) >> 5))
                & MAX_STANDARD),
        }
    }

    /// The 8 CAN data bytes (bytes 9–16).
    pub fn data(&self) -> [u8; 8] {
        let mut d = [0u8; 8];
        d.copy_from_slice(&self.bytes[9..17]);
        d
    }

    /// The CAN frame inside (DLC 8).
    pub fn to_raw(&self) -> Result<RawFrame, UsbError> {
        Ok(RawFrame::eight(self.can_id()?, self.data()))
    }
}

impl TryFrom<&UsbFrame> for RawFrame {
    type Error = UsbError;
    fn try_from(f: &UsbFrame) -> Result<Self, UsbError> {
        f.to_raw()
    }
}

/// Bytes 0–16 of a frame (what the checksum covers).
fn body(b: &[u8; FRAME_LEN]) -> [u8; FRAME_LEN - 1] {
    core::array::from_fn(|i| b[i])
}

fn eight_bytes(frame: &RawFrame) -> Result<&[u8; 8], UsbError> {
    if frame.dlc() != 8 {
        return Err(UsbError::NotEightBytes {
            id: frame.id(),
            dlc: frame.dlc(),
        });
    }
    Ok(frame.payload())
}

/// How the deframer lost and regained frame boundaries. Every discarded byte is in exactly one
/// event (or still pending, see [`Deframer::pending_skipped`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resync {
    /// Bytes skipped while hunting for `F0 55` (garbage, or the rest of a broken frame); the event
    /// comes when the next start of frame is found.
    Skipped {
        /// How many bytes were skipped.
        bytes: u32,
    },
    /// 18 bytes that began with `F0 55` but whose checksum did not match: the first byte is
    /// dropped and the other 17 are searched again for a start of frame (a frame that lost a
    /// byte is found this way, and so is the frame after it).
    Checksum {
        /// Byte 17 as received.
        received: u8,
        /// The checksum of bytes 0–16.
        computed: u8,
    },
}

impl Resync {
    /// The bytes this event discarded.
    pub const fn discarded_bytes(&self) -> u32 {
        match self {
            Resync::Skipped { bytes } => *bytes,
            Resync::Checksum { .. } => 1,
        }
    }
}

/// What the deframer found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Deframed {
    /// A frame with the right start bytes and checksum.
    Frame(UsbFrame),
    /// Frame boundaries were lost and found again.
    Resync(Resync),
}

/// Counters of a [`Deframer`] since it was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DeframerStats {
    /// Bytes taken in.
    pub bytes: u64,
    /// Frames found.
    pub frames: u64,
    /// Bytes discarded (never part of a frame that was found).
    pub discarded_bytes: u64,
    /// Candidates rejected for their checksum.
    pub checksum_errors: u64,
    /// [`Resync::Skipped`] events reported.
    pub skips: u64,
}

/// A streaming finder of USB frames in a gap-free byte stream.
///
/// It holds at most one frame's bytes (no allocation). Feed it whatever a read returned, in any
/// split: frames cut across reads, several frames per read, garbage between or inside frames, a
/// frame with a wrong checksum or a lost byte. It searches for `F0 55`, takes 18 bytes, checks
/// the checksum, and on a mismatch slides forward one byte and searches the rest again.
///
/// A false start (`F0 55` in garbage) costs at most the frame it overlaps only if its 18 bytes
/// also pass the 8-bit checksum (1 in 256); once in step, frames are read back to back and the
/// data bytes are never searched.
#[derive(Debug, Clone)]
pub struct Deframer {
    window: [u8; FRAME_LEN],
    len: usize,
    /// Bytes of a rejected candidate still to be searched again (at most 17), and how many of
    /// them were taken back.
    replay: [u8; FRAME_LEN - 1],
    replay_len: usize,
    replay_pos: usize,
    /// Bytes skipped since the last start of frame (reported with the next one).
    skipped: u32,
    stats: DeframerStats,
}

impl Default for Deframer {
    fn default() -> Self {
        Self::new()
    }
}

impl Deframer {
    /// A deframer that has seen nothing.
    pub const fn new() -> Self {
        Self {
            window: [0; FRAME_LEN],
            len: 0,
            replay: [0; FRAME_LEN - 1],
            replay_len: 0,
            replay_pos: 0,
            skipped: 0,
            stats: DeframerStats {
                bytes: 0,
                frames: 0,
                discarded_bytes: 0,
                checksum_errors: 0,
                skips: 0,
            },
        }
    }

    /// The counters so far.
    pub const fn stats(&self) -> &DeframerStats {
        &self.stats
    }

    /// Bytes skipped and not yet reported (the stream ended, or is in, a run of garbage).
    pub const fn pending_skipped(&self) -> u32 {
        self.skipped
    }

    /// Bytes held for a frame not yet complete (or to be searched again).
    pub const fn buffered(&self) -> usize {
        self.len + self.replay_len - self.replay_pos
    }

    /// Forgets any partial frame (after a reconnect); what it held counts as skipped.
    pub fn reset(&mut self) {
        let held = self.buffered() as u32;
        self.stats.discarded_bytes += u64::from(held);
        self.skipped = self.skipped.saturating_add(held);
        self.len = 0;
        self.replay_len = 0;
        self.replay_pos = 0;
    }

    /// The next frame or event from the bytes held and from `input`, consuming from `input`
    /// only what it needs. `None`: `input` is used up and nothing more can be said yet.
    pub fn next_event(&mut self, input: &mut &[u8]) -> Option<Deframed> {
        loop {
            let b = if self.replay_pos < self.replay_len {
                self.replay_pos += 1;
                self.replay[self.replay_pos - 1]
            } else {
                let (&first, rest) = input.split_first()?;
                *input = rest;
                self.stats.bytes += 1;
                first
            };
            if let Some(ev) = self.step(b) {
                return Some(ev);
            }
        }
    }

    /// The events in `input` (an iterator; drain it: bytes it has not reached when dropped are
    /// not read).
    pub fn feed<'d, 'i>(&'d mut self, input: &'i [u8]) -> Feed<'d, 'i> {
        Feed {
            deframer: self,
            input,
        }
    }

    /// Takes one byte.
    fn step(&mut self, b: u8) -> Option<Deframed> {
        match self.len {
            0 => {
                if b == SYNC[0] {
                    self.start(b);
                } else {
                    self.skip(1);
                }
                None
            }
            1 => {
                if b == SYNC[1] {
                    self.window[1] = b;
                    self.len = 2;
                    self.report_skipped()
                } else {
                    // the F0 was not a start; this byte may be one
                    self.skip(1);
                    self.len = 0;
                    self.step(b)
                }
            }
            n => {
                self.window[n] = b;
                self.len = n + 1;
                (self.len == FRAME_LEN).then(|| self.complete())
            }
        }
    }

    fn start(&mut self, b: u8) {
        self.window[0] = b;
        self.len = 1;
    }

    fn skip(&mut self, n: u32) {
        self.skipped = self.skipped.saturating_add(n);
        self.stats.discarded_bytes += u64::from(n);
    }

    fn report_skipped(&mut self) -> Option<Deframed> {
        if self.skipped == 0 {
            return None;
        }
        let bytes = core::mem::take(&mut self.skipped);
        self.stats.skips += 1;
        Some(Deframed::Resync(Resync::Skipped { bytes }))
    }

    /// 18 bytes from a start of frame: a frame, or a checksum error and a slide by one byte.
    fn complete(&mut self) -> Deframed {
        self.len = 0;
        match UsbFrame::from_bytes(&self.window) {
            Ok(f) => {
                self.stats.frames += 1;
                Deframed::Frame(f)
            }
            Err(_) => {
                let received = self.window[FRAME_LEN - 1];
                let computed = checksum(&body(&self.window));
                self.stats.checksum_errors += 1;
                self.stats.discarded_bytes += 1;
                // A candidate fills from an empty window, so the 17 bytes of the last replay
                // were all taken before this one completed: the buffer is free.
                self.replay.copy_from_slice(&self.window[1..]);
                self.replay_len = FRAME_LEN - 1;
                self.replay_pos = 0;
                Deframed::Resync(Resync::Checksum { received, computed })
            }
        }
    }
}

/// The events of one chunk of input ([`Deframer::feed`]).
#[derive(Debug)]
pub struct Feed<'d, 'i> {
    deframer: &'d mut Deframer,
    input: &'i [u8],
}

impl Feed<'_, '_> {
    /// The input not yet consumed.
    pub fn remaining(&self) -> &[u8] {
        self.input
    }
}

impl Iterator for Feed<'_, '_> {
    type Item = Deframed;
    fn next(&mut self) -> Option<Deframed> {
        self.deframer.next_event(&mut self.input)
    }
}
