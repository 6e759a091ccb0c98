//! `sweep completions bash|zsh|fish`: the scripts parse, and a real bash
//! completes partial command lines with real subcommands, flags and values.

mod common;

use std::process::Command;

use common::{Sandbox, stdout};

/// sweep's public subcommands, written out by hand (`task` is hidden: only
/// the Slurm batch scripts call it).
const SUBCOMMANDS: [&str; 9] = [
    "run",
    "plan",
    "status",
    "report",
    "clean",
    "audit",
    "cancel",
    "setup",
    "completions",
];

fn script(shell: &str) -> String {
    let sandbox = Sandbox::new();
    let out = sandbox.run(&["completions", shell]);
    assert!(out.status.success(), "sweep completions {shell}: {out:?}");
    stdout(&out)
}

/// What bash's programmable completion offers for `words` (the last one is
/// the word being completed): the script is sourced, `complete -p sweep`
/// names the function bash would call, and it is called as bash calls it,
/// with COMP_WORDS/COMP_CWORD/COMP_LINE/COMP_POINT set and the command, the
/// current word and the previous word as arguments.
fn bash_complete(words: &[&str]) -> Vec<String> {
    let sandbox = Sandbox::new();
    let path = sandbox.path().join("sweep.bash");
    std::fs::write(&path, script("bash")).unwrap();
    let driver = r#"
        source "$1"; shift
        spec="$(complete -p sweep)" || exit 3
        func="${spec#*-F }"; func="${func%% *}"
        COMP_WORDS=("$@"); COMP_CWORD=$(( $# - 1 ))
        COMP_LINE="$*"; COMP_POINT=${#COMP_LINE}
        COMPREPLY=()
        "$func" sweep "${COMP_WORDS[COMP_CWORD]}" "${COMP_WORDS[COMP_CWORD-1]}"
        printf '%s\n' "${COMPREPLY[@]}"
    "#;
    let out = Command::new("bash")
        .args(["--norc", "--noprofile", "-c", driver, "bash"])
        .arg(&path)
        .args(words)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "bash completion of {words:?}: {out:?}"
    );
    stdout(&out)
        .lines()
        .filter(|l| !l.is_empty())
        .map(str::to_owned)
        .collect()
}

#[test]
fn the_subcommand_list_is_what_help_prints() {
    let out = Sandbox::new().run(&["--help"]);
    let help = stdout(&out);
    let listed: Vec<&str> = help
        .split_once("Commands:")
        .expect("a Commands: section")
        .1
        .lines()
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|name| *name != "help")
        .collect();
    assert_eq!(listed, SUBCOMMANDS, "{help}");
}

#[test]
fn the_bash_script_parses() {
    let sandbox = Sandbox::new();
    let path = sandbox.path().join("sweep.bash");
    std::fs::write(&path, script("bash")).unwrap();
    let out = Command::new("bash").arg("-n").arg(&path).output().unwrap();
    assert!(out.status.success(), "bash -n: {out:?}");
}

#[test]
fn bash_completes_subcommands_flags_and_values() {
    let all = bash_complete(&["sweep", ""]);
    for sub in SUBCOMMANDS {
        assert!(
            all.iter().any(|w| w == sub),
            "`sweep <TAB>` lacks {sub}: {all:?}"
        );
    }
    assert!(
        !all.iter().any(|w| w == "task"),
        "the hidden `task` is offered: {all:?}"
    );

    assert_eq!(bash_complete(&["sweep", "pl"]), ["plan"]);
    let mut ex = bash_complete(&["sweep", "plan", "--ex"]);
    ex.sort();
    assert_eq!(ex, ["--executor", "--explain"]);
    assert_eq!(bash_complete(&["sweep", "plan", "--expl"]), ["--explain"]);
    assert_eq!(bash_complete(&["sweep", "report", "--auc"]), ["--auc-axis"]);
    assert_eq!(
        bash_complete(&["sweep", "run", "--retry-f"]),
        ["--retry-failed"]
    );
    assert_eq!(bash_complete(&["sweep", "audit", "cl"]), ["claims"]);
    let mut progress = bash_complete(&["sweep", "run", "--progress", ""]);
    progress.sort();
    assert_eq!(progress, ["auto", "bar", "none", "plain"]);
    let shells = bash_complete(&["sweep", "completions", ""]);
    for shell in ["bash", "zsh", "fish"] {
        assert!(shells.iter().any(|w| w == shell), "{shells:?}");
    }
    // A flag of another subcommand is not offered.
    assert_eq!(
        bash_complete(&["sweep", "status", "--ex"]),
        Vec::<String>::new()
    );
}

#[test]
fn zsh_and_fish_scripts_name_every_subcommand() {
    let zsh = script("zsh");
    assert!(
        zsh.starts_with("#compdef sweep"),
        "{}",
        &zsh[..zsh.len().min(200)]
    );
    let fish = script("fish");
    for sub in SUBCOMMANDS {
        // zsh's `_describe` entries are 'NAME:help'; fish offers a
        // subcommand with `-a "NAME"` while none is given yet.
        assert!(zsh.contains(&format!("'{sub}:")), "zsh lacks {sub}");
        assert!(
            fish.lines()
                .any(|l| l.contains("__fish_sweep_needs_command")
                    && l.contains(&format!("-a \"{sub}\""))),
            "fish lacks {sub}"
        );
    }
    assert!(
        !zsh.contains("'task:") && !fish.contains("-a \"task\""),
        "the hidden `task` is offered"
    );
}
