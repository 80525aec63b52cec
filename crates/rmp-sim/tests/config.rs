//! `SimConfig` through TOML: defaults, round trips, documented example, typed errors.

use rmp_sim::{ConfigError, SimConfig, Simulator};

#[test]
fn default_round_trips_through_toml() {
    let c = SimConfig::default();
    let text = c.to_toml_string().unwrap();
    let back = SimConfig::from_toml_str(&text).unwrap();
    assert_eq!(back, c);
    assert_eq!(SimConfig::from_toml_str("").unwrap(), c);
    Simulator::new(back, 0).unwrap();
}

#[test]
fn documented_example_parses() {
    let text = r#"
physics_dt_s = 0.001
sensor_delay_cycles = 1
faults = ["impulse@3.0=20", "drop-status@5.0+0.2"]

[firmware]
initial_mode = "balance"

[initial]
pitch_rad = 0.02

[noise.pitch]
std_dev = 0.001
"#;
    let c = SimConfig::from_toml_str(text).unwrap();
    assert_eq!(c.firmware.initial_mode, rmp_sim::OperationalMode::Balance);
    assert_eq!(c.fault_plan().unwrap().faults.len(), 2);
    assert_eq!(c.noise.pitch.std_dev, 0.001);
    assert_eq!(c.firmware.watchdog_timeout_s, 0.4);
    Simulator::new(c, 0).unwrap();
}

#[test]
fn errors_name_the_field() {
    let e = SimConfig::from_toml_str("physics_dt_s = \"fast\"").unwrap_err();
    assert!(
        matches!(e, ConfigError::Toml(ref m) if m.contains("physics_dt_s")),
        "{e}"
    );
    let e = SimConfig::from_toml_str("[firmware]\nwatchdog = 1").unwrap_err();
    assert!(e.to_string().contains("watchdog"), "{e}");
    let cases: [(&str, &str); 6] = [
        ("physics_dt_s = 0.003", "physics_dt_s"),
        ("physics_dt_s = -1.0", "physics_dt_s"),
        ("frame_spacing_s = 0.005", "frame_spacing_s"),
        (
            "[support]\nfront_pitch_rad = -0.1",
            "support.front_pitch_rad",
        ),
        (
            "[firmware]\ninitial_current_limit_scale = 1.5",
            "firmware.initial_current_limit_scale",
        ),
        ("[balance]\nr_diag = [0.0, 1.0]", "balance.r_diag[0]"),
    ];
    for (text, field) in cases {
        let c = SimConfig::from_toml_str(text).unwrap();
        let e = Simulator::new(c, 0).unwrap_err();
        assert!(e.to_string().contains(field), "{text}: {e}");
    }
    let mut c = SimConfig::default();
    c.robot.wheel_radius_m = f64::NAN;
    assert!(
        Simulator::new(c, 0)
            .unwrap_err()
            .to_string()
            .contains("robot")
    );
}

#[test]
fn time_errors_are_typed() {
    let mut s = Simulator::rmp100(0);
    s.advance_to(1.0).unwrap();
    assert!(matches!(
        s.advance_to(0.5),
        Err(rmp_sim::TimeError::Backwards { .. })
    ));
    assert!(matches!(
        s.advance_to(f64::NAN),
        Err(rmp_sim::TimeError::Invalid(_))
    ));
    assert!(matches!(
        s.advance_to(-1.0),
        Err(rmp_sim::TimeError::Invalid(_))
    ));
    s.advance_to(1.0).unwrap();
}

#[test]
fn shipped_example_is_the_default() {
    let text = include_str!("../examples/rmp100-sim.toml");
    assert_eq!(
        SimConfig::from_toml_str(text).unwrap(),
        SimConfig::default()
    );
}

#[test]
fn supports_can_be_removed_in_toml() {
    let c = SimConfig::from_toml_str("[support]\nsides = \"none\"").unwrap();
    assert_eq!(c.support.sides, rmp_sim::plant::SupportSides::None);
}
