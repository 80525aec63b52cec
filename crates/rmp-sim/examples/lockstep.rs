//! Drives the simulator in lockstep the way the executor does: one 0x413 per 10 ms cycle, the
//! status set decoded by rmp-can's `StatusAssembler`. Balance mode, a 0.5 m/s step at 1 s.
//!
//! `cargo run -p rmp-sim --example lockstep --release [seconds]`

use rmp_can::{Command, ConfigCommand, ModeRequest, StatusAssembler};
use rmp_sim::{Simulator, TxItem};

fn main() {
    let seconds: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let mut sim = Simulator::rmp100(7);
    let platform = *sim.platform();
    let mut assembler = StatusAssembler::new(platform);
    let balance = Command::new(0.0, 0.0)
        .with_config(ConfigCommand::OperationalMode(ModeRequest::Balance))
        .encode(&platform)
        .to_raw();
    if let Err(e) = sim.receive(&balance) {
        eprintln!("{e}");
    }
    let cycles = seconds * 100;
    let mut sets = 0;
    for k in 1..=cycles {
        let v = if k >= 100 { 0.5 } else { 0.0 };
        let cmd = Command::new(v, 0.0).encode(&platform).to_raw();
        if let Err(e) = sim.receive(&cmd) {
            eprintln!("{e}");
        }
        if let Err(e) = sim.advance_to_ns(k * 10_000_000) {
            eprintln!("{e}");
            return;
        }
        while let Some(tx) = sim.poll_transmit() {
            if let TxItem::Frame(f) = tx.item
                && let Some(status) = assembler.push(&f).status
            {
                sets += 1;
                if k % 50 == 0 {
                    println!(
                        "t={:5.2} s  pitch={:+6.2}°  v={:+.3} m/s  x={:+.3} m",
                        tx.at_s(),
                        status.pitch_rad.to_degrees(),
                        status.forward_velocity_m_s(),
                        status.fore_aft_displacement_m,
                    );
                }
            }
        }
    }
    let t = sim.truth();
    println!(
        "{sets} status sets; truth: x={:.3} m y={:.3} m pitch={:.3}° v={:.3} m/s",
        t.pose.x_m,
        t.pose.y_m,
        t.pitch_rad.to_degrees(),
        t.velocity_m_s
    );
}
