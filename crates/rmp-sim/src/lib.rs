//! # rmp-sim — a virtual Segway RMP-100 that speaks the real CAN protocol
//!
//! The simulator is the default plant of `rmp run` and the robot at the other end of every
//! hardware-in-the-loop test, so it behaves like the machine at the CAN boundary: 0x413 and
//! 0x412 frames in, the 10 ms status set 0x400–0x407 and 0x680 out, quantised exactly as the
//! real frames carry it (rmp-can's per-frame count structs and [`rmp_can::Platform`]).
//!
//! - [`plant`]: rmp-model's nonlinear dynamics (4.4) + planar pose (4.2), RK4 at 1 kHz, the
//!   tractor-mode support and the floor as stiff damped pitch contacts, impulses.
//! - [`firmware`]: the control unit — command limits, scale factors, acceleration ramps, the
//!   0.4 s command watchdog, table 5.2's configuration commands, tractor mode (per-wheel PI
//!   servos, [`servo`]), balance mode ([`balance`]: a discrete LQR per gain schedule, engaging
//!   only within ±5°), trips (pitch > 45°, roll > 60°), shutdown, status words.
//! - [`sensors`], [`noise`]: readings with seeded Gaussian noise and bias, delay in whole cycles.
//! - [`fault`]: fault injection and its text grammar (`drop-status@5.0+0.2`, `impulse@3.0=20`).
//! - [`config`]: [`SimConfig`], serde/TOML with documented defaults.
//! - [`sim`]: [`Simulator`], the sans-IO core: `receive`, `advance_to`, `poll_transmit`, `truth`.
//!
//! ```
//! use rmp_can::{Command, Platform};
//! use rmp_sim::{Simulator, TxItem};
//!
//! let mut sim = Simulator::rmp100(42);
//! let platform = Platform::rmp100();
//! for k in 1..=100 {
//!     sim.receive(&Command::new(0.3, 0.0).encode(&platform).to_raw()).unwrap();
//!     sim.advance_to(k as f64 * 0.01).unwrap();
//!     while let Some(tx) = sim.poll_transmit() {
//!         if let TxItem::Frame(frame) = tx.item {
//!             assert!((0x400..=0x407).contains(&frame.id()) || frame.id() == 0x680);
//!         }
//!     }
//! }
//! assert!(sim.truth().velocity_m_s > 0.25);
//! ```
//!
//! ## Room
//! This crate owns the virtual robot: plant integration, firmware behaviour, sensors, faults and
//! the simulator's configuration. It never touches sockets, clocks, threads or files (the
//! executor in rmp-cli does), never decides what a host should command (rmp-control), and
//! never re-implements the codec (rmp-can) or the physics (rmp-model).
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod balance;
pub mod config;
pub mod fault;
pub mod firmware;
pub mod link;
pub mod noise;
pub mod plant;
pub mod sensors;
pub mod servo;
pub mod sim;
pub mod watchdog;

pub use config::{ConfigError, CuClock, SimConfig, TorqueReport};
pub use fault::{Fault, FaultKind, FaultPlan, FaultSpecError, HandMotionKind, Sensor};
pub use firmware::{OperationalMode, Power, PowerOffCause};
pub use sim::{
    BusCondition, GroundTruth, ReceiveError, Reception, SimError, SimEvent, SimEventKind, SimStats,
    Simulator, TimeError, Transmit, TxItem,
};
