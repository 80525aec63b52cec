//! `lqr-recovery`: the thesis' LQR for balance, and a bang-bang push-recovery mode on the
//! firmware's set-point ramp for pushes the LQR cannot hold.
//!
//! # Why the LQR falls
//! In tractor mode the host's command is a wheel speed that the firmware slews at most at
//! `a_max` (2 m/s²) and its servos track ([`super::push_bound`]). The LQR designs a torque and
//! integrates it into a speed command (7.2) as if that torque drove the wheels: after a push it
//! asks for far more than `a_max`, its command runs ahead of the set-point the firmware is
//! really following (windup against the ramp), and when the pitch turns it is still commanding
//! speeds the set-point has not reached — the recovery comes late and the body falls onto its
//! support near 23 N·s. An MPC on the same torque model (`mpc-balance`) has the same blind spot.
//!
//! # The recovery law
//! With the wheels following the set-point, the pitch is a saddle driven by the set-point
//! acceleration `a`: `α̈ = ω² α − κ a` (module [`super::push_bound`]). Its time-optimal law to
//! upright rest for `|a| ≤ a_max` is bang-bang with the switching curve made of the two
//! full-acceleration orbits through the origin, `α̇ = Γ(α) = −sgn(α) ω √(α² + 2|α| α_a)`,
//! `α_a = κ a_max / ω²`: `a = +a_max` above the curve (`α̇ > Γ(α)`), `−a_max` below. It reaches
//! every state from which recovery is possible at all, so it recovers pushes up to the physical
//! bound (less the host's reaction delay), where a saturated linear law gives up earlier.
//!
//! The controller keeps its own estimate of the firmware's set-point (the ramp is
//! deterministic: `sp ← sp + clamp(v_c − sp, ±a_max dt)`), and in recovery commands
//! `sp ± 2 a_max dt`, so the ramp runs at full rate whatever the phase of the command within the
//! firmware's cycle. The switching curve uses `switch_fraction · α_a` (default 0.8): switching a
//! little early costs a few milliseconds of sliding along the curve; switching late overshoots,
//! and the robot's mass and centre of mass are only known to ±20 %.
//!
//! # Mode switching
//! - Balance (the LQR, exactly `lqr-regulator` with the same gains) while the divergent
//!   component `ξ = α + α̇/ω` stays below `enter_capture_rad`; its speed command is held within
//!   one ramp step of the set-point estimate, so it never winds up against the ramp (in normal
//!   balance it asks for far less than `a_max` and this never acts).
//! - Recovery (bang-bang) from `|ξ| > enter_capture_rad` until `|ξ| < exit_capture_rad` and
//!   `|α| < exit_pitch_rad`; then the LQR resumes with its (7.2) integrals at the set-point and,
//!   with `reanchor_position`, its position set-point where the robot is (a pushed robot stops
//!   where the push left it instead of driving back at once).
//!
//! The step is closed-form: a few microseconds, no solver, no allocation.

use rmp_model::Parameters;
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, positive};
use crate::controller::{ControlFault, Controller, ControllerEvent, Signal, check_observation};
use crate::observation::{Observation, VelocityCommand};
use crate::tractor::lqr::{LqrRegulator, LqrRegulatorConfig};
use crate::tractor::push_bound::PitchSaddle;

/// Configuration of [`LqrRecovery`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LqrRecoveryConfig {
    /// The balance law (the `lqr-regulator` settings).
    pub lqr: LqrRegulatorConfig,
    /// The firmware's set-point acceleration limit the recovery plans with, m/s² (the
    /// simulator's and the RMP's full acceleration scale: 2.0).
    pub setpoint_accel_m_s2: f64,
    /// Recovery starts when |α + α̇/ω| exceeds this, rad.
    pub enter_capture_rad: f64,
    /// Recovery ends when |α + α̇/ω| is below this, rad …
    pub exit_capture_rad: f64,
    /// … and |α| below this, rad.
    pub exit_pitch_rad: f64,
    /// The switching curve uses this fraction of the model's α_a (0 < f ≤ 1).
    pub switch_fraction: f64,
    /// After a recovery, hold the position where the robot is instead of the old set-point.
    pub reanchor_position: bool,
}

impl Default for LqrRecoveryConfig {
    fn default() -> Self {
        Self {
            lqr: LqrRegulatorConfig::default(),
            setpoint_accel_m_s2: 2.0,
            enter_capture_rad: 0.2,
            exit_capture_rad: 0.04,
            exit_pitch_rad: 0.04,
            switch_fraction: 0.8,
            reanchor_position: true,
        }
    }
}

impl LqrRecoveryConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        positive("setpoint_accel_m_s2", self.setpoint_accel_m_s2)?;
        positive("enter_capture_rad", self.enter_capture_rad)?;
        positive("exit_capture_rad", self.exit_capture_rad)?;
        positive("exit_pitch_rad", self.exit_pitch_rad)?;
        positive("switch_fraction", self.switch_fraction)?;
        if self.switch_fraction > 1.0 {
            return Err(ConfigError::invalid(
                "switch_fraction",
                format!("must be at most 1, got {}", self.switch_fraction),
            ));
        }
        if self.exit_capture_rad >= self.enter_capture_rad {
            return Err(ConfigError::invalid(
                "exit_capture_rad",
                format!(
                    "must be below enter_capture_rad ({}), got {}",
                    self.enter_capture_rad, self.exit_capture_rad
                ),
            ));
        }
        Ok(())
    }
}

/// The mode the controller is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Balance,
    Recovery,
}

/// LQR balance with a bang-bang push-recovery mode. Factory name `lqr-recovery`.
#[derive(Debug, Clone)]
pub struct LqrRecovery {
    cfg: LqrRecoveryConfig,
    lqr: LqrRegulator,
    saddle: PitchSaddle,
    /// α_a of the switching curve (with `switch_fraction`), rad.
    switch_pitch_rad: f64,
    max_v_m_s: f64,
    mode: Mode,
    setpoint_m_s: f64,
    last_time_s: Option<f64>,
    event: Option<ControllerEvent>,
    signals: [Signal; 5],
}

impl LqrRecovery {
    /// Design the controller for robot `params`.
    pub fn new(cfg: LqrRecoveryConfig, params: &Parameters) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let lqr = LqrRegulator::new(cfg.lqr, params).map_err(|e| e.within("lqr"))?;
        let saddle = PitchSaddle::of(params)?;
        Ok(Self {
            switch_pitch_rad: cfg.switch_fraction * saddle.held_pitch_rad(cfg.setpoint_accel_m_s2),
            max_v_m_s: cfg.lqr.limits.max_v_m_s,
            cfg,
            lqr,
            saddle,
            mode: Mode::Balance,
            setpoint_m_s: 0.0,
            last_time_s: None,
            event: None,
            signals: [
                ("recovery", 0.0),
                ("capture_rad", 0.0),
                ("setpoint_estimate_m_s", 0.0),
                ("v_c_m_s", 0.0),
                ("omega_c_rad_s", 0.0),
            ],
        })
    }

    /// The pitch model the recovery law uses.
    pub fn saddle(&self) -> &PitchSaddle {
        &self.saddle
    }

    /// The divergent component ξ = α + α̇/ω, rad.
    fn capture_rad(&self, obs: &Observation) -> f64 {
        obs.pitch_rad + obs.pitch_rate_rad_s / self.saddle.omega_rad_s
    }

    /// The bang-bang set-point acceleration's sign: +1 above the switching curve, −1 below.
    fn bang_sign(&self, obs: &Observation) -> f64 {
        let a = obs.pitch_rad;
        let curve = -a.signum()
            * self.saddle.omega_rad_s
            * (a * a + 2.0 * a.abs() * self.switch_pitch_rad).sqrt();
        if obs.pitch_rate_rad_s > curve {
            1.0
        } else {
            -1.0
        }
    }

    fn set_mode(&mut self, mode: Mode, obs: &Observation) {
        if mode == self.mode {
            return;
        }
        self.mode = mode;
        if mode == Mode::Balance {
            if self.cfg.reanchor_position {
                self.lqr.set_setpoint_x_m(obs.forward_displacement_m);
            }
            self.lqr
                .restart_at(VelocityCommand::new(self.setpoint_m_s, obs.yaw_rate_rad_s));
        }
        self.event = Some(ControllerEvent::PhaseChange {
            time_s: obs.time_s,
            phase: match mode {
                Mode::Balance => "balance",
                Mode::Recovery => "push-recovery",
            },
        });
    }
}

impl Controller for LqrRecovery {
    fn name(&self) -> &'static str {
        "lqr-recovery"
    }

    fn step(&mut self, obs: &Observation) -> Result<VelocityCommand, ControlFault> {
        let dt = check_observation(obs, self.last_time_s)?;
        if self.last_time_s.is_none() {
            self.setpoint_m_s = obs.forward_velocity_m_s;
        }
        self.last_time_s = Some(obs.time_s);
        let xi = self.capture_rad(obs);
        match self.mode {
            Mode::Balance if xi.abs() > self.cfg.enter_capture_rad => {
                self.set_mode(Mode::Recovery, obs);
            }
            Mode::Recovery
                if xi.abs() < self.cfg.exit_capture_rad
                    && obs.pitch_rad.abs() < self.cfg.exit_pitch_rad =>
            {
                self.set_mode(Mode::Balance, obs);
            }
            _ => {}
        }
        // One ramp step of the firmware's set-point over the period just ahead.
        let step_m_s = self.cfg.setpoint_accel_m_s2 * if dt > 0.0 { dt } else { self.cfg.lqr.dt_s };
        let lqr_cmd = self.lqr.step(obs)?;
        let cmd = match self.mode {
            Mode::Balance => {
                let v = lqr_cmd.v_m_s.clamp(
                    self.setpoint_m_s - 2.0 * step_m_s,
                    self.setpoint_m_s + 2.0 * step_m_s,
                );
                let cmd = VelocityCommand::new(v, lqr_cmd.omega_rad_s);
                if v != lqr_cmd.v_m_s {
                    self.lqr.restart_at(cmd);
                }
                cmd
            }
            Mode::Recovery => {
                let v = self.setpoint_m_s + self.bang_sign(obs) * 2.0 * step_m_s;
                let cmd = VelocityCommand::new(
                    v.clamp(-self.max_v_m_s, self.max_v_m_s),
                    lqr_cmd.omega_rad_s,
                );
                self.lqr.restart_at(cmd);
                cmd
            }
        };
        let d = cmd.v_m_s - self.setpoint_m_s;
        self.setpoint_m_s += d.clamp(-step_m_s, step_m_s);
        let vals = [
            f64::from(u8::from(self.mode == Mode::Recovery)),
            xi,
            self.setpoint_m_s,
            cmd.v_m_s,
            cmd.omega_rad_s,
        ];
        for (s, v) in self.signals.iter_mut().zip(vals) {
            s.1 = v;
        }
        Ok(cmd)
    }

    fn reset(&mut self) {
        self.lqr.reset();
        self.lqr.set_setpoint_x_m(self.cfg.lqr.setpoint_x_m);
        self.mode = Mode::Balance;
        self.setpoint_m_s = 0.0;
        self.last_time_s = None;
        self.event = None;
    }

    fn signals(&self) -> &[Signal] {
        &self.signals
    }

    fn take_event(&mut self) -> Option<ControllerEvent> {
        self.event.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_thresholds_are_named() {
        let p = Parameters::rmp100();
        let cfg = LqrRecoveryConfig {
            exit_capture_rad: 0.2,
            ..Default::default()
        };
        let e = LqrRecovery::new(cfg, &p).unwrap_err();
        assert!(e.to_string().contains("exit_capture_rad"), "{e}");
        let cfg = LqrRecoveryConfig {
            switch_fraction: 1.5,
            ..Default::default()
        };
        let e = LqrRecovery::new(cfg, &p).unwrap_err();
        assert!(e.to_string().contains("switch_fraction"), "{e}");
    }
}
