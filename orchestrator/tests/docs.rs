//! The docs lead nowhere that does not exist: every relative link in
//! README.md, docs/*.md and python_workers/*.md resolves, and every sweep
//! flag they name is a flag of sweep, asked of the real clap `Command`.
//!
//! Links: `[text](target)` outside code. An `http(s):`/`mailto:` target is
//! not followed; a relative one must name an existing file or directory,
//! relative to the Markdown file; a `#fragment` must be the GitHub anchor of
//! a heading of the target (or of the file itself), which must be Markdown.
//!
//! Which flags are sweep's — the rule:
//! - A *command line* is a line of a fenced code block (shell comments in it
//!   are read as prose) or the text of a code span. In it, a command whose
//!   program is sweep (`sweep`, `bin/sweep`, any path ending in `/sweep`;
//!   after a `$ ` prompt, `VAR=value` words, `exec`/`time`/`env`, or a `|`,
//!   `;`, `&&`, `||`, `$(`) is followed down the subcommands its words name,
//!   and every `--long` or `-s` word up to the command's end must be a flag
//!   of the subcommand reached (the value of a flag that takes one is
//!   skipped; a word naming no subcommand where one is required is an
//!   error). Commands of every other program (`cargo`, `python`, `uv`,
//!   `sbatch`, …) are not read.
//! - A code span that is only flags (it starts with `-`) is a prose mention:
//!   in a table row after a span holding a sweep command line, it must be a
//!   flag of that command's subcommand; anywhere else, a flag of some sweep
//!   subcommand — unless [`OTHER_PROGRAMS`] lists it with the program whose
//!   flag it is, as the Slurm page does for sbatch's options.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use clap::{ArgAction, Command, CommandFactory};

/// Flags the docs mention in prose that belong to another program.
const OTHER_PROGRAMS: &[(&str, &str)] = &[
    ("--cpus-per-task", "sbatch"),
    ("--mem", "sbatch"),
    ("--time", "sbatch"),
    ("--gpus-per-task", "sbatch"),
    ("--signal", "sbatch"),
    ("--requeue", "sbatch"),
    ("--locked", "cargo"),
];

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn sweep_command() -> Command {
    let mut cmd = sweep::cli::Cli::command();
    cmd.build();
    cmd
}

/// The Markdown files the test reads: README.md, docs/*.md, python_workers/*.md.
fn doc_files() -> Vec<PathBuf> {
    let root = repo();
    let mut files = vec![root.join("README.md")];
    for dir in ["docs", "python_workers"] {
        let mut in_dir: Vec<PathBuf> = std::fs::read_dir(root.join(dir))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "md"))
            .collect();
        in_dir.sort();
        files.extend(in_dir);
    }
    files
}

#[derive(Default)]
struct Findings {
    problems: Vec<String>,
    links: usize,
    flags: usize,
}

#[test]
fn every_relative_link_and_every_sweep_flag_in_the_docs_exists() {
    let files = doc_files();
    assert!(
        files.iter().any(|f| f.starts_with(repo().join("docs"))),
        "no docs/*.md found"
    );
    let cmd = sweep_command();
    let mut found = Findings::default();
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        let name = file.strip_prefix(repo()).unwrap().display().to_string();
        check_markdown(&name, file, &text, &cmd, &mut found);
    }
    println!(
        "{} files, {} links, {} flags checked",
        files.len(),
        found.links,
        found.flags
    );
    assert!(
        found.problems.is_empty(),
        "{} problem(s) in the docs:\n{}",
        found.problems.len(),
        found.problems.join("\n")
    );
    // The docs link between their pages and name many flags: a parser that
    // found none would pass vacuously.
    assert!(found.links >= 20, "only {} links checked", found.links);
    assert!(found.flags >= 50, "only {} flags checked", found.flags);
}

/// Reads one Markdown file: its code blocks' lines as command lines, its
/// prose paragraphs, list items and table rows for links and code spans.
fn check_markdown(name: &str, path: &Path, text: &str, cmd: &Command, found: &mut Findings) {
    let mut fence: Option<(char, usize)> = None;
    let mut unit: Vec<&str> = Vec::new();
    let mut unit_line = 0;
    // A code line ending in `\` continues on the next (from `continued_line`).
    let mut continued = String::new();
    let mut continued_line = 0;
    let flush = |unit: &mut Vec<&str>, line: usize, found: &mut Findings| {
        if !unit.is_empty() {
            let at = format!("{name}:{line}");
            check_prose(&at, path, &unit.join(" "), cmd, found);
            unit.clear();
        }
    };
    for (i, line) in text.lines().enumerate() {
        let n = i + 1;
        let trimmed = line.trim_start();
        if let Some((c, len)) = fence {
            if trimmed.starts_with(&c.to_string().repeat(len))
                && trimmed.trim_start_matches(c).trim().is_empty()
            {
                fence = None;
            } else if let Some(head) = line.strip_suffix('\\') {
                if continued.is_empty() {
                    continued_line = n;
                }
                continued.push_str(head);
                continued.push(' ');
            } else if continued.is_empty() {
                check_code_line(&format!("{name}:{n}"), path, line, cmd, found);
            } else {
                let whole = std::mem::take(&mut continued) + line;
                check_code_line(
                    &format!("{name}:{continued_line}"),
                    path,
                    &whole,
                    cmd,
                    found,
                );
            }
            continue;
        }
        if let Some(c) = ['`', '~']
            .into_iter()
            .find(|c| trimmed.starts_with(&c.to_string().repeat(3)))
        {
            flush(&mut unit, unit_line, found);
            fence = Some((c, trimmed.len() - trimmed.trim_start_matches(c).len()));
            continue;
        }
        let starts_unit = trimmed.starts_with('|')
            || trimmed.starts_with('#')
            || trimmed.starts_with("- ")
            || trimmed.starts_with("* ")
            || trimmed
                .split_once(". ")
                .is_some_and(|(d, _)| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()));
        if trimmed.is_empty() || starts_unit {
            flush(&mut unit, unit_line, found);
        }
        if trimmed.is_empty() {
            continue;
        }
        if unit.is_empty() {
            unit_line = n;
        }
        unit.push(line);
        // A table row is a unit of its own (its spans share the row's
        // context), and so is a heading.
        if trimmed.starts_with('|') || trimmed.starts_with('#') {
            flush(&mut unit, unit_line, found);
        }
    }
    flush(&mut unit, unit_line, found);
}

/// A line of a code block: the command before any comment, the comment as prose.
fn check_code_line(at: &str, path: &Path, line: &str, cmd: &Command, found: &mut Findings) {
    let (code, comment) = split_comment(line);
    check_command_line(at, code, cmd, found);
    if let Some(comment) = comment {
        check_prose(at, path, comment, cmd, found);
    }
}

/// Splits a shell line at a `#` that starts a word outside quotes.
fn split_comment(line: &str) -> (&str, Option<&str>) {
    let mut quote: Option<char> = None;
    let mut prev_space = true;
    for (i, c) in line.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '\'' || c == '"' => quote = Some(c),
            None if c == '#' && prev_space => return (&line[..i], Some(&line[i + 1..])),
            None => {}
        }
        prev_space = c.is_whitespace();
    }
    (line, None)
}

/// A paragraph, list item or table row: its links, and its code spans.
fn check_prose(at: &str, path: &Path, text: &str, cmd: &Command, found: &mut Findings) {
    let (spans, masked) = code_spans(text);
    for target in link_targets(&masked) {
        found.links += 1;
        if let Err(problem) = check_link(path, &target) {
            found
                .problems
                .push(format!("{at}: link `{target}`: {problem}"));
        }
    }
    let is_row = text.trim_start().starts_with('|');
    let mut row_command: Option<Vec<String>> = None;
    for span in spans {
        let span = span.replace("\\|", "|");
        if span.starts_with('-') {
            let flags: Vec<&str> = span
                .split_whitespace()
                .flat_map(|w| w.split('/'))
                .filter(|w| is_flag(w))
                .collect();
            for flag in flags {
                found.flags += 1;
                let result = match (&row_command, is_row) {
                    (Some(path), true) => check_flag(&subcommand(cmd, path), flag),
                    _ => check_flag_anywhere(cmd, flag),
                };
                if let Err(problem) = result {
                    found.problems.push(format!("{at}: `{span}`: {problem}"));
                }
            }
        } else if let Some(path) = check_command_line(at, &span, cmd, found) {
            row_command = Some(path);
        }
    }
}

/// CommonMark code spans: a run of n backticks up to the next run of exactly
/// n. Returns the spans' texts and the text with each span blanked out (so a
/// bracket inside code is not read as a link).
fn code_spans(text: &str) -> (Vec<String>, String) {
    let chars: Vec<char> = text.chars().collect();
    let run = |i: usize| chars[i..].iter().take_while(|&&c| c == '`').count();
    let mut spans = Vec::new();
    let mut masked = String::new();
    let mut i = 0;
    while i < chars.len() {
        if chars[i] != '`' {
            masked.push(chars[i]);
            i += 1;
            continue;
        }
        let n = run(i);
        let mut j = i + n;
        let close = loop {
            if j >= chars.len() {
                break None;
            }
            if chars[j] == '`' {
                let m = run(j);
                if m == n {
                    break Some(j);
                }
                j += m;
            } else {
                j += 1;
            }
        };
        match close {
            Some(j) => {
                let inner: String = chars[i + n..j].iter().collect();
                let stripped = match inner.strip_prefix(' ').and_then(|s| s.strip_suffix(' ')) {
                    Some(s) if !s.trim().is_empty() => s.to_owned(),
                    _ => inner,
                };
                spans.push(stripped);
                masked.push_str("CODE");
                i = j + n;
            }
            None => {
                // An unmatched run is literal text.
                masked.extend(std::iter::repeat_n('`', n));
                i += n;
            }
        }
    }
    (spans, masked)
}

/// The targets of `[text](target)` and `![alt](target)` links.
fn link_targets(text: &str) -> Vec<String> {
    let mut targets = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find("](") {
        let after = &rest[at + 2..];
        let Some(end) = after.find(')') else { break };
        // `[x](target "title")`: the target is the first word.
        if let Some(target) = after[..end].split_whitespace().next() {
            targets.push(target.trim_matches(['<', '>']).to_owned());
        }
        rest = &after[end..];
    }
    targets
}

fn check_link(from: &Path, target: &str) -> Result<(), String> {
    if ["http://", "https://", "mailto:"]
        .iter()
        .any(|s| target.starts_with(s))
    {
        return Ok(());
    }
    if target.starts_with('/') {
        return Err("an absolute path; link relative to this file".into());
    }
    let (file, fragment) = match target.split_once('#') {
        Some((f, frag)) => (f, Some(frag)),
        None => (target, None),
    };
    let resolved = if file.is_empty() {
        from.to_path_buf()
    } else {
        from.parent().unwrap().join(file)
    };
    if !resolved.exists() {
        let shown = resolved.strip_prefix(repo()).unwrap_or(&resolved);
        return Err(format!("{} does not exist", shown.display()));
    }
    let Some(fragment) = fragment else {
        return Ok(());
    };
    if resolved.extension().is_none_or(|x| x != "md") {
        return Err("a #fragment on a file that is not Markdown".into());
    }
    let anchors = heading_anchors(&std::fs::read_to_string(&resolved).unwrap());
    if anchors.contains(fragment) {
        Ok(())
    } else {
        Err(format!(
            "no heading with anchor #{fragment} (there are: {anchors:?})"
        ))
    }
}

/// GitHub's anchors for a Markdown file's headings: the heading's text
/// without inline markup, lower-cased, with every character that is not a
/// letter, digit, space, `-` or `_` removed and spaces made `-`; a repeated
/// anchor gets `-1`, `-2`, ….
fn heading_anchors(text: &str) -> BTreeSet<String> {
    let mut anchors = BTreeSet::new();
    let mut in_fence = false;
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with("```") || t.starts_with("~~~") {
            in_fence = !in_fence;
            continue;
        }
        if in_fence || !t.starts_with('#') {
            continue;
        }
        let hashes = t.len() - t.trim_start_matches('#').len();
        let Some(title) = t[hashes..].strip_prefix(' ') else {
            continue;
        };
        if hashes > 6 {
            continue;
        }
        let base: String = title
            .trim()
            .to_lowercase()
            .chars()
            .filter(|c| c.is_alphanumeric() || matches!(c, ' ' | '-' | '_'))
            .map(|c| if c == ' ' { '-' } else { c })
            .collect();
        let mut anchor = base.clone();
        let mut k = 0;
        while anchors.contains(&anchor) {
            k += 1;
            anchor = format!("{base}-{k}");
        }
        anchors.insert(anchor);
    }
    anchors
}

fn is_flag(word: &str) -> bool {
    let mut chars = word.chars();
    chars.next() == Some('-')
        && match chars.next() {
            Some('-') => chars.next().is_some_and(|c| c.is_ascii_alphabetic()),
            Some(c) => c.is_ascii_alphabetic(),
            None => false,
        }
}

/// Checks every sweep command in a command line; returns the subcommand
/// path of the last one (for a table row's later flag spans).
fn check_command_line(
    at: &str,
    line: &str,
    cmd: &Command,
    found: &mut Findings,
) -> Option<Vec<String>> {
    let mut last = None;
    for words in commands(line) {
        let mut words = words.into_iter().skip_while(|w| {
            w == "$"
                || matches!(w.as_str(), "exec" | "time" | "env")
                || w.split_once('=').is_some_and(|(k, _)| {
                    !k.is_empty() && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                })
        });
        let Some(program) = words.next() else {
            continue;
        };
        if program.rsplit('/').next() != Some("sweep") {
            continue;
        }
        let rest: Vec<String> = words.collect();
        last = Some(check_sweep_words(at, &rest, cmd, found));
    }
    last
}

/// Splits a shell line into its commands' words at `|`, `;`, `&&`, `||`,
/// `&` and `$( … )`; quotes are dropped from the words.
fn commands(line: &str) -> Vec<Vec<String>> {
    let mut out = vec![Vec::new()];
    for raw in line.split_whitespace() {
        let mut word = raw;
        let mut starts = false;
        for prefix in ["\"$(", "$(", "(", "`"] {
            if let Some(w) = word.strip_prefix(prefix) {
                word = w;
                starts = true;
                break;
            }
        }
        if starts || matches!(word, "|" | ";" | "&&" | "||" | "&") {
            out.push(Vec::new());
            if !starts {
                continue;
            }
        }
        let mut ends = false;
        for suffix in [")\"", ")", ";", "`"] {
            if let Some(w) = word.strip_suffix(suffix) {
                word = w;
                ends = true;
                break;
            }
        }
        let word = word.trim_matches(['"', '\'']);
        if !word.is_empty() {
            out.last_mut().unwrap().push(word.to_owned());
        }
        if ends {
            out.push(Vec::new());
        }
    }
    out
}

/// Follows `words` down sweep's subcommands, checking every flag on the
/// subcommand reached so far. Returns the subcommand path.
fn check_sweep_words(
    at: &str,
    words: &[String],
    root: &Command,
    found: &mut Findings,
) -> Vec<String> {
    let mut path: Vec<String> = Vec::new();
    let mut positional_seen = false;
    let mut skip_value = false;
    for word in words {
        if skip_value {
            skip_value = false;
            continue;
        }
        if word == "--" {
            break;
        }
        let cmd = subcommand(root, &path);
        if is_flag(word) {
            found.flags += 1;
            match check_flag(&cmd, word) {
                Ok(takes_value) => skip_value = takes_value && !word.contains('='),
                Err(problem) => found.problems.push(format!(
                    "{at}: `sweep {} {word}`: {problem}",
                    path.join(" ")
                )),
            }
            continue;
        }
        if !positional_seen && cmd.has_subcommands() {
            if let Some(sub) = cmd.find_subcommand(word.as_str()) {
                path.push(sub.get_name().to_owned());
                continue;
            }
            if cmd.is_subcommand_required_set() || cmd.get_positionals().next().is_none() {
                found.problems.push(format!(
                    "{at}: `sweep {} {word}`: no such subcommand",
                    path.join(" ")
                ));
                break;
            }
        }
        positional_seen = true;
    }
    path
}

fn subcommand(root: &Command, path: &[String]) -> Command {
    path.iter().fold(root.clone(), |cmd, name| {
        cmd.find_subcommand(name.as_str()).unwrap().clone()
    })
}

/// Whether `flag` (`--name`, `--name=value` or `-c…`) is an argument of
/// `cmd`; on success, whether it takes a value.
fn check_flag(cmd: &Command, flag: &str) -> Result<bool, String> {
    let found = if let Some(long) = flag.strip_prefix("--") {
        let long = long.split_once('=').map_or(long, |(name, _)| name);
        cmd.get_arguments().find(|a| {
            a.get_long() == Some(long) || a.get_all_aliases().is_some_and(|al| al.contains(&long))
        })
    } else {
        let short = flag.chars().nth(1).unwrap();
        cmd.get_arguments().find(|a| {
            a.get_short() == Some(short)
                || a.get_all_short_aliases()
                    .is_some_and(|al| al.contains(&short))
        })
    };
    match found {
        Some(arg) => Ok(matches!(
            arg.get_action(),
            ArgAction::Set | ArgAction::Append
        )),
        None => Err(format!("`sweep {}` has no flag {flag}", cmd.get_name())),
    }
}

/// A prose mention: a flag of some sweep subcommand, or another program's.
fn check_flag_anywhere(root: &Command, flag: &str) -> Result<bool, String> {
    let name = flag.split_once('=').map_or(flag, |(name, _)| name);
    if OTHER_PROGRAMS.iter().any(|(other, _)| *other == name) {
        return Ok(false);
    }
    let mut stack = vec![root.clone()];
    while let Some(cmd) = stack.pop() {
        if check_flag(&cmd, flag).is_ok() {
            return Ok(false);
        }
        stack.extend(cmd.get_subcommands().cloned());
    }
    Err(format!(
        "no sweep subcommand has {flag} (another program's? list it in OTHER_PROGRAMS)"
    ))
}

// The checker against hand-made pages: it must fail where the docs are wrong.

fn problems_in(markdown: &str) -> Vec<String> {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("other.md"),
        "# Other page\n\n## A `code` heading (twice)\n",
    )
    .unwrap();
    let page = dir.path().join("page.md");
    std::fs::write(&page, markdown).unwrap();
    let mut found = Findings::default();
    check_markdown("page.md", &page, markdown, &sweep_command(), &mut found);
    found.problems
}

#[test]
fn a_broken_link_or_fragment_is_found() {
    assert_eq!(
        problems_in("See [it](other.md#a-code-heading-twice) and [top](#title).\n\n# Title\n"),
        Vec::<String>::new()
    );
    let problems = problems_in(
        "# Title\n\nSee [it](missing.md), [this](other.md#nope) and\n[that](#untitled).\n",
    );
    assert_eq!(problems.len(), 3, "{problems:?}");
    assert!(
        problems[0].starts_with("page.md:3: link `missing.md`"),
        "{problems:?}"
    );
    assert!(problems[1].contains("#nope"), "{problems:?}");
    assert!(problems[2].contains("#untitled"), "{problems:?}");
    // A bracket inside code is not a link.
    assert_eq!(problems_in("`a[0](x)` is code\n"), Vec::<String>::new());
}

#[test]
fn an_invented_flag_is_found_on_command_lines_and_in_prose() {
    let ok = "```sh\nsweep plan exp.yaml --explain --only seed=0   # see `--json`\n\
              PYTHONPATH=x \"$(bin/sweep setup)\" -m pytest -q -p no:cacheprovider\n\
              cargo build --release --locked -p sweep\n```\n\n\
              `sweep audit claims FILE --json` and `--jobs/-j N`; sbatch's `--mem`.\n\n\
              | `sweep report [STORE]` | `--baseline METHOD`, `--last K` |\n";
    assert_eq!(problems_in(ok), Vec::<String>::new());

    let bad = "```sh\nsweep plan exp.yaml --explian   # see `--jsn`\n```\n\n\
               Run `sweep status --tail 3 --follow`, or `--no-such-flag`.\n\n\
               | `sweep status [STORE]` | `--explain` |\n\n\
               `sweep frobnicate --json`\n";
    let problems = problems_in(bad);
    let expect = [
        ("page.md:2:", "--explian"),
        ("page.md:2:", "--jsn"),
        ("page.md:5:", "--follow"),
        ("page.md:5:", "--no-such-flag"),
        ("page.md:7:", "--explain"),
        ("page.md:9:", "frobnicate"),
    ];
    assert_eq!(problems.len(), expect.len(), "{problems:#?}");
    for (problem, (at, what)) in problems.iter().zip(expect) {
        assert!(
            problem.starts_with(at) && problem.contains(what),
            "{problem} (expected {at} {what})"
        );
    }
}
