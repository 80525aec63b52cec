//! Bit flags: the CU status words of frame 0x680 and the reset-integrators mask of 0x413.
//!
//! Always test single bits (`contains`), never compare whole words: one open driver reads
//! "motors enabled" as `word == 0x80` and so reports any other flag as an e-stop. Undocumented
//! bits are kept (`from_bits_retain`) so that a frame re-encodes to the same bytes.

bitflags::bitflags! {
    /// 0x680 slot 1: CU status word 1 (docs/protocol.md, "Status word 1 bits").
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct StatusWord1: u16 {
        /// Safety shutdown, type 1.
        const SAFETY_SHUTDOWN_1 = 0x0001;
        /// Safety shutdown, type 2.
        const SAFETY_SHUTDOWN_2 = 0x0004;
        /// The CU will not respond to commands.
        const DISABLE_RESPONSE = 0x0008;
        /// Speed limited to 4 mph.
        const SPEED_LIMIT_4_MPH = 0x0010;
        /// Speed limited to 0 mph.
        const SPEED_LIMIT_0_MPH = 0x0020;
        /// System integrity fault.
        const SYSTEM_INTEGRITY_FAULT = 0x0040;
        /// Motors enabled.
        const MOTORS_ENABLED = 0x0080;
        /// Balance mode active.
        const BALANCE_MODE = 0x0100;
        /// Yaw transient.
        const YAW_TRANSIENT = 0x0200;
        /// Empty battery hazard.
        const EMPTY_BATTERY_HAZARD = 0x0400;
        /// Wheel slip detected.
        const WHEEL_SLIP = 0x1000;
        /// Motor feedback fault.
        const MOTOR_FEEDBACK_FAULT = 0x2000;
        /// Low battery hazard.
        const LOW_BATTERY_HAZARD = 0x4000;
    }
}

bitflags::bitflags! {
    /// 0x680 slot 2: CU status word 2, one bit per fault and side (A in the low byte, B in the
    /// high byte).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct StatusWord2: u16 {
        /// Side A: pitch angle limit exceeded.
        const PITCH_LIMIT_A = 0x0001;
        /// Side A: e-stop switch open.
        const ESTOP_OPEN_A = 0x0002;
        /// Side A: position error limit exceeded.
        const POSITION_ERROR_A = 0x0004;
        /// Side A: maximum velocity exceeded.
        const MAX_VELOCITY_A = 0x0008;
        /// Side A: battery empty.
        const BATTERY_EMPTY_A = 0x0010;
        /// Side A: battery temperature out of range.
        const BATTERY_TEMPERATURE_A = 0x0020;
        /// Side A: roll angle limit exceeded.
        const ROLL_LIMIT_A = 0x0040;
        /// Side A: low battery bus voltage.
        const LOW_BUS_VOLTAGE_A = 0x0080;
        /// Side B: pitch angle limit exceeded.
        const PITCH_LIMIT_B = 0x0100;
        /// Side B: e-stop switch open.
        const ESTOP_OPEN_B = 0x0200;
        /// Side B: position error limit exceeded.
        const POSITION_ERROR_B = 0x0400;
        /// Side B: maximum velocity exceeded.
        const MAX_VELOCITY_B = 0x0800;
        /// Side B: battery empty.
        const BATTERY_EMPTY_B = 0x1000;
        /// Side B: battery temperature out of range.
        const BATTERY_TEMPERATURE_B = 0x2000;
        /// Side B: roll angle limit exceeded.
        const ROLL_LIMIT_B = 0x4000;
        /// Side B: low battery bus voltage.
        const LOW_BUS_VOLTAGE_B = 0x8000;
    }
}

bitflags::bitflags! {
    /// Configuration command 50 value: which integrators the CU resets to zero.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub struct ResetIntegrators: u16 {
        /// Right wheel displacement.
        const RIGHT_WHEEL = 0x01;
        /// Left wheel displacement.
        const LEFT_WHEEL = 0x02;
        /// Yaw displacement.
        const YAW = 0x04;
        /// Fore/aft displacement.
        const FORE_AFT = 0x08;
    }
}

#[cfg(feature = "serde")]
mod serde_impls {
    //! Status words serialize as their raw u16 (lossless, undocumented bits included); the
    //! reset mask as its u16 too, validated on the way in.
    use super::*;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    macro_rules! as_u16 {
        ($t:ty) => {
            impl Serialize for $t {
                fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                    s.serialize_u16(self.bits())
                }
            }
            impl<'de> Deserialize<'de> for $t {
                fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                    u16::deserialize(d).map(<$t>::from_bits_retain)
                }
            }
        };
    }
    as_u16!(StatusWord1);
    as_u16!(StatusWord2);

    impl Serialize for ResetIntegrators {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            s.serialize_u16(self.bits())
        }
    }
    impl<'de> Deserialize<'de> for ResetIntegrators {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            let v = u16::deserialize(d)?;
            ResetIntegrators::from_bits(v).ok_or_else(|| {
                serde::de::Error::custom("reset-integrators mask has bits above 0x0F")
            })
        }
    }
}
