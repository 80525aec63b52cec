//! A minimal host for tests at the CAN boundary: sends 0x413/0x412 frames, advances the
//! simulator one 10 ms cycle at a time, and decodes what comes back with rmp-can.
#![allow(dead_code)]

use rmp_can::{
    Command, CommandEcho, ConfigCommand, CuStatus, ForeAftYawDisplacement, ModeBattery,
    MotorTorque, PitchRoll, Platform, RawFrame, RmpFrame, WheelDisplacement, WheelVelocityYawRate,
};
use rmp_sim::{SimConfig, Simulator, TxItem};

/// The decoded frames of one status set (the latest of each id seen in the cycle).
#[derive(Debug, Clone, Default)]
pub struct Cycle {
    pub at_ns: Vec<u64>,
    pub frames: Vec<RawFrame>,
    pub bus_errors: Vec<rmp_sim::BusCondition>,
    pub pitch_roll: Option<PitchRoll>,
    pub wheels: Option<WheelVelocityYawRate>,
    pub displacement: Option<WheelDisplacement>,
    pub fore_aft_yaw: Option<ForeAftYawDisplacement>,
    pub torque: Option<MotorTorque>,
    pub mode: Option<ModeBattery>,
    pub echo: Option<CommandEcho>,
    pub cu: Option<CuStatus>,
    pub decode_errors: usize,
}

impl Cycle {
    pub fn pitch_rad(&self, p: &Platform) -> f64 {
        self.pitch_roll.expect("0x401").pitch_rad(p)
    }
    pub fn velocity_m_s(&self, p: &Platform) -> f64 {
        let w = self.wheels.expect("0x402");
        0.5 * (w.left_wheel_velocity_m_s(p) + w.right_wheel_velocity_m_s(p))
    }
    pub fn yaw_rate_rad_s(&self, p: &Platform) -> f64 {
        self.wheels.expect("0x402").yaw_rate_rad_s(p)
    }
    pub fn cu(&self) -> CuStatus {
        self.cu.expect("0x680")
    }
    pub fn ids(&self) -> Vec<u16> {
        self.frames.iter().map(|f| f.id()).collect()
    }
}

pub struct Host {
    pub sim: Simulator,
    pub platform: Platform,
    pub t_ns: u64,
}

pub const CYCLE_NS: u64 = 10_000_000;

impl Host {
    pub fn new(config: SimConfig, seed: u64) -> Self {
        let sim = Simulator::new(config, seed).expect("valid config");
        let platform = *sim.platform();
        let mut h = Self {
            sim,
            platform,
            t_ns: 0,
        };
        // Drain the t = 0 set.
        h.collect();
        h
    }

    pub fn default_balance() -> Self {
        let mut c = SimConfig::default();
        c.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
        Self::new(c, 1)
    }

    pub fn command(&self, v: f64, w: f64) -> RawFrame {
        Command::new(v, w).encode(&self.platform).to_raw()
    }

    pub fn config_command(&self, config: ConfigCommand) -> RawFrame {
        Command::new(0.0, 0.0)
            .with_config(config)
            .encode(&self.platform)
            .to_raw()
    }

    fn collect(&mut self) -> Cycle {
        let mut c = Cycle::default();
        while let Some(tx) = self.sim.poll_transmit() {
            match tx.item {
                TxItem::Frame(f) => {
                    c.at_ns.push(tx.at_ns);
                    c.frames.push(f);
                    match RmpFrame::decode(&f) {
                        Ok(RmpFrame::PitchRoll(x)) => c.pitch_roll = Some(x),
                        Ok(RmpFrame::WheelVelocityYawRate(x)) => c.wheels = Some(x),
                        Ok(RmpFrame::WheelDisplacement(x)) => c.displacement = Some(x),
                        Ok(RmpFrame::ForeAftYawDisplacement(x)) => c.fore_aft_yaw = Some(x),
                        Ok(RmpFrame::MotorTorque(x)) => c.torque = Some(x),
                        Ok(RmpFrame::ModeBattery(x)) => c.mode = Some(x),
                        Ok(RmpFrame::CommandEcho(x)) => c.echo = Some(x),
                        Ok(RmpFrame::CuStatus(x)) => c.cu = Some(x),
                        Ok(_) => {}
                        Err(_) => c.decode_errors += 1,
                    }
                }
                TxItem::BusError(b) => c.bus_errors.push(b),
            }
        }
        c
    }

    /// Sends `frames` at the present time, then advances one cycle and returns its status set.
    pub fn cycle(&mut self, frames: &[RawFrame]) -> Cycle {
        for f in frames {
            let _ = self.sim.receive(f);
        }
        self.t_ns += CYCLE_NS;
        self.sim.advance_to_ns(self.t_ns).expect("monotonic");
        self.collect()
    }

    /// Runs `n` cycles sending the same frames each cycle; returns every cycle.
    pub fn run(&mut self, n: usize, frames: &[RawFrame]) -> Vec<Cycle> {
        (0..n).map(|_| self.cycle(frames)).collect()
    }
}
