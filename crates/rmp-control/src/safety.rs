//! The safety filter every controller's output passes through before it is encoded: saturation
//! to the command limits, a rate limit, and NaN/±inf → 0.
//!
//! The limits come from the model ([`rmp_model::envelope`]), per operational mode:
//! [`CommandLimits::balance`] is what a balancing robot can follow (its acceleration bounded by
//! the lean it needs, `a = m_p g l_p sin α / (m_p l_p cos α + m11 r)` from (4.4)), and
//! [`CommandLimits::tractor`] what a tractor-mode balance loop may command (the platform limits
//! of table 4.1 and a share of the peak torque). [`CommandLimits::RMP100`] keeps the old
//! platform-table limits that the thesis' controllers use internally.

use serde::{Deserialize, Serialize};

use rmp_model::{Envelope, EnvelopeMargins, Parameters};

use crate::config::{ConfigError, positive};
use crate::observation::VelocityCommand;

/// Limits enforced by the [`SafetyFilter`] (and used as hard constraints by the MPCs and as the
/// feasibility check of trajectories). Its `Default` is [`CommandLimits::balance`] of the
/// RMP-100 (≈ 1.93 m/s, 1.69 rad/s, 0.51 m/s², 7.9 rad/s²).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandLimits {
    /// Largest |v_c| (m/s). RMP-100: 2.8 (table 4.1).
    pub max_v_m_s: f64,
    /// Largest |ω_c| (rad/s). RMP-100: 2.5 (table 4.1).
    pub max_omega_rad_s: f64,
    /// Largest |dv_c/dt| (m/s²).
    pub max_accel_m_s2: f64,
    /// Largest |dω_c/dt| (rad/s²).
    pub max_yaw_accel_rad_s2: f64,
}

impl Default for CommandLimits {
    fn default() -> Self {
        Self::balance(&Parameters::rmp100())
    }
}

impl From<Envelope> for CommandLimits {
    fn from(e: Envelope) -> Self {
        Self {
            max_v_m_s: e.max_v_m_s,
            max_omega_rad_s: e.max_omega_rad_s,
            max_accel_m_s2: e.max_accel_m_s2,
            max_yaw_accel_rad_s2: e.max_yaw_accel_rad_s2,
        }
    }
}

impl CommandLimits {
    /// What a balancing robot `p` can follow, with the default margins
    /// ([`Envelope::balance`]): the limits of self-balance mode's commands, and of the reference
    /// a tractor-mode controller that balances the robot follows.
    pub fn balance(p: &Parameters) -> Self {
        Envelope::balance(p, &EnvelopeMargins::DEFAULT).into()
    }

    /// What a tractor-mode balance loop may command to the wheel servos of robot `p`
    /// ([`Envelope::tractor_command`]).
    pub fn tractor(p: &Parameters) -> Self {
        Envelope::tractor_command(p, &EnvelopeMargins::DEFAULT).into()
    }

    /// Each limit the smaller of `self`'s and `other`'s.
    pub fn min(&self, other: &Self) -> Self {
        Self {
            max_v_m_s: self.max_v_m_s.min(other.max_v_m_s),
            max_omega_rad_s: self.max_omega_rad_s.min(other.max_omega_rad_s),
            max_accel_m_s2: self.max_accel_m_s2.min(other.max_accel_m_s2),
            max_yaw_accel_rad_s2: self.max_yaw_accel_rad_s2.min(other.max_yaw_accel_rad_s2),
        }
    }

    /// The RMP-100's platform limits (table 4.1) with rate limits of 5 m/s² and 10 rad/s²: the
    /// thesis' controllers' own defaults. Not what a balancing robot can follow (5 m/s² needs a
    /// lean of ≈ 1.2 rad): the executor's filter applies [`CommandLimits::balance`] or
    /// [`CommandLimits::tractor`] after them.
    pub const RMP100: Self = Self {
        max_v_m_s: 2.8,
        max_omega_rad_s: 2.5,
        max_accel_m_s2: 5.0,
        max_yaw_accel_rad_s2: 10.0,
    };

    /// Every limit finite and > 0.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("max_v_m_s", self.max_v_m_s)?;
        positive("max_omega_rad_s", self.max_omega_rad_s)?;
        positive("max_accel_m_s2", self.max_accel_m_s2)?;
        positive("max_yaw_accel_rad_s2", self.max_yaw_accel_rad_s2)?;
        Ok(())
    }
}

/// Why the filter had to replace a command component.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SafetyFault {
    /// v_c was NaN or ±inf (the target became 0).
    #[error("commanded velocity was not finite")]
    NonFiniteVelocity,
    /// ω_c was NaN or ±inf (the target became 0).
    #[error("commanded yaw rate was not finite")]
    NonFiniteYawRate,
    /// Both components were non-finite.
    #[error("commanded velocity and yaw rate were not finite")]
    NonFiniteBoth,
}

/// The filtered command with what the filter did to it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Filtered {
    /// The command to send.
    pub command: VelocityCommand,
    /// Set if a non-finite component was replaced by 0 (a fault the executor must report).
    pub fault: Option<SafetyFault>,
    /// A component was clipped to the magnitude limit.
    pub saturated: bool,
    /// A component was clipped by the rate limit.
    pub rate_limited: bool,
}

/// Saturation + rate limit + NaN guard, stateful (it remembers the last output and its time).
///
/// Order: non-finite components become a target of 0 (and a fault is reported), the target is
/// saturated to ±max, and the output moves from the previous output towards the target by at
/// most `max_rate · dt`. A non-finite command therefore ramps the robot down at the rate limit
/// rather than stepping to zero, which is the gentler stop for a balancing robot; the supervisor
/// decides what happens next. The first call after construction or [`SafetyFilter::reset`]
/// assumes the previous output was zero (robot at rest).
#[derive(Debug, Clone)]
pub struct SafetyFilter {
    limits: CommandLimits,
    /// The limits it was built with: a run-time change may lower the speed limits, never
    /// raise them above these.
    configured: CommandLimits,
    last: VelocityCommand,
    last_time_s: Option<f64>,
}

impl SafetyFilter {
    /// A filter with validated limits.
    pub fn new(limits: CommandLimits) -> Result<Self, ConfigError> {
        limits.validate()?;
        Ok(Self {
            limits,
            configured: limits,
            last: VelocityCommand::ZERO,
            last_time_s: None,
        })
    }

    /// The limits in force.
    pub fn limits(&self) -> &CommandLimits {
        &self.limits
    }

    /// The limits it was built with (the configuration's).
    pub fn configured_limits(&self) -> &CommandLimits {
        &self.configured
    }

    /// Sets the speed limits at run time (a ROS 2 parameter): each finite, > 0 and at most the
    /// configured one, else nothing changes and the error says why (a static text: the control
    /// loop calls this and allocates nothing). A command above a lowered limit is brought down
    /// at the acceleration limits (the rate limit follows the saturation), never stepped.
    pub fn set_speed_limits(
        &mut self,
        max_v_m_s: f64,
        max_omega_rad_s: f64,
    ) -> Result<(), &'static str> {
        for (v, most, bad, above) in [
            (
                max_v_m_s,
                self.configured.max_v_m_s,
                "max_v_m_s must be finite and > 0",
                "max_v_m_s is above the configured limit (it may only be lowered)",
            ),
            (
                max_omega_rad_s,
                self.configured.max_omega_rad_s,
                "max_omega_rad_s must be finite and > 0",
                "max_omega_rad_s is above the configured limit (it may only be lowered)",
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad);
            }
            if v > most {
                return Err(above);
            }
        }
        self.limits.max_v_m_s = max_v_m_s;
        self.limits.max_omega_rad_s = max_omega_rad_s;
        Ok(())
    }

    /// The last output.
    pub fn last_output(&self) -> VelocityCommand {
        self.last
    }

    /// Forget the last output (the next command is rate limited from zero).
    pub fn reset(&mut self) {
        self.last = VelocityCommand::ZERO;
        self.last_time_s = None;
    }

    /// Filter `cmd` issued at time `time_s` (seconds; the rate limit uses the time since the last
    /// call, and a non-finite or backwards time is treated as a zero interval).
    pub fn apply(&mut self, time_s: f64, cmd: VelocityCommand) -> Filtered {
        let v_bad = !cmd.v_m_s.is_finite();
        let w_bad = !cmd.omega_rad_s.is_finite();
        let fault = match (v_bad, w_bad) {
            (true, true) => Some(SafetyFault::NonFiniteBoth),
            (true, false) => Some(SafetyFault::NonFiniteVelocity),
            (false, true) => Some(SafetyFault::NonFiniteYawRate),
            (false, false) => None,
        };
        let v_target = if v_bad { 0.0 } else { cmd.v_m_s };
        let w_target = if w_bad { 0.0 } else { cmd.omega_rad_s };

        let v_sat = v_target.clamp(-self.limits.max_v_m_s, self.limits.max_v_m_s);
        let w_sat = w_target.clamp(-self.limits.max_omega_rad_s, self.limits.max_omega_rad_s);
        let saturated = v_sat != v_target || w_sat != w_target;

        let dt = match self.last_time_s {
            // First command: allow one nominal 10 ms step of change from rest.
            None => 0.01,
            Some(prev) if time_s.is_finite() && time_s > prev => time_s - prev,
            Some(_) => 0.0,
        };
        let dv = self.limits.max_accel_m_s2 * dt;
        let dw = self.limits.max_yaw_accel_rad_s2 * dt;
        let v = v_sat.clamp(self.last.v_m_s - dv, self.last.v_m_s + dv);
        let w = w_sat.clamp(self.last.omega_rad_s - dw, self.last.omega_rad_s + dw);
        let rate_limited = v != v_sat || w != w_sat;

        self.last = VelocityCommand::new(v, w);
        if time_s.is_finite() {
            self.last_time_s = Some(self.last_time_s.map_or(time_s, |p| p.max(time_s)));
        }
        Filtered {
            command: self.last,
            fault,
            saturated,
            rate_limited,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn speed_limits_lower_but_never_rise_and_a_lowered_one_ramps_down() {
        let mut f = SafetyFilter::new(CommandLimits::RMP100).unwrap();
        let cfg = CommandLimits::RMP100;
        assert!(f.set_speed_limits(cfg.max_v_m_s + 0.1, 1.0).is_err());
        assert!(f.set_speed_limits(0.0, 1.0).is_err());
        assert!(f.set_speed_limits(1.0, f64::NAN).is_err());
        assert_eq!(f.limits(), &cfg);
        let mut t = 0.0;
        let mut out = f.apply(t, VelocityCommand::new(1.0, 0.0));
        while out.command.v_m_s < 1.0 {
            t += 0.01;
            out = f.apply(t, VelocityCommand::new(1.0, 0.0));
        }
        f.set_speed_limits(0.3, 1.0).unwrap();
        assert_eq!(f.configured_limits(), &cfg);
        let step = cfg.max_accel_m_s2 * 0.01;
        let out = f.apply(t + 0.01, VelocityCommand::new(1.0, 0.0));
        assert!((out.command.v_m_s - (1.0 - step)).abs() < 1e-12, "{out:?}");
        for i in 2..1000 {
            f.apply(t + 0.01 * f64::from(i), VelocityCommand::new(1.0, 0.0));
        }
        assert_eq!(f.last_output().v_m_s, 0.3);
        f.set_speed_limits(cfg.max_v_m_s, cfg.max_omega_rad_s)
            .unwrap();
    }

    #[test]
    fn nan_becomes_zero_with_fault() {
        let mut f = SafetyFilter::new(CommandLimits::RMP100).unwrap();
        let out = f.apply(0.0, VelocityCommand::new(f64::NAN, f64::INFINITY));
        assert_eq!(out.fault, Some(SafetyFault::NonFiniteBoth));
        assert_eq!(out.command, VelocityCommand::ZERO);
        let out = f.apply(0.01, VelocityCommand::new(0.01, f64::NEG_INFINITY));
        assert_eq!(out.fault, Some(SafetyFault::NonFiniteYawRate));
        assert_eq!(out.command.omega_rad_s, 0.0);
        assert_eq!(out.command.v_m_s, 0.01);
    }

    #[test]
    fn saturates_and_rate_limits() {
        let mut f = SafetyFilter::new(CommandLimits::RMP100).unwrap();
        let mut t = 0.0;
        let mut out = f.apply(t, VelocityCommand::new(10.0, -10.0));
        assert!(out.saturated && out.rate_limited);
        assert!((out.command.v_m_s - 0.05).abs() < 1e-12);
        for _ in 0..200 {
            t += 0.01;
            out = f.apply(t, VelocityCommand::new(10.0, -10.0));
        }
        assert_eq!(out.command, VelocityCommand::new(2.8, -2.5));
        assert!(out.saturated && !out.rate_limited);
    }

    #[test]
    fn rejects_bad_limits_naming_field() {
        let err = SafetyFilter::new(CommandLimits {
            max_accel_m_s2: -1.0,
            ..CommandLimits::RMP100
        })
        .unwrap_err();
        assert!(err.to_string().contains("max_accel_m_s2"), "{err}");
    }

    proptest! {
        /// Whatever goes in, the output is finite, within the limits, and changes by no more
        /// than the rate limit allows.
        #[test]
        fn output_always_within_limits(
            cmds in proptest::collection::vec((proptest::num::f64::ANY, proptest::num::f64::ANY, 0.0f64..0.05), 1..50)
        ) {
            let lim = CommandLimits::RMP100;
            let mut f = SafetyFilter::new(lim).unwrap();
            let mut t = 0.0;
            let mut prev = VelocityCommand::ZERO;
            for (i, (v, w, dt)) in cmds.into_iter().enumerate() {
                t += dt;
                let out = f.apply(t, VelocityCommand::new(v, w)).command;
                prop_assert!(out.v_m_s.is_finite() && out.omega_rad_s.is_finite());
                prop_assert!(out.v_m_s.abs() <= lim.max_v_m_s);
                prop_assert!(out.omega_rad_s.abs() <= lim.max_omega_rad_s);
                let dt_eff = if i == 0 { 0.01 } else { dt };
                prop_assert!((out.v_m_s - prev.v_m_s).abs() <= lim.max_accel_m_s2 * dt_eff + 1e-12);
                prop_assert!((out.omega_rad_s - prev.omega_rad_s).abs() <= lim.max_yaw_accel_rad_s2 * dt_eff + 1e-12);
                prev = out;
            }
        }
    }
}
