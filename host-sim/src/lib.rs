//! # footfall-sim
//!
//! The simulator of the paper's 3-link and 5-link bipeds (being written; see issue 3).
