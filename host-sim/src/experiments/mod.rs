//! The paper's experiments on the simulator: walking trials, learning (Section IV-A), timing
//! (Sections II-B, IV-B) and stability (Section IV-C).

pub mod walk;
