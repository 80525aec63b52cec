//! Self-balance mode controllers: the RMP's own balance loop is trusted and the robot is
//! treated as a unicycle ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω (4.2) commanded in (v_c, ω_c)
//! (thesis chapter 6).
//!
//! - [`oriolo`]: dynamic feedback linearisation (3.8) with the PD regulator (3.9) and the
//!   tracker (3.19) of Oriolo, De Luca and Vendittelli (2002).
//! - [`tanner`]: the discontinuous kinematic law (3.13)–(3.14) of Tanner and Kyriakopoulos
//!   with a backstepping layer to acceleration inputs (3.15)–(3.16).

pub mod oriolo;
pub mod tanner;

use rmp_model::Pose;

/// The robot's pose expressed in the goal frame (goal at the origin, heading along +x), as the
/// regulators of §3.2.2 assume: x, y, and the heading error wrapped to (−π, π].
pub(crate) fn in_goal_frame(pose: &Pose, goal: &Pose) -> (f64, f64, f64) {
    let p = pose.relative_to(goal);
    (p.x_m, p.y_m, p.theta_rad)
}
