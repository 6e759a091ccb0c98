//! Reproducibility audits. `store`: whether a results store is complete,
//! traceable and intact. `claims`: printed comparisons checked against
//! their own summary statistics, for when only a paper is at hand.

pub mod claims;
pub mod determinism;
pub mod store;
