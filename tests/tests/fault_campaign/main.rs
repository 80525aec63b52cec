//! The fault campaign (issue 17): every way rmp was found to fail safely-but-wrongly, as a test
//! that drives the `rmp` binary the way a hostile user or another tool's user would.
//!
//! One module per area, so the campaign runs as one target (`cargo test --test fault_campaign`).

mod common;
mod data;
mod inputs;
mod safety;
