//! The in-process bus: rmp-sim's virtual RMP in lockstep with the executor. `sync(t)`
//! advances the plant and firmware to `t`; reads return the frames it emitted up to then;
//! writes go straight into its firmware. Its bus conditions (bus-off, restart) arrive as CAN
//! error frames, exactly as a SocketCAN socket would report them.

use rmp_can::RawFrame;
use rmp_sim::{BusCondition, SimEvent, Simulator, TxItem};

use super::{Bus, BusEvent, RecvError, SendError, Truth, error_class};

/// The simulator as a bus.
#[derive(Debug)]
pub struct SimBus {
    sim: Simulator,
    truth: Truth,
    sim_events: u64,
    last_sim_event: Option<SimEvent>,
    time_errors: u64,
}

impl SimBus {
    /// Wraps a simulator (already configured, at time zero).
    pub fn new(sim: Simulator) -> Self {
        let mut b = Self {
            sim,
            truth: Truth::default(),
            sim_events: 0,
            last_sim_event: None,
            time_errors: 0,
        };
        b.refresh_truth();
        b
    }

    /// The simulator.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// The simulator, mutably (fault injection in tests).
    pub fn simulator_mut(&mut self) -> &mut Simulator {
        &mut self.sim
    }

    /// Simulator events seen (firmware actions, faults, rejected frames).
    pub fn sim_events(&self) -> u64 {
        self.sim_events
    }

    /// Times `sync` was asked to go backwards or to an invalid time (ignored).
    pub fn time_errors(&self) -> u64 {
        self.time_errors
    }

    fn refresh_truth(&mut self) {
        let t = self.sim.truth();
        self.truth = Truth {
            x_m: t.pose.x_m,
            y_m: t.pose.y_m,
            theta_rad: t.pose.theta_rad,
            pitch_rad: t.pitch_rad,
            pitch_rate_rad_s: t.pitch_rate_rad_s,
            v_m_s: t.velocity_m_s,
            omega_rad_s: t.yaw_rate_rad_s,
        };
    }
}

/// The error frame a simulator bus condition shows up as on SocketCAN.
pub fn condition_event(c: BusCondition) -> BusEvent {
    let class = match c {
        BusCondition::BusOff => error_class::BUS_OFF,
        BusCondition::Restarted => error_class::RESTARTED,
    };
    BusEvent::Error {
        class,
        data: [0; 8],
    }
}

impl Bus for SimBus {
    fn describe(&self) -> &str {
        "sim"
    }

    fn sync(&mut self, t_s: f64) {
        if self.sim.advance_to(t_s).is_err() {
            self.time_errors += 1;
        }
        while let Some(e) = self.sim.poll_event() {
            self.sim_events += 1;
            self.last_sim_event = Some(e);
        }
        self.refresh_truth();
    }

    fn try_recv(&mut self) -> Result<Option<BusEvent>, RecvError> {
        Ok(self.sim.poll_transmit().map(|t| match t.item {
            TxItem::Frame(f) => BusEvent::Frame(f),
            TxItem::BusError(c) => condition_event(c),
        }))
    }

    fn try_send(&mut self, frame: &RawFrame) -> Result<(), SendError> {
        // A frame the firmware rejects is still "on the bus": the sender cannot know.
        let _ = self.sim.receive(frame);
        Ok(())
    }

    fn truth(&self) -> Option<Truth> {
        Some(self.truth)
    }
}
