//! Reproducibility audits. `claims`: printed comparisons checked against
//! their own summary statistics, for when only a paper is at hand.

pub mod claims;
