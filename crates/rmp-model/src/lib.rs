//! # rmp-model — kinematics, odometry and dynamics of the Segway RMP-100
//!
//! The models of the thesis' chapter 4 (tables 4.1 and 4.2, equations (4.2)–(4.4)) and the
//! linearisation of chapter 7, rederived from the energies of appendix B.1:
//!
//! - [`Parameters`]: table 4.2 and the limits of table 4.1, serde/TOML, validated.
//! - [`Pose`], [`DiffDrive`]: the pose model (4.2) and configuration model (4.3), both ways.
//! - [`Odometry`], [`CounterOdometry`]: exact arc integration of wheel displacements, wrap-safe.
//! - [`Dynamics`]: the reduced nonlinear model (4.4) — `M`, `C`, `g`, input map, forward dynamics,
//!   RK4, energy, optional wheel friction, planar pose.
//! - [`envelope`]: the speeds, turn rates and accelerations a balancing robot can follow,
//!   from (4.4) and a lean margin.
//! - [`linear`]: linearisation about upright rest (analytic and by numerical Jacobian), ZOH
//!   discretisation, and the thesis' printed closed forms for cross-checks.
//! - `urdf` (with `std`): a URDF of the robot from its parameters (rviz2's RobotModel,
//!   `/robot_description`).
//!
//! ## Conventions
//! State `[x, θ, α, ẋ, θ̇, α̇]`, input `[τ_l, τ_r]` (N·m at the wheel axle, positive driving the
//! wheel forward). Heading `θ` counter-clockwise positive; **pitch `α` positive when the body
//! leans forward**. The left wheel is at `+L` (left of the heading). SI units everywhere.
//!
//! ## Example
//! ```
//! use rmp_model::{Dynamics, Input, State};
//! let model = Dynamics::rmp100();
//! // Released from a 0.05 rad forward lean with 1 N·m on each wheel, for 10 ms at 1 kHz.
//! let mut z = State::new(0.0, 0.0, 0.05, 0.0, 0.0, 0.0);
//! for _ in 0..10 {
//!     z = model.rk4_step(&z, &Input::new(1.0, 1.0), 1e-3);
//! }
//! assert!(z[2] > 0.05); // still falling forward
//! let lin = model.linearize_upright();
//! assert!((lin.eigenvalues()[0].re - 4.6146).abs() < 1e-4); // the unstable pole, 1/s
//! let d = lin.discretize_zoh(0.01).expect("valid period");
//! assert_eq!(d.ad[(0, 3)] > 0.0, true);
//! ```
//!
//! ## Room
//! This crate owns the physics: parameters, kinematics, odometry, dynamics, linearisation. It
//! never does I/O, reads clocks, allocates on the hot path, or knows about CAN frames, firmware
//! behaviour (that is `rmp-sim`) or control laws (`rmp-control`). `no_std` with
//! `--no-default-features --features libm`.
//!
//! Every place where the code differs from the printed thesis is documented in the module that
//! holds the formula ([`params`], [`dynamics`], [`linear`]).
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod dynamics;
pub mod envelope;
#[cfg(feature = "std")]
pub mod identify;
pub mod kinematics;
pub mod linear;
mod math;
pub mod odometry;
pub mod params;
pub mod pose;
#[cfg(feature = "std")]
pub mod urdf;

/// The linear algebra crate of every matrix and vector in this API.
pub use nalgebra;

pub use dynamics::{Dynamics, INPUT_NAMES, Input, InputMap, PlanarState, STATE_NAMES, State};
pub use envelope::{Envelope, EnvelopeMargins};
pub use kinematics::{ConfigurationRates, DiffDrive, Twist, WheelRates, WheelSpeeds};
pub use linear::{DiscreteLinearization, Linearization, LinearizeError, ThesisCoefficients};
pub use odometry::{CounterOdometry, Odometry, OdometryError, WrappingCounter};
pub use params::{
    Limits, ParameterError, Parameters, PendulumParameters, WheelFriction, WheelParameters,
};
pub use pose::{Pose, PoseRate};

/// Wraps an angle to `(-π, π]`, rad.
pub fn wrap_angle_rad(angle_rad: f64) -> f64 {
    math::wrap_angle(angle_rad)
}
