//! `rmp decode [FILE]`: candump log (either format) in, one JSON object per frame out (JSON
//! Lines), every value in SI with its unit in the key. `--usb`: the input is a raw byte capture
//! of the RMP's USB link instead ([`super::decode_usb`]), decoded to the same records.

use super::{PlatformArgError, load_platform};
use crate::candump::{CandumpError, parse_line};
use rmp_can::{ConfigCommand, Platform, RmpFrame, StatusWord1, StatusWord2};
use serde::Serialize;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `rmp decode`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// candump log to read (`candump -L` or default format); stdin when absent or `-`.
    pub file: Option<PathBuf>,
    /// Stop with exit status 1 at the first line or frame that does not decode.
    #[arg(long)]
    pub strict: bool,
    /// Scale table: rmp100 (default), rmp200, or a TOML file (`base` plus overrides).
    #[arg(long, default_value = "rmp100")]
    pub platform: String,
    /// The input is a raw byte capture of the USB link (18-byte frames), not a candump log.
    #[arg(long)]
    pub usb: bool,
}

/// Errors of `rmp decode`; each names the input and line.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// `--platform` could not be used.
    #[error(transparent)]
    Platform(#[from] PlatformArgError),
    /// The input file could not be opened.
    #[error("cannot open {path}: {source}")]
    Open {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Reading the input failed (or it is not UTF-8).
    #[error("{path}:{line}: cannot read: {source}")]
    Read {
        /// The input.
        path: String,
        /// 1-based line number.
        line: usize,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A line is not a candump line (`--strict` only; otherwise reported and skipped).
    #[error("{path}:{line}: not a candump line: {source}")]
    BadLine {
        /// The input.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        source: CandumpError,
    },
    /// A frame did not decode (`--strict` only; otherwise printed as `{"id", "error"}`).
    #[error("{path}:{line}: {message}")]
    BadFrame {
        /// The input.
        path: String,
        /// 1-based line number.
        line: usize,
        /// The decoder's message, naming the frame id.
        message: String,
    },
    /// Writing to stdout failed.
    #[error("writing to stdout: {0}")]
    Write(std::io::Error),
}

#[derive(Serialize)]
pub(super) struct Record<'a> {
    pub(super) t: Option<f64>,
    pub(super) iface: &'a str,
    pub(super) id: u16,
    pub(super) name: &'static str,
    #[serde(flatten)]
    pub(super) fields: Fields,
}

#[derive(Serialize)]
pub(super) struct ErrorRecord<'a> {
    pub(super) id: u32,
    pub(super) error: &'a str,
}

#[derive(Serialize)]
pub(super) struct ConfigJson {
    command: &'static str,
    value: u16,
}

#[derive(Serialize)]
#[serde(untagged)]
pub(super) enum Fields {
    Raw {
        raw: [u16; 4],
    },
    PitchRoll {
        pitch_rad: f64,
        pitch_rate_rad_s: f64,
        roll_rad: f64,
        roll_rate_rad_s: f64,
    },
    WheelVelocityYawRate {
        left_wheel_velocity_m_s: f64,
        right_wheel_velocity_m_s: f64,
        yaw_rate_rad_s: f64,
        servo_frames: u16,
    },
    WheelDisplacement {
        left_wheel_displacement_m: f64,
        right_wheel_displacement_m: f64,
        left_wheel_counts: i32,
        right_wheel_counts: i32,
    },
    ForeAftYawDisplacement {
        fore_aft_displacement_m: f64,
        yaw_displacement_rad: f64,
        fore_aft_counts: i32,
        yaw_counts: i32,
    },
    MotorTorque {
        left_motor_torque_nm: f64,
        right_motor_torque_nm: f64,
    },
    ModeBattery {
        operational_mode: &'static str,
        gain_schedule: &'static str,
        ui_battery_v: f64,
        powerbase_battery_v: f64,
    },
    CommandEcho {
        velocity_command_m_s: f64,
        turn_command_rad_s: f64,
    },
    CuStatus {
        status_word1: u16,
        status_word2: u16,
        flags: Vec<String>,
    },
    UiHeartbeat {
        raw: [u16; 4],
        ui_battery_bits: u16,
        ui_status_bits: u16,
    },
    Shutdown {},
    Command {
        velocity_m_s: f64,
        turn_rad_s: f64,
        config: ConfigJson,
    },
}

fn flag_names(w1: StatusWord1, w2: StatusWord2) -> Vec<String> {
    w1.iter_names()
        .map(|(n, _)| n)
        .chain(w2.iter_names().map(|(n, _)| n))
        .map(str::to_ascii_lowercase)
        .collect()
}

pub(super) fn fields(frame: &RmpFrame, p: &Platform) -> Fields {
    match frame {
        RmpFrame::SetStart(m) => Fields::Raw { raw: m.raw },
        RmpFrame::PitchRoll(m) => Fields::PitchRoll {
            pitch_rad: m.pitch_rad(p),
            pitch_rate_rad_s: m.pitch_rate_rad_s(p),
            roll_rad: m.roll_rad(p),
            roll_rate_rad_s: m.roll_rate_rad_s(p),
        },
        RmpFrame::WheelVelocityYawRate(m) => Fields::WheelVelocityYawRate {
            left_wheel_velocity_m_s: m.left_wheel_velocity_m_s(p),
            right_wheel_velocity_m_s: m.right_wheel_velocity_m_s(p),
            yaw_rate_rad_s: m.yaw_rate_rad_s(p),
            servo_frames: m.servo_frames,
        },
        RmpFrame::WheelDisplacement(m) => Fields::WheelDisplacement {
            left_wheel_displacement_m: m.left_wheel_displacement_m(p),
            right_wheel_displacement_m: m.right_wheel_displacement_m(p),
            left_wheel_counts: m.left_wheel_counts,
            right_wheel_counts: m.right_wheel_counts,
        },
        RmpFrame::ForeAftYawDisplacement(m) => Fields::ForeAftYawDisplacement {
            fore_aft_displacement_m: m.fore_aft_displacement_m(p),
            yaw_displacement_rad: m.yaw_displacement_rad(p),
            fore_aft_counts: m.fore_aft_counts,
            yaw_counts: m.yaw_counts,
        },
        RmpFrame::MotorTorque(m) => Fields::MotorTorque {
            left_motor_torque_nm: m.left_motor_torque_nm(p),
            right_motor_torque_nm: m.right_motor_torque_nm(p),
        },
        RmpFrame::ModeBattery(m) => Fields::ModeBattery {
            operational_mode: m.operational_mode().map_or("unknown", |o| o.name()),
            gain_schedule: m.gain_schedule().map_or("unknown", |g| g.name()),
            ui_battery_v: m.ui_battery_v(p),
            powerbase_battery_v: m.powerbase_battery_v(p),
        },
        RmpFrame::CommandEcho(m) => Fields::CommandEcho {
            velocity_command_m_s: m.velocity_command_m_s(p),
            turn_command_rad_s: m.turn_command_rad_s(p),
        },
        RmpFrame::CuStatus(m) => Fields::CuStatus {
            status_word1: m.status_word1.bits(),
            status_word2: m.status_word2.bits(),
            flags: flag_names(m.status_word1, m.status_word2),
        },
        RmpFrame::UiHeartbeat(m) => Fields::UiHeartbeat {
            raw: m.raw,
            ui_battery_bits: m.ui_battery_bits(),
            ui_status_bits: m.ui_status_bits(),
        },
        RmpFrame::Shutdown(_) => Fields::Shutdown {},
        RmpFrame::Command(c) => {
            let si = rmp_can::Command::from_frame(c, p);
            Fields::Command {
                velocity_m_s: si.velocity_m_s,
                turn_rad_s: si.turn_rad_s,
                config: config_json(&c.config),
            }
        }
    }
}

fn config_json(c: &ConfigCommand) -> ConfigJson {
    ConfigJson {
        command: c.name(),
        value: c.value(),
    }
}

/// Runs `rmp decode`.
pub fn run(args: Args) -> Result<ExitCode, DecodeError> {
    let platform = load_platform(&args.platform)?;
    let (path, input): (String, Box<dyn Read>) = match &args.file {
        None => ("<stdin>".into(), Box::new(std::io::stdin().lock())),
        Some(p) if p.as_os_str() == "-" => ("<stdin>".into(), Box::new(std::io::stdin().lock())),
        Some(p) => {
            let name = p.display().to_string();
            let file = std::fs::File::open(p).map_err(|source| DecodeError::Open {
                path: name.clone(),
                source,
            })?;
            (name, Box::new(file))
        }
    };
    let stdout = std::io::stdout().lock();
    let decoded = if args.usb {
        super::decode_usb::decode_usb_stream(input, stdout, &path, &platform, args.strict)
    } else {
        decode_stream(BufReader::new(input), stdout, &path, &platform, args.strict)
    };
    match decoded {
        // `rmp decode log | head` closes the pipe early: that is not an error.
        Err(DecodeError::Write(e)) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            Ok(ExitCode::SUCCESS)
        }
        other => other,
    }
}

/// Decodes every line of `input` to JSON Lines on `out`. Bad lines are reported on stderr with
/// their line number; frames that do not decode print `{"id": …, "error": …}`. With `strict`,
/// the first of either is returned as an error.
pub fn decode_stream<R: BufRead, W: Write>(
    input: R,
    out: W,
    path: &str,
    platform: &Platform,
    strict: bool,
) -> Result<ExitCode, DecodeError> {
    let mut out = std::io::BufWriter::new(out);
    for (i, line) in input.lines().enumerate() {
        let n = i + 1;
        let line = line.map_err(|source| DecodeError::Read {
            path: path.to_string(),
            line: n,
            source,
        })?;
        let record = match parse_line(&line) {
            Ok(Some(r)) => r,
            Ok(None) => continue,
            Err(source) => {
                let err = DecodeError::BadLine {
                    path: path.to_string(),
                    line: n,
                    source,
                };
                if strict {
                    out.flush().map_err(DecodeError::Write)?;
                    return Err(err);
                }
                eprintln!("rmp decode: {err}");
                continue;
            }
        };
        let decoded = match record.frame {
            Ok(raw) => RmpFrame::try_from(&raw).map_err(|e| (u32::from(raw.id()), e.to_string())),
            Err(u) => Err((u.id, format!("frame {:#x}: {}", u.id, u.reason))),
        };
        let written = match decoded {
            Ok(frame) => serde_json::to_writer(
                &mut out,
                &Record {
                    t: record.time_s,
                    iface: record.iface,
                    id: frame.id(),
                    name: frame.name(),
                    fields: fields(&frame, platform),
                },
            ),
            Err((id, message)) => {
                let message = format!("line {n}: {message}");
                let written = serde_json::to_writer(
                    &mut out,
                    &ErrorRecord {
                        id,
                        error: &message,
                    },
                );
                if strict {
                    writeln!(out).map_err(DecodeError::Write)?;
                    out.flush().map_err(DecodeError::Write)?;
                    return Err(DecodeError::BadFrame {
                        path: path.to_string(),
                        line: n,
                        message,
                    });
                }
                written
            }
        };
        written.map_err(|e| DecodeError::Write(e.into()))?;
        writeln!(out).map_err(DecodeError::Write)?;
    }
    out.flush().map_err(DecodeError::Write)?;
    Ok(ExitCode::SUCCESS)
}
