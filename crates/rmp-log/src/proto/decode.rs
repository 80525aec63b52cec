//! The protobuf decoders of the log's channels, back into the records the tools use. Unknown
//! fields are skipped (a later writer may add some); a field of the wrong wire type, or bytes
//! that do not frame, make the message an error the reader reports and skips.

use super::descriptor::RMP_EXTENSION_FIELDS as X;
use super::pb::{self, Malformed, Value};
use crate::record::{
    CanFrameRecord, CommandRecord, CommandSource, EventLevel, PoseRecord, SimTruthRecord,
    StatusRecord, TimingRecord,
};

/// Calls `each(field, value)` for every field of `data`.
fn each<'a>(
    data: &'a [u8],
    mut each: impl FnMut(u32, Value<'a>) -> Result<(), Malformed>,
) -> Result<(), Malformed> {
    for item in pb::fields(data) {
        let (k, v) = item?;
        each(k, v)?;
    }
    Ok(())
}

/// The value of a `double` field: a fixed 64-bit value, nothing else.
fn dbl(v: Value<'_>) -> Result<f64, Malformed> {
    match v {
        Value::I64(b) => Ok(f64::from_bits(b)),
        _ => Err(wrong()),
    }
}

/// The value of an integer field: a varint, nothing else.
fn int(v: Value<'_>) -> Result<u64, Malformed> {
    match v {
        Value::Varint(x) => Ok(x),
        _ => Err(wrong()),
    }
}

/// An integer field that must fit `T` (an `int32`'s negative values are sign-extended varints).
fn small<T: TryFrom<i64>>(v: Value<'_>) -> Result<T, Malformed> {
    T::try_from(int(v)? as i64).map_err(|_| Malformed {
        at: 0,
        what: "integer out of its field's range",
    })
}

fn wrong() -> Malformed {
    Malformed {
        at: 0,
        what: "field of the wrong wire type",
    }
}

fn text(v: Value<'_>) -> Result<String, Malformed> {
    match v {
        Value::Len(b) => Ok(String::from_utf8_lossy(b).into_owned()),
        _ => Err(wrong()),
    }
}

/// `/rmp/status`; the time is the message's log time.
pub fn status(t_ns: u64, data: &[u8]) -> Result<StatusRecord, Malformed> {
    let mut s = StatusRecord::zeroed(0, t_ns);
    each(data, |k, v| {
        match k {
            2 => s.cycle = int(v)?,
            3 => s.pitch_rad = dbl(v)?,
            4 => s.pitch_rate_rad_s = dbl(v)?,
            5 => s.roll_rad = dbl(v)?,
            6 => s.roll_rate_rad_s = dbl(v)?,
            7 => s.left_wheel_m_s = dbl(v)?,
            8 => s.right_wheel_m_s = dbl(v)?,
            9 => s.yaw_rate_rad_s = dbl(v)?,
            10 => s.servo_frames = small(v)?,
            11 => s.left_wheel_m = dbl(v)?,
            12 => s.right_wheel_m = dbl(v)?,
            13 => s.fore_aft_m = dbl(v)?,
            14 => s.yaw_rad = dbl(v)?,
            15 => s.left_torque_nm = dbl(v)?,
            16 => s.right_torque_nm = dbl(v)?,
            17 => s.operational_mode = small(v)?,
            18 => s.gain_schedule = small(v)?,
            19 => s.ui_battery_v = dbl(v)?,
            20 => s.base_battery_v = dbl(v)?,
            21 => s.velocity_echo_m_s = dbl(v)?,
            22 => s.turn_echo_rad_s = dbl(v)?,
            23 => s.cu_mode = small(v)?,
            24 => s.status_word1 = small(v)?,
            25 => s.status_word2 = small(v)?,
            _ => {}
        }
        Ok(())
    })?;
    Ok(s)
}

/// `/rmp/pose` (the planar fields; the Foxglove pose is made from them).
pub fn pose(t_ns: u64, data: &[u8]) -> Result<PoseRecord, Malformed> {
    let mut p = PoseRecord {
        cycle: 0,
        t_ns,
        x_m: 0.0,
        y_m: 0.0,
        theta_rad: 0.0,
        pitch_rad: 0.0,
        pitch_rate_rad_s: 0.0,
        v_m_s: 0.0,
        omega_rad_s: 0.0,
    };
    each(data, |k, v| {
        match k {
            k if k == X + 1 => p.cycle = int(v)?,
            k if k == X + 2 => p.x_m = dbl(v)?,
            k if k == X + 3 => p.y_m = dbl(v)?,
            k if k == X + 4 => p.theta_rad = dbl(v)?,
            k if k == X + 5 => p.pitch_rad = dbl(v)?,
            k if k == X + 6 => p.pitch_rate_rad_s = dbl(v)?,
            k if k == X + 7 => p.v_m_s = dbl(v)?,
            k if k == X + 8 => p.omega_rad_s = dbl(v)?,
            _ => {}
        }
        Ok(())
    })?;
    Ok(p)
}

/// `/rmp/command`.
pub fn command(t_ns: u64, data: &[u8]) -> Result<CommandRecord, Malformed> {
    let mut c = CommandRecord {
        cycle: 0,
        t_ns,
        v_cmd_m_s: 0.0,
        omega_cmd_rad_s: 0.0,
        v_ctrl_m_s: 0.0,
        omega_ctrl_rad_s: 0.0,
        velocity_counts: 0,
        turn_counts: 0,
        config_id: 0,
        config_value: 0,
        source: CommandSource::Controller,
        // Not in the log (the JSON did not carry it either): the records' default.
        supervisor: Default::default(),
    };
    each(data, |k, v| {
        match k {
            2 => c.cycle = int(v)?,
            3 => c.v_cmd_m_s = dbl(v)?,
            4 => c.omega_cmd_rad_s = dbl(v)?,
            5 => c.v_ctrl_m_s = dbl(v)?,
            6 => c.omega_ctrl_rad_s = dbl(v)?,
            7 => c.velocity_counts = small(v)?,
            8 => c.turn_counts = small(v)?,
            9 => c.config_id = small(v)?,
            10 => c.config_value = small(v)?,
            11 => {
                c.source = match int(v)? {
                    0 => CommandSource::Controller,
                    1 => CommandSource::Hold,
                    2 => CommandSource::Zero,
                    3 => CommandSource::Ramp,
                    _ => {
                        return Err(Malformed {
                            at: 0,
                            what: "unknown command source",
                        });
                    }
                }
            }
            _ => {}
        }
        Ok(())
    })?;
    Ok(c)
}

/// `/executor/timing`.
pub fn timing(t_ns: u64, data: &[u8]) -> Result<TimingRecord, Malformed> {
    let mut t = TimingRecord {
        cycle: 0,
        t_ns,
        period_s: 0.0,
        wake_jitter_s: 0.0,
        compute_s: 0.0,
        latency_s: 0.0,
        status_age_s: 0.0,
        overruns: 0,
        missed_cycles: 0,
    };
    each(data, |k, v| {
        match k {
            2 => t.cycle = int(v)?,
            3 => t.period_s = dbl(v)?,
            4 => t.wake_jitter_s = dbl(v)?,
            5 => t.compute_s = dbl(v)?,
            6 => t.latency_s = dbl(v)?,
            7 => t.status_age_s = dbl(v)?,
            8 => t.overruns = int(v)?,
            9 => t.missed_cycles = int(v)?,
            _ => {}
        }
        Ok(())
    })?;
    Ok(t)
}

/// `/sim/truth`.
pub fn sim_truth(t_ns: u64, data: &[u8]) -> Result<SimTruthRecord, Malformed> {
    let mut s = SimTruthRecord {
        cycle: 0,
        t_ns,
        x_m: 0.0,
        y_m: 0.0,
        theta_rad: 0.0,
        pitch_rad: 0.0,
        pitch_rate_rad_s: 0.0,
        v_m_s: 0.0,
        omega_rad_s: 0.0,
    };
    each(data, |k, v| {
        match k {
            2 => s.cycle = int(v)?,
            3 => s.x_m = dbl(v)?,
            4 => s.y_m = dbl(v)?,
            5 => s.theta_rad = dbl(v)?,
            6 => s.pitch_rad = dbl(v)?,
            7 => s.pitch_rate_rad_s = dbl(v)?,
            8 => s.v_m_s = dbl(v)?,
            9 => s.omega_rad_s = dbl(v)?,
            _ => {}
        }
        Ok(())
    })?;
    Ok(s)
}

/// `/can/rx` or `/can/tx` logged at `t_ns`: the frames, each with the message's cycle and its
/// own time (the message's plus the frame's offset).
pub fn can_frames(
    t_ns: u64,
    data: &[u8],
    mut frame: impl FnMut(CanFrameRecord),
) -> Result<(), Malformed> {
    let mut cycle = 0;
    let mut frames: Vec<&[u8]> = Vec::new();
    each(data, |k, v| {
        match k {
            2 => cycle = int(v)?,
            3 => match v {
                Value::Len(b) => frames.push(b),
                _ => return Err(wrong()),
            },
            _ => {}
        }
        Ok(())
    })?;
    for b in frames {
        let (mut dt_ns, mut id, mut dlc, mut payload) = (0i64, 0u16, 0u8, &[][..]);
        each(b, |k, v| {
            match k {
                1 => dt_ns = pb::unzigzag(int(v)?),
                2 => id = small(v)?,
                3 => dlc = small(v)?,
                4 => {
                    payload = match v {
                        Value::Len(b) => b,
                        _ => return Err(wrong()),
                    }
                }
                _ => {}
            }
            Ok(())
        })?;
        let at = t_ns.wrapping_add(dt_ns as u64);
        frame(CanFrameRecord::new(cycle, at, id, dlc, payload));
    }
    Ok(())
}

/// An `/events` message read back.
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    /// Executor cycle.
    pub cycle: u64,
    /// Severity.
    pub level: EventLevel,
    /// Kind.
    pub kind: String,
    /// The message, the detail appended after `": "`.
    pub message: String,
    /// Detail text.
    pub detail: String,
    /// Values.
    pub values: Vec<f64>,
}

/// `/events`.
pub fn event(data: &[u8]) -> Result<Event, Malformed> {
    let mut e = Event {
        cycle: 0,
        level: EventLevel::from_foxglove(0),
        kind: String::new(),
        message: String::new(),
        detail: String::new(),
        values: Vec::new(),
    };
    each(data, |k, v| {
        match k {
            2 => e.level = EventLevel::from_foxglove(small(v)?),
            3 => e.message = text(v)?,
            k if k == X + 1 => e.cycle = int(v)?,
            k if k == X + 2 => e.kind = text(v)?,
            k if k == X + 3 => e.detail = text(v)?,
            k if k == X + 4 => match v {
                Value::Len(b) => e.values.extend(pb::unpack_doubles(b)),
                Value::I64(b) => e.values.push(f64::from_bits(b)),
                _ => return Err(wrong()),
            },
            _ => {}
        }
        Ok(())
    })?;
    Ok(e)
}

/// `/log/stats`: sent, dropped, written.
pub fn log_stats(data: &[u8]) -> Result<(u64, u64, u64), Malformed> {
    let mut s = (0, 0, 0);
    each(data, |k, v| {
        match k {
            2 => s.0 = int(v)?,
            3 => s.1 = int(v)?,
            4 => s.2 = int(v)?,
            _ => {}
        }
        Ok(())
    })?;
    Ok(s)
}

/// `/control/<controller>`: the cycle and each signal named by `names` (field number → name,
/// from the channel's descriptor); fields without a name are skipped.
pub fn signals(
    data: &[u8],
    names: &[(u32, String)],
) -> Result<(u64, Vec<(String, f64)>), Malformed> {
    let mut cycle = 0;
    let mut out = Vec::with_capacity(names.len());
    each(data, |k, v| {
        if k == 2 {
            cycle = int(v)?;
        } else if let Some((_, n)) = names.iter().find(|(num, _)| k != 1 && *num == k) {
            out.push((n.clone(), dbl(v)?));
        }
        Ok(())
    })?;
    // A field at its default (+0.0) is not on the wire: it reads back as 0.
    for (num, n) in names {
        if *num > 2 && !out.iter().any(|(m, _)| m == n) {
            out.push((n.clone(), 0.0));
        }
    }
    Ok((cycle, out))
}
