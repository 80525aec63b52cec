//! One case run and measured: `rmp run`'s own path ([`run::prepare_config`] on the case's
//! `rmp run` arguments, then [`run::drive`], the executor, supervisor and simulator of every
//! virtual-time run) with the simulator's bus wrapped in a [`MeteredBus`] that reads the
//! ground truth after each cycle's `sync`: whether the body touched its support or the floor,
//! |pitch|, wheel torque and speed, mechanical energy, settling, the pitch envelope.

use std::path::Path;
use std::sync::{Arc, Mutex};

use rmp_can::RawFrame;
use rmp_runtime::bus::sim::SimBus;
use rmp_runtime::bus::{Bus, BusEvent, RecvError, SendError, Truth};
use rmp_runtime::clock::VirtualClock;
use rmp_runtime::executor::RunEnd;

use super::cases::{Case, Plan};
use crate::cmd::run::{self, BusChoice, RunOptions};

/// Width of a pitch-envelope bin, s.
pub const ENVELOPE_BIN_S: f64 = 0.05;

/// How a case ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Outcome {
    /// Upright at the end, no safe stop (the body may have touched its support and come back:
    /// `support_contact_s`).
    Stood,
    /// The supervisor's fall or pitch-limit stop, or the body lying on its support or the floor
    /// at the end: what `rmp run` reports as a fall.
    Fell,
    /// The supervisor stopped the robot (without a fall).
    SafeStop,
    /// The robot never armed.
    StartupFailed,
}

impl Outcome {
    /// Its name in the table.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Stood => "stood",
            Outcome::Fell => "fell",
            Outcome::SafeStop => "safe-stop",
            Outcome::StartupFailed => "startup-failed",
        }
    }

    /// The outcome a table names.
    pub fn parse(s: &str) -> Option<Outcome> {
        [
            Outcome::Stood,
            Outcome::Fell,
            Outcome::SafeStop,
            Outcome::StartupFailed,
        ]
        .into_iter()
        .find(|o| o.as_str() == s)
    }
}

/// What one case measured (a row of the table).
#[derive(Debug, Clone, PartialEq)]
pub struct CaseMetrics {
    /// How it ended.
    pub outcome: Outcome,
    /// The first safe stop's reason (or, for a fall without one, `contact`).
    pub cause: String,
    /// When the supervisor first safe-stopped the robot, s.
    pub safe_stop_s: Option<f64>,
    /// When the body first touched its support or the floor, s (a case can recover from it).
    pub support_contact_s: Option<f64>,
    /// Max |pitch| of the truth, rad.
    pub max_abs_pitch_rad: f64,
    /// Tracking error (estimate vs reference), RMS, m (trackers only).
    pub tracking_rms_m: Option<f64>,
    /// Max, m.
    pub tracking_max_m: Option<f64>,
    /// Max over the second half, m.
    pub tracking_max_second_half_m: Option<f64>,
    /// From the first disturbance (or the start) until |pitch| stayed within the settle
    /// band, s; `None` for a case that did not stand.
    pub settling_s: Option<f64>,
    /// Max |wheel torque|, N·m (at the wheel).
    pub peak_torque_nm: f64,
    /// Max |wheel rim speed|, m/s.
    pub peak_wheel_speed_m_s: f64,
    /// ∫ Σ|τ·ω| dt over both wheels, sampled each cycle, J.
    pub energy_j: f64,
}

/// The per-bin min and max of the true pitch, rad (NaN: no sample).
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    /// Minimum per bin.
    pub min: Vec<f64>,
    /// Maximum per bin.
    pub max: Vec<f64>,
}

impl Envelope {
    /// An empty envelope over `duration_s`.
    pub fn new(duration_s: f64) -> Self {
        let n = (duration_s / ENVELOPE_BIN_S).ceil() as usize + 1;
        Self {
            min: vec![f64::NAN; n],
            max: vec![f64::NAN; n],
        }
    }

    fn add(&mut self, t_s: f64, pitch: f64) {
        let i = ((t_s / ENVELOPE_BIN_S).floor().max(0.0) as usize).min(self.min.len() - 1);
        self.min[i] = self.min[i].min(pitch);
        self.max[i] = self.max[i].max(pitch);
    }

    /// Widens this envelope by `other` (order-free: min and max are exact).
    pub fn merge(&mut self, other: &Envelope) {
        for (a, b) in self.min.iter_mut().zip(&other.min) {
            *a = a.min(*b);
        }
        for (a, b) in self.max.iter_mut().zip(&other.max) {
            *a = a.max(*b);
        }
    }
}

/// The truth accumulated over a run.
#[derive(Debug, Clone)]
struct Meter {
    duration_s: f64,
    disturbance_s: f64,
    band_rad: f64,
    wheel_radius_m: f64,
    last_t_s: f64,
    contact_s: Option<f64>,
    in_contact_at_end: bool,
    max_abs_pitch_rad: f64,
    peak_torque_nm: f64,
    peak_speed_m_s: f64,
    energy_j: f64,
    last_out_of_band_s: Option<f64>,
    envelope: Envelope,
}

impl Meter {
    fn observe(&mut self, t_s: f64, g: &rmp_sim::GroundTruth) {
        // The controlled stop after the run's duration is not part of the case.
        if t_s > self.duration_s + 1e-9 {
            return;
        }
        if g.in_contact && self.contact_s.is_none() {
            self.contact_s = Some(t_s);
        }
        self.in_contact_at_end = g.in_contact;
        let p = g.pitch_rad;
        self.max_abs_pitch_rad = self.max_abs_pitch_rad.max(p.abs());
        let dt = (t_s - self.last_t_s).max(0.0);
        self.last_t_s = t_s;
        for w in 0..2 {
            let tau = g.wheel_torque_nm[w];
            let v = g.wheel_velocity_m_s[w];
            self.peak_torque_nm = self.peak_torque_nm.max(tau.abs());
            self.peak_speed_m_s = self.peak_speed_m_s.max(v.abs());
            self.energy_j += (tau * v / self.wheel_radius_m).abs() * dt;
        }
        if t_s >= self.disturbance_s && p.abs() > self.band_rad {
            self.last_out_of_band_s = Some(t_s);
        }
        self.envelope.add(t_s, p);
    }
}

/// The simulator's bus, measuring the truth after each `sync` (every other call passed on).
#[derive(Debug)]
pub struct MeteredBus {
    inner: SimBus,
    meter: Meter,
    out: Arc<Mutex<Option<Meter>>>,
}

impl Bus for MeteredBus {
    fn describe(&self) -> &str {
        self.inner.describe()
    }
    fn sync(&mut self, t_s: f64) {
        self.inner.sync(t_s);
        let g = self.inner.simulator().truth();
        self.meter.observe(t_s, &g);
    }
    fn try_recv(&mut self) -> Result<Option<BusEvent>, RecvError> {
        self.inner.try_recv()
    }
    fn try_send(&mut self, frame: &RawFrame) -> Result<(), SendError> {
        self.inner.try_send(frame)
    }
    fn last_receive_time(&self) -> Option<std::time::SystemTime> {
        self.inner.last_receive_time()
    }
    fn receive_times_are_arrivals(&self) -> bool {
        self.inner.receive_times_are_arrivals()
    }
    fn wait_readable(&mut self, timeout: std::time::Duration) -> bool {
        self.inner.wait_readable(timeout)
    }
    fn truth(&self) -> Option<Truth> {
        self.inner.truth()
    }
}

impl Drop for MeteredBus {
    fn drop(&mut self) {
        if let Ok(mut slot) = self.out.lock() {
            *slot = Some(self.meter.clone());
        }
    }
}

/// A case's measurements and its pitch envelope.
#[derive(Debug, Clone)]
pub struct CaseResult {
    /// The row.
    pub metrics: CaseMetrics,
    /// Its envelope.
    pub envelope: Envelope,
}

/// Runs `case` of `plan` in virtual time; with `log`, writes its MCAP there.
pub fn run_case(plan: &Plan, case: &Case, log: Option<&Path>) -> Result<CaseResult, String> {
    let at = |e: String| format!("case {} ({}): {e}", case.index, case.command_line(plan));
    let cfg = run::prepare_config(&case.run_args(plan)).map_err(|e| at(e.to_string()))?;
    run::check_controller_mode(&cfg.run.controller, cfg.run.mode).map_err(|e| at(e.to_string()))?;
    let sim = run::build_sim(&cfg).map_err(|e| at(e.to_string()))?;
    let duration_s = plan.spec.duration_s;
    let out = Arc::new(Mutex::new(None));
    let bus = MeteredBus {
        meter: Meter {
            duration_s,
            disturbance_s: Plan::disturbance_s(case),
            band_rad: plan.spec.settle_band_rad,
            wheel_radius_m: sim.config().robot.wheel_radius_m,
            last_t_s: 0.0,
            contact_s: None,
            in_contact_at_end: false,
            max_abs_pitch_rad: 0.0,
            peak_torque_nm: 0.0,
            peak_speed_m_s: 0.0,
            energy_j: 0.0,
            last_out_of_band_s: None,
            envelope: Envelope::new(duration_s),
        },
        inner: SimBus::new(sim),
        out: Arc::clone(&out),
    };
    let opts = RunOptions {
        bus: BusChoice::Sim,
        realtime: false,
        log_path: log.map(Path::to_path_buf),
        overwrite_log: true,
        progress: false,
        signals: false,
        duration_s: Some(duration_s),
        live: None,
        wait_for_robot: false,
    };
    let outcome = run::drive(bus, VirtualClock::new(), &cfg, &opts, "virtual")
        .map_err(|e| at(e.to_string()))?;
    if let Some(e) = outcome.log_error {
        return Err(at(format!("log: {e}")));
    }
    let meter = out
        .lock()
        .ok()
        .and_then(|mut m| m.take())
        .ok_or_else(|| at("the bus gave no measurements back".into()))?;
    Ok(metrics_of(&outcome.report, meter))
}

fn metrics_of(r: &rmp_runtime::executor::RunReport, m: Meter) -> CaseResult {
    use rmp_runtime::supervisor::SafeStopReason;
    let stop = r.first_safe_stop.filter(|(t, _)| *t <= m.duration_s + 1e-9);
    let fall_stop = matches!(
        stop,
        Some((
            _,
            SafeStopReason::Fall { .. } | SafeStopReason::PitchLimit { .. }
        ))
    );
    let (outcome, cause) = match (r.end, stop) {
        (RunEnd::StartupFailed(e), _) => (Outcome::StartupFailed, e.to_string()),
        (_, Some((_, s))) if fall_stop => (Outcome::Fell, s.to_string()),
        (_, Some((_, s))) => (Outcome::SafeStop, s.to_string()),
        (_, None) if m.in_contact_at_end => (Outcome::Fell, "on its support".to_string()),
        (_, None) => (Outcome::Stood, String::new()),
    };
    let mo = &r.motion;
    let tracked = mo.tracked_cycles > 0;
    let track = |v: f64| (tracked && v.is_finite()).then_some(v);
    let settling_s = (outcome == Outcome::Stood).then(|| {
        m.last_out_of_band_s
            .map_or(0.0, |t| (t - m.disturbance_s).max(0.0))
    });
    CaseResult {
        metrics: CaseMetrics {
            outcome,
            cause,
            safe_stop_s: stop.map(|(t, _)| t),
            support_contact_s: m.contact_s,
            max_abs_pitch_rad: m.max_abs_pitch_rad,
            tracking_rms_m: track(mo.tracking_rms_m),
            tracking_max_m: track(mo.tracking_max_m),
            tracking_max_second_half_m: track(mo.tracking_max_second_half_m),
            settling_s,
            peak_torque_nm: m.peak_torque_nm,
            peak_wheel_speed_m_s: m.peak_speed_m_s,
            energy_j: m.energy_j,
        },
        envelope: m.envelope,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn envelopes_merge_in_any_order() {
        let mut a = Envelope::new(0.1);
        a.add(0.0, 0.1);
        let mut b = Envelope::new(0.1);
        b.add(0.0, -0.2);
        b.add(0.06, 0.3);
        let mut ab = a.clone();
        ab.merge(&b);
        let mut ba = b.clone();
        ba.merge(&a);
        assert_eq!(ab.min[0], -0.2);
        assert_eq!(ab.max[0], 0.1);
        assert_eq!(ab.min[1].to_bits(), ba.min[1].to_bits());
        assert!(ab.min[2].is_nan());
    }
}
