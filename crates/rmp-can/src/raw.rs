//! [`RawFrame`]: an 11-bit classic CAN data frame, and the RMP frame ids.

use crate::Error;

/// The identifiers of the RMP protocol's frames (docs/protocol.md, "Frames").
pub mod id {
    /// First frame of each 10 ms status set (payload kept raw).
    pub const SET_START: u16 = 0x400;
    /// Pitch angle, pitch rate, roll angle, roll rate.
    pub const PITCH_ROLL: u16 = 0x401;
    /// Left/right wheel velocity, yaw rate, servo frame counter.
    pub const WHEEL_VELOCITY_YAW_RATE: u16 = 0x402;
    /// Integrated left/right wheel displacement.
    pub const WHEEL_DISPLACEMENT: u16 = 0x403;
    /// Integrated fore/aft and yaw displacement.
    pub const FORE_AFT_YAW_DISPLACEMENT: u16 = 0x404;
    /// Left/right motor torque.
    pub const MOTOR_TORQUE: u16 = 0x405;
    /// Operational mode, gain schedule, UI and powerbase battery.
    pub const MODE_BATTERY: u16 = 0x406;
    /// Velocity and turn command as received by the CU.
    pub const COMMAND_ECHO: u16 = 0x407;
    /// Shutdown request, host → CU.
    pub const SHUTDOWN: u16 = 0x412;
    /// Motion and configuration command, host → CU.
    pub const COMMAND: u16 = 0x413;
    /// CU status words.
    pub const CU_STATUS: u16 = 0x680;
    /// UI board heartbeat (UI → CU, seen on the bus).
    pub const UI_HEARTBEAT: u16 = 0x688;
    /// Largest 11-bit standard identifier.
    pub const MAX_STANDARD: u16 = 0x7FF;
}

/// A classic CAN 2.0A data frame with an 11-bit id, as it travels on the bus.
///
/// Invariants, enforced by the constructors: `id <= 0x7FF`, `dlc <= 15`, and the payload bytes past
/// the data length (`min(dlc, 8)`) are zero. A DLC of 9..=15 is legal on a classic bus and means 8
/// data bytes; the RMP decoders reject any DLC other than 8, but a `RawFrame` can still hold one so
/// that whatever arrived can be reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(try_from = "RawFrameRepr", into = "RawFrameRepr")
)]
pub struct RawFrame {
    id: u16,
    dlc: u8,
    data: [u8; 8],
}

impl RawFrame {
    /// A frame with `data.len()` bytes (the DLC equals the length).
    ///
    /// Fails if `id` is above 0x7FF or `data` is longer than 8 bytes.
    pub fn new(id: u16, data: &[u8]) -> Result<Self, Error> {
        if id > id::MAX_STANDARD {
            return Err(Error::IdOutOfRange { id: u32::from(id) });
        }
        if data.len() > 8 {
            return Err(Error::PayloadTooLong {
                id,
                len: data.len(),
            });
        }
        let mut payload = [0u8; 8];
        payload[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            dlc: data.len() as u8,
            data: payload,
        })
    }

    /// A frame with an explicit DLC (0..=15) and an 8-byte buffer of which the first `min(dlc, 8)`
    /// bytes are the data; the rest of the buffer is ignored.
    pub fn with_dlc(id: u16, dlc: u8, data: [u8; 8]) -> Result<Self, Error> {
        if id > id::MAX_STANDARD {
            return Err(Error::IdOutOfRange { id: u32::from(id) });
        }
        if dlc > 15 {
            return Err(Error::DlcOutOfRange { id, dlc });
        }
        let mut payload = [0u8; 8];
        let len = usize::from(dlc.min(8));
        payload[..len].copy_from_slice(&data[..len]);
        Ok(Self {
            id,
            dlc,
            data: payload,
        })
    }

    /// An 8-byte frame of one of the RMP ids (all of which are valid standard ids).
    pub(crate) const fn eight(id: u16, data: [u8; 8]) -> Self {
        Self { id, dlc: 8, data }
    }

    /// The 11-bit identifier.
    pub const fn id(&self) -> u16 {
        self.id
    }

    /// The data length code as received (0..=15).
    pub const fn dlc(&self) -> u8 {
        self.dlc
    }

    /// The data bytes: the first `min(dlc, 8)` bytes of the payload.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.dlc.min(8))]
    }

    /// The whole 8-byte payload buffer (bytes past the data length are zero).
    pub const fn payload(&self) -> &[u8; 8] {
        &self.data
    }
}

impl core::fmt::Display for RawFrame {
    /// `cansend` / `candump -L` syntax: `413#00C9FFAD00000000`; a DLC of 9..=15 is appended
    /// as can-utils does (`401#0011223344556677_C`).
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{:03X}#", self.id)?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        if self.dlc > 8 {
            write!(f, "_{:X}", self.dlc)?;
        }
        Ok(())
    }
}

#[cfg(feature = "serde")]
#[derive(serde::Serialize, serde::Deserialize)]
struct RawFrameRepr {
    id: u16,
    dlc: u8,
    data: [u8; 8],
}

#[cfg(feature = "serde")]
impl TryFrom<RawFrameRepr> for RawFrame {
    type Error = Error;
    fn try_from(r: RawFrameRepr) -> Result<Self, Error> {
        RawFrame::with_dlc(r.id, r.dlc, r.data)
    }
}

#[cfg(feature = "serde")]
impl From<RawFrame> for RawFrameRepr {
    fn from(f: RawFrame) -> Self {
        RawFrameRepr {
            id: f.id,
            dlc: f.dlc,
            data: f.data,
        }
    }
}

/// Reads slot `i` (0..4) of a payload as a big-endian u16.
#[inline]
pub(crate) const fn slot_u16(p: &[u8; 8], i: usize) -> u16 {
    u16::from_be_bytes([p[2 * i], p[2 * i + 1]])
}

/// Reads slot `i` of a payload as a big-endian two's-complement i16.
#[inline]
pub(crate) const fn slot_i16(p: &[u8; 8], i: usize) -> i16 {
    i16::from_be_bytes([p[2 * i], p[2 * i + 1]])
}

/// Reads the 32-bit integrator in slots `i` (low word) and `i + 1` (high word), each word
/// big-endian, as a signed i32: `(slot[i+1] << 16) | slot[i]`.
#[inline]
pub(crate) const fn slot_i32(p: &[u8; 8], i: usize) -> i32 {
    let low = slot_u16(p, i) as u32;
    let high = slot_u16(p, i + 1) as u32;
    ((high << 16) | low) as i32
}

/// Writes slots from four u16 words, big-endian.
#[inline]
pub(crate) const fn payload_from_slots(s: [u16; 4]) -> [u8; 8] {
    let a = s[0].to_be_bytes();
    let b = s[1].to_be_bytes();
    let c = s[2].to_be_bytes();
    let d = s[3].to_be_bytes();
    [a[0], a[1], b[0], b[1], c[0], c[1], d[0], d[1]]
}

/// Splits an i32 integrator into its (low word, high word) slots.
#[inline]
pub(crate) const fn i32_to_slots(v: i32) -> (u16, u16) {
    let u = v as u32;
    ((u & 0xFFFF) as u16, (u >> 16) as u16)
}
