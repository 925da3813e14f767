//! The paper's experiments on the simulator: walking trials, learning (Section IV-A), timing
//! (Sections II-B, IV-B) and stability (Section IV-C).
//!
//! - [`walk`]: one closed-loop trial of the firmware controller against the simulated robot.
//! - [`learn`]: `footfall-sim learn`, learning foot placement over trials, several seeds at once.
//! - [`map_storage`]: a seed's learning with the Poincaré map dense or sparse.
//! - [`timing`]: `footfall-sim timing`, fixed against adapted walking frequency on slopes.
//! - [`stability`]: `footfall-sim stability`, the learned cycle's fixed point and eq. (21).
//! - [`robustness`]: `footfall-sim robustness`, learned policies on a grid of
//!   sensing, plant and slope.
//! - [`estimation`]: `footfall-sim estimation`, the controller's state estimate against the truth.
//! - [`plots`]: the paper's figures as SVG and PNG.

pub mod estimation;
pub mod files;
pub mod learn;
pub mod map_storage;
pub mod plots;
pub mod policy;
pub mod records;
pub mod robustness;
pub mod shards;
pub mod stability;
pub mod timing;
pub mod walk;
