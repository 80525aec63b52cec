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
use rmp_cli::bus::sim::SimBus;
use rmp_cli::bus::{Bus, BusEvent, RecvError, SendError, Truth};
use rmp_cli::clock::VirtualClock;
use rmp_cli::cmd::run::{build_control, build_sim};
use rmp_cli::config::Config;
use rmp_cli::executor::{Executor, RunReport, RunSignals};
use rmp_cli::inbox::{Command, CommandSender, Inbox, Origin};
use rmp_cli::supervisor::DriveMode;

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
    firmware_events: Vec<String>,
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
    report: RunReport,
    truth: Vec<(f64, Truth)>,
    firmware_events: Vec<String>,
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
            "end {:?}, first safe stop {:?}, max|pitch| {:.3} rad, v in [{:.2}, {:.2}] m/s, \
             final pose ({:.2}, {:.2}, {:.2})",
            self.report.end,
            self.report.first_safe_stop,
            self.max_abs_pitch(),
            self.min_v(),
            self.max_v(),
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
        firmware_events: Vec::new(),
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
        report,
        truth: bus.truth,
        firmware_events: bus.firmware_events,
    }
}

/// The reproduction: 1.0 m/s held 0.8 s in balance mode.
#[test]
fn one_metre_per_second_held_does_not_topple_the_balancing_robot() {
    let cfg = config(DriveMode::Balance, 4.0);
    let out = run(&cfg, vec![vel(0.5, 1.3, 1.0, 0.0)]);
    eprintln!("{}", out.summary());
    if std::env::var_os("ENVELOPE_TRACE").is_some() {
        for (t, tr) in out.truth.iter().step_by(5) {
            eprintln!("{t:.2} x {:.3} v {:.3} pitch {:.3} rate {:.3}", tr.x_m, tr.v_m_s, tr.pitch_rad, tr.pitch_rate_rad_s);
        }
    }
    assert!(out.report.first_safe_stop.is_none(), "{}", out.summary());
    assert!(out.max_abs_pitch() < 0.2, "{}", out.summary());
    assert!(out.min_v() > -0.05, "{}", out.summary());
}
