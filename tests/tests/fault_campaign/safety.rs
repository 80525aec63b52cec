//! Fault campaign: safety.
