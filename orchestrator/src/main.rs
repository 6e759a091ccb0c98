use clap::Parser;
use sweep::cli::{Cli, Cmd};
use sweep::commands::{self, Error};

fn main() {
    let cli = Cli::parse();
    #[cfg(unix)]
    if matches!(
        cli.command,
        Cmd::Plan(_) | Cmd::Status(_) | Cmd::Completions(_)
    ) {
        sweep::exec::signals::end_quietly_on_closed_stdout();
    }
    let result: Result<i32, Error> = match cli.command {
        Cmd::Run(args) => commands::run(args),
        Cmd::Plan(args) => commands::plan(args),
        Cmd::Status(args) => commands::status(args),
        Cmd::Report(args) => commands::report(args),
        Cmd::Clean(args) => commands::clean(args),
        Cmd::Audit(args) => commands::audit(args),
        Cmd::Cancel(args) => commands::cancel(args),
        Cmd::Setup => commands::setup(),
        Cmd::Completions(args) => commands::completions(args),
        Cmd::Task(args) => commands::task(args),
    };
    // The workers' pooled cgroups go with sweep (`exit` runs no destructors).
    #[cfg(target_os = "linux")]
    sweep::exec::cgroup::remove_idle();
    match result {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("{}", e.render());
            std::process::exit(e.exit_code());
        }
    }
}
