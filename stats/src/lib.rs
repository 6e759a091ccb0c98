//! Statistics for reinforcement-learning reports: pure functions over
//! slices, no I/O, each documented with its formula.
//!
//! This crate knows nothing of files or runs; `sweep report` hands it
//! numbers. Every test statistic is checked against values scipy computed
//! (`tests/golden/`, with the script that wrote them).
//!
//! Conventions, stated once: standard deviations are *sample* SDs
//! (ddof = 1); intervals are two-sided; a statistic that is undefined for
//! its input (too few values, zero variance) is `NaN`, never a panic.
#![deny(missing_docs)]

mod bootstrap;
pub mod claims;
mod correction;
mod curves;
mod describe;
mod effect;
mod kendall;
mod ttest;

pub use bootstrap::{Rng, bootstrap_diff_interval, bootstrap_mean_interval};
pub use correction::{Correction, adjust, bonferroni, holm};
pub use curves::{auc, auc_episodes, final_return};
pub use describe::{Summary, iqm, mean, median, sample_sd, summarize, t_interval};
pub use effect::{EffectSize, hedges_g, min_detectable_effect, probability_of_improvement};
pub use kendall::tau_b;
pub use ttest::{TTest, Tost, Variance, t_test, tost, welch};
