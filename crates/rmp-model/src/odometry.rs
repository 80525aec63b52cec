//! Wheel odometry: the pose from the distances the two wheels have rolled.
//!
//! Between two samples the wheels are assumed to roll at a constant ratio, so the axle midpoint
//! moves along a circular arc; [`Pose::advanced_along_arc`] integrates that arc exactly (no
//! Euler error, no special case for straight lines or turns on the spot).
//!
//! Robots report integrated wheel displacements as wrapping integer counters (the RMP's are
//! 32-bit). [`CounterOdometry`] takes the raw counters and differences them with wrapping
//! arithmetic, so a counter that passes `i32::MAX` in the middle of a run changes nothing.
//! [`Odometry`] takes displacements already in metres, either as increments or as integrated
//! totals with an optional wrap period.
//!
//! With rmp-can: either feed the raw 0x403 counters (`i32`) to [`CounterOdometry::update`], or
//! the status set's unwrapped `left_wheel_displacement_m` / `right_wheel_displacement_m` to
//! [`Odometry::update_totals`]. After an integrator reset command, call `rebase()` so the
//! counters' return to zero is not taken for motion.

use crate::kinematics::DiffDrive;
use crate::math;
use crate::params::ParameterError;
use crate::pose::Pose;

/// Why an odometry update was refused (the pose is left unchanged).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum OdometryError {
    /// A displacement was NaN or infinite.
    #[error("non-finite wheel displacement (left {left_m} m, right {right_m} m)")]
    NonFinite {
        /// Left increment, m.
        left_m: f64,
        /// Right increment, m.
        right_m: f64,
    },
    /// One step moved a wheel further than the configured plausibility bound: usually a missed
    /// integrator reset or a corrupted counter. Call `rebase` after a deliberate reset.
    #[error(
        "wheel step of {step_m} m exceeds the plausible {max_step_m} m (missed integrator reset?)"
    )]
    ImplausibleStep {
        /// The larger of the two increments, m.
        step_m: f64,
        /// The configured bound, m.
        max_step_m: f64,
    },
}

/// Differential-drive odometry from wheel displacements in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry {
    drive: DiffDrive,
    pose: Pose,
    distance_m: f64,
    max_step_m: f64,
    last_total: Option<(f64, f64)>,
    wrap_period_m: Option<f64>,
}

impl Odometry {
    /// Odometry for a drive starting at `initial`, with no step bound and no wrap.
    pub fn new(drive: DiffDrive, initial: Pose) -> Self {
        Odometry {
            drive,
            pose: initial,
            distance_m: 0.0,
            max_step_m: f64::INFINITY,
            last_total: None,
            wrap_period_m: None,
        }
    }

    /// Refuse single steps larger than `max_step_m` (e.g. 3 m/s × 10 ms × 10 margin = 0.3 m).
    pub fn with_max_step_m(mut self, max_step_m: f64) -> Result<Self, ParameterError> {
        if max_step_m.is_nan() || max_step_m <= 0.0 {
            return Err(ParameterError::Invalid {
                field: "max_step_m",
                value: max_step_m,
                reason: "must be > 0",
            });
        }
        self.max_step_m = max_step_m;
        Ok(self)
    }

    /// Integrated totals given to [`Odometry::update_totals`] wrap with this period, m (for a
    /// 32-bit counter with `k` counts per metre: `2³² / k`).
    pub fn with_wrap_period_m(mut self, period_m: f64) -> Result<Self, ParameterError> {
        if !(period_m.is_finite() && period_m > 0.0) {
            return Err(ParameterError::Invalid {
                field: "wrap_period_m",
                value: period_m,
                reason: "must be finite and > 0",
            });
        }
        self.wrap_period_m = Some(period_m);
        Ok(self)
    }

    /// The current pose estimate.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// Signed path length travelled by the axle midpoint since construction/reset, m.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }

    /// The drive geometry.
    pub fn drive(&self) -> DiffDrive {
        self.drive
    }

    /// Sets the pose (e.g. to a known start) and zeroes the travelled distance.
    pub fn reset(&mut self, pose: Pose) {
        self.pose = pose;
        self.distance_m = 0.0;
    }

    /// Forgets the last integrated total, so the next [`Odometry::update_totals`] only sets the
    /// baseline. Call it when the robot's integrators were reset.
    pub fn rebase(&mut self) {
        self.last_total = None;
    }

    /// Advances by wheel increments (distance rolled by each contact point since the last call),
    /// along the exact arc. Returns the new pose.
    pub fn update_increments(&mut self, left_m: f64, right_m: f64) -> Result<Pose, OdometryError> {
        if !(left_m.is_finite() && right_m.is_finite()) {
            return Err(OdometryError::NonFinite { left_m, right_m });
        }
        let step_m = left_m.abs().max(right_m.abs());
        if step_m > self.max_step_m {
            return Err(OdometryError::ImplausibleStep {
                step_m,
                max_step_m: self.max_step_m,
            });
        }
        let (ds, dtheta) = self.drive.arc(left_m, right_m);
        self.pose = self.pose.advanced_along_arc(ds, dtheta);
        self.distance_m += ds;
        Ok(self.pose)
    }

    /// Advances from integrated wheel displacements (totals since some origin), m. The first call
    /// (and the first after [`Odometry::rebase`]) only records the baseline. With a wrap period,
    /// increments are taken modulo the period into `[-period/2, period/2)`.
    pub fn update_totals(
        &mut self,
        left_total_m: f64,
        right_total_m: f64,
    ) -> Result<Pose, OdometryError> {
        if !(left_total_m.is_finite() && right_total_m.is_finite()) {
            return Err(OdometryError::NonFinite {
                left_m: left_total_m,
                right_m: right_total_m,
            });
        }
        let Some((l0, r0)) = self.last_total else {
            self.last_total = Some((left_total_m, right_total_m));
            return Ok(self.pose);
        };
        let wrap = |d: f64| match self.wrap_period_m {
            Some(p) => math::rem_euclid(d + 0.5 * p, p) - 0.5 * p,
            None => d,
        };
        let pose = self.update_increments(wrap(left_total_m - l0), wrap(right_total_m - r0))?;
        self.last_total = Some((left_total_m, right_total_m));
        Ok(pose)
    }
}

/// Differences a wrapping 32-bit counter: the step between two readings is the wrapping
/// difference, correct as long as fewer than 2³¹ counts pass between readings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WrappingCounter {
    last: Option<i32>,
}

impl WrappingCounter {
    /// A counter with no baseline yet.
    pub const fn new() -> Self {
        WrappingCounter { last: None }
    }

    /// The step since the previous reading (0 for the first reading, which sets the baseline).
    #[inline]
    pub fn step(&mut self, raw: i32) -> i32 {
        let d = match self.last {
            Some(prev) => raw.wrapping_sub(prev),
            None => 0,
        };
        self.last = Some(raw);
        d
    }

    /// Forgets the baseline (after an integrator reset).
    pub fn rebase(&mut self) {
        self.last = None;
    }

    /// The last reading, if any.
    pub fn last(&self) -> Option<i32> {
        self.last
    }
}

/// Odometry from the raw integrated wheel displacement counters of a robot (wrap-safe).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CounterOdometry {
    odometry: Odometry,
    left: WrappingCounter,
    right: WrappingCounter,
    left_m_per_count: f64,
    right_m_per_count: f64,
}

impl CounterOdometry {
    /// Odometry with the given counts-per-metre scale of each wheel's displacement counter
    /// (separate so that a platform with a mirrored wheel can give a negative scale).
    pub fn new(
        odometry: Odometry,
        left_counts_per_m: f64,
        right_counts_per_m: f64,
    ) -> Result<Self, ParameterError> {
        for (field, v) in [
            ("left_counts_per_m", left_counts_per_m),
            ("right_counts_per_m", right_counts_per_m),
        ] {
            if !(v.is_finite() && v != 0.0) {
                return Err(ParameterError::Invalid {
                    field,
                    value: v,
                    reason: "must be finite and non-zero",
                });
            }
        }
        Ok(CounterOdometry {
            odometry,
            left: WrappingCounter::new(),
            right: WrappingCounter::new(),
            left_m_per_count: 1.0 / left_counts_per_m,
            right_m_per_count: 1.0 / right_counts_per_m,
        })
    }

    /// Feeds one pair of raw counter readings; the first pair (and the first after
    /// [`CounterOdometry::rebase`]) sets the baseline.
    pub fn update(&mut self, left_count: i32, right_count: i32) -> Result<Pose, OdometryError> {
        let (l0, r0) = (self.left, self.right);
        let dl = self.left.step(left_count);
        let dr = self.right.step(right_count);
        let res = self.odometry.update_increments(
            f64::from(dl) * self.left_m_per_count,
            f64::from(dr) * self.right_m_per_count,
        );
        if res.is_err() {
            // Keep the old baseline so that a refused sample does not silently swallow motion.
            self.left = l0;
            self.right = r0;
        }
        res
    }

    /// Forgets both baselines (call after the robot's integrators were reset).
    pub fn rebase(&mut self) {
        self.left.rebase();
        self.right.rebase();
    }

    /// The current pose estimate.
    pub fn pose(&self) -> Pose {
        self.odometry.pose()
    }

    /// The underlying metre-based odometry.
    pub fn odometry(&self) -> &Odometry {
        &self.odometry
    }

    /// Sets the pose and zeroes the travelled distance (counter baselines are kept).
    pub fn reset(&mut self, pose: Pose) {
        self.odometry.reset(pose);
    }
}
