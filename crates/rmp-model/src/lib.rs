//! rmp-model
