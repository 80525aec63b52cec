//! Per-wheel velocity servo of the RMP firmware: a PI loop on wheel rim speed with torque
//! saturation and anti-windup (conditional integration), as the wheel control units of the thesis'
//! figure 4.7 run it in tractor mode.

/// Peak motor current of table 4.1, A.
pub const PEAK_CURRENT_A: f64 = 70.0;
/// Motor torque constant of table 4.1, N·m/A.
pub const TORQUE_CONSTANT_NM_PER_A: f64 = 0.054;
/// Gear ratio of table 4.1 (motor turns per wheel turn).
pub const GEAR_RATIO: f64 = 24.0;
/// Peak torque at one wheel: 70 A × 0.054 N·m/A × 24 = 90.72 N·m.
pub const PEAK_WHEEL_TORQUE_NM: f64 = PEAK_CURRENT_A * TORQUE_CONSTANT_NM_PER_A * GEAR_RATIO;

/// A PI velocity servo for one wheel. Input: rim-speed set-point and measurement (m/s);
/// output: wheel torque (N·m), saturated at `±limit_nm`.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelServo {
    kp_nm_s_per_m: f64,
    ki_nm_per_m: f64,
    integral_m: f64,
}

impl WheelServo {
    /// A servo with proportional gain `kp` (N·m per m/s) and integral gain `ki` (N·m per m).
    pub fn new(kp_nm_s_per_m: f64, ki_nm_per_m: f64) -> Self {
        Self {
            kp_nm_s_per_m,
            ki_nm_per_m,
            integral_m: 0.0,
        }
    }

    /// One control step of `dt_s`: torque for the speed error, saturated at `±limit_nm`. The
    /// integrator only grows when the output is not saturated in the error's direction
    /// (conditional integration), so a stalled wheel does not wind it up.
    pub fn update(
        &mut self,
        setpoint_m_s: f64,
        measured_m_s: f64,
        limit_nm: f64,
        dt_s: f64,
    ) -> f64 {
        let error = setpoint_m_s - measured_m_s;
        let limit = limit_nm.max(0.0);
        let candidate = self.integral_m + error * dt_s;
        let unsat = self.kp_nm_s_per_m * error + self.ki_nm_per_m * candidate;
        let out = unsat.clamp(-limit, limit);
        if unsat == out || (unsat > limit && error < 0.0) || (unsat < -limit && error > 0.0) {
            self.integral_m = candidate;
        }
        out
    }

    /// Clears the integrator (mode changes, motor power-up).
    pub fn reset(&mut self) {
        self.integral_m = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_torque_is_table_4_1() {
        assert!((PEAK_WHEEL_TORQUE_NM - 90.72).abs() < 1e-12);
    }

    #[test]
    fn saturates_and_does_not_wind_up() {
        let mut s = WheelServo::new(100.0, 500.0);
        for _ in 0..1000 {
            let t = s.update(1.0, 0.0, 10.0, 0.001);
            assert_eq!(t, 10.0);
        }
        // After release the output leaves saturation at once: no wound-up integral.
        let t = s.update(0.0, 0.0, 10.0, 0.001);
        assert!(t.abs() < 10.0, "{t}");
    }

    #[test]
    fn integral_removes_steady_error() {
        // A first-order wheel with a constant drag torque: v' = (tau - 5) / 2.
        let mut s = WheelServo::new(20.0, 100.0);
        let mut v = 0.0;
        for _ in 0..20_000 {
            let tau = s.update(1.0, v, 90.0, 0.001);
            v += (tau - 5.0) / 2.0 * 0.001;
        }
        assert!((v - 1.0).abs() < 1e-6, "{v}");
    }
}
