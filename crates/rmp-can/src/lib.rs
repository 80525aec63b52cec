//! rmp-can
