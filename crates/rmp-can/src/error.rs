//! The crate's one error type.

/// Everything that can go wrong when building, decoding or converting an RMP frame.
///
/// Every variant names the frame id (or the field) it is about, so a message printed from it says
/// what was wrong and where.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The identifier does not fit the 11 bits of a CAN 2.0A standard id.
    #[error("CAN id {id:#x} is not an 11-bit standard id (max 0x7FF)")]
    IdOutOfRange {
        /// The offending identifier.
        id: u32,
    },
    /// The frame uses a 29-bit extended identifier; the RMP protocol only uses standard ids.
    #[error("CAN id {id:#x} is an extended (29-bit) id; the RMP uses 11-bit ids only")]
    ExtendedId {
        /// The extended identifier.
        id: u32,
    },
    /// A remote-transmission-request frame, which the RMP protocol never uses.
    #[error("frame {id:#05x} is a remote (RTR) frame; the RMP uses data frames only")]
    RemoteFrame {
        /// The frame id.
        id: u16,
    },
    /// More than eight payload bytes were given for a classic CAN frame.
    #[error("frame {id:#05x}: payload of {len} bytes, a classic CAN frame carries at most 8")]
    PayloadTooLong {
        /// The frame id.
        id: u16,
        /// The payload length given.
        len: usize,
    },
    /// A data length code outside 0..=15.
    #[error("frame {id:#05x}: DLC {dlc} is outside 0..=15")]
    DlcOutOfRange {
        /// The frame id.
        id: u16,
        /// The DLC given.
        dlc: u8,
    },
    /// The id is a valid CAN id but not one of the RMP protocol's frames.
    #[error("frame {id:#05x} is not an RMP frame")]
    UnknownId {
        /// The frame id.
        id: u16,
    },
    /// A typed decoder was handed a frame with another id.
    #[error("frame {id:#05x} was given to the decoder of frame {expected:#05x}")]
    UnexpectedId {
        /// The frame id received.
        id: u16,
        /// The id the decoder handles.
        expected: u16,
    },
    /// Every RMP frame carries exactly 8 bytes (DLC 8).
    #[error("frame {id:#05x}: DLC {dlc}, expected 8")]
    WrongDlc {
        /// The frame id.
        id: u16,
        /// The DLC received.
        dlc: u8,
    },
    /// A 0x413 command carries a configuration command id that table 5.2 does not define.
    #[error("frame 0x413: unknown configuration command id {command}")]
    UnknownConfigCommand {
        /// The configuration command id (slot 2).
        command: u16,
    },
    /// A configuration command value outside the range that command accepts.
    #[error("frame 0x413: value {value} is out of range for configuration command {command}")]
    ConfigValueOutOfRange {
        /// The configuration command's name.
        command: &'static str,
        /// The value received (slot 3).
        value: u16,
    },
    /// Text that should name a configuration command (`reset-integrators=all`) does not.
    #[error("configuration command {text:?}: {reason}")]
    InvalidConfigSpec {
        /// What was wrong.
        reason: &'static str,
        /// The first bytes of the offending text (at most 32).
        text: ShortText,
    },
    /// A platform scale table entry that cannot be used (zero, negative, not finite, too large).
    #[error("platform field {field} = {value}: {reason}")]
    InvalidPlatform {
        /// The field's name as in the TOML/serde representation.
        field: &'static str,
        /// The value found.
        value: f64,
        /// What is wrong with it.
        reason: &'static str,
    },
}

/// A short, inline copy of a piece of text for error messages (no allocation: `no_std`).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct ShortText {
    bytes: [u8; 32],
    len: u8,
}

impl ShortText {
    /// Copies at most 32 bytes of `s`, cut at a character boundary.
    pub fn new(s: &str) -> Self {
        let mut end = s.len().min(32);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        let mut bytes = [0u8; 32];
        bytes[..end].copy_from_slice(&s.as_bytes()[..end]);
        Self {
            bytes,
            len: end as u8,
        }
    }

    /// The stored text.
    pub fn as_str(&self) -> &str {
        // The stored bytes are a prefix of a `str` cut at a char boundary.
        core::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }
}

impl core::fmt::Debug for ShortText {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        core::fmt::Debug::fmt(self.as_str(), f)
    }
}

impl core::fmt::Display for ShortText {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}
