//! What a bus recording says, in the robot's terms: the runtime's 0x413 commands, the
//! simulator's status sets, its wheel velocities and command echo, decoded with rmp-can.
//!
//! The trace is the tests' independent witness: the runtime's own log says what it believes it
//! did, the trace shows what actually crossed the bus and when.

use std::time::Duration;

use rmp_can::{CommandEcho, CommandFrame, ConfigCommand, Platform, RawFrame, RmpFrame};
use socketcan::CanFrame;

use super::can::Seen;

/// One decoded frame with its receive time.
#[derive(Debug, Clone, Copy)]
pub struct At<T> {
    /// Receive time on the monitor's time base.
    pub t: Duration,
    /// The decoded value.
    pub v: T,
}

/// A finished bus recording.
pub struct Trace {
    /// Every frame, in receive order.
    pub seen: Vec<Seen>,
    platform: Platform,
}

impl Trace {
    /// Wraps a recording, decoding with the RMP-100 platform's scales.
    pub fn new(seen: Vec<Seen>) -> Trace {
        Trace {
            seen,
            platform: Platform::rmp100(),
        }
    }

    /// The platform used for unit conversions.
    pub fn platform(&self) -> &Platform {
        &self.platform
    }

    fn decoded(&self) -> impl Iterator<Item = At<RmpFrame>> + '_ {
        self.seen.iter().filter_map(|s| {
            let CanFrame::Data(_) = &s.frame else {
                return None;
            };
            let raw = RawFrame::new(s.data_id()?, s.data()).ok()?;
            RmpFrame::decode(&raw).ok().map(|v| At { t: s.t, v })
        })
    }

    /// Every well-formed 0x413 command.
    pub fn commands(&self) -> Vec<At<CommandFrame>> {
        self.decoded()
            .filter_map(|a| match a.v {
                RmpFrame::Command(c) => Some(At { t: a.t, v: c }),
                _ => None,
            })
            .collect()
    }

    /// Every 0x407 command echo (the last frame of each status set).
    pub fn echoes(&self) -> Vec<At<CommandEcho>> {
        self.decoded()
            .filter_map(|a| match a.v {
                RmpFrame::CommandEcho(e) => Some(At { t: a.t, v: e }),
                _ => None,
            })
            .collect()
    }

    /// Mean wheel velocity (m/s) from each 0x402 frame.
    pub fn wheel_speed_m_s(&self) -> Vec<At<f64>> {
        self.decoded()
            .filter_map(|a| match a.v {
                RmpFrame::WheelVelocityYawRate(w) => Some(At {
                    t: a.t,
                    v: 0.5
                        * (w.left_wheel_velocity_m_s(&self.platform)
                            + w.right_wheel_velocity_m_s(&self.platform)),
                }),
                _ => None,
            })
            .collect()
    }

    /// Pitch (rad) from each 0x401 frame.
    pub fn pitch_rad(&self) -> Vec<At<f64>> {
        self.decoded()
            .filter_map(|a| match a.v {
                RmpFrame::PitchRoll(p) => Some(At {
                    t: a.t,
                    v: p.pitch_rad(&self.platform),
                }),
                _ => None,
            })
            .collect()
    }

    /// The operational mode the CU reports in each 0x406 frame (raw wire value: 1 tractor,
    /// 2 balance).
    pub fn reported_modes(&self) -> Vec<At<u16>> {
        self.decoded()
            .filter_map(|a| match a.v {
                RmpFrame::ModeBattery(m) => Some(At {
                    t: a.t,
                    v: m.operational_mode_raw,
                }),
                _ => None,
            })
            .collect()
    }

    /// Fore/aft displacement (m) from each 0x404 frame.
    pub fn fore_aft_m(&self) -> Vec<At<f64>> {
        self.decoded()
            .filter_map(|a| match a.v {
                RmpFrame::ForeAftYawDisplacement(d) => Some(At {
                    t: a.t,
                    v: d.fore_aft_displacement_m(&self.platform),
                }),
                _ => None,
            })
            .collect()
    }

    /// Frames with id `id` (any DLC).
    pub fn with_id(&self, id: u16) -> Vec<&Seen> {
        self.seen
            .iter()
            .filter(|s| s.data_id() == Some(id))
            .collect()
    }

    /// Error frames.
    pub fn error_frames(&self) -> Vec<&Seen> {
        self.seen
            .iter()
            .filter(|s| matches!(s.frame, CanFrame::Error(_)))
            .collect()
    }
}

/// A command that moves nothing: zero velocity and turn.
pub fn is_zero(c: &CommandFrame) -> bool {
    c.velocity_counts == 0 && c.turn_counts == 0
}

/// The configuration command a 0x413 carries, if any.
pub fn config_of(c: &CommandFrame) -> Option<ConfigCommand> {
    (c.config != ConfigCommand::None).then_some(c.config)
}

/// Median and maximum of a set of durations (ms), for reports.
pub fn median_max_ms(values: &mut [f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let median = rmp_log::quantile::median(values);
    (median, values[values.len() - 1])
}

/// How much of [start, end] the intervals (sorted by start) cover, overlaps counted once.
pub fn covered(sorted: &[(Duration, Duration)], start: Duration, end: Duration) -> Duration {
    let mut total = Duration::ZERO;
    let mut reached = start;
    for &(a, b) in sorted {
        let (a, b) = (a.max(reached), b.min(end));
        if b > a {
            total += b - a;
            reached = b;
        }
    }
    total
}

#[cfg(test)]
#[test]
fn covered_counts_overlapping_stalls_once_and_only_inside_the_interval() {
    let ms = Duration::from_millis;
    let stalls = [
        (ms(0), ms(5)),
        (ms(3), ms(8)),
        (ms(20), ms(30)),
        (ms(40), ms(41)),
    ];
    assert_eq!(covered(&stalls, ms(2), ms(25)), ms(6) + ms(5));
    assert_eq!(covered(&stalls, ms(9), ms(19)), ms(0));
    assert_eq!(covered(&stalls, ms(0), ms(100)), ms(8) + ms(10) + ms(1));
    assert_eq!(covered(&stalls, ms(4), ms(4)), ms(0));
}
