//! rmp-control
