//! Fault campaign: data.
