//! rmp-cli: the library behind the `rmp` binary — everything that touches sockets, clocks,
//! threads and files (the codec, model, controllers and simulator it drives are sans-IO crates).
//!
//! Each subcommand lives in [`cmd`]`::<name>` with its clap `Args` and a `run` function;
//! `main.rs` only parses the command line and dispatches.
pub mod authority;
pub mod bus;
pub mod candump;
pub mod clock;
pub mod cmd;
pub mod config;
pub mod estimator;
pub mod executor;
pub mod files;
pub mod inbox;
pub mod live;
pub mod log;
pub mod rate;
pub mod ros2;
pub mod rt;
pub mod supervisor;
