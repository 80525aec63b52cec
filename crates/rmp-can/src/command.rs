//! Host → CU: the 0x413 motion/configuration command and the 0x412 shutdown.

use crate::platform::{Conversion, Platform, Quantity};
use crate::raw::{id, payload_from_slots, slot_i16, slot_u16};
use crate::{Error, RawFrame, ResetIntegrators, RmpMessage, ShortText};

/// A scale in sixteenths, 0..=16 → 0.0..=1.0 (configuration commands 10, 11, 12).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(try_from = "u16", into = "u16"))]
pub struct Scale16(u8);

impl Scale16 {
    /// Full scale (16/16).
    pub const FULL: Self = Self(16);

    /// `sixteenths` in 0..=16, else `None`.
    pub const fn new(sixteenths: u16) -> Option<Self> {
        if sixteenths <= 16 {
            Some(Self(sixteenths as u8))
        } else {
            None
        }
    }

    /// The wire value, 0..=16.
    pub const fn get(self) -> u16 {
        self.0 as u16
    }

    /// The scale as a fraction of full, 0.0..=1.0.
    pub fn fraction(self) -> f64 {
        f64::from(self.0) / 16.0
    }
}

impl TryFrom<u16> for Scale16 {
    type Error = Error;
    fn try_from(v: u16) -> Result<Self, Error> {
        Self::new(v).ok_or(Error::ConfigValueOutOfRange {
            command: "scale (0..=16)",
            value: v,
        })
    }
}

impl From<Scale16> for u16 {
    fn from(s: Scale16) -> u16 {
        s.get()
    }
}

/// A scale in 256ths, 0..=256 → 0.0..=1.0 (configuration command 14, current limit). Sent as a
/// full big-endian 16-bit value: 256 is `01 00`, never truncated to a byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(try_from = "u16", into = "u16"))]
pub struct Scale256(u16);

impl Scale256 {
    /// Full scale (256/256).
    pub const FULL: Self = Self(256);

    /// `v` in 0..=256, else `None`.
    pub const fn new(v: u16) -> Option<Self> {
        if v <= 256 { Some(Self(v)) } else { None }
    }

    /// The wire value, 0..=256.
    pub const fn get(self) -> u16 {
        self.0
    }

    /// The scale as a fraction of full, 0.0..=1.0.
    pub fn fraction(self) -> f64 {
        f64::from(self.0) / 256.0
    }
}

impl TryFrom<u16> for Scale256 {
    type Error = Error;
    fn try_from(v: u16) -> Result<Self, Error> {
        Self::new(v).ok_or(Error::ConfigValueOutOfRange {
            command: "current_limit_scale",
            value: v,
        })
    }
}

impl From<Scale256> for u16 {
    fn from(s: Scale256) -> u16 {
        s.get()
    }
}

/// Gain schedule (configuration command 13; also reported in 0x406 slot 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum GainSchedule {
    /// 0: light / normal load.
    Light,
    /// 1: tall load.
    Tall,
    /// 2: heavy load.
    Heavy,
}

impl GainSchedule {
    /// The wire value.
    pub const fn value(self) -> u16 {
        match self {
            GainSchedule::Light => 0,
            GainSchedule::Tall => 1,
            GainSchedule::Heavy => 2,
        }
    }

    /// From the wire value.
    pub const fn from_value(v: u16) -> Option<Self> {
        match v {
            0 => Some(GainSchedule::Light),
            1 => Some(GainSchedule::Tall),
            2 => Some(GainSchedule::Heavy),
            _ => None,
        }
    }

    /// Lower-case name: `light`, `tall`, `heavy`.
    pub const fn name(self) -> &'static str {
        match self {
            GainSchedule::Light => "light",
            GainSchedule::Tall => "tall",
            GainSchedule::Heavy => "heavy",
        }
    }
}

/// Balance mode lockout (configuration command 15).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum BalanceLockout {
    /// 0: balance mode may be entered.
    Allowed,
    /// 1: balance mode is locked out.
    LockedOut,
}

/// A requested operational mode (configuration command 16).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum ModeRequest {
    /// 1: tractor mode (statically stable on a caster).
    Tractor,
    /// 2: balance mode (engages only within about ±5° of vertical).
    Balance,
    /// 3: power down (added by the open drivers; not in the thesis' table 5.2).
    PowerDown,
}

impl ModeRequest {
    /// The wire value.
    pub const fn value(self) -> u16 {
        match self {
            ModeRequest::Tractor => 1,
            ModeRequest::Balance => 2,
            ModeRequest::PowerDown => 3,
        }
    }
}

/// A configuration command carried in 0x413 slots 2 (id) and 3 (value), thesis table 5.2.
///
/// Every value is validated: decoding a 0x413 with an unknown id or an out-of-range value is an
/// error, and the variants cannot hold an invalid value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum ConfigCommand {
    /// 0: no configuration change (the value is ignored by the CU and sent as 0).
    #[default]
    None,
    /// 10: maximum velocity scale.
    MaxVelocityScale(Scale16),
    /// 11: maximum acceleration scale.
    MaxAccelerationScale(Scale16),
    /// 12: maximum turn-rate scale.
    MaxTurnRateScale(Scale16),
    /// 13: gain schedule.
    GainSchedule(GainSchedule),
    /// 14: current limit scale.
    CurrentLimitScale(Scale256),
    /// 15: balance mode lockout.
    BalanceLockout(BalanceLockout),
    /// 16: operational mode.
    OperationalMode(ModeRequest),
    /// 50: reset the integrators in the mask.
    ResetIntegrators(ResetIntegrators),
}

impl ConfigCommand {
    /// Configuration command id of "none".
    pub const ID_NONE: u16 = 0;
    /// Id of max velocity scale.
    pub const ID_MAX_VELOCITY_SCALE: u16 = 10;
    /// Id of max acceleration scale.
    pub const ID_MAX_ACCELERATION_SCALE: u16 = 11;
    /// Id of max turn-rate scale.
    pub const ID_MAX_TURN_RATE_SCALE: u16 = 12;
    /// Id of gain schedule.
    pub const ID_GAIN_SCHEDULE: u16 = 13;
    /// Id of current limit scale.
    pub const ID_CURRENT_LIMIT_SCALE: u16 = 14;
    /// Id of balance lockout.
    pub const ID_BALANCE_LOCKOUT: u16 = 15;
    /// Id of operational mode.
    pub const ID_OPERATIONAL_MODE: u16 = 16;
    /// Id of reset integrators.
    pub const ID_RESET_INTEGRATORS: u16 = 50;

    /// The configuration command id (0x413 slot 2).
    pub const fn id(&self) -> u16 {
        match self {
            ConfigCommand::None => Self::ID_NONE,
            ConfigCommand::MaxVelocityScale(_) => Self::ID_MAX_VELOCITY_SCALE,
            ConfigCommand::MaxAccelerationScale(_) => Self::ID_MAX_ACCELERATION_SCALE,
            ConfigCommand::MaxTurnRateScale(_) => Self::ID_MAX_TURN_RATE_SCALE,
            ConfigCommand::GainSchedule(_) => Self::ID_GAIN_SCHEDULE,
            ConfigCommand::CurrentLimitScale(_) => Self::ID_CURRENT_LIMIT_SCALE,
            ConfigCommand::BalanceLockout(_) => Self::ID_BALANCE_LOCKOUT,
            ConfigCommand::OperationalMode(_) => Self::ID_OPERATIONAL_MODE,
            ConfigCommand::ResetIntegrators(_) => Self::ID_RESET_INTEGRATORS,
        }
    }

    /// The configuration value (0x413 slot 3, big-endian 16-bit).
    pub const fn value(&self) -> u16 {
        match self {
            ConfigCommand::None => 0,
            ConfigCommand::MaxVelocityScale(s)
            | ConfigCommand::MaxAccelerationScale(s)
            | ConfigCommand::MaxTurnRateScale(s) => s.get(),
            ConfigCommand::GainSchedule(g) => g.value(),
            ConfigCommand::CurrentLimitScale(s) => s.get(),
            ConfigCommand::BalanceLockout(BalanceLockout::Allowed) => 0,
            ConfigCommand::BalanceLockout(BalanceLockout::LockedOut) => 1,
            ConfigCommand::OperationalMode(m) => m.value(),
            ConfigCommand::ResetIntegrators(r) => r.bits(),
        }
    }

    /// Snake-case name: `none`, `max_velocity_scale`, …, `reset_integrators`.
    pub const fn name(&self) -> &'static str {
        match self {
            ConfigCommand::None => "none",
            ConfigCommand::MaxVelocityScale(_) => "max_velocity_scale",
            ConfigCommand::MaxAccelerationScale(_) => "max_acceleration_scale",
            ConfigCommand::MaxTurnRateScale(_) => "max_turn_rate_scale",
            ConfigCommand::GainSchedule(_) => "gain_schedule",
            ConfigCommand::CurrentLimitScale(_) => "current_limit_scale",
            ConfigCommand::BalanceLockout(_) => "balance_lockout",
            ConfigCommand::OperationalMode(_) => "operational_mode",
            ConfigCommand::ResetIntegrators(_) => "reset_integrators",
        }
    }

    /// Decodes slots 2 and 3 of a 0x413. For id 0 the value is ignored, as the CU does.
    pub fn from_parts(command: u16, value: u16) -> Result<Self, Error> {
        let out_of_range = |command: &'static str| Error::ConfigValueOutOfRange { command, value };
        let scale16 = |name| Scale16::new(value).ok_or(out_of_range(name));
        Ok(match command {
            Self::ID_NONE => ConfigCommand::None,
            Self::ID_MAX_VELOCITY_SCALE => {
                ConfigCommand::MaxVelocityScale(scale16("max_velocity_scale")?)
            }
            Self::ID_MAX_ACCELERATION_SCALE => {
                ConfigCommand::MaxAccelerationScale(scale16("max_acceleration_scale")?)
            }
            Self::ID_MAX_TURN_RATE_SCALE => {
                ConfigCommand::MaxTurnRateScale(scale16("max_turn_rate_scale")?)
            }
            Self::ID_GAIN_SCHEDULE => ConfigCommand::GainSchedule(
                GainSchedule::from_value(value).ok_or(out_of_range("gain_schedule"))?,
            ),
            Self::ID_CURRENT_LIMIT_SCALE => ConfigCommand::CurrentLimitScale(
                Scale256::new(value).ok_or(out_of_range("current_limit_scale"))?,
            ),
            Self::ID_BALANCE_LOCKOUT => ConfigCommand::BalanceLockout(match value {
                0 => BalanceLockout::Allowed,
                1 => BalanceLockout::LockedOut,
                _ => return Err(out_of_range("balance_lockout")),
            }),
            Self::ID_OPERATIONAL_MODE => ConfigCommand::OperationalMode(match value {
                1 => ModeRequest::Tractor,
                2 => ModeRequest::Balance,
                3 => ModeRequest::PowerDown,
                _ => return Err(out_of_range("operational_mode")),
            }),
            Self::ID_RESET_INTEGRATORS => ConfigCommand::ResetIntegrators(
                ResetIntegrators::from_bits(value).ok_or(out_of_range("reset_integrators"))?,
            ),
            _ => return Err(Error::UnknownConfigCommand { command }),
        })
    }
}

impl core::fmt::Display for ConfigCommand {
    /// The `name=value` syntax accepted by [`str::parse`], kebab-case: `reset-integrators=15`.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        for c in self.name().chars() {
            let mut buf = [0u8; 4];
            f.write_str(if c == '_' {
                "-"
            } else {
                c.encode_utf8(&mut buf)
            })?;
        }
        match self {
            ConfigCommand::None => Ok(()),
            ConfigCommand::GainSchedule(g) => write!(f, "={}", g.name()),
            ConfigCommand::BalanceLockout(BalanceLockout::Allowed) => f.write_str("=allowed"),
            ConfigCommand::BalanceLockout(BalanceLockout::LockedOut) => f.write_str("=locked-out"),
            ConfigCommand::OperationalMode(ModeRequest::Tractor) => f.write_str("=tractor"),
            ConfigCommand::OperationalMode(ModeRequest::Balance) => f.write_str("=balance"),
            ConfigCommand::OperationalMode(ModeRequest::PowerDown) => f.write_str("=power-down"),
            other => write!(f, "={}", other.value()),
        }
    }
}

/// Compares two names treating `-` and `_` alike, ASCII case-insensitively.
fn name_eq(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes().zip(b.bytes()).all(|(x, y)| {
            let norm = |c: u8| {
                if c == b'-' {
                    b'_'
                } else {
                    c.to_ascii_lowercase()
                }
            };
            norm(x) == norm(y)
        })
}

fn parse_u16(s: &str) -> Option<u16> {
    let s = s.trim();
    if let Some(hex) = s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        u16::from_str_radix(hex, 16).ok()
    } else {
        s.parse().ok()
    }
}

impl core::str::FromStr for ConfigCommand {
    type Err = Error;

    /// Parses `name[=value]`, names in kebab- or snake-case:
    /// `none`, `max-velocity-scale=0..16`, `max-acceleration-scale=0..16`,
    /// `max-turn-rate-scale=0..16`, `gain-schedule=light|tall|heavy`,
    /// `current-limit-scale=0..256`, `balance-lockout=allowed|locked-out|0|1`,
    /// `operational-mode=tractor|balance|power-down`,
    /// `reset-integrators=all|right-wheel+left-wheel+yaw+fore-aft|<mask>`.
    fn from_str(text: &str) -> Result<Self, Error> {
        let bad = |reason| Error::InvalidConfigSpec {
            reason,
            text: ShortText::new(text),
        };
        let (name, value) = match text.split_once('=') {
            Some((n, v)) => (n.trim(), Some(v.trim())),
            None => (text.trim(), None),
        };
        let need = || value.ok_or(bad("needs a value: name=value"));
        let number = |range_reason| need().and_then(|v| parse_u16(v).ok_or(bad(range_reason)));
        let from = |id: u16, v: u16| {
            ConfigCommand::from_parts(id, v).map_err(|_| bad("value out of range"))
        };
        if name_eq(name, "none") {
            return match value {
                None => Ok(ConfigCommand::None),
                Some(_) => Err(bad("none takes no value")),
            };
        }
        for (n, id) in [
            ("max_velocity_scale", Self::ID_MAX_VELOCITY_SCALE),
            ("max_acceleration_scale", Self::ID_MAX_ACCELERATION_SCALE),
            ("max_turn_rate_scale", Self::ID_MAX_TURN_RATE_SCALE),
        ] {
            if name_eq(name, n) {
                return from(id, number("value must be an integer 0..=16")?);
            }
        }
        if name_eq(name, "current_limit_scale") {
            return from(
                Self::ID_CURRENT_LIMIT_SCALE,
                number("value must be an integer 0..=256")?,
            );
        }
        if name_eq(name, "gain_schedule") {
            let v = need()?;
            for g in [GainSchedule::Light, GainSchedule::Tall, GainSchedule::Heavy] {
                if name_eq(v, g.name()) || parse_u16(v) == Some(g.value()) {
                    return Ok(ConfigCommand::GainSchedule(g));
                }
            }
            return Err(bad("gain schedule must be light, tall or heavy"));
        }
        if name_eq(name, "balance_lockout") {
            let v = need()?;
            return match v {
                _ if name_eq(v, "allowed") || v == "0" => {
                    Ok(ConfigCommand::BalanceLockout(BalanceLockout::Allowed))
                }
                _ if name_eq(v, "locked_out") || name_eq(v, "locked") || v == "1" => {
                    Ok(ConfigCommand::BalanceLockout(BalanceLockout::LockedOut))
                }
                _ => Err(bad("balance lockout must be allowed or locked-out")),
            };
        }
        if name_eq(name, "operational_mode") {
            let v = need()?;
            for (n, m) in [
                ("tractor", ModeRequest::Tractor),
                ("balance", ModeRequest::Balance),
                ("power_down", ModeRequest::PowerDown),
            ] {
                if name_eq(v, n) || parse_u16(v) == Some(m.value()) {
                    return Ok(ConfigCommand::OperationalMode(m));
                }
            }
            return Err(bad(
                "operational mode must be tractor, balance or power-down",
            ));
        }
        if name_eq(name, "reset_integrators") {
            let v = need()?;
            if let Some(mask) = parse_u16(v) {
                return from(Self::ID_RESET_INTEGRATORS, mask);
            }
            let mut mask = ResetIntegrators::empty();
            for part in v.split(['+', ',', '|']) {
                let part = part.trim();
                mask |= if name_eq(part, "all") {
                    ResetIntegrators::all()
                } else if name_eq(part, "right_wheel") || name_eq(part, "right") {
                    ResetIntegrators::RIGHT_WHEEL
                } else if name_eq(part, "left_wheel") || name_eq(part, "left") {
                    ResetIntegrators::LEFT_WHEEL
                } else if name_eq(part, "yaw") {
                    ResetIntegrators::YAW
                } else if name_eq(part, "fore_aft") {
                    ResetIntegrators::FORE_AFT
                } else {
                    return Err(bad(
                        "integrators are all, right-wheel, left-wheel, yaw, fore-aft (joined by +)",
                    ));
                };
            }
            return Ok(ConfigCommand::ResetIntegrators(mask));
        }
        Err(bad("unknown configuration command"))
    }
}

/// Frame 0x413 in raw counts: what goes on the wire every control cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CommandFrame {
    /// Slot 0: velocity command, counts (forward positive).
    pub velocity_counts: i16,
    /// Slot 1: turn command, counts, in the wire's sign convention.
    pub turn_counts: i16,
    /// Slots 2–3: configuration command.
    pub config: ConfigCommand,
}

impl RmpMessage for CommandFrame {
    const ID: u16 = id::COMMAND;
    const NAME: &'static str = "command";

    fn from_payload(p: &[u8; 8]) -> Result<Self, Error> {
        let slots = CommandSlots::from_payload(p);
        Ok(Self {
            velocity_counts: slots.velocity_counts,
            turn_counts: slots.turn_counts,
            config: slots.config()?,
        })
    }

    fn to_payload(&self) -> [u8; 8] {
        payload_from_slots([
            self.velocity_counts as u16,
            self.turn_counts as u16,
            self.config.id(),
            self.config.value(),
        ])
    }
}

/// Frame 0x413 slot by slot, the configuration command not yet validated.
///
/// [`CommandFrame`] refuses a frame whose configuration command the CU would reject (unknown
/// id, value out of range) and drops the value that rides beside id 0. A reader of logs needs
/// the motion fields of such a frame all the same, and the raw id and value to show what was
/// sent: this is that view. [`CommandSlots::config`] gives the typed command, or why not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct CommandSlots {
    /// Slot 0: velocity command, counts (forward positive).
    pub velocity_counts: i16,
    /// Slot 1: turn command, counts, in the wire's sign convention.
    pub turn_counts: i16,
    /// Slot 2: configuration command id, raw.
    pub config_id: u16,
    /// Slot 3: configuration command value, raw (also for id 0, whose value the CU ignores).
    pub config_value: u16,
}

impl CommandSlots {
    /// The four slots of a 0x413 payload; never fails.
    pub const fn from_payload(p: &[u8; 8]) -> Self {
        Self {
            velocity_counts: slot_i16(p, 0),
            turn_counts: slot_i16(p, 1),
            config_id: slot_u16(p, 2),
            config_value: slot_u16(p, 3),
        }
    }

    /// Decodes a frame, checking only its id (0x413) and DLC (8).
    pub fn decode(frame: &RawFrame) -> Result<Self, Error> {
        if frame.id() != id::COMMAND {
            return Err(Error::UnexpectedId {
                id: frame.id(),
                expected: id::COMMAND,
            });
        }
        if frame.dlc() != 8 {
            return Err(Error::WrongDlc {
                id: frame.id(),
                dlc: frame.dlc(),
            });
        }
        Ok(Self::from_payload(frame.payload()))
    }

    /// The configuration command, validated as the CU does ([`ConfigCommand::from_parts`]).
    pub fn config(&self) -> Result<ConfigCommand, Error> {
        ConfigCommand::from_parts(self.config_id, self.config_value)
    }

    /// Velocity command, m/s, forward positive.
    pub fn velocity_m_s(&self, platform: &Platform) -> f64 {
        platform.to_si(Quantity::VelocityCommand, self.velocity_counts.into())
    }

    /// Turn command, rad/s, counter-clockwise positive.
    pub fn turn_rad_s(&self, platform: &Platform) -> f64 {
        platform.to_si(Quantity::TurnCommand, self.turn_counts.into())
    }
}

/// Frame 0x412: the CU cuts motor power at once (a balancing robot falls).
///
/// The CU ignores the payload, so decoding accepts any DLC 0..=15 (a `412#` typed by hand is a
/// real shutdown and must be recognised as one); encoding sends 8 zero bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Shutdown;

impl RmpMessage for Shutdown {
    const ID: u16 = id::SHUTDOWN;
    const NAME: &'static str = "shutdown";

    fn from_payload(_: &[u8; 8]) -> Result<Self, Error> {
        Ok(Shutdown)
    }

    fn to_payload(&self) -> [u8; 8] {
        [0; 8]
    }
}

/// A motion command in SI units, plus the configuration command that rides along with it.
///
/// `velocity_m_s` is forward positive; `turn_rad_s` is counter-clockwise (left) positive, seen
/// from above. Encoding rounds to the nearest count (ties away from zero), saturates to the
/// platform's count limits and replaces NaN/±inf by 0, reporting each case in
/// [`EncodedCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Command {
    /// Forward velocity command, m/s.
    pub velocity_m_s: f64,
    /// Turn-rate command, rad/s, counter-clockwise positive.
    pub turn_rad_s: f64,
    /// Configuration command sent in the same frame.
    pub config: ConfigCommand,
}

impl Command {
    /// Zero velocity, zero turn, no configuration change.
    pub const STOP: Self = Self {
        velocity_m_s: 0.0,
        turn_rad_s: 0.0,
        config: ConfigCommand::None,
    };

    /// A motion command without configuration change.
    pub const fn new(velocity_m_s: f64, turn_rad_s: f64) -> Self {
        Self {
            velocity_m_s,
            turn_rad_s,
            config: ConfigCommand::None,
        }
    }

    /// The same command with a configuration command attached.
    pub const fn with_config(self, config: ConfigCommand) -> Self {
        Self { config, ..self }
    }

    /// Quantises the command for `platform`.
    #[inline]
    pub fn encode(&self, platform: &Platform) -> EncodedCommand {
        let v = platform.velocity_command_counts(self.velocity_m_s);
        let w = platform.turn_command_counts(self.turn_rad_s);
        EncodedCommand {
            frame: CommandFrame {
                velocity_counts: v.counts,
                turn_counts: w.counts,
                config: self.config,
            },
            velocity: v.conversion,
            turn: w.conversion,
        }
    }

    /// The SI command a 0x413 carries (what the CU's firmware sees).
    pub fn from_frame(frame: &CommandFrame, platform: &Platform) -> Self {
        Self {
            velocity_m_s: platform.to_si(Quantity::VelocityCommand, frame.velocity_counts.into()),
            turn_rad_s: platform.to_si(Quantity::TurnCommand, frame.turn_counts.into()),
            config: frame.config,
        }
    }
}

/// A quantised [`Command`] and what quantisation did to each axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct EncodedCommand {
    /// The frame to send.
    pub frame: CommandFrame,
    /// What happened to the velocity.
    pub velocity: Conversion,
    /// What happened to the turn rate.
    pub turn: Conversion,
}

impl EncodedCommand {
    /// True when neither axis was saturated or replaced.
    pub fn is_in_range(&self) -> bool {
        self.velocity == Conversion::InRange && self.turn == Conversion::InRange
    }

    /// The 0x413 frame.
    #[inline]
    pub fn to_raw(&self) -> RawFrame {
        self.frame.to_raw()
    }
}
