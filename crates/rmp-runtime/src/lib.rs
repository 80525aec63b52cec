//! rmp-runtime: the part of rmp that makes a controller safe to run on a robot — the
//! deterministic 100 Hz executor (read → update → write), the supervisor that decides, the
//! command inbox with its authority arbiter, the state estimator, injected clocks, the
//! real-time thread set-up, and the buses the loop talks to (the simulator, and behind features
//! SocketCAN and the USB link).
//!
//! The sans-IO crates (`rmp-can`, `rmp-model`, `rmp-control`, `rmp-sim`) are pure; this crate
//! is where the clock, the threads and the sockets are. Sinks (the MCAP log of `rmp-log`, the
//! live server of `rmp-live`, the ROS 2 bridge of `rmp-ros2`) sit around the loop, never in it.
#![warn(missing_docs)]

pub mod authority;
pub mod bounds;
pub mod bus;
pub mod clock;
pub mod estimator;
pub mod executor;
pub mod inbox;
pub mod notify;
pub mod plan;
pub mod rate;
pub mod rt;
pub mod supervisor;
