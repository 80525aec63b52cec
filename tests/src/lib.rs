//! Integration tests of rmp, and the hardware-in-the-loop harness they run on.
//!
//! The [`hil`] module owns everything a HIL test needs that is not the test itself: deciding where
//! the tests can run (a host with a vcan interface, or a small Linux VM booted with qemu on hosts
//! whose kernel has no CAN), building the static binaries, packing and booting the VM, and mapping
//! the guest's results back to pass/fail. It never decides what a test asserts.

pub mod foxglove_ws;
pub mod hil;
pub mod netns;
pub mod phase;
pub mod python;
pub mod rmp_bin;
