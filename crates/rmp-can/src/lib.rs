//! # rmp-can — the typed CAN codec of the Segway RMP-100
//!
//! **Owns:** every frame of the RMP 50/100/200/400 legacy CAN protocol in both directions
//! (status 0x400–0x407, CU status 0x680, UI heartbeat 0x688, shutdown 0x412, command 0x413),
//! the per-platform scale tables and the wire's sign convention ([`Platform`]), wrap-safe
//! handling of the 32-bit integrators ([`Unwrapper`]), command quantisation ([`Command`]) and
//! assembly of status sets into snapshots ([`StatusAssembler`] → [`RmpStatus`]), and the factory
//! USB link's 18-byte frame and streaming deframer ([`usb`]: [`UsbFrame`], [`Deframer`]).
//!
//! **Never does:** I/O, clocks, threads or allocation. It is `#![no_std]`, decodes
//! [`RawFrame`]s you give it and returns frames for you to send; sockets live in `rmp-cli`.
//!
//! The protocol reference is `docs/protocol.md` and the thesis' chapter 5.3.3
//! (tables 5.2 and 5.3). Conventions at the API: SI units with the unit in the name, x forward,
//! z up, counter-clockwise yaw positive. Raw counts stay reachable in the typed frame structs.
//!
//! ```
//! use rmp_can::{Command, ConfigCommand, Platform, RawFrame, ResetIntegrators, RmpFrame};
//!
//! let rmp100 = Platform::rmp100();
//! // 0.5 m/s forward, turning 0.2 rad/s clockwise, resetting every integrator.
//! let cmd = Command::new(0.5, -0.2)
//!     .with_config(ConfigCommand::ResetIntegrators(ResetIntegrators::all()));
//! let encoded = cmd.encode(&rmp100);
//! assert!(encoded.is_in_range());
//! let frame: RawFrame = encoded.to_raw();
//! assert_eq!(frame.to_string(), "413#00C900530032000F");
//!
//! // Decoding is fallible and typed.
//! let pitch = RawFrame::new(0x401, &[0xFF, 0xF7, 0x00, 0x4E, 0x80, 0x00, 0x7F, 0xFF])?;
//! match RmpFrame::try_from(&pitch)? {
//!     RmpFrame::PitchRoll(pr) => {
//!         assert_eq!(pr.pitch_counts, -9);
//!         assert!((pr.pitch_rad(&rmp100) - (-9.0 / 7.8_f64).to_radians()).abs() < 1e-12);
//!     }
//!     other => panic!("unexpected {other:?}"),
//! }
//! # Ok::<(), rmp_can::Error>(())
//! ```
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod command;
pub mod dbc;
#[cfg(feature = "embedded-can")]
mod embedded;
mod error;
mod flags;
mod frames;
mod integrator;
mod platform;
mod raw;
mod status;
pub mod usb;

pub use command::{
    BalanceLockout, Command, CommandFrame, CommandSlots, ConfigCommand, EncodedCommand,
    GainSchedule, ModeRequest, Scale16, Scale256, Shutdown,
};
pub use error::{Error, ShortText};
pub use flags::{ResetIntegrators, StatusWord1, StatusWord2};
pub use frames::{
    CommandEcho, CuStatus, ForeAftYawDisplacement, ModeBattery, MotorTorque, OperationalMode,
    PitchRoll, RmpFrame, RmpMessage, SetStart, UiHeartbeat, WheelDisplacement,
    WheelVelocityYawRate,
};
pub use integrator::{Unwrapper, wrapping_delta};
pub use platform::{
    Conversion, Platform, PlatformBase, PlatformConfig, Quantity, Quantized, SiScales, Sign,
    SignOverrides, WireSigns, WireYaw, round_saturate,
};
pub use raw::{RawFrame, id};
pub use status::{
    AssemblerStats, AssemblyEvent, IntegratedCounts, Pushed, RmpStatus, StatusAssembler,
    StatusFrames,
};
pub use usb::{Deframed, Deframer, DeframerStats, Origin, Resync, UsbError, UsbFrame};

/// The README's example runs as a doc test.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
