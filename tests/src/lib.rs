//! # footfall-tests
//!
//! Closed-loop tests across the crates live in `tests/tests/`. This library holds what they share.
