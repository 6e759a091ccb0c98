//! `sweep completions SHELL`: the shell's completion script, on stdout.

use std::io::Write;

use clap::CommandFactory;

use super::{EXIT_OK, Error};
use crate::cli::{Cli, CompletionsArgs};

/// Writes the completion script generated from the clap definition, so it
/// can never name a subcommand or flag that sweep lacks.
pub fn completions(args: CompletionsArgs) -> Result<i32, Error> {
    let mut script = Vec::new();
    clap_complete::generate(args.shell, &mut public_command(), "sweep", &mut script);
    // A closed pipe (`sweep completions bash | head`) is not worth an error;
    // the shell only needs what it read.
    let _ = std::io::stdout().lock().write_all(&script);
    Ok(EXIT_OK)
}

/// sweep's command without its hidden subcommands (`task`, which only the
/// Slurm batch scripts call): clap_complete would offer them too, and clap
/// cannot remove a subcommand, so the command is rebuilt from the rest.
fn public_command() -> clap::Command {
    let full = Cli::command();
    clap::Command::new("sweep")
        .version(env!("CARGO_PKG_VERSION"))
        .about(full.get_about().cloned().unwrap_or_default())
        .args(full.get_arguments().cloned())
        .subcommand_required(true)
        .subcommands(
            full.get_subcommands()
                .filter(|sub| !sub.is_hide_set())
                .cloned(),
        )
}
