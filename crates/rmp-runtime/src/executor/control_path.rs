//! The pure part of a cycle: status → estimate → controller → safety filter. No bus, no
//! clock, no log: the executor runs it every cycle, and `rmp replay` runs it again on a logged
//! status stream to check that every command comes out bit-identical.

use rmp_can::RmpStatus;
use rmp_control::{
    ControlFault, Controller, Filtered, Observation, SafetyFault, SafetyFilter, VelocityCommand,
};
use rmp_model::Pose;

use crate::estimator::{EstimateError, Estimator};

/// What the controller asked for and what the safety filter let through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// The controller's command, before the filter.
    pub requested: VelocityCommand,
    /// The filtered command (what is sent unless the supervisor overrides it).
    pub filtered: Filtered,
}

/// Why the control path produced no command this cycle. Every one is a fault: the supervisor
/// safe-stops.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// The controller refused the observation or its own output.
    #[error("controller fault: {0}")]
    Controller(#[from] ControlFault),
    /// The safety filter had to replace a non-finite command.
    #[error("safety filter: {0}")]
    Safety(#[from] SafetyFault),
    /// The status could not be turned into an observation.
    #[error("estimator: {0}")]
    Estimate(#[from] EstimateError),
}

/// Estimator + controller + safety filter.
pub struct ControlPath {
    estimator: Estimator,
    controller: Box<dyn Controller>,
    filter: SafetyFilter,
    initial_pose: Pose,
}

impl std::fmt::Debug for ControlPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlPath")
            .field("controller", &self.controller.name())
            .field("initial_pose", &self.initial_pose)
            .finish()
    }
}

impl ControlPath {
    /// A control path that starts the pose estimate at `initial_pose` when armed.
    pub fn new(
        estimator: Estimator,
        controller: Box<dyn Controller>,
        filter: SafetyFilter,
        initial_pose: Pose,
    ) -> Self {
        Self {
            estimator,
            controller,
            filter,
            initial_pose,
        }
    }

    /// The run is armed: pose estimate back to the initial pose, controller and filter reset.
    pub fn arm(&mut self) {
        self.estimator.restart(self.initial_pose);
        self.controller.reset();
        self.filter.reset();
    }

    /// The run is re-armed without a jump in the pose: the estimate continues from where it
    /// was (the integrator reset of the handshake is rebased away), controller and filter
    /// reset. Used after a reconnection, and at every re-arm of a controller driven from
    /// outside (its commands and goals are in the odometry frame a ROS user sees).
    pub fn arm_keeping_pose(&mut self) {
        self.rebase_pose();
        self.controller.reset();
        self.filter.reset();
    }

    /// The pose estimate stays where it is and the next status set is the new baseline of the
    /// wheel displacements (a robot that comes back after a lost link reports counters of its
    /// own: without this their difference to the last ones would be one huge step).
    pub fn rebase_pose(&mut self) {
        let pose = self.estimator.pose();
        self.estimator.restart(pose);
    }

    /// Odometry restarts at the initial pose (`~/reset_odometry`): the next status set is the
    /// new baseline of the wheel displacements, so the pose moves to the initial pose once
    /// and continues from there without a jump in velocity.
    pub fn reset_odometry(&mut self) {
        self.estimator.restart(self.initial_pose);
    }

    /// The pose the estimate starts at when armed (and returns to at an odometry reset).
    pub fn initial_pose(&self) -> Pose {
        self.initial_pose
    }

    /// Folds in a complete status set (every set, whatever the supervisor decides).
    #[inline]
    pub fn observe(
        &mut self,
        time_s: f64,
        status: &RmpStatus,
    ) -> Result<Observation, ControlError> {
        Ok(self.estimator.update(time_s, status)?)
    }

    /// One control action on `obs`.
    #[inline]
    pub fn control(&mut self, obs: &Observation) -> Result<ControlOutput, ControlError> {
        let requested = self.controller.step(obs)?;
        let filtered = self.filter.apply(obs.time_s, requested);
        if let Some(f) = filtered.fault {
            return Err(ControlError::Safety(f));
        }
        Ok(ControlOutput {
            requested,
            filtered,
        })
    }

    /// One whole cycle of a replay: observe, then control.
    pub fn step(&mut self, time_s: f64, status: &RmpStatus) -> Result<ControlOutput, ControlError> {
        let obs = self.observe(time_s, status)?;
        self.control(&obs)
    }

    /// The controller.
    pub fn controller(&self) -> &dyn Controller {
        self.controller.as_ref()
    }

    /// The controller, mutably (time budget, events).
    pub fn controller_mut(&mut self) -> &mut dyn Controller {
        self.controller.as_mut()
    }

    /// The safety filter, mutably (run-time speed limits: it checks them itself).
    pub fn filter_mut(&mut self) -> &mut SafetyFilter {
        &mut self.filter
    }

    /// The current pose estimate.
    pub fn pose(&self) -> Pose {
        self.estimator.pose()
    }
}
