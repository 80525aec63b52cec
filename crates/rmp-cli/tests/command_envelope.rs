//! Commands the robot can follow (issue 22, part 1): the whole command envelope of the
//! `external` controller in closed loop, in virtual time, through the executor and the inbox
//! (`Origin::Api`, as a program using rmp-cli as a library sends them).
//!
//! Each case streams a velocity command (re-sent every 0.1 s, as a teleop panel does) or sends a
//! goal, in balance mode (the simulated firmware balances) and in tractor mode (rmp's LQR
//! tracker balances), and asserts: no safe stop and no firmware trip, |pitch| within the lean
//! the limits allow, and the robot moves the commanded way (never backwards by more than a few
//! centimetres). The first case is the regression of the issue: 1.0 m/s held 0.8 s made the
//! balancing RMP fall (pitch 0.275 rad, wheels −4.2 m/s, "position error limit exceeded").

use std::sync::Arc;

use rmp_can::RawFrame;
use rmp_cli::cmd::run::{build_control, build_sim};
use rmp_cli::config::Config;
use rmp_runtime::bus::sim::SimBus;
use rmp_runtime::bus::{Bus, BusEvent, RecvError, SendError, Truth};
use rmp_runtime::clock::VirtualClock;
use rmp_runtime::executor::{Executor, RunReport, RunSignals};
use rmp_runtime::inbox::{Command, CommandSender, Inbox, Origin};
use rmp_runtime::supervisor::DriveMode;

/// A scripted command: from `from_s` to `until_s`, the command is re-sent every `every_s` (a
/// goal is sent once at `from_s`).
#[derive(Clone, Copy, Debug)]
struct Segment {
    from_s: f64,
    until_s: f64,
    command: Command,
}

fn vel(from_s: f64, until_s: f64, v_m_s: f64, omega_rad_s: f64) -> Segment {
    Segment {
        from_s,
        until_s,
        command: Command::Velocity { v_m_s, omega_rad_s },
    }
}

/// How often a velocity stream is re-sent, s.
const EVERY_S: f64 = 0.1;

/// The simulator bus with the script, recording the simulator's truth every cycle.
struct Scripted {
    inner: SimBus,
    sender: CommandSender,
    script: Vec<Segment>,
    truth: Vec<(f64, Truth)>,
}

impl Bus for Scripted {
    fn describe(&self) -> &str {
        "sim"
    }
    fn sync(&mut self, t_s: f64) {
        for s in &self.script {
            let due = match s.command {
                Command::Velocity { .. } => {
                    t_s >= s.from_s - 1e-9 && t_s < s.until_s - 1e-9 && {
                        let k = ((t_s - s.from_s) / EVERY_S).round();
                        (t_s - s.from_s - k * EVERY_S).abs() < 1e-6
                    }
                }
                _ => (t_s - s.from_s).abs() < 1e-6,
            };
            if due {
                self.sender.send(s.command).expect("inbox has room");
            }
        }
        self.inner.sync(t_s);
        if let Some(t) = self.inner.truth() {
            self.truth.push((t_s, t));
        }
    }
    fn try_recv(&mut self) -> Result<Option<BusEvent>, RecvError> {
        self.inner.try_recv()
    }
    fn try_send(&mut self, frame: &RawFrame) -> Result<(), SendError> {
        self.inner.try_send(frame)
    }
    fn truth(&self) -> Option<Truth> {
        self.inner.truth()
    }
}

/// What a run gave.
struct Outcome {
    mode: DriveMode,
    duration_s: f64,
    report: RunReport,
    truth: Vec<(f64, Truth)>,
}

impl Outcome {
    fn max_abs_pitch(&self) -> f64 {
        self.truth
            .iter()
            .map(|(_, t)| t.pitch_rad.abs())
            .fold(0.0, f64::max)
    }
    fn min_v(&self) -> f64 {
        self.truth.iter().map(|(_, t)| t.v_m_s).fold(0.0, f64::min)
    }
    fn max_v(&self) -> f64 {
        self.truth.iter().map(|(_, t)| t.v_m_s).fold(0.0, f64::max)
    }
    fn summary(&self) -> String {
        format!(
            "end {:?}, first safe stop {:?}, max|pitch| {:.3} rad ({:.3} until the end), v in \
             [{:.2}, {:.2}] m/s, x in [{:.3}, {:.3}] m, final pose ({:.2}, {:.2}, {:.2})",
            self.report.end,
            self.report.first_safe_stop,
            self.max_abs_pitch(),
            self.max_abs_pitch_until(self.duration_s),
            self.min_v(),
            self.max_v(),
            self.truth.iter().map(|t| t.1.x_m).fold(f64::MAX, f64::min),
            self.truth.iter().map(|t| t.1.x_m).fold(f64::MIN, f64::max),
            self.truth.last().map_or(0.0, |t| t.1.x_m),
            self.truth.last().map_or(0.0, |t| t.1.y_m),
            self.truth.last().map_or(0.0, |t| t.1.theta_rad),
        )
    }
}

fn config(mode: DriveMode, duration_s: f64) -> Config {
    let mut c = Config::default();
    c.run.controller = "external".into();
    c.run.mode = mode;
    c.run.duration_s = duration_s;
    c
}

fn run(cfg: &Config, script: Vec<Segment>) -> Outcome {
    cfg.validate(None, None).expect("valid config");
    let (control, supervisor) = build_control(cfg).expect("control");
    let (inbox, sender) = Inbox::new(64);
    let signals = RunSignals::new();
    let bus = Scripted {
        inner: SimBus::new(build_sim(cfg).expect("sim")),
        sender: sender.with_origin(Origin::Api),
        script,
        truth: Vec::new(),
    };
    let mut exec = Executor::new(
        bus,
        VirtualClock::new(),
        cfg.platform().expect("platform"),
        control,
        supervisor,
        None,
        cfg.executor.clone(),
        Arc::clone(&signals),
    );
    exec.attach_inbox(inbox);
    let report = exec.run(Some(cfg.run.duration_s));
    let (bus, _) = exec.into_parts();
    Outcome {
        mode: cfg.run.mode,
        duration_s: cfg.run.duration_s,
        report,
        truth: bus.truth,
    }
}

impl Outcome {
    /// Signed progress along `direction` (+1 forward, −1 backward) from the start: the
    /// smallest value, and the largest fall-back from the best progress so far, m.
    fn progress(&self, direction: f64) -> (f64, f64) {
        let (mut min, mut best, mut fall_back) = (0.0f64, 0.0f64, 0.0f64);
        for (_, t) in &self.truth {
            let p = direction * t.x_m;
            min = min.min(p);
            best = best.max(p);
            fall_back = fall_back.max(best - p);
        }
        (min, fall_back)
    }

    fn trace(&self) {
        if std::env::var_os("ENVELOPE_TRACE").is_some() {
            for (t, tr) in self.truth.iter().step_by(10) {
                eprintln!(
                    "{t:.2} x {:.3} v {:.3} pitch {:.3} rate {:.3} theta {:.3}",
                    tr.x_m, tr.v_m_s, tr.pitch_rad, tr.pitch_rate_rad_s, tr.theta_rad
                );
            }
        }
    }

    fn final_truth(&self) -> Truth {
        self.truth.last().expect("ran").1
    }

    /// |pitch| until `t_s`, rad.
    fn max_abs_pitch_until(&self, t_s: f64) -> f64 {
        self.truth
            .iter()
            .filter(|(t, _)| *t <= t_s)
            .map(|(_, t)| t.pitch_rad.abs())
            .fold(0.0, f64::max)
    }

    /// No safe stop, no firmware trip, |pitch| within `max_pitch_rad` — in tractor mode until
    /// the run's end (then the controlled stop ends rmp's balancing and the body settles on
    /// its support, as every tractor-mode run ends).
    fn assert_followed(&self, what: &str, max_pitch_rad: f64) {
        let pitch = if self.mode == DriveMode::Tractor {
            self.max_abs_pitch_until(self.duration_s)
        } else {
            self.max_abs_pitch()
        };
        assert!(
            self.report.first_safe_stop.is_none(),
            "{what}: {}",
            self.summary()
        );
        assert!(
            pitch <= max_pitch_rad,
            "{what}: pitch beyond {max_pitch_rad} rad: {}",
            self.summary()
        );
    }
}

/// |pitch| bound of the balance-mode envelope: the firmware's lean set-point limit (0.2 rad),
/// well inside the 0.26 rad of the supports.
const BALANCE_PITCH_RAD: f64 = 0.2;
/// "Never backwards by more than a few centimetres" (the wheels first roll back so the body
/// can lean forward: a few cm at the start of every acceleration).
const BACK_M: f64 = 0.05;

/// The reproduction: 1.0 m/s held 0.8 s in balance mode. Before the derived limits:
/// the command ramped at 5 m/s², pitch 0.308 rad, wheels −4.24 m/s, position-error safe stop at
/// 1.3 s. After: pitch 0.132 rad, never below −0.04 m/s, no stop.
#[test]
fn one_metre_per_second_held_does_not_topple_the_balancing_robot() {
    let cfg = config(DriveMode::Balance, 4.0);
    let out = run(&cfg, vec![vel(0.5, 1.3, 1.0, 0.0)]);
    eprintln!("{}", out.summary());
    out.assert_followed("1 m/s for 0.8 s", BALANCE_PITCH_RAD);
    assert!(out.min_v() > -0.1, "{}", out.summary());
    assert!(out.progress(1.0).0 > -BACK_M, "{}", out.summary());
}

/// Wider configured limits (the old 5 m/s² table, for the filter and for the external
/// controller's own `limits`) do not let an outside command exceed what the balancing robot
/// can follow: the external reference stays within the envelope derived from `[robot]`.
/// Before: the same 1, 2, 10 m/s held 0.8 s fell like the default did.
#[test]
fn wider_configured_limits_do_not_widen_the_envelope_of_outside_commands() {
    let old = rmp_control::CommandLimits::RMP100;
    for v in [1.0, 2.0, 10.0, -2.0] {
        let mut cfg = config(DriveMode::Balance, 6.0);
        cfg.limits = rmp_cli::config::LimitSettings::given(old);
        let mut section = toml::Table::new();
        section.insert(
            "limits".into(),
            toml::Value::try_from(old).expect("limits as TOML"),
        );
        cfg.controller.insert("external".into(), section);
        let out = run(&cfg, vec![vel(0.5, 1.3, v, 0.0)]);
        eprintln!("{v} m/s, old limits: {}", out.summary());
        out.assert_followed(&format!("{v} m/s with the old limits"), BALANCE_PITCH_RAD);
        assert!(
            out.progress(v.signum()).0 > -BACK_M,
            "{v}: {}",
            out.summary()
        );
    }
}

/// The envelope of the reference an outside source may ask for, in both modes: what the
/// balancing robot can follow (in tractor mode the filter's own limits are those of rmp's
/// balance loop, wider; the external controller's reference stays within these).
fn reference_limits(cfg: &Config) -> rmp_control::CommandLimits {
    rmp_control::CommandLimits::balance(&cfg.robot)
}

/// How far above the reference's speed limit the robot may run: the firmware's balance
/// controller overshoots by ≈ 3 % (2.00 for 1.93 m/s), rmp's tractor-mode LQR tracker by ≈ 10 %
/// (2.13 m/s: its position reference runs up to 0.5 m ahead while the robot accelerates, and it
/// catches up) — both inside the wheels' 2.8 m/s.
fn overshoot(mode: DriveMode) -> f64 {
    match mode {
        DriveMode::Balance => 1.05,
        DriveMode::Tractor => 1.15,
    }
}

/// Steps 0 → ±max_v and back to 0 (the stream stops: the timeout ramp), and a reversal
/// +max_v → −max_v, in `mode`.
fn speed_steps(mode: DriveMode, max_pitch_rad: f64) {
    let cfg = config(mode, 12.0);
    let max_v = reference_limits(&cfg).max_v_m_s;
    for dir in [1.0, -1.0] {
        let out = run(&cfg, vec![vel(0.5, 8.0, dir * max_v, 0.0)]);
        eprintln!("{mode:?} step to {} m/s: {}", dir * max_v, out.summary());
        out.trace();
        out.assert_followed("speed step", max_pitch_rad);
        let (min, fall_back) = out.progress(dir);
        assert!(
            min > -BACK_M && fall_back < BACK_M,
            "{min} {fall_back}: {}",
            out.summary()
        );
        // It reached the commanded speed (the ramp takes max_v / max_accel).
        let peak = if dir > 0.0 { out.max_v() } else { -out.min_v() };
        assert!(peak > 0.9 * max_v, "peak {peak}: {}", out.summary());
        assert!(
            peak < overshoot(mode) * max_v,
            "peak {peak}: {}",
            out.summary()
        );
        assert!(out.final_truth().v_m_s.abs() < 0.1, "{}", out.summary());
    }
    let cfg = config(mode, 18.0);
    let out = run(
        &cfg,
        vec![vel(0.5, 7.0, max_v, 0.0), vel(7.0, 14.0, -max_v, 0.0)],
    );
    eprintln!("{mode:?} reversal: {}", out.summary());
    out.assert_followed("reversal", max_pitch_rad);
    assert!(out.min_v() < -0.9 * max_v && out.max_v() > 0.9 * max_v);
}

/// ω steps to ±max_ω in place, and max_v with ±max_ω together, in `mode`.
fn turn_steps(mode: DriveMode, max_pitch_rad: f64) {
    let cfg = config(mode, 6.0);
    let lim = reference_limits(&cfg);
    for dir in [1.0, -1.0] {
        let out = run(&cfg, vec![vel(0.5, 3.5, 0.0, dir * lim.max_omega_rad_s)]);
        eprintln!(
            "{mode:?} turn {}: {}",
            dir * lim.max_omega_rad_s,
            out.summary()
        );
        out.assert_followed("turn step", max_pitch_rad);
        let turned = dir * out.final_truth().theta_rad;
        // ≈ max_ω over 3.5 s of command and timeout hold, less the ramps (wrapped: > 0.5 rad).
        assert!(turned.abs() > 0.5, "{turned}: {}", out.summary());
        let xy = out.final_truth().x_m.hypot(out.final_truth().y_m);
        assert!(xy < BACK_M * 2.0, "turning in place moved {xy} m");
    }
    let cfg = config(mode, 12.0);
    for dir in [1.0, -1.0] {
        let out = run(
            &cfg,
            vec![vel(0.5, 8.0, lim.max_v_m_s, dir * lim.max_omega_rad_s)],
        );
        eprintln!("{mode:?} v+ω {dir}: {}", out.summary());
        out.assert_followed("v and ω", max_pitch_rad);
    }
}

/// A goal near and one 1000 m away: driven to within the same limits.
fn goals(mode: DriveMode, max_pitch_rad: f64) {
    let cfg = config(mode, 12.0);
    let lim = reference_limits(&cfg);
    let near = Segment {
        from_s: 0.5,
        until_s: 0.5,
        command: Command::Goal {
            x_m: 1.0,
            y_m: 0.5,
            theta_rad: 0.3,
        },
    };
    let out = run(&cfg, vec![near]);
    eprintln!("{mode:?} near goal: {}", out.summary());
    out.assert_followed("near goal", max_pitch_rad);
    let end = out.final_truth();
    assert!(
        (end.x_m - 1.0).hypot(end.y_m - 0.5) < 0.15,
        "near goal not reached: {}",
        out.summary()
    );
    let far = Segment {
        from_s: 0.5,
        until_s: 0.5,
        command: Command::Goal {
            x_m: 1000.0,
            y_m: 0.0,
            theta_rad: 0.0,
        },
    };
    let out = run(&cfg, vec![far]);
    eprintln!("{mode:?} goal 1000 m away: {}", out.summary());
    out.assert_followed("far goal", max_pitch_rad);
    let (min, fall_back) = out.progress(1.0);
    assert!(min > -BACK_M && fall_back < BACK_M, "{}", out.summary());
    assert!(
        out.max_v() <= lim.max_v_m_s * overshoot(mode),
        "{}",
        out.summary()
    );
    // Accelerating at max_accel for the whole run after the goal at 0.5 s, at most.
    let bound = 0.5 * lim.max_accel_m_s2 * (12.0f64 - 0.5).powi(2);
    assert!(out.final_truth().x_m < bound, "{}", out.summary());
}

#[test]
fn balance_mode_speed_steps_and_reversal() {
    speed_steps(DriveMode::Balance, BALANCE_PITCH_RAD);
}

#[test]
fn balance_mode_turn_steps_and_combined() {
    turn_steps(DriveMode::Balance, BALANCE_PITCH_RAD);
}

#[test]
fn balance_mode_goals_near_and_far() {
    goals(DriveMode::Balance, BALANCE_PITCH_RAD);
}

#[test]
fn tractor_mode_speed_steps_and_reversal() {
    speed_steps(DriveMode::Tractor, BALANCE_PITCH_RAD);
}

#[test]
fn tractor_mode_turn_steps_and_combined() {
    turn_steps(DriveMode::Tractor, BALANCE_PITCH_RAD);
}

#[test]
fn tractor_mode_goals_near_and_far() {
    goals(DriveMode::Tractor, BALANCE_PITCH_RAD);
}

/// A run-time setting (a ROS 2 parameter set, issue 23): a lowered `limits.max_v_m_s` caps an
/// outside command above it, through the safety filter, brought down at the acceleration
/// limit; a setting above the configured limit is refused by the filter and changes nothing.
#[test]
fn a_lowered_speed_limit_caps_outside_commands_and_a_raised_one_is_refused() {
    use rmp_runtime::inbox::Setting;
    let cfg = config(DriveMode::Balance, 8.0);
    let l = cfg.command_limits();
    let set = |from_s, max_v_m_s| Segment {
        from_s,
        until_s: from_s,
        command: Command::Setting(Setting::SpeedLimits {
            max_v_m_s,
            max_omega_rad_s: l.max_omega_rad_s,
        }),
    };
    let out = run(&cfg, vec![vel(0.5, 7.0, 0.8, 0.0), set(4.0, 0.3)]);
    eprintln!("{}", out.summary());
    out.assert_followed("0.8 m/s, then max_v 0.3", BALANCE_PITCH_RAD);
    let v_at = |t0: f64, t1: f64| {
        let s: Vec<f64> = out
            .truth
            .iter()
            .filter(|(t, _)| (t0..t1).contains(t))
            .map(|(_, tr)| tr.v_m_s)
            .collect();
        s.iter().sum::<f64>() / s.len() as f64
    };
    let (before, after) = (v_at(3.0, 4.0), v_at(6.0, 7.0));
    let max_after = out
        .truth
        .iter()
        .filter(|(t, _)| (5.5..7.0).contains(t))
        .map(|(_, tr)| tr.v_m_s)
        .fold(0.0, f64::max);
    eprintln!(
        "v before the set {before:.3} m/s, after {after:.3} m/s (max {max_after:.3} m/s from 5.5 s)"
    );
    assert!((before - 0.8).abs() < 0.08, "{before}");
    assert!(after > 0.2 && max_after < 0.35, "{after} {max_after}");

    // A raise above the configured limit after a lowering: refused, the lowered limit stays
    // (accepted, v would climb back to 0.8 m/s); and the run is the one without the raise.
    let lowered = vec![vel(0.5, 7.0, 0.8, 0.0), set(2.0, 0.3)];
    let mut raised = lowered.clone();
    raised.push(set(4.0, l.max_v_m_s + 1.0));
    let out = run(&cfg, raised);
    let baseline = run(&cfg, lowered);
    let max_late = out
        .truth
        .iter()
        .filter(|(t, _)| (6.0..7.0).contains(t))
        .map(|(_, tr)| tr.v_m_s)
        .fold(0.0, f64::max);
    eprintln!("with a refused raise: max v {max_late:.3} m/s at 6-7 s");
    assert!(
        max_late < 0.35,
        "a refused raise lifted the lowered limit: {max_late}"
    );
    let same = out.truth.len() == baseline.truth.len()
        && out
            .truth
            .iter()
            .zip(&baseline.truth)
            .all(|(a, b)| a.0 == b.0 && a.1.x_m == b.1.x_m && a.1.v_m_s == b.1.v_m_s);
    assert!(same, "a refused setting changed the run: {}", out.summary());
}
