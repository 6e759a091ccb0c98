//! `sweep run FILE`: check the flags, then run the sweep (`engine`).

use std::time::Duration;

use super::{Error, load};
use crate::cli::{ExecutorArgs, ExecutorKind, RunArgs};
use crate::engine::{self, On, RunOptions};
use crate::exec::slurm::scripts::{self, SlurmOptions};

pub fn run(args: RunArgs) -> Result<i32, Error> {
    let loaded = load(&args.experiment)?;
    if args.grace < 0.0 || !args.grace.is_finite() {
        return Err(Error::Usage(
            "--grace must be a number of seconds, 0 or more".into(),
        ));
    }
    if args.jobs == Some(0) {
        return Err(Error::Usage("--jobs must be at least 1".into()));
    }
    let on = match args.executor.executor {
        ExecutorKind::Slurm => {
            let options = slurm_options(&args.executor);
            scripts::check(&engine::this_binary()?, &loaded.store.root, &options)
                .map_err(crate::exec::slurm::Error::from)?;
            On::Slurm {
                options,
                detach: args.detach,
            }
        }
        ExecutorKind::Local if args.detach => {
            return Err(Error::Usage("--detach is for --executor slurm".into()));
        }
        ExecutorKind::Local => On::Local,
    };
    engine::run(
        &loaded,
        RunOptions {
            jobs: args.jobs,
            retries: args.retries,
            retry_failed: args.retry_failed,
            progress: args.progress,
            grace: Duration::from_secs_f64(args.grace),
            log_limit: crate::exec::logs::LogLimit(args.log_limit),
            on,
        },
    )
}

/// The Slurm site options given on the command line.
pub(crate) fn slurm_options(a: &ExecutorArgs) -> SlurmOptions {
    SlurmOptions {
        partition: a.partition.clone(),
        account: a.account.clone(),
        qos: a.qos.clone(),
        array_parallelism: a.array_parallelism,
        sbatch_args: a.sbatch_args.clone(),
        max_array_size: a.max_array_size,
        signal_seconds: a.signal_seconds,
    }
}
