//! The simulator encodes with its own platform table, signs included: a `[sim.platform.signs]`
//! that disagrees with the host's table emulates a unit whose fields have the other sign.

use rmp_can::{Platform, PlatformConfig, SignOverrides, StatusAssembler, WireSigns};
use rmp_sim::{SimConfig, Simulator};

/// The first complete set after `t_s` of a simulator moving forward and turning, read with the
/// default host table.
fn read(signs: Option<SignOverrides>) -> rmp_can::RmpStatus {
    let mut cfg = SimConfig::default();
    cfg.initial.velocity_m_s = 0.5;
    cfg.initial.yaw_rate_rad_s = 0.4;
    cfg.initial.pitch_rad = 0.05;
    cfg.initial.pitch_rate_rad_s = 0.2;
    cfg.firmware.motors_enabled = false;
    cfg.platform = PlatformConfig {
        signs,
        ..PlatformConfig::default()
    };
    let mut sim = Simulator::new(cfg, 1).expect("valid config");
    sim.advance_to(0.1).expect("time");
    let mut asm = StatusAssembler::new(Platform::rmp100());
    let mut last = None;
    while let Some(t) = sim.poll_transmit() {
        if let Some(f) = t.frame()
            && let Some(s) = asm.push(f).status
        {
            last = Some(s);
        }
    }
    last.expect("a complete set")
}

/// A status field: its sign's name and its value.
type Field = (&'static str, fn(&rmp_can::RmpStatus) -> f64);

#[test]
fn each_sim_sign_flips_what_the_host_reads() {
    let base = read(None);
    assert!(base.pitch_rad > 0.01 && base.left_wheel_velocity_m_s > 0.1);
    assert!(base.left_wheel_displacement_m > 0.01 && base.yaw_rate_rad_s > 0.1);
    let get: [Field; 8] = [
        ("pitch", |r| r.pitch_rad),
        ("pitch_rate", |r| r.pitch_rate_rad_s),
        ("left_wheel_velocity", |r| r.left_wheel_velocity_m_s),
        ("right_wheel_velocity", |r| r.right_wheel_velocity_m_s),
        ("left_wheel_displacement", |r| r.left_wheel_displacement_m),
        ("right_wheel_displacement", |r| r.right_wheel_displacement_m),
        ("yaw_rate", |r| r.yaw_rate_rad_s),
        ("yaw_displacement", |r| r.yaw_displacement_rad),
    ];
    for (i, (name, _)) in get.iter().enumerate() {
        let mut s = WireSigns::default();
        let x = s
            .field_mut(name)
            .unwrap_or_else(|| panic!("no sign field {name}"));
        *x = x.flipped();
        let st = read(Some(SignOverrides::all(s)));
        for (j, (other, g)) in get.iter().enumerate() {
            let (a, b) = (g(&st), g(&base));
            assert!(b.abs() > 1e-3, "{other} reads {b}: nothing to flip");
            let want = if i == j { -b } else { b };
            assert!(
                (a - want).abs() < 1e-9,
                "sim sign {name}: {other} = {a}, want {want}"
            );
        }
    }
}
