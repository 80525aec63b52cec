//! Known-answer tests on the model itself: a differing robot balanced by an LQR on the
//! tables, driven by a multisine, sampled at 100 Hz like the status sets.

use super::*;
use crate::dynamics::{Dynamics, Input, State};
use crate::params::WheelFriction;
use nalgebra::{SMatrix, SVector};

fn truth() -> Parameters {
    let mut p = Parameters::rmp100();
    p.pendulum.mass_kg = 63.0;
    p.pendulum.com_distance_m = 0.19;
    p.pendulum.inertia_y_kg_m2 = 4.4;
    p.pendulum.inertia_z_kg_m2 = 2.3;
    p.friction = WheelFriction {
        viscous_nm_s_rad: 0.4,
        coulomb_nm: 1.2,
        coulomb_smoothing_rad_s: 0.05,
    };
    p
}

/// A discrete LQR for the tables' model by Riccati iteration.
fn lqr_gain(params: &Parameters) -> SMatrix<f64, 2, 6> {
    let lin = Dynamics::new(*params).unwrap().linearize_upright();
    let d = lin.discretize_zoh(0.01).unwrap();
    let (a, b) = (d.ad, d.bd);
    let q = SMatrix::<f64, 6, 6>::identity() * 100.0;
    let r = SMatrix::<f64, 2, 2>::identity();
    let mut p = q;
    for _ in 0..5000 {
        let btp = b.transpose() * p;
        let k = (r + btp * b).try_inverse().unwrap() * btp * a;
        p = q + a.transpose() * p * (a - b * k);
    }
    let btp = b.transpose() * p;
    (r + btp * b).try_inverse().unwrap() * btp * a
}

fn multisine(t: f64, amp: f64, freqs: &[f64]) -> (f64, f64) {
    let n = freqs.len() as f64;
    freqs.iter().enumerate().fold((0.0, 0.0), |(v, a), (i, f)| {
        let w = std::f64::consts::TAU * f;
        let ph = std::f64::consts::PI * (i * i) as f64 / n;
        let c = amp / n;
        (v + c * (w * t + ph).sin(), a + c * w * (w * t + ph).cos())
    })
}

/// 100 Hz samples of `robot` tracking multisine velocity references (amplitudes in m/s and
/// rad/s) for `duration_s`.
fn simulate(robot: &Parameters, v_amp: f64, w_amp: f64, duration_s: f64) -> Vec<Sample> {
    let model = Dynamics::new(*robot).unwrap();
    let k = lqr_gain(&Parameters::rmp100());
    let fv = [0.07, 0.13, 0.23, 0.37, 0.53, 0.79, 1.1];
    let fw = [0.05, 0.11, 0.19, 0.31, 0.47, 0.71, 0.97];
    let mut z = State::zeros();
    let (mut xr, mut thr) = (0.0, 0.0);
    let mut out = Vec::new();
    let (mut dl, mut dr) = (0.0, 0.0);
    let n = (duration_s / 0.01) as usize;
    let mut tau_prev = [0.0; 2];
    // Each sample reports the mean torque of the period before it (TorqueTiming::PeriodMean).
    let mut mean_prev = [0.0; 2];
    for i in 0..n {
        let t = i as f64 * 0.01;
        let (v, _) = multisine(t, v_amp, &fv);
        let (w, _) = multisine(t, w_amp, &fw);
        xr += v * 0.01;
        thr += w * 0.01;
        let err = SVector::<f64, 6>::from_column_slice(&[
            z[0] - xr,
            z[1] - thr,
            z[2],
            z[3] - v,
            z[4] - w,
            z[5],
        ]);
        let u = -(k * err);
        let tau = [u[0].clamp(-90.0, 90.0), u[1].clamp(-90.0, 90.0)];
        out.push(Sample {
            t_s: t,
            pitch_rad: z[2],
            pitch_rate_rad_s: z[5],
            left_wheel_m: dl,
            right_wheel_m: dr,
            left_torque_nm: mean_prev[0],
            right_torque_nm: mean_prev[1],
        });
        let mut sum = [0.0; 2];
        // The torque ramps from the last command's to this one's over the first millisecond,
        // like a current loop, then holds.
        for s in 0..10 {
            let f = if s == 0 { 0.5 } else { 1.0 };
            let ts = [
                tau_prev[0] + f * (tau[0] - tau_prev[0]),
                tau_prev[1] + f * (tau[1] - tau_prev[1]),
            ];
            sum[0] += ts[0] / 10.0;
            sum[1] += ts[1] / 10.0;
            let rates = model.wheel_rates_rad_s(&z);
            let z1 = model.rk4_step(&z, &Input::new(ts[0], ts[1]), 1e-3);
            let rates1 = model.wheel_rates_rad_s(&z1);
            dl += 0.5 * (rates[0] + rates1[0]) * 1e-3 * robot.wheel_radius_m;
            dr += 0.5 * (rates[1] + rates1[1]) * 1e-3 * robot.wheel_radius_m;
            z = z1;
        }
        tau_prev = tau;
        mean_prev = sum;
    }
    out
}

fn options() -> Options {
    Options {
        torque_timing: TorqueTiming::PeriodMean,
        ..Options::default()
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn recovers_a_differing_robot_from_clean_samples() {
    let robot = truth();
    let samples = simulate(&robot, 0.4, 0.6, 90.0);
    let mut prior = Parameters::rmp100();
    prior.friction.coulomb_smoothing_rad_s = 0.05;
    let id = identify(std::slice::from_ref(&samples), &prior, &options()).unwrap();
    for e in &id.estimates {
        eprintln!("{e:?}");
    }
    eprintln!("{:?}", id.fit);
    let want = [
        robot.pendulum.mass_kg,
        robot.pendulum.com_distance_m,
        robot.pendulum.inertia_y_kg_m2,
        robot.pendulum.inertia_z_kg_m2,
        robot.friction.viscous_nm_s_rad,
        robot.friction.coulomb_nm,
    ];
    for (e, w) in id.estimates.iter().zip(want) {
        let v = e
            .value
            .unwrap_or_else(|| panic!("{}: {}", e.path, e.verdict.text()));
        let tol = if e.path.starts_with("friction") {
            0.05
        } else {
            0.03
        };
        assert!(rel(v, w) < tol, "{}: {v} vs {w}", e.path);
        let std = e.std.unwrap();
        assert!(
            (v - w).abs() < 5.0 * std + tol * w,
            "{}: {v} ± {std} vs {w}",
            e.path
        );
    }
    // The re-simulation with the fitted parameters is closer to the log than with the tables.
    let fitted = predict(
        std::slice::from_ref(&samples),
        &prior,
        &id.parameters,
        &options(),
    )
    .unwrap();
    let tables = predict(&[samples], &prior, &prior, &options()).unwrap();
    eprintln!(
        "fitted {fitted:?}\ntables {tables:?}",
        fitted = (fitted.pitch_rms_rad, fitted.velocity_rms_m_s),
        tables = (tables.pitch_rms_rad, tables.velocity_rms_m_s)
    );
    assert!(fitted.pitch_rms_rad < 0.5 * tables.pitch_rms_rad);
    assert!(fitted.velocity_rms_m_s < 0.5 * tables.velocity_rms_m_s);
}

#[test]
fn standing_still_is_not_identifiable() {
    let robot = truth();
    let samples = simulate(&robot, 0.0, 0.0, 30.0);
    let id = identify(&[samples], &Parameters::rmp100(), &options()).unwrap();
    for e in &id.estimates {
        assert!(e.value.is_none(), "{e:?}");
        let text = e.verdict.text();
        assert!(
            text.starts_with("not identifiable (missing excitation: "),
            "{text}"
        );
    }
    assert_eq!(id.parameters, Parameters::rmp100());
}

#[test]
fn turning_only_identifies_the_yaw_inertia_but_not_the_pitch() {
    let robot = truth();
    let samples = simulate(&robot, 0.0, 0.6, 60.0);
    let id = identify(&[samples], &Parameters::rmp100(), &options()).unwrap();
    let iz = id.get("pendulum.inertia_z_kg_m2").unwrap();
    eprintln!("{:?}", id.estimates);
    assert!(
        rel(iz.value.unwrap(), robot.pendulum.inertia_z_kg_m2) < 0.05,
        "{iz:?}"
    );
    let l = id.get("pendulum.com_distance_m").unwrap();
    assert!(l.value.is_none(), "{l:?}");
    let text = l.verdict.text();
    assert!(
        text.contains("pitch acceleration") || text.contains("forward acceleration"),
        "{text}"
    );
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let mut samples = simulate(&truth(), 0.1, 0.1, 5.0);
    samples[17].pitch_rad = f64::NAN;
    let err = identify(
        std::slice::from_ref(&samples),
        &Parameters::rmp100(),
        &options(),
    )
    .unwrap_err();
    assert_eq!(
        err,
        IdentifyError::NonFinite {
            segment: 0,
            index: 17,
            field: "pitch_rad"
        }
    );
    samples[17].pitch_rad = 0.0;
    samples[40].t_s += 0.004;
    let err = identify(
        std::slice::from_ref(&samples),
        &Parameters::rmp100(),
        &options(),
    )
    .unwrap_err();
    assert!(
        matches!(err, IdentifyError::BadTime { segment: 0, .. }),
        "{err}"
    );
    let err = identify(&[samples[..5].to_vec()], &Parameters::rmp100(), &options()).unwrap_err();
    assert!(matches!(err, IdentifyError::TooFewSamples { .. }), "{err}");
    assert!(identify(&[], &Parameters::rmp100(), &options()).is_err());
}
