//! Parameters: defaults, TOML round trip, and validation errors that name the field.

use rmp_model::{Dynamics, ParameterError, Parameters};

const EXAMPLE: &str = include_str!("../../../examples/rmp100.toml");

#[test]
fn default_is_table_4_2_and_validates() {
    let p = Parameters::rmp100();
    assert_eq!(p, Parameters::default());
    p.validate().expect("table 4.2 validates");
    assert_eq!(p.wheel_radius_m, 0.2);
    assert_eq!(p.half_track_m, 0.234);
    assert_eq!(p.pendulum.mass_kg, 53.6825);
    assert_eq!(p.pendulum.com_distance_m, 0.1513);
    assert_eq!(p.limits.max_velocity_m_s, 2.8);
    assert_eq!(p.limits.max_yaw_rate_rad_s, 2.5);
    assert!((p.limits.peak_wheel_torque_nm() - 90.72).abs() < 1e-9);
    assert!((p.limits.continuous_wheel_torque_nm() - 31.104).abs() < 1e-9);
}

#[test]
fn example_file_is_the_rmp100() {
    let p = Parameters::from_toml_str(EXAMPLE).expect("example parses");
    assert_eq!(p, Parameters::rmp100());
}

#[test]
fn toml_round_trip() {
    let mut p = Parameters::rmp100();
    p.friction.viscous_nm_s_rad = 0.25;
    p.right_wheel.mass_kg = 2.5;
    let text = p.to_toml_string();
    assert_eq!(Parameters::from_toml_str(&text).expect("round trip"), p);
}

fn with(edit: &str, value: &str) -> String {
    // Replaces the first line starting with `edit =` in the example.
    let mut out = String::new();
    let mut done = false;
    for line in EXAMPLE.lines() {
        if !done && line.trim_start().starts_with(&format!("{edit} =")) {
            out.push_str(&format!("{edit} = {value}\n"));
            done = true;
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    assert!(done, "no line {edit}");
    out
}

#[test]
fn invalid_values_name_the_field() {
    for (key, value, field) in [
        ("mass_kg", "-1.0", "pendulum.mass_kg"),
        ("wheel_radius_m", "0.0", "wheel_radius_m"),
        ("half_track_m", "nan", "half_track_m"),
        ("inertia_y_kg_m2", "-0.1", "pendulum.inertia_y_kg_m2"),
        ("gear_ratio", "0", "limits.gear_ratio"),
        (
            "motor_continuous_current_a",
            "80.0",
            "limits.motor_continuous_current_a",
        ),
        ("gravity_m_s2", "inf", "gravity_m_s2"),
    ] {
        let err = Parameters::from_toml_str(&with(key, value)).expect_err("must be rejected");
        match &err {
            ParameterError::Invalid { field: f, .. } => assert_eq!(*f, field, "{err}"),
            other => panic!("expected Invalid for {field}, got {other}"),
        }
        assert!(
            err.to_string().contains(field),
            "message names the field: {err}"
        );
    }
    // The right wheel is reported as the right wheel.
    let mut p = Parameters::rmp100();
    p.right_wheel.inertia_spin_kg_m2 = -1.0;
    assert!(matches!(
        p.validate(),
        Err(ParameterError::Invalid {
            field: "right_wheel.inertia_spin_kg_m2",
            ..
        })
    ));
    assert!(Dynamics::new(p).is_err());
}

#[test]
fn syntax_errors_unknown_and_missing_keys_are_reported() {
    let typo = EXAMPLE.replace("com_distance_m", "com_distance");
    let err = Parameters::from_toml_str(&typo).expect_err("typo");
    assert!(matches!(err, ParameterError::Toml { .. }));
    assert!(err.to_string().contains("com_distance"), "{err}");
    let missing = EXAMPLE.replace("wheel_radius_m = 0.2", "");
    let err = Parameters::from_toml_str(&missing).expect_err("missing");
    assert!(err.to_string().contains("wheel_radius_m"), "{err}");
    assert!(Parameters::from_toml_str("wheel_radius_m = [").is_err());
}

#[test]
fn singular_combinations_are_rejected() {
    // A massless pendulum pivot with no inertia anywhere: forward/pitch block singular.
    let mut p = Parameters::rmp100();
    p.pendulum.inertia_y_kg_m2 = 0.0;
    p.left_wheel.mass_kg = 0.0;
    p.right_wheel.mass_kg = 0.0;
    p.left_wheel.inertia_spin_kg_m2 = 0.0;
    p.right_wheel.inertia_spin_kg_m2 = 0.0;
    assert!(
        matches!(p.validate(), Err(ParameterError::Inconsistent { .. })),
        "{:?}",
        p.validate()
    );
    // No yaw inertia at all.
    let mut p = Parameters::rmp100();
    p.pendulum.inertia_z_kg_m2 = 0.0;
    p.left_wheel.inertia_diametral_kg_m2 = 0.0;
    p.right_wheel.inertia_diametral_kg_m2 = 0.0;
    p.left_wheel.mass_kg = 0.0;
    p.right_wheel.mass_kg = 0.0;
    p.left_wheel.inertia_spin_kg_m2 = 0.0;
    p.right_wheel.inertia_spin_kg_m2 = 0.0;
    assert!(matches!(
        p.validate(),
        Err(ParameterError::Inconsistent { .. })
    ));
}

#[test]
fn friction_section_is_optional_and_validated() {
    let p = Parameters::from_toml_str(EXAMPLE).expect("parses");
    assert!(!p.friction.is_active());
    let text = format!("{EXAMPLE}\n[friction]\nviscous_nm_s_rad = 0.4\n");
    let p = Parameters::from_toml_str(&text).expect("parses");
    assert_eq!(p.friction.viscous_nm_s_rad, 0.4);
    assert_eq!(p.friction.coulomb_nm, 0.0);
    let text = format!("{EXAMPLE}\n[friction]\ncoulomb_nm = -1.0\n");
    assert!(matches!(
        Parameters::from_toml_str(&text),
        Err(ParameterError::Invalid {
            field: "friction.coulomb_nm",
            ..
        })
    ));
}
