//! The in-process bus: rmp-sim's virtual RMP in lockstep with the executor. `sync(t)`
//! advances the plant and firmware to `t`; reads return the frames it emitted up to then;
//! writes go straight into its firmware. Its bus conditions (bus-off, restart) arrive as CAN
//! error frames, exactly as a SocketCAN socket would report them.
//!
//! [`SimBus::realtime`] instead follows `CLOCK_MONOTONIC`: the simulator is advanced to the
//! present at every read and write (through its [`rmp_sim::CuClock`]: drift and phase), so its
//! status sets arrive at the simulated CU's own cadence, not at the executor's deadlines, and
//! each frame carries its emission time as its receive timestamp (what `SO_TIMESTAMPNS` gives
//! on a real bus). That is what the executor's phase lock is tested against.

use rmp_can::RawFrame;
use rmp_sim::{BusCondition, SimEvent, Simulator, TxItem};

use super::{Bus, BusEvent, RecvError, SendError, Truth, error_class};
use crate::clock::{Nanos, monotonic_now_ns, sleep_until_abs};

/// The simulator as a bus.
#[derive(Debug)]
pub struct SimBus {
    sim: Simulator,
    truth: Truth,
    sim_events: u64,
    last_sim_event: Option<SimEvent>,
    time_errors: u64,
    cu: rmp_sim::CuClock,
    /// Real time: `CLOCK_MONOTONIC` at the simulator's host time zero (set by the first
    /// `sync`); `None` for a lockstep bus.
    paced: Option<Pacing>,
    /// Real time: the emission time of the frame last read (wall clock).
    last_rx: Option<std::time::SystemTime>,
}

#[derive(Debug, Clone, Copy)]
struct Pacing {
    origin_ns: Option<Nanos>,
}

impl SimBus {
    /// Wraps a simulator (already configured, at time zero).
    pub fn new(sim: Simulator) -> Self {
        let cu = sim.config().cu_clock();
        let mut b = Self {
            sim,
            truth: Truth::default(),
            sim_events: 0,
            last_sim_event: None,
            time_errors: 0,
            cu,
            paced: None,
            last_rx: None,
        };
        b.refresh_truth();
        b
    }

    /// The simulator paced by `CLOCK_MONOTONIC` (see the module docs): for real-time runs.
    pub fn realtime(sim: Simulator) -> Self {
        let mut b = Self::new(sim);
        b.paced = Some(Pacing { origin_ns: None });
        b
    }

    /// Real time: host ns since the simulator's time zero, now.
    fn host_now_ns(&self) -> Option<Nanos> {
        let origin = self.paced?.origin_ns?;
        Some(monotonic_now_ns().saturating_sub(origin))
    }

    /// Real time: brings the simulator to the present.
    fn catch_up(&mut self) {
        if let Some(h) = self.host_now_ns()
            && self.sim.advance_to_ns(self.cu.sim_ns(h)).is_err()
        {
            self.time_errors += 1;
        }
    }

    fn drain_sim_events(&mut self) {
        while let Some(e) = self.sim.poll_event() {
            self.sim_events += 1;
            self.last_sim_event = Some(e);
        }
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
        if let Some(p) = self.paced.as_mut() {
            if p.origin_ns.is_none() {
                let t_ns = (t_s.max(0.0) * 1e9).round() as Nanos;
                p.origin_ns = Some(monotonic_now_ns().saturating_sub(t_ns));
            }
            self.catch_up();
        } else if !(0.0..1.8e10).contains(&t_s) {
            self.time_errors += 1;
        } else {
            let t_ns = (t_s * 1e9).round() as u64;
            if self.sim.advance_to_ns(self.cu.sim_ns(t_ns)).is_err() {
                self.time_errors += 1;
            }
        }
        self.drain_sim_events();
        self.refresh_truth();
    }

    fn try_recv(&mut self) -> Result<Option<BusEvent>, RecvError> {
        self.catch_up();
        let Some(t) = self.sim.poll_transmit() else {
            return Ok(None);
        };
        if let Some(now) = self.host_now_ns() {
            // The frame's emission time, on the wall clock (as a kernel timestamp is).
            let emitted = self.cu.host_ns(t.at_ns).min(now);
            let age = std::time::Duration::from_nanos(now - emitted);
            self.last_rx = std::time::SystemTime::now().checked_sub(age);
        }
        Ok(Some(match t.item {
            TxItem::Frame(f) => BusEvent::Frame(f),
            TxItem::BusError(c) => condition_event(c),
        }))
    }

    fn try_send(&mut self, frame: &RawFrame) -> Result<(), SendError> {
        self.catch_up();
        // A frame the firmware rejects is still "on the bus": the sender cannot know.
        let _ = self.sim.receive(frame);
        Ok(())
    }

    fn last_receive_time(&self) -> Option<std::time::SystemTime> {
        self.paced.and(self.last_rx)
    }

    fn receive_times_are_arrivals(&self) -> bool {
        self.paced.is_some()
    }

    fn wait_readable(&mut self, timeout: std::time::Duration) -> bool {
        let (Some(origin), Some(now)) = (self.paced.and_then(|p| p.origin_ns), self.host_now_ns())
        else {
            return false;
        };
        self.catch_up();
        let limit = now.saturating_add(timeout.as_nanos() as Nanos);
        let at = self
            .sim
            .next_transmit_ns()
            .unwrap_or_else(|| self.sim.next_status_ns());
        let due = self.cu.host_ns(at).clamp(now, limit);
        if due > now {
            sleep_until_abs(origin + due);
        }
        self.catch_up();
        self.sim
            .next_transmit_ns()
            .is_some_and(|at| at <= self.sim.now_ns())
    }

    fn truth(&self) -> Option<Truth> {
        Some(self.truth)
    }
}
