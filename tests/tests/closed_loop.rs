//! Closed loops of every rmp-control controller against the virtual RMP-100 (rmp-sim) through
//! the real CAN frames: 0x413 commands in, quantised status sets out, decoded by rmp-can,
//! odometry by rmp-model, commands through the safety filter. Thesis initial conditions (§6.1.1,
//! §6.2.1, §7.1.1) and others; bounds from the thesis' experiments (figures 6.5, 6.11, 6.18,
//! 7.4, 7.6), which include the balance loop's disturbances the simulator reproduces.
#![allow(clippy::field_reassign_with_default)]

use rmp_can::{Command, RawFrame, RmpStatus, StatusAssembler};
use rmp_control::factory::build;
use rmp_control::{CommandLimits, Controller, Observation, SafetyFilter, VelocityCommand};
use rmp_model::{DiffDrive, Odometry, Pose};
use rmp_sim::{GroundTruth, OperationalMode, SimConfig, Simulator, TxItem};

const CYCLE_NS: u64 = 10_000_000;

struct Host {
    sim: Simulator,
    assembler: StatusAssembler,
    odometry: Odometry,
    filter: SafetyFilter,
    pending: Option<RawFrame>,
    k: u64,
}

fn observation(t_s: f64, pose: Pose, s: &RmpStatus) -> Observation {
    Observation {
        time_s: t_s,
        pose,
        forward_velocity_m_s: 0.5 * (s.left_wheel_velocity_m_s + s.right_wheel_velocity_m_s),
        yaw_rate_rad_s: s.yaw_rate_rad_s,
        pitch_rad: s.pitch_rad,
        pitch_rate_rad_s: s.pitch_rate_rad_s,
        left_wheel_velocity_m_s: s.left_wheel_velocity_m_s,
        right_wheel_velocity_m_s: s.right_wheel_velocity_m_s,
        forward_displacement_m: s.fore_aft_displacement_m,
    }
}

impl Host {
    fn new(mode: OperationalMode, start: Pose, pitch_rad: f64) -> Self {
        let mut config = SimConfig::default();
        config.firmware.initial_mode = mode;
        config.initial.x_m = start.x_m;
        config.initial.y_m = start.y_m;
        config.initial.heading_rad = start.theta_rad;
        config.initial.pitch_rad = pitch_rad;
        Self::with_config(config)
    }

    /// A host on a simulator of any configuration (robot, faults), starting at its initial pose.
    fn with_config(config: SimConfig) -> Self {
        let mode = config.firmware.initial_mode;
        let start = Pose::new(
            config.initial.x_m,
            config.initial.y_m,
            config.initial.heading_rad,
        );
        let sim = Simulator::new(config, 7).expect("valid sim config");
        let platform = *sim.platform();
        let drive = DiffDrive::from_parameters(&sim.config().robot).expect("valid robot");
        Self {
            assembler: StatusAssembler::new(platform),
            odometry: Odometry::new(drive, start),
            // The limits the runtime's filter applies in this mode (derived from the robot).
            filter: SafetyFilter::new(match mode {
                OperationalMode::Balance => CommandLimits::balance(&sim.config().robot),
                OperationalMode::Tractor => CommandLimits::tractor(&sim.config().robot),
            })
            .expect("limits"),
            pending: None,
            sim,
            k: 0,
        }
    }

    /// One 10 ms cycle: deliver the last command, advance, run the controller on every
    /// complete status set. Returns the filtered command of the cycle, if any.
    fn cycle(&mut self, ctl: &mut dyn Controller) -> Option<VelocityCommand> {
        if let Some(f) = self.pending.take() {
            self.sim.receive(&f).expect("command frame accepted");
        }
        self.k += 1;
        self.sim
            .advance_to_ns(self.k * CYCLE_NS)
            .expect("monotonic time");
        let platform = *self.sim.platform();
        let mut out = None;
        while let Some(tx) = self.sim.poll_transmit() {
            if let TxItem::Frame(f) = tx.item
                && let Some(s) = self.assembler.push(&f).status
            {
                let pose = self
                    .odometry
                    .update_totals(s.left_wheel_displacement_m, s.right_wheel_displacement_m)
                    .expect("odometry step");
                let obs = observation(tx.at_s(), pose, &s);
                let cmd = ctl.step(&obs).expect("controller fault");
                let filtered = self.filter.apply(obs.time_s, cmd);
                assert!(filtered.fault.is_none());
                self.pending = Some(
                    Command::new(filtered.command.v_m_s, filtered.command.omega_rad_s)
                        .encode(&platform)
                        .to_raw(),
                );
                out = Some(filtered.command);
            }
        }
        out
    }

    fn truth(&self) -> GroundTruth {
        self.sim.truth()
    }
}

fn run(
    name: &str,
    toml: Option<&str>,
    mode: OperationalMode,
    start: Pose,
    pitch_rad: f64,
    seconds: f64,
) -> (Vec<GroundTruth>, Box<dyn Controller>) {
    let mut host = Host::new(mode, start, pitch_rad);
    let params = host.sim.config().robot;
    let mut ctl = build(name, toml, &params).expect("controller builds");
    let mut truth = Vec::new();
    for _ in 0..(seconds * 100.0) as usize {
        host.cycle(ctl.as_mut());
        let t = host.truth();
        // Never on the support, and in balance mode the firmware never gives up balancing (it
        // drops to tractor when the body leans too far or the position error grows too large:
        // a controller that only "tracks" after that has failed).
        assert!(
            !t.in_contact,
            "{name}: fell onto the support at {} s",
            t.time_ns as f64 * 1e-9
        );
        assert_eq!(
            host.sim.firmware().mode(),
            mode,
            "{name}: the firmware left {mode:?} mode at {} s",
            t.time_ns as f64 * 1e-9
        );
        truth.push(t);
    }
    (truth, ctl)
}

fn wrap(a: f64) -> f64 {
    rmp_model::wrap_angle_rad(a)
}

#[test]
fn oriolo_regulator_reaches_the_posture_in_the_simulator() {
    for start in [Pose::new(-1.0, 1.0, 0.0), Pose::new(1.5, -0.5, 2.0)] {
        let (tr, _) = run(
            "oriolo-regulator",
            None,
            OperationalMode::Balance,
            start,
            0.0,
            60.0,
        );
        let end = tr.last().expect("ran").pose;
        let d = end.x_m.hypot(end.y_m);
        println!(
            "sim oriolo-regulator from {start:?}: |p| = {d:.3} m, θ = {:.3} rad",
            wrap(end.theta_rad)
        );
        // Thesis experiment (figure 6.5): small errors relative to the platform; we ask 5 cm and
        // 0.05 rad of the final posture (odometry drift and the balance loop included).
        assert!(d < 0.05, "from {start:?}: {d}");
        assert!(
            wrap(end.theta_rad).abs() < 0.05,
            "from {start:?}: θ {}",
            end.theta_rad
        );
    }
}

#[test]
fn tanner_regulator_reaches_the_origin_in_the_simulator() {
    for start in [Pose::new(-1.0, 1.0, 0.0), Pose::new(0.8, 1.2, -1.0)] {
        let (tr, _) = run(
            "tanner-regulator",
            None,
            OperationalMode::Balance,
            start,
            0.0,
            100.0,
        );
        let end = tr.last().expect("ran").pose;
        let d = end.x_m.hypot(end.y_m);
        println!(
            "sim tanner-regulator from {start:?}: |p| = {d:.3} m, θ = {:.3} rad",
            wrap(end.theta_rad)
        );
        // Thesis experiment (figure 6.11): x within 0.02 m, θ ≈ 0 after ~110 s (the final
        // heading alignment stops at 2 cm).
        assert!(d < 0.05, "from {start:?}: {d}");
        assert!(
            wrap(end.theta_rad).abs() < 0.05,
            "from {start:?}: θ {}",
            end.theta_rad
        );
    }
}

fn circle(t: f64) -> (f64, f64) {
    let w0 = 2.0 * core::f64::consts::PI / 15.0;
    ((w0 * t).sin(), 1.0 - (w0 * t).cos())
}

#[test]
fn trackers_lock_onto_the_circle_in_the_simulator() {
    for name in ["oriolo-tracker", "mpc-tracker"] {
        for start in [Pose::new(0.0, 0.0, 0.0), Pose::new(-0.4, 0.3, 1.0)] {
            let toml = (name == "mpc-tracker").then_some("max_solve_time_s = 60.0");
            let (tr, ctl) = run(name, toml, OperationalMode::Balance, start, 0.0, 45.0);
            let mut worst: f64 = 0.0;
            let mut sq = 0.0;
            let from = 1500;
            for (k, t) in tr.iter().enumerate().skip(from) {
                let (xd, yd) = circle((k + 1) as f64 * 0.01);
                let e = (t.pose.x_m - xd).hypot(t.pose.y_m - yd);
                worst = worst.max(e);
                sq += e * e;
            }
            let rms = (sq / (tr.len() - from) as f64).sqrt();
            let max_pitch_deg = tr
                .iter()
                .map(|t| t.pitch_rad.abs())
                .fold(0.0, f64::max)
                .to_degrees();
            println!(
                "sim {name} from {start:?}: after one period RMS {rms:.2e} m, worst {worst:.2e} m, max |pitch| {max_pitch_deg:.1}°; {:?}",
                ctl.signals().last()
            );
            // Starting at rest, the lean that gets the robot going stays well short of the
            // support (15°).
            assert!(
                max_pitch_deg < 11.0,
                "{name} from {start:?}: max |pitch| {max_pitch_deg}°"
            );
            // Thesis experiment (figure 6.18): errors within ±0.2 m (x) and ±0.1 m (y).
            assert!(
                rms < 0.05 && worst < 0.15,
                "{name} from {start:?}: rms {rms}, worst {worst}"
            );
        }
    }
}

#[test]
fn tractor_lqr_balances_from_the_thesis_start_and_returns_x() {
    // q(0) = [0, 0.0174, 0.0349]: θ = 1°, α = 2° (§7.1.1).
    let (tr, _) = run(
        "lqr-regulator",
        None,
        OperationalMode::Tractor,
        Pose::new(0.0, 0.0, 0.0174),
        0.0349,
        30.0,
    );
    let late_pitch = tr[1000..]
        .iter()
        .map(|t| t.pitch_rad.abs())
        .fold(0.0, f64::max);
    let end = tr.last().expect("ran");
    println!(
        "sim lqr-regulator: max |α| after 10 s {:.3}°, x {:.3} m, θ {:.4} rad",
        late_pitch.to_degrees(),
        end.forward_m,
        end.pose.theta_rad
    );
    // Figure 7.4: α within ±0.5° of upright, θ within ±0.25°; x settles near 0.05 m.
    assert!(late_pitch < 0.5f64.to_radians());
    assert!(end.pose.theta_rad.abs() < 0.25f64.to_radians());
    assert!(end.forward_m.abs() < 0.1);
}

#[test]
fn tractor_integral_lqr_balances_from_minus_ten_degrees() {
    for pitch in [-10f64.to_radians(), 6f64.to_radians()] {
        let (tr, _) = run(
            "lqr-integral",
            None,
            OperationalMode::Tractor,
            Pose::new(0.0, 0.0, 0.0),
            pitch,
            30.0,
        );
        let late_pitch = tr[500..]
            .iter()
            .map(|t| t.pitch_rad.abs())
            .fold(0.0, f64::max);
        let late_x = tr[2000..]
            .iter()
            .map(|t| t.forward_m.abs())
            .fold(0.0, f64::max);
        println!(
            "sim lqr-integral from {:.0}°: max |α| after 5 s {:.3}°, max |x| after 20 s {late_x:.3} m",
            pitch.to_degrees(),
            late_pitch.to_degrees()
        );
        // Figure 7.6: ±0.5° about upright after ~2 s, x back within ±0.01 m after ~5 s. Both hold
        // here (measured from −10° / 6°: 0.23° / 0.18° after 5 s, 0.003 m after 20 s).
        assert!(
            late_pitch < 0.5f64.to_radians(),
            "{:.3}°",
            late_pitch.to_degrees()
        );
        assert!(late_x < 0.01, "{late_x:.4} m");
    }
}

#[test]
fn tractor_lqr_tracker_and_mpc_balance_in_the_simulator() {
    let (tr, _) = run(
        "lqr-tracker",
        None,
        OperationalMode::Tractor,
        Pose::new(0.0, 0.0, 0.0),
        0.0,
        30.0,
    );
    let w0 = 2.0 * core::f64::consts::PI / 15.0;
    let end = tr.last().expect("ran");
    let t_end = tr.len() as f64 * 0.01;
    println!(
        "sim lqr-tracker: x_r {:.3} vs {:.3} m, θ {:.3} vs {:.3} rad",
        end.forward_m,
        w0 * t_end,
        end.pose.theta_rad,
        w0 * t_end
    );
    assert!((end.forward_m - w0 * t_end).abs() < 0.2);
    assert!((end.pose.theta_rad - w0 * t_end).abs() < 0.1);

    let (tr, ctl) = run(
        "mpc-balance",
        Some("max_solve_time_s = 60.0"),
        OperationalMode::Tractor,
        Pose::new(0.0, 0.0, 0.0174),
        0.0349,
        20.0,
    );
    let late_pitch = tr[1000..]
        .iter()
        .map(|t| t.pitch_rad.abs())
        .fold(0.0, f64::max);
    let fallbacks = ctl
        .signals()
        .iter()
        .find(|(n, _)| *n == "fallbacks")
        .map(|(_, v)| *v);
    println!(
        "sim mpc-balance: max |α| after 10 s {:.3}°, fallbacks {fallbacks:?}",
        late_pitch.to_degrees()
    );
    assert!(late_pitch < 0.5f64.to_radians());
    // No solve may fall back to the LQR here (the time limit is lifted): a fallback is a
    // solver failure, not a timing artefact.
    assert_eq!(fallbacks, Some(0.0), "mpc-balance fell back to the LQR");
}

/// How a push test's robot differs from the default: the body's mass and centre-of-mass
/// distance as factors.
#[derive(Clone, Copy, Debug)]
struct Variant {
    mass: f64,
    com: f64,
}

const NOMINAL: Variant = Variant {
    mass: 1.0,
    com: 1.0,
};

/// Cycles of a push run: 10 s.
const PUSH_RUN_CYCLES: usize = 1000;

/// Tractor mode, upright at rest, a forward push of `impulse_n_s` at 2 s, 10 s in all: the
/// ground truth of every cycle up to the first touch of the support, and whether it touched.
fn push_run(name: &str, impulse_n_s: f64, v: Variant) -> (Vec<GroundTruth>, bool) {
    let mut config = SimConfig::default();
    config.firmware.initial_mode = OperationalMode::Tractor;
    config.robot.pendulum.mass_kg *= v.mass;
    config.robot.pendulum.com_distance_m *= v.com;
    config.faults = vec![format!("impulse@2={impulse_n_s}")];
    let mut host = Host::with_config(config);
    // The controller is designed for the nominal robot: the variant is the plant's alone.
    let mut ctl = build(name, None, &rmp_model::Parameters::rmp100()).expect("controller builds");
    let mut truth = Vec::new();
    for _ in 0..PUSH_RUN_CYCLES {
        host.cycle(ctl.as_mut());
        let t = host.truth();
        truth.push(t);
        if t.in_contact {
            return (truth, true);
        }
    }
    (truth, false)
}

/// Push recovery (issue 25): `lqr-recovery` holds pushes the LQR cannot, on the default robot
/// and with the body's mass ±20 % and its centre-of-mass distance ±15 % (the controller knows
/// only the nominal robot). Each point is also run with `lqr-regulator`, which must touch the
/// support there, so the test bites. The points: just above the LQR's largest, and 90 % of the
/// bound for any controller (rmp-control's `push_bound`: 28.9, 25.0, 32.7, 29.1, 28.8 N·s).
#[test]
fn lqr_recovery_holds_pushes_the_lqr_cannot() {
    let cases = [
        (NOMINAL, [21.5, 26.0]),
        (
            Variant {
                mass: 0.8,
                com: 1.0,
            },
            [18.5, 22.5],
        ),
        (
            Variant {
                mass: 1.2,
                com: 1.0,
            },
            [24.5, 29.5],
        ),
        (
            Variant {
                mass: 1.0,
                com: 0.85,
            },
            [21.5, 26.5],
        ),
        (
            Variant {
                mass: 1.0,
                com: 1.15,
            },
            [21.5, 26.0],
        ),
    ];
    for (v, points) in cases {
        for j in points {
            let (lqr, lqr_fell) = push_run("lqr-regulator", j, v);
            let (rec, rec_fell) = push_run("lqr-recovery", j, v);
            let peak =
                |tr: &[GroundTruth]| tr.iter().map(|t| t.pitch_rad.abs()).fold(0.0, f64::max);
            println!(
                "{v:?} push {j} N·s: lqr-regulator fell {lqr_fell} (max |α| {:.3}), lqr-recovery fell {rec_fell} (max |α| {:.3})",
                peak(&lqr),
                peak(&rec)
            );
            assert!(
                lqr_fell,
                "{v:?} {j} N·s: the LQR held (the test would not bite)"
            );
            assert!(!rec_fell, "{v:?} {j} N·s: lqr-recovery touched the support");
            let end = rec.last().expect("ran");
            // Upright and nearly stopped 8 s after the push (the LQR brakes from up to 1 m/s).
            assert!(
                end.pitch_rad.abs() < 0.02 && end.velocity_m_s.abs() < 0.2,
                "{v:?} {j} N·s: not settled at the end: {end:?}"
            );
        }
    }
    for j in [-26.0, 10.0] {
        let (_, fell) = push_run("lqr-recovery", j, NOMINAL);
        assert!(!fell, "{j} N·s: lqr-recovery touched the support");
    }
}

/// The recovery is deterministic: the same push twice gives the same run bit for bit.
#[test]
fn lqr_recovery_push_runs_repeat_bit_for_bit() {
    let bits = |tr: &[GroundTruth]| {
        tr.iter()
            .flat_map(|t| {
                [
                    t.pitch_rad.to_bits(),
                    t.forward_m.to_bits(),
                    t.velocity_m_s.to_bits(),
                ]
            })
            .collect::<Vec<u64>>()
    };
    let (a, _) = push_run("lqr-recovery", 26.0, NOMINAL);
    let (b, _) = push_run("lqr-recovery", 26.0, NOMINAL);
    assert_eq!(a.len(), PUSH_RUN_CYCLES);
    assert_eq!(bits(&a), bits(&b));
}
