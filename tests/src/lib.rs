//! Integration tests of rmp.
