//! Fault injection: a typed plan of faults and the small text grammar behind `rmp run --fault`.
//!
//! # Grammar
//!
//! ```text
//! plan     := fault ( (',' | ';') fault )*        (whitespace around items is ignored)
//! fault    := kind [ ':' target ] '@' start [ '+' duration ] [ '=' value ]
//! start    := seconds of simulated time (decimal, >= 0)
//! duration := seconds (decimal, >= 0)
//! value    := decimal number in the SI unit named below, within its physical range
//! ```
//!
//! An empty plan (nothing, or only blanks) is an error, like an empty item: a `--fault ""` that
//! does nothing must not pass for a fault campaign.
//!
//! | fault | target | duration | value | effect |
//! |---|---|---|---|---|
//! | `drop-status` | — | required | — | no status frame (0x400–0x407, 0x680) leaves the robot in `[start, start+duration)` |
//! | `freeze:SENSOR` | sensor | optional (forever) | — | the reported field keeps the value it had at `start` |
//! | `bias:SENSOR` | continuous sensor | optional (forever) | required, SI unit of the sensor, \|value\| ≤ [`Sensor::bias_limit`] | the sensor reads `value` too high; the firmware sees it too |
//! | `corrupt:dlc` | — | optional (one status set) | optional DLC `0..=15`, default 4 | status frames go out with a wrong DLC |
//! | `corrupt:payload` | — | optional (one status set) | — | status payloads replaced by seeded random bytes |
//! | `corrupt:unknown-id` | — | optional (one status set) | optional id `0..=0x7FF`, default `0x4F0` | an extra frame with that id follows each status set |
//! | `bus-off` | — | optional (instant) | — | a bus-off error item; during `duration` no frame moves either way, then a restarted item |
//! | `impulse` | — | — | required, N·s, + forward, \|value\| ≤ [`MAX_IMPULSE_N_S`] | a horizontal push at the body's centre of mass |
//! | `watchdog-stop` | — | optional (forever) | — | the firmware's command watchdog clock stops: the last command never expires |
//! | `estop` | — | — | — | the e-stop switch opens: motors off, latched |
//! | `hand:tilt` | — | required | required, rad, + forward, \|value\| ≤ [`MAX_HAND_TILT_RAD`] | an operator tilts the body by `value` and back (pitch `α₀ + value·sin²(πs)`, s the fraction of the duration) |
//! | `hand:roll` | — | required | required, m, + forward, \|value\| ≤ [`MAX_HAND_ROLL_M`] | an operator rolls the robot straight by `value` (`x₀ + value·(1 − cos πs)/2`) |
//! | `hand:turn` | — | required | required, rad, + left (counter-clockwise), \|value\| ≤ 2π | an operator turns the robot in place by `value` |
//!
//! Sensors: `pitch`, `pitch-rate`, `roll`, `roll-rate`, `yaw-rate`, `left-wheel-velocity`,
//! `right-wheel-velocity` (continuous, may be biased), and `left-wheel-position`,
//! `right-wheel-position`, `fore-aft-position`, `yaw-position`, `left-torque`, `right-torque`
//! (may only be frozen). Angles in rad, rates in rad/s, velocities in m/s.
//!
//! Examples: `drop-status@5.0+0.2`, `impulse@3.0=20`, `freeze:pitch@2+1.5`,
//! `bias:roll@1.0=1.2`, `corrupt:dlc@4.0+0.05=6`, `bus-off@7+0.3`, `watchdog-stop@2`,
//! `hand:tilt@2+1.5=0.15`, `hand:roll@5+2=0.5`, `hand:turn@9+2=1.57`.
//!
//! The `hand:` kinds are the operator's hands of `rmp bringup`: during the interval the plant's
//! pitch, forward position and heading follow the profile exactly (every other coordinate held,
//! velocities the profile's), whatever the motors do, and at its end the robot is left at rest
//! at the profile's end point. The firmware keeps running on what it measures, as a real CU
//! would; with the motors on in tractor mode its wheel servos would fight the hands, so bring-up
//! is done with the motors off.
//!
//! Every [`Fault`] prints back in this grammar (`Display`), and parsing what it prints gives the
//! same fault.

use core::fmt;
use core::str::FromStr;

/// Nanoseconds per second, the simulator's time unit.
pub(crate) const NS_PER_S: u64 = 1_000_000_000;

/// A status field that a fault can freeze or bias.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Sensor {
    /// Pitch angle (0x401 slot 0), rad.
    Pitch,
    /// Pitch rate (0x401 slot 1), rad/s.
    PitchRate,
    /// Roll angle (0x401 slot 2), rad.
    Roll,
    /// Roll rate (0x401 slot 3), rad/s.
    RollRate,
    /// Yaw rate (0x402 slot 2), rad/s.
    YawRate,
    /// Left wheel velocity (0x402 slot 0), m/s.
    LeftWheelVelocity,
    /// Right wheel velocity (0x402 slot 1), m/s.
    RightWheelVelocity,
    /// Left wheel integrated displacement (0x403), m.
    LeftWheelPosition,
    /// Right wheel integrated displacement (0x403), m.
    RightWheelPosition,
    /// Fore/aft integrated displacement (0x404), m.
    ForeAftPosition,
    /// Yaw integrated displacement (0x404), rad.
    YawPosition,
    /// Left motor torque (0x405 slot 0), N·m.
    LeftTorque,
    /// Right motor torque (0x405 slot 1), N·m.
    RightTorque,
}

impl Sensor {
    /// Every sensor, in frame order.
    pub const ALL: [Sensor; 13] = [
        Sensor::Pitch,
        Sensor::PitchRate,
        Sensor::Roll,
        Sensor::RollRate,
        Sensor::YawRate,
        Sensor::LeftWheelVelocity,
        Sensor::RightWheelVelocity,
        Sensor::LeftWheelPosition,
        Sensor::RightWheelPosition,
        Sensor::ForeAftPosition,
        Sensor::YawPosition,
        Sensor::LeftTorque,
        Sensor::RightTorque,
    ];

    /// The kebab-case name used in fault specs.
    pub const fn name(self) -> &'static str {
        match self {
            Sensor::Pitch => "pitch",
            Sensor::PitchRate => "pitch-rate",
            Sensor::Roll => "roll",
            Sensor::RollRate => "roll-rate",
            Sensor::YawRate => "yaw-rate",
            Sensor::LeftWheelVelocity => "left-wheel-velocity",
            Sensor::RightWheelVelocity => "right-wheel-velocity",
            Sensor::LeftWheelPosition => "left-wheel-position",
            Sensor::RightWheelPosition => "right-wheel-position",
            Sensor::ForeAftPosition => "fore-aft-position",
            Sensor::YawPosition => "yaw-position",
            Sensor::LeftTorque => "left-torque",
            Sensor::RightTorque => "right-torque",
        }
    }

    /// Whether the sensor is a continuous measurement that can carry a bias (IMU, wheel speed).
    pub const fn is_continuous(self) -> bool {
        matches!(
            self,
            Sensor::Pitch
                | Sensor::PitchRate
                | Sensor::Roll
                | Sensor::RollRate
                | Sensor::YawRate
                | Sensor::LeftWheelVelocity
                | Sensor::RightWheelVelocity
        )
    }

    /// The SI unit of the sensor's reading.
    pub const fn unit(self) -> &'static str {
        match self {
            Sensor::Pitch | Sensor::Roll | Sensor::YawPosition => "rad",
            Sensor::PitchRate | Sensor::RollRate | Sensor::YawRate => "rad/s",
            Sensor::LeftWheelVelocity | Sensor::RightWheelVelocity => "m/s",
            Sensor::LeftWheelPosition | Sensor::RightWheelPosition | Sensor::ForeAftPosition => "m",
            Sensor::LeftTorque | Sensor::RightTorque => "N·m",
        }
    }

    /// Largest bias magnitude, SI unit of the sensor: a quarter turn for angles, 50 rad/s for
    /// rates, 10 m/s for wheel speeds — past these a reading is not biased but meaningless
    /// (the RMP-100's wire carries ±73 rad and ±81 m/s, so a larger bias would only saturate).
    pub const fn bias_limit(self) -> f64 {
        match self {
            Sensor::Pitch | Sensor::Roll => core::f64::consts::FRAC_PI_2,
            Sensor::PitchRate | Sensor::RollRate | Sensor::YawRate => 50.0,
            _ => 10.0,
        }
    }

    pub(crate) const fn index(self) -> usize {
        self as usize
    }
}

impl fmt::Display for Sensor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Sensor {
    type Err = UnknownSensor;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Sensor::ALL
            .iter()
            .copied()
            .find(|x| x.name() == s)
            .ok_or_else(|| UnknownSensor(s.to_owned()))
    }
}

/// A sensor name that is not one of [`Sensor::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown sensor `{0}` (expected one of: pitch, pitch-rate, roll, roll-rate, yaw-rate, left-wheel-velocity, right-wheel-velocity, left-wheel-position, right-wheel-position, fore-aft-position, yaw-position, left-torque, right-torque)"
)]
pub struct UnknownSensor(pub String);

/// How `corrupt` damages status frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Corruption {
    /// Status frames go out with this DLC (0..=15) instead of 8; the payload is unchanged.
    Dlc(u8),
    /// Status payloads are replaced by seeded random bytes (DLC stays 8).
    Payload,
    /// An extra frame with this unknown 11-bit id follows each status set.
    UnknownId(u16),
}

/// Largest impulse magnitude, N·s. 300 N·s changes a 57 kg RMP-100's speed by 5 m/s — more
/// than a hard shove or a collision at walking speed; beyond it the simulator would only fling
/// the body around (10¹⁰ N·s gave 73 rad of pitch) or overflow.
pub const MAX_IMPULSE_N_S: f64 = 300.0;

/// Largest `hand:tilt`, rad (≈ 29°: short of the firmware's 45° pitch trip).
pub const MAX_HAND_TILT_RAD: f64 = 0.5;
/// Largest `hand:roll`, m.
pub const MAX_HAND_ROLL_M: f64 = 10.0;

/// Which motion an operator's hands give the robot (the `hand:` faults).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HandMotionKind {
    /// The body tilted by the amount (rad, + forward) and back.
    Tilt,
    /// The robot rolled straight by the amount (m, + forward).
    Roll,
    /// The robot turned in place by the amount (rad, + left, counter-clockwise).
    Turn,
}

impl HandMotionKind {
    /// The name after `hand:`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Tilt => "tilt",
            Self::Roll => "roll",
            Self::Turn => "turn",
        }
    }
}

/// Default DLC of `corrupt:dlc` when no value is given.
pub const DEFAULT_CORRUPT_DLC: u8 = 4;
/// Default id of `corrupt:unknown-id` when no value is given (not used by the RMP protocol).
pub const DEFAULT_UNKNOWN_ID: u16 = 0x4F0;

/// What a fault does. Values are in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// No status frames for the interval.
    DropStatus,
    /// The reported value of a sensor stays at its value at the start.
    Freeze(Sensor),
    /// The sensor reads `offset` too high (SI unit of the sensor); the firmware sees it too.
    Bias {
        /// Which sensor.
        sensor: Sensor,
        /// Offset added to the reading, SI unit of the sensor.
        offset: f64,
    },
    /// Status frames are corrupted.
    Corrupt(Corruption),
    /// A bus-off error item; during the interval no frame moves in either direction.
    BusOff,
    /// A horizontal impulse at the body's centre of mass, N·s, positive forward.
    Impulse {
        /// Impulse, N·s.
        impulse_n_s: f64,
    },
    /// The firmware's command watchdog clock stops during the interval.
    WatchdogStop,
    /// The e-stop switch opens: motors off, latched.
    EStop,
    /// An operator moves the robot by hand over the interval (see the module docs).
    Hand {
        /// Tilt, roll or turn.
        motion: HandMotionKind,
        /// rad (tilt, turn) or m (roll).
        amount: f64,
    },
}

/// One scheduled fault: what, when (ns of simulated time) and for how long.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    /// What the fault does.
    pub kind: FaultKind,
    /// Start, ns of simulated time.
    pub start_ns: u64,
    /// Duration in ns; `None` = the kind's default (see the module table).
    pub duration_ns: Option<u64>,
}

impl Fault {
    /// End of the fault's interval (exclusive) in ns, `None` = open-ended (or instantaneous kinds).
    pub fn end_ns(&self) -> Option<u64> {
        self.duration_ns.map(|d| self.start_ns.saturating_add(d))
    }

    /// Whether the fault is in effect at `t_ns` for interval kinds with `forever` as the
    /// default when no duration was given.
    pub(crate) fn active_at(&self, t_ns: u64) -> bool {
        t_ns >= self.start_ns && self.end_ns().is_none_or(|e| t_ns < e)
    }
}

/// Why a fault spec did not parse: which item (0-based), its text, and what was wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("fault spec item {index} `{text}`: {kind}")]
pub struct FaultSpecError {
    /// 0-based index of the item in the comma/semicolon separated plan.
    pub index: usize,
    /// The item's text.
    pub text: String,
    /// What was wrong.
    pub kind: FaultSpecErrorKind,
}

/// What was wrong with one fault spec item.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultSpecErrorKind {
    /// Nothing between two separators.
    #[error("empty item")]
    Empty,
    /// The kind is not one of the grammar's kinds.
    #[error(
        "unknown fault kind `{0}` (expected drop-status, freeze, bias, corrupt, bus-off, impulse, watchdog-stop, estop or hand)"
    )]
    UnknownKind(String),
    /// No `@start`.
    #[error("missing `@start` time")]
    MissingStart,
    /// A number did not parse or is out of its range.
    #[error("bad {field} `{text}`: {reason}")]
    BadNumber {
        /// `start`, `duration` or `value`.
        field: &'static str,
        /// The text that failed.
        text: String,
        /// Why.
        reason: &'static str,
    },
    /// A value beyond its physical range.
    #[error("{what} {value} is beyond its physical range of ±{limit} {unit}")]
    OutOfRange {
        /// What the value is (`impulse`, `bias of pitch`).
        what: String,
        /// The value given.
        value: f64,
        /// The largest magnitude.
        limit: f64,
        /// Its unit.
        unit: &'static str,
    },
    /// The kind needs a `:target`.
    #[error("`{0}` needs a `:target`")]
    MissingTarget(&'static str),
    /// The kind takes no `:target`.
    #[error("`{0}` takes no `:target`")]
    UnexpectedTarget(&'static str),
    /// Unknown sensor name.
    #[error(transparent)]
    UnknownSensor(#[from] UnknownSensor),
    /// A sensor that cannot be biased (an integrated position or a torque).
    #[error(
        "sensor `{0}` cannot be biased (only pitch, pitch-rate, roll, roll-rate, yaw-rate, left/right-wheel-velocity)"
    )]
    NotBiasable(Sensor),
    /// Unknown hand motion.
    #[error("unknown hand motion `{0}` (expected tilt, roll or turn)")]
    UnknownHandMotion(String),
    /// Unknown corruption mode.
    #[error("unknown corruption `{0}` (expected dlc, payload or unknown-id)")]
    UnknownCorruption(String),
    /// The kind needs a `+duration`.
    #[error("`{0}` needs a `+duration`")]
    MissingDuration(&'static str),
    /// The kind takes no `+duration`.
    #[error("`{0}` takes no `+duration`")]
    UnexpectedDuration(&'static str),
    /// The kind needs an `=value`.
    #[error("`{0}` needs an `=value`")]
    MissingValue(&'static str),
    /// The kind takes no `=value`.
    #[error("`{0}` takes no `=value`")]
    UnexpectedValue(&'static str),
}

fn parse_seconds(field: &'static str, text: &str) -> Result<u64, FaultSpecErrorKind> {
    let bad = |reason| FaultSpecErrorKind::BadNumber {
        field,
        text: text.to_owned(),
        reason,
    };
    let v: f64 = text.trim().parse().map_err(|_| bad("not a number"))?;
    if !v.is_finite() {
        return Err(bad("not finite"));
    }
    if v < 0.0 {
        return Err(bad("negative"));
    }
    let ns = (v * NS_PER_S as f64).round();
    if ns > 1.0e18 {
        return Err(bad("too large (at most 1e9 s)"));
    }
    Ok(ns as u64)
}

fn parse_value(text: &str) -> Result<f64, FaultSpecErrorKind> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| FaultSpecErrorKind::BadNumber {
            field: "value",
            text: text.to_owned(),
            reason: "not a number",
        })?;
    if !v.is_finite() {
        return Err(FaultSpecErrorKind::BadNumber {
            field: "value",
            text: text.to_owned(),
            reason: "not finite",
        });
    }
    Ok(v)
}

/// `value` must be within ±`limit`.
fn within(
    what: String,
    value: f64,
    limit: f64,
    unit: &'static str,
) -> Result<(), FaultSpecErrorKind> {
    if value.abs() <= limit {
        Ok(())
    } else {
        Err(FaultSpecErrorKind::OutOfRange {
            what,
            value,
            limit,
            unit,
        })
    }
}

fn parse_int_value(text: &str, max: u32) -> Result<u32, FaultSpecErrorKind> {
    let t = text.trim();
    let bad = |reason| FaultSpecErrorKind::BadNumber {
        field: "value",
        text: text.to_owned(),
        reason,
    };
    let v = if let Some(hex) = t.strip_prefix("0x").or_else(|| t.strip_prefix("0X")) {
        u32::from_str_radix(hex, 16).map_err(|_| bad("not an integer"))?
    } else {
        t.parse::<u32>().map_err(|_| bad("not an integer"))?
    };
    if v > max {
        return Err(bad("out of range"));
    }
    Ok(v)
}

impl FromStr for Fault {
    type Err = FaultSpecErrorKind;

    /// Parses one item of the grammar (no separators); see the module docs.
    fn from_str(item: &str) -> Result<Self, Self::Err> {
        let item = item.trim();
        if item.is_empty() {
            return Err(FaultSpecErrorKind::Empty);
        }
        let (head, rest) = item
            .split_once('@')
            .ok_or(FaultSpecErrorKind::MissingStart)?;
        let (timing, value) = match rest.split_once('=') {
            Some((t, v)) => (t, Some(v)),
            None => (rest, None),
        };
        let (start, duration) = match timing.split_once('+') {
            Some((s, d)) => (s, Some(d)),
            None => (timing, None),
        };
        if start.trim().is_empty() {
            return Err(FaultSpecErrorKind::MissingStart);
        }
        let start_ns = parse_seconds("start", start)?;
        let duration_ns = duration.map(|d| parse_seconds("duration", d)).transpose()?;
        let (kind_name, target) = match head.split_once(':') {
            Some((k, t)) => (k.trim(), Some(t.trim())),
            None => (head.trim(), None),
        };

        // Per-kind rules on target, duration and value.
        let name: &'static str = match kind_name {
            "drop-status" => "drop-status",
            "freeze" => "freeze",
            "bias" => "bias",
            "corrupt" => "corrupt",
            "bus-off" => "bus-off",
            "impulse" => "impulse",
            "watchdog-stop" => "watchdog-stop",
            "estop" => "estop",
            "hand" => "hand",
            other => return Err(FaultSpecErrorKind::UnknownKind(other.to_owned())),
        };
        let needs_target = matches!(name, "freeze" | "bias" | "corrupt" | "hand");
        match (needs_target, target) {
            (true, None) => return Err(FaultSpecErrorKind::MissingTarget(name)),
            (false, Some(_)) => return Err(FaultSpecErrorKind::UnexpectedTarget(name)),
            _ => {}
        }
        if matches!(name, "drop-status" | "hand") && duration_ns.is_none() {
            return Err(FaultSpecErrorKind::MissingDuration(name));
        }
        if matches!(name, "impulse" | "estop") && duration_ns.is_some() {
            return Err(FaultSpecErrorKind::UnexpectedDuration(name));
        }
        let takes_value = matches!(name, "bias" | "impulse" | "corrupt" | "hand");
        if !takes_value && value.is_some() {
            return Err(FaultSpecErrorKind::UnexpectedValue(name));
        }
        if matches!(name, "bias" | "impulse" | "hand") && value.is_none() {
            return Err(FaultSpecErrorKind::MissingValue(name));
        }

        let kind = match name {
            "drop-status" => FaultKind::DropStatus,
            "freeze" => FaultKind::Freeze(target.unwrap_or_default().parse()?),
            "bias" => {
                let sensor: Sensor = target.unwrap_or_default().parse()?;
                if !sensor.is_continuous() {
                    return Err(FaultSpecErrorKind::NotBiasable(sensor));
                }
                let offset = parse_value(value.unwrap_or_default())?;
                within(
                    format!("bias of {sensor}"),
                    offset,
                    sensor.bias_limit(),
                    sensor.unit(),
                )?;
                FaultKind::Bias { sensor, offset }
            }
            "corrupt" => FaultKind::Corrupt(match target.unwrap_or_default() {
                "dlc" => Corruption::Dlc(match value {
                    Some(v) => parse_int_value(v, 15)? as u8,
                    None => DEFAULT_CORRUPT_DLC,
                }),
                "payload" => {
                    if value.is_some() {
                        return Err(FaultSpecErrorKind::UnexpectedValue("corrupt:payload"));
                    }
                    Corruption::Payload
                }
                "unknown-id" => Corruption::UnknownId(match value {
                    Some(v) => parse_int_value(v, 0x7FF)? as u16,
                    None => DEFAULT_UNKNOWN_ID,
                }),
                other => return Err(FaultSpecErrorKind::UnknownCorruption(other.to_owned())),
            }),
            "bus-off" => FaultKind::BusOff,
            "impulse" => {
                let impulse_n_s = parse_value(value.unwrap_or_default())?;
                within("impulse".into(), impulse_n_s, MAX_IMPULSE_N_S, "N·s")?;
                FaultKind::Impulse { impulse_n_s }
            }
            "watchdog-stop" => FaultKind::WatchdogStop,
            "hand" => {
                let (motion, limit, unit) = match target.unwrap_or_default() {
                    "tilt" => (HandMotionKind::Tilt, MAX_HAND_TILT_RAD, "rad"),
                    "roll" => (HandMotionKind::Roll, MAX_HAND_ROLL_M, "m"),
                    "turn" => (HandMotionKind::Turn, core::f64::consts::TAU, "rad"),
                    other => return Err(FaultSpecErrorKind::UnknownHandMotion(other.to_owned())),
                };
                let amount = parse_value(value.unwrap_or_default())?;
                within(format!("hand:{}", motion.name()), amount, limit, unit)?;
                FaultKind::Hand { motion, amount }
            }
            _ => FaultKind::EStop,
        };
        Ok(Fault {
            kind,
            start_ns,
            duration_ns,
        })
    }
}

/// Writes ns as decimal seconds, exactly, without trailing zeros (`5.2`, `3`, `0.000001`).
fn write_seconds(f: &mut fmt::Formatter<'_>, ns: u64) -> fmt::Result {
    let s = ns / NS_PER_S;
    let frac = ns % NS_PER_S;
    if frac == 0 {
        return write!(f, "{s}");
    }
    let mut digits = format!("{frac:09}");
    while digits.ends_with('0') {
        digits.pop();
    }
    write!(f, "{s}.{digits}")
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.kind {
            FaultKind::DropStatus => f.write_str("drop-status")?,
            FaultKind::Freeze(s) => write!(f, "freeze:{s}")?,
            FaultKind::Bias { sensor, .. } => write!(f, "bias:{sensor}")?,
            FaultKind::Corrupt(Corruption::Dlc(_)) => f.write_str("corrupt:dlc")?,
            FaultKind::Corrupt(Corruption::Payload) => f.write_str("corrupt:payload")?,
            FaultKind::Corrupt(Corruption::UnknownId(_)) => f.write_str("corrupt:unknown-id")?,
            FaultKind::BusOff => f.write_str("bus-off")?,
            FaultKind::Impulse { .. } => f.write_str("impulse")?,
            FaultKind::WatchdogStop => f.write_str("watchdog-stop")?,
            FaultKind::EStop => f.write_str("estop")?,
            FaultKind::Hand { motion, .. } => write!(f, "hand:{}", motion.name())?,
        }
        f.write_str("@")?;
        write_seconds(f, self.start_ns)?;
        if let Some(d) = self.duration_ns {
            f.write_str("+")?;
            write_seconds(f, d)?;
        }
        match self.kind {
            FaultKind::Bias { offset, .. } => write!(f, "={offset}"),
            FaultKind::Impulse { impulse_n_s } => write!(f, "={impulse_n_s}"),
            FaultKind::Hand { amount, .. } => write!(f, "={amount}"),
            FaultKind::Corrupt(Corruption::Dlc(d)) => write!(f, "={d}"),
            FaultKind::Corrupt(Corruption::UnknownId(id)) => write!(f, "={id:#05x}"),
            _ => Ok(()),
        }
    }
}

/// An ordered list of faults (the whole `--fault` argument, or the `faults` list of the TOML
/// config, each entry of which may itself hold several items).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultPlan {
    /// The faults, in the order given.
    pub faults: Vec<Fault>,
}

impl FaultPlan {
    /// An empty plan.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends a fault.
    pub fn push(&mut self, fault: Fault) {
        self.faults.push(fault);
    }

    /// Appends every fault of `other`.
    pub fn extend(&mut self, other: FaultPlan) {
        self.faults.extend(other.faults);
    }

    /// Whether the plan holds no fault.
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }
}

impl FromStr for FaultPlan {
    type Err = FaultSpecError;

    /// Parses `fault (',' | ';') fault ...`; an empty or all-blank string is an error
    /// ([`FaultSpecErrorKind::Empty`] at item 0), as is an empty item.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut plan = FaultPlan::new();
        for (index, item) in s.split([',', ';']).enumerate() {
            let fault = item.parse::<Fault>().map_err(|kind| FaultSpecError {
                index,
                text: item.trim().to_owned(),
                kind,
            })?;
            plan.push(fault);
        }
        Ok(plan)
    }
}

impl fmt::Display for FaultPlan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, fault) in self.faults.iter().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            write!(f, "{fault}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> Fault {
        s.parse().expect(s)
    }

    #[test]
    fn hand_motions_parse_and_print_back() {
        for text in [
            "hand:tilt@2+1.5=0.15",
            "hand:roll@5+2=-0.5",
            "hand:turn@9.25+2=1.57",
        ] {
            let f = p(text);
            assert!(matches!(f.kind, FaultKind::Hand { .. }), "{text}");
            assert_eq!(f.to_string(), text);
        }
        assert_eq!(
            p("hand:roll@5+2=0.5").kind,
            FaultKind::Hand {
                motion: HandMotionKind::Roll,
                amount: 0.5
            }
        );
        for (bad, want) in [
            ("hand:tilt@2=0.1", "needs a `+duration`"),
            ("hand:tilt@2+1", "needs an `=value`"),
            ("hand@2+1=0.1", "needs a `:target`"),
            ("hand:jump@2+1=0.1", "unknown hand motion `jump`"),
            ("hand:tilt@2+1=0.6", "beyond its physical range of ±0.5 rad"),
            ("hand:turn@2+1=7", "beyond its physical range"),
        ] {
            let e = bad.parse::<Fault>().expect_err(bad).to_string();
            assert!(e.contains(want), "{bad}: {e}");
        }
    }

    #[test]
    fn examples_parse() {
        assert_eq!(
            p("drop-status@5.0+0.2"),
            Fault {
                kind: FaultKind::DropStatus,
                start_ns: 5_000_000_000,
                duration_ns: Some(200_000_000)
            }
        );
        assert_eq!(
            p("impulse@3.0=20").kind,
            FaultKind::Impulse { impulse_n_s: 20.0 }
        );
        assert_eq!(
            p("freeze:pitch@2+1.5").kind,
            FaultKind::Freeze(Sensor::Pitch)
        );
        assert_eq!(
            p(" bias:roll@1.0=1.2 ").kind,
            FaultKind::Bias {
                sensor: Sensor::Roll,
                offset: 1.2
            }
        );
        assert_eq!(
            p("corrupt:dlc@4").kind,
            FaultKind::Corrupt(Corruption::Dlc(4))
        );
        assert_eq!(
            p("corrupt:unknown-id@4=0x123").kind,
            FaultKind::Corrupt(Corruption::UnknownId(0x123))
        );
        assert_eq!(p("bus-off@7+0.3").duration_ns, Some(300_000_000));
        assert_eq!(p("watchdog-stop@2").duration_ns, None);
        assert_eq!(p("estop@0.01").start_ns, 10_000_000);
    }

    #[test]
    fn plan_splits_and_reports_item_index() {
        let plan: FaultPlan = "drop-status@5+0.2; impulse@3=-20 ,estop@9".parse().unwrap();
        assert_eq!(plan.faults.len(), 3);
        let err = "estop@1,impulse@2".parse::<FaultPlan>().unwrap_err();
        assert_eq!(err.index, 1);
        assert_eq!(err.kind, FaultSpecErrorKind::MissingValue("impulse"));
        assert!(err.to_string().contains("item 1 `impulse@2`"), "{err}");
        for blank in ["", "  ", "estop@1,"] {
            let err = blank.parse::<FaultPlan>().unwrap_err();
            assert_eq!(err.kind, FaultSpecErrorKind::Empty, "{blank:?}");
        }
    }

    #[test]
    fn typed_errors() {
        use FaultSpecErrorKind as K;
        let e = |s: &str| s.parse::<Fault>().unwrap_err();
        assert_eq!(e(""), K::Empty);
        assert_eq!(e("explode@1"), K::UnknownKind("explode".into()));
        assert_eq!(e("estop"), K::MissingStart);
        assert_eq!(e("estop@"), K::MissingStart);
        assert!(matches!(
            e("estop@-1"),
            K::BadNumber {
                field: "start",
                reason: "negative",
                ..
            }
        ));
        assert!(matches!(
            e("estop@abc"),
            K::BadNumber { field: "start", .. }
        ));
        assert!(matches!(
            e("estop@inf"),
            K::BadNumber {
                reason: "not finite",
                ..
            }
        ));
        assert!(matches!(
            e("drop-status@1+x"),
            K::BadNumber {
                field: "duration",
                ..
            }
        ));
        assert_eq!(e("drop-status@1"), K::MissingDuration("drop-status"));
        assert_eq!(e("freeze@1"), K::MissingTarget("freeze"));
        assert_eq!(e("estop:pitch@1"), K::UnexpectedTarget("estop"));
        assert!(matches!(e("freeze:nose@1"), K::UnknownSensor(_)));
        assert_eq!(
            e("bias:left-torque@1=2"),
            K::NotBiasable(Sensor::LeftTorque)
        );
        assert_eq!(e("bias:pitch@1"), K::MissingValue("bias"));
        assert_eq!(e("impulse@1+2=3"), K::UnexpectedDuration("impulse"));
        assert_eq!(e("estop@1=3"), K::UnexpectedValue("estop"));
        assert_eq!(e("corrupt:bits@1"), K::UnknownCorruption("bits".into()));
        assert!(matches!(
            e("corrupt:dlc@1=16"),
            K::BadNumber {
                reason: "out of range",
                ..
            }
        ));
        assert!(matches!(
            e("corrupt:unknown-id@1=0x800"),
            K::BadNumber { .. }
        ));
        assert!(matches!(
            e("impulse@1=nan"),
            K::BadNumber {
                reason: "not finite",
                ..
            }
        ));
    }

    #[test]
    fn values_beyond_their_physical_range_are_refused() {
        use FaultSpecErrorKind as K;
        let e = |s: &str| s.parse::<Fault>().unwrap_err();
        for s in ["impulse@1=1e10", "impulse@1=1e300", "impulse@1=-300.5"] {
            assert!(
                matches!(
                    e(s),
                    K::OutOfRange {
                        limit: MAX_IMPULSE_N_S,
                        ..
                    }
                ),
                "{s}"
            );
        }
        assert!(e("impulse@1=1e10").to_string().contains("±300 N·s"));
        assert!(
            p("impulse@1=-300").kind
                == FaultKind::Impulse {
                    impulse_n_s: -300.0
                }
        );
        assert!(matches!(e("bias:pitch@1=2"), K::OutOfRange { .. }));
        assert!(matches!(e("bias:yaw-rate@1=-51"), K::OutOfRange { .. }));
        assert!(matches!(
            e("bias:left-wheel-velocity@1=10.5"),
            K::OutOfRange { .. }
        ));
        assert!(p("bias:left-wheel-velocity@1=10").kind != FaultKind::EStop);
    }

    #[test]
    fn display_round_trips() {
        for s in [
            "drop-status@5.2+0.2",
            "impulse@3=20.5",
            "freeze:yaw-position@0.000001",
            "bias:pitch-rate@1+2=-0.01",
            "corrupt:dlc@4+0.05=6",
            "corrupt:payload@4",
            "corrupt:unknown-id@4=0x4f0",
            "bus-off@7+0.3",
            "watchdog-stop@2",
            "estop@9",
        ] {
            let f = p(s);
            assert_eq!(f.to_string(), s);
            assert_eq!(p(&f.to_string()), f);
        }
    }
}
