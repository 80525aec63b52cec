//! Fault campaign: inputs.
