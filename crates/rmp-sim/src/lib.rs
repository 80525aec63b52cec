//! rmp-sim
