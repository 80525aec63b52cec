//! The one trait every controller implements, its faults and events.

use crate::external::ExternalCommand;
use crate::observation::{Observation, VelocityCommand};

/// A named scalar exposed for logging: the reference and internal variables of a controller.
pub type Signal = (&'static str, f64);

/// Why a controller refused to produce a command this cycle. The executor treats any fault as
/// a reason to command zero and let the supervisor decide.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ControlFault {
    /// An observation field is NaN or infinite.
    #[error("observation field `{field}` is not finite")]
    NonFiniteObservation {
        /// The offending field.
        field: &'static str,
    },
    /// Time did not advance monotonically between two steps.
    #[error("observation time went backwards: {previous_s} s then {now_s} s")]
    TimeWentBackwards {
        /// Time of the previous step.
        previous_s: f64,
        /// Time of this step.
        now_s: f64,
    },
    /// The control law produced a non-finite value (e.g. a singularity that the guard missed).
    #[error("control law produced a non-finite `{signal}`")]
    NonFiniteOutput {
        /// The internal signal that went non-finite.
        signal: &'static str,
    },
    /// The reference (trajectory or goal) is not defined at this time.
    #[error("reference undefined at t = {time_s} s")]
    ReferenceUndefined {
        /// Time at which evaluation failed.
        time_s: f64,
    },
}

/// Something a controller wants the executor to log (not a fault: the command is still valid).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerEvent {
    /// The MPC's QP did not return `Solved`; the LQR command was used instead.
    MpcFallback {
        /// Observation time of the step.
        time_s: f64,
        /// The solver status (clarabel `SolverStatus` as text).
        status: &'static str,
        /// Wall time the solver spent, seconds.
        solve_time_s: f64,
    },
    /// The posture regulator switched phase (e.g. into final heading alignment).
    PhaseChange {
        /// Observation time of the step.
        time_s: f64,
        /// The new phase's name.
        phase: &'static str,
    },
    /// The Oriolo compensator state ε was held at its minimum magnitude (singularity guard).
    SingularityGuard {
        /// Observation time of the step.
        time_s: f64,
    },
    /// The `external` controller reached its goal pose within the tolerances.
    GoalReached {
        /// Observation time of the step.
        time_s: f64,
        /// Distance to the goal, m.
        distance_m: f64,
        /// Heading error, rad.
        heading_error_rad: f64,
    },
    /// The `external` controller's velocity command is older than `motor_timeout_s`: the
    /// reference ramps to zero.
    CommandTimeout {
        /// Observation time of the step.
        time_s: f64,
        /// Age of the command, s.
        age_s: f64,
    },
}

/// A feedback controller in the executor's read → update → write loop.
///
/// Implementations are pure and deterministic: the same sequence of observations gives the same
/// commands bit for bit; `step` allocates nothing. The reference (goal posture or trajectory) is
/// part of the controller's configuration.
pub trait Controller: Send {
    /// Kebab-case name, the one the factory accepts (e.g. `"oriolo-regulator"`).
    fn name(&self) -> &'static str;

    /// One control cycle: observation in, velocity command out (before the safety filter).
    fn step(&mut self, obs: &Observation) -> Result<VelocityCommand, ControlFault>;

    /// Forget all internal state (integrators, compensators, phase): the next `step` starts a
    /// new run, with its time origin at that step's observation time.
    fn reset(&mut self);

    /// The reference and internal variables after the last step, as (name, value) pairs, for
    /// logging. Fixed-size storage inside the controller: no allocation.
    fn signals(&self) -> &[Signal];

    /// Wall time left in this cycle for the controller (seconds); `f64::INFINITY` when no
    /// wall clock is to be kept up with (virtual time), so the solver runs to its iteration cap
    /// and the step does not depend on how busy the machine is. Only optimisation-based
    /// controllers use it (as their solver time limit); the default ignores it.
    fn set_time_budget(&mut self, _budget_s: f64) {}

    /// The event raised by the last step, if any (taken: a second call returns `None`).
    fn take_event(&mut self) -> Option<ControllerEvent> {
        None
    }

    /// A command from outside the process (velocity or goal pose, see
    /// [`crate::external`]). Only the `external` controller follows them; the default refuses
    /// (returns false), so a built-in controller is never steered from outside.
    fn command(&mut self, _cmd: &ExternalCommand) -> bool {
        false
    }

    /// Drop every outside command held (a safe stop ends what the robot was following): the
    /// next reference is zero until a new command arrives. The default holds none.
    fn drop_commands(&mut self) {}

    /// How long an outside velocity command is held after it was received, s (the `external`
    /// controller's `motor_timeout_s`); None for a controller that takes no outside commands.
    fn command_timeout_s(&self) -> Option<f64> {
        None
    }

    /// Sets that hold time at run time (a ROS 2 parameter); false (nothing changed) for a
    /// controller that takes no outside commands or a time that is not finite, > 0 and at most
    /// the configured one.
    fn set_command_timeout_s(&mut self, _timeout_s: f64) -> bool {
        false
    }
}

/// Checks an observation and the time step since the previous one; shared by all controllers.
///
/// Returns the elapsed time since `previous_time_s` (0 on the first step).
pub(crate) fn check_observation(
    obs: &Observation,
    previous_time_s: Option<f64>,
) -> Result<f64, ControlFault> {
    if let Some(field) = obs.first_non_finite_field() {
        return Err(ControlFault::NonFiniteObservation { field });
    }
    match previous_time_s {
        None => Ok(0.0),
        Some(prev) if obs.time_s < prev => Err(ControlFault::TimeWentBackwards {
            previous_s: prev,
            now_s: obs.time_s,
        }),
        Some(prev) => Ok(obs.time_s - prev),
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * core::f64::consts::PI;
    let mut r = a % two_pi;
    if r > core::f64::consts::PI {
        r -= two_pi;
    } else if r <= -core::f64::consts::PI {
        r += two_pi;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    #[test]
    fn wrap_angle_range() {
        for k in -20..=20 {
            let a = k as f64 * 0.7;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "wrap_angle({a}) = {w}");
            // a − w is a whole number of turns: the distance to the nearest one, either side.
            let turns = (a - w) / (2.0 * PI);
            assert!(
                (turns - turns.round()).abs() < 1e-9,
                "wrap_angle({a}) = {w} is {turns} turns from {a}"
            );
        }
        // Known answers: three quarters of a turn either way is a quarter turn the other way.
        assert!((wrap_angle(1.5 * PI) + 0.5 * PI).abs() < 1e-12);
        assert!((wrap_angle(-1.5 * PI) - 0.5 * PI).abs() < 1e-12);
        assert!((wrap_angle(7.0) - (7.0 - 2.0 * PI)).abs() < 1e-12);
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
    }
}
