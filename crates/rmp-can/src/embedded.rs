//! `embedded-can` interoperability: [`RawFrame`] implements [`embedded_can::Frame`], so frames of
//! any driver implementing that trait (the socketcan crate's `CanFrame`, for one) convert both
//! ways.

use crate::{Error, RawFrame};
use embedded_can::{Frame, Id, StandardId};

impl Frame for RawFrame {
    /// A standard-id data frame of up to 8 bytes; `None` for an extended id or a longer payload.
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        match id.into() {
            Id::Standard(sid) => RawFrame::new(sid.as_raw(), data).ok(),
            Id::Extended(_) => None,
        }
    }

    /// Always `None`: the RMP protocol uses no remote frames and `RawFrame` cannot hold one.
    fn new_remote(_id: impl Into<Id>, _dlc: usize) -> Option<Self> {
        None
    }

    fn is_extended(&self) -> bool {
        false
    }

    fn is_remote_frame(&self) -> bool {
        false
    }

    fn id(&self) -> Id {
        // `RawFrame` ids are ≤ 0x7FF by construction, so `new` always succeeds.
        Id::Standard(StandardId::new(self.id()).unwrap_or(StandardId::ZERO))
    }

    fn dlc(&self) -> usize {
        usize::from(RawFrame::dlc(self))
    }

    fn data(&self) -> &[u8] {
        RawFrame::data(self)
    }
}

impl RawFrame {
    /// Copies any [`embedded_can::Frame`] (e.g. a socketcan `CanFrame`) into a `RawFrame`.
    ///
    /// Fails for extended ids, remote frames and payloads over 8 bytes.
    pub fn from_frame<F: Frame>(frame: &F) -> Result<Self, Error> {
        let sid = match frame.id() {
            Id::Standard(s) => s.as_raw(),
            Id::Extended(e) => return Err(Error::ExtendedId { id: e.as_raw() }),
        };
        if frame.is_remote_frame() {
            return Err(Error::RemoteFrame { id: sid });
        }
        let data = frame.data();
        if data.len() > 8 {
            return Err(Error::PayloadTooLong {
                id: sid,
                len: data.len(),
            });
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        let dlc = u8::try_from(frame.dlc()).unwrap_or(u8::MAX);
        // Keep a DLC of 9..=15 as received when the driver reports one with 8 data bytes.
        let dlc = if data.len() == 8 && (8..=15).contains(&dlc) {
            dlc
        } else {
            data.len() as u8
        };
        RawFrame::with_dlc(sid, dlc, buf)
    }

    /// Builds a frame of another `embedded_can` implementation (e.g. a socketcan `CanFrame`).
    pub fn to_frame<F: Frame>(&self) -> Option<F> {
        let sid = StandardId::new(self.id())?;
        F::new(sid, self.data())
    }
}
