//! Validation: every class of bad experiment file gets an error naming file,
//! line, column and key, exit code 2, and nothing written.

mod common;
use common::*;

/// Runs `sweep run` and `sweep plan` on `yaml`; both must fail with exit 2,
/// print every `expected` fragment, and leave no file behind.
fn rejects(yaml: &str, expected: &[&str]) {
    let sb = Sandbox::new();
    sb.experiment(yaml);
    for cmd in ["run", "plan"] {
        let out = sb.run(&[cmd, "exp.yaml", "--store", "store"]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{cmd}: {err}");
        for e in expected {
            assert!(err.contains(e), "{cmd}: expected {e:?} in:\n{err}");
        }
        assert!(err.contains("nothing was run or written"), "{err}");
        assert!(sb.files().is_empty(), "{cmd} wrote {:?}", sb.files());
        assert!(!sb.store().exists());
    }
}

#[test]
fn unknown_key_with_suggestion() {
    rejects(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparms: {x: 1}\n{worker}\n",
        &[
            "exp.yaml:5:1: key `parms`: unknown key",
            "did you mean `params`?",
        ],
    );
}

#[test]
fn unknown_nested_key() {
    rejects(
        "name: t\nenvs: [a]\nmethods: [m]\nresources:\n  thread: 2\n{worker}\n",
        &[
            "exp.yaml:5:3: key `resources.thread`: unknown key",
            "did you mean `threads`?",
        ],
    );
}

#[test]
fn unknown_environment_and_method_names_for_the_project_workers() {
    rejects(
        "name: t\nenvs: [reachr, hopper]\nmethods: [env_rewrd]\n",
        &[
            "exp.yaml:2:8: key `envs[0]`: unknown environment `reachr`",
            "did you mean `reacher`?",
            "exp.yaml:3:11: key `methods[0]`: unknown method `env_rewrd`",
            "did you mean `env_reward`?",
        ],
    );
}

#[test]
fn a_variant_must_use_a_method_the_workers_implement() {
    rejects(
        "name: t\nenvs: [reacher]\nmethods:\n  r4-noisy:\n    use: r5\n    params: {rater: {noise: 0.2}}\n",
        &[
            "exp.yaml:5:10: key `methods.r4-noisy.use`: unknown method `r5`",
            "did you mean `r4`?",
        ],
    );
    rejects(
        "name: t\nenvs: {long: {use: reacher/x}}\nmethods: [env_reward]\n",
        &["exp.yaml:2:20: key `envs.long.use`: `reacher/x` would escape"],
    );
}

#[test]
fn wrong_types() {
    rejects(
        "name: t\nseeds: five\nenvs: [a]\nmethods: [m]\nresources: {threads: two, time_limit: soon}\nretry: {backoff: later}\n{worker}\n",
        &[
            "exp.yaml:2:8: key `seeds`: expected a list of seeds",
            "key `resources.threads`: expected a non-negative integer, found a string",
            "key `resources.time_limit`: cannot read `soon` as a duration",
            "key `retry.backoff`: cannot read `later` as a duration",
        ],
    );
    // A count alone could mean either; the hint writes both.
    rejects(
        "name: t\nseeds: 5\nenvs: [a]\nmethods: [m]\n{worker}\n",
        &[
            "exp.yaml:2:8: key `seeds`: expected a list of seeds or {count, start}, found an integer",
            "hint: `seeds: {count: 5}` runs 5 seeds from 0; `seeds: [5]` runs seed 5",
        ],
    );
    // A count of 0 would be no seeds: only the list is offered.
    rejects(
        "name: t\nseeds: 0\nenvs: [a]\nmethods: [m]\n{worker}\n",
        &["found an integer\n  hint: `seeds: [0]` runs seed 0"],
    );
}

/// Both durations of a file say what one looks like.
#[test]
fn a_bad_duration_gets_an_example() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nenvs: [a]\nmethods: [m]\nresources: {time_limit: soon}\nretry: {backoff: later}\n{worker}\n");
    let err = stderr(&sb.run(&["plan", "exp.yaml"]));
    assert_eq!(
        err.matches("hint: for example 90s, 30m, 2h or 1h30m")
            .count(),
        2,
        "{err}"
    );
}

#[test]
fn empty_grids() {
    rejects(
        "name: t\nseeds: []\nenvs: [a]\nmethods: [m]\n{worker}\n",
        &["exp.yaml:2:8: key `seeds`: no seeds: the grid is empty"],
    );
    rejects(
        "name: t\nenvs: []\nmethods: [m]\n{worker}\n",
        &["exp.yaml:2:7: key `envs`: no envs: the grid is empty"],
    );
    rejects(
        "name: t\nenvs: [a]\n{worker}\n",
        &["key `methods`: missing"],
    );
}

#[test]
fn duplicate_names() {
    rejects(
        "name: t\nenvs: [a, b, a]\nmethods: [m]\n{worker}\n",
        &["exp.yaml:2:14: key `envs`: `a` is listed twice"],
    );
    rejects(
        "name: t\nseeds: [1, 1]\nenvs: [a]\nmethods: [m]\n{worker}\n",
        &["key `seeds`: seed 1 is listed twice"],
    );
    rejects(
        "name: t\nenvs: [a]\nmethods: [m]\nstages:\n  - {name: s}\n  - {name: s}\n{worker}\n",
        &["exp.yaml:6:12: key `stages[1].name`: stage `s` is defined twice"],
    );
    rejects(
        "name: t\nname: u\n",
        &["exp.yaml:2:1: invalid YAML: duplicate key `name`"],
    );
}

#[test]
fn names_that_would_escape_the_store() {
    rejects(
        "name: ../evil\nenvs: [a]\nmethods: [m]\n{worker}\n",
        &["exp.yaml:1:7: key `name`: `../evil` would escape the store directory"],
    );
    rejects(
        "name: t\nenvs: [a/b]\nmethods: [m]\n{worker}\n",
        &["key `envs[0]`: `a/b` would escape the store directory"],
    );
}

#[test]
fn stage_dag_errors() {
    rejects(
        "name: t\nenvs: [a]\nmethods: [m]\nstages:\n  - {name: collect, over: [env]}\n  - {name: train, needs: [colect]}\n{worker}\n",
        &[
            "exp.yaml:6:26: key `stages[1].needs`: unknown stage `colect`",
            "did you mean `collect`?",
        ],
    );
    rejects(
        "name: t\nenvs: [a]\nmethods: [m]\nstages:\n  - {name: x, needs: [y]}\n  - {name: y, needs: [x]}\n{worker}\n",
        &["the stages' needs form a cycle: x -> y -> x"],
    );
    rejects(
        "name: t\nenvs: [a]\nmethods: [m]\nstages:\n  - {name: x, over: [env, sed]}\n{worker}\n",
        &["unknown axis `sed`", "did you mean `seed`?"],
    );
}

/// A typo in the methods list breaks the overrides that name the method
/// right: the typo's error comes first (the file's order), and the
/// override's does not suggest the typo as the fix.
#[test]
fn a_typo_in_the_methods_list_comes_first_and_is_not_suggested() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nenvs: [reacher]\nmethods: [env_reward, rbrll]\noverrides:\n  - when: {method: rbrl}\n    params: {x: 1}\n");
    let out = sb.run(&["plan", "exp.yaml"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    let typo = err
        .find(
            "exp.yaml:3:23: key `methods[1]`: unknown method `rbrll`\n  hint: did you mean `rbrl`?",
        )
        .expect(&err);
    let broken = err
        .find("exp.yaml:5:20: key `overrides[0].when.method`: `rbrl` is not one of the experiment's methods\n  hint: this experiment's methods: env_reward, rbrll")
        .expect(&err);
    assert!(typo < broken, "not in the file's order:\n{err}");
    assert!(!err.contains("did you mean `rbrll`"), "{err}");
}

#[test]
fn unknown_stage_names_for_the_project_workers_point_at_the_name() {
    rejects(
        "name: t\nenvs: [reacher]\nmethods: [env_reward]\nstages:\n  - name: trian\n",
        &[
            "exp.yaml:5:11: key `stages[0].name`: unknown stage `trian`",
            "did you mean `train`?",
        ],
    );
}

#[test]
fn override_references_are_checked() {
    rejects(
        "name: t\nenvs: [a]\nmethods: [m]\noverrides:\n  - when: {env: b}\n    params: {x: 1}\n{worker}\n",
        &[
            "exp.yaml:5:17: key `overrides[0].when.env`: `b` is not one of the experiment's envs",
            "hint: this experiment's envs: a",
        ],
    );
    // Each name at its own place, in the override it is in (the second
    // override's used to point at the first's line).
    rejects(
        "name: t\nseeds: [0, 1]\nenvs: [a, b]\nmethods: [m]\nstages:\n  - {name: train, methods: [m, n]}\noverrides:\n  - when: {env: a}\n    params: {x: 1}\n  - when: {env: [a, c], seed: [1, 5]}\n    params: {x: 2}\n{worker}\n",
        &[
            "exp.yaml:6:32: key `stages[0].methods[1]`: `n` is not one of the experiment's methods",
            "exp.yaml:10:21: key `overrides[1].when.env[1]`: `c` is not one of the experiment's envs",
            "exp.yaml:10:35: key `overrides[1].when.seed[1]`: seed 5 is not among the experiment's seeds",
        ],
    );
}

#[test]
fn yaml_syntax_errors_have_positions() {
    rejects(
        "name: t\nenvs: [a\nmethods: [m]\n",
        &["exp.yaml:", "invalid YAML"],
    );
}

#[test]
fn bad_set_and_only() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nenvs: [a]\nmethods: [m]\n{worker}\n");
    let out = sb.run(&[
        "run",
        "exp.yaml",
        "--store",
        "store",
        "--set",
        "total_steps=5",
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--set: key `total_steps`: unknown key"),
        "{err}"
    );
    let out = sb.run(&["run", "exp.yaml", "--store", "store", "--set", "params.x"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("expected KEY=VALUE"),
        "{}",
        stderr(&out)
    );
    // A value that is not YAML says where in the value it broke.
    for (set, place) in [
        ("seeds=[0, 1]]", "invalid value (column 7): "),
        ("seeds=[0, 1", "invalid value (at its end): "),
        ("params.x={a: 1}}", "invalid value (column 7): "),
    ] {
        let out = sb.run(&["run", "exp.yaml", "--store", "store", "--set", set]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(place), "{set}: {err}");
    }
    assert!(!sb.path().join("store").exists());
    let out = sb.run(&["run", "exp.yaml", "--store", "store", "--only", "env=b"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("--only: key `env=b`: unknown env `b`"),
        "{}",
        stderr(&out)
    );
    // Seeds are listed, not guessed at by edit distance ("did you mean `0`?").
    let out = sb.run(&["run", "exp.yaml", "--store", "store", "--only", "seed=9"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains(
            "--only: key `seed=9`: seed 9 is not among the experiment's seeds\n  hint: this experiment's seeds: 0\n"
        ),
        "{}",
        stderr(&out)
    );
    assert!(sb.files().is_empty());
    // One job reads in the singular.
    let out = sb.run(&["plan", "exp.yaml", "--store", "store"]);
    assert!(
        stdout(&out).contains("\n1 job: 0 done,"),
        "{}",
        stdout(&out)
    );
}

/// Slurm's site options that would write a broken `#SBATCH` line are
/// usage errors before anything is written: an empty name
/// (`--partition=`), a throttle of 0 tasks (`%0`), a line break.
#[test]
fn slurm_options_that_would_break_the_batch_script_are_refused() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\n{worker}\n");
    for (args, expected) in [
        (&["--partition", ""][..], "--partition is empty"),
        (&["--account="][..], "--account is empty"),
        (&["--sbatch="][..], "--sbatch is empty"),
        (&["--array-parallelism", "0"][..], "0 is not in 1.."),
        (
            &["--qos", "a\n#SBATCH --mem=1"][..],
            "--qos `a\n#SBATCH --mem=1`: use letters",
        ),
        (&["--sbatch=--x\nrm x"][..], "spans lines"),
    ] {
        for cmd in ["run", "plan"] {
            let out = sb.run(
                &[
                    &[cmd, "exp.yaml", "--store", "store", "--executor", "slurm"],
                    args,
                ]
                .concat(),
            );
            let err = stderr(&out);
            assert_eq!(out.status.code(), Some(2), "{cmd} {args:?}: {err}");
            assert!(
                err.contains(expected),
                "{cmd} {args:?}: expected {expected:?} in:\n{err}"
            );
            assert!(!sb.store().exists(), "{cmd} {args:?} made the store");
        }
    }
}

#[test]
fn several_errors_are_reported_together() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nenvs: []\nmethods: [m]\nretry: {retries: -1}\nextra: 1\n{worker}\n");
    let out = sb.run(&["plan", "exp.yaml", "--store", "store"]);
    let err = stderr(&out);
    assert!(err.contains("3 errors"), "{err}");
}

#[test]
fn missing_file() {
    let sb = Sandbox::new();
    let out = sb.run(&["run", "nope.yaml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("nope.yaml: cannot read the experiment file"),
        "{}",
        stderr(&out)
    );
}

/// Nine levels of ten aliases each: 10⁹ values once expanded.
fn alias_bomb(indent: &str) -> String {
    let mut text = format!("{indent}l0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]\n");
    for level in 1..=9 {
        let prev = format!("*l{}", level - 1);
        let items = [prev.as_str(); 10].join(", ");
        text.push_str(&format!("{indent}l{level}: &l{level} [{items}]\n"));
    }
    text
}

/// The largest resident set of any child this test process has waited for,
/// in KiB (Linux reports ru_maxrss in KiB).
#[cfg(target_os = "linux")]
fn children_max_rss_kib() -> i64 {
    let mut usage = std::mem::MaybeUninit::<nix::libc::rusage>::zeroed();
    // SAFETY: getrusage writes a complete rusage into the pointer.
    let rc = unsafe { nix::libc::getrusage(nix::libc::RUSAGE_CHILDREN, usage.as_mut_ptr()) };
    assert_eq!(rc, 0);
    unsafe { usage.assume_init() }.ru_maxrss
}

/// Issue 14: alias bombs used 4–8 GB before an allocation failure.
#[test]
fn alias_bombs_are_refused_with_a_position_in_bounded_memory() {
    rejects(
        &format!(
            "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\n{}{{worker}}\n",
            alias_bomb("")
        ),
        &[
            "exp.yaml:",
            "invalid YAML: the document holds more than 200000 values once its aliases are expanded",
        ],
    );
    rejects(
        &format!(
            "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams:\n{}{{worker}}\n",
            alias_bomb("  ")
        ),
        &["alias bomb"],
    );
    #[cfg(target_os = "linux")]
    {
        let kib = children_max_rss_kib();
        assert!(kib < 200 * 1024, "a sweep process used {kib} KiB");
    }
}

#[test]
fn huge_and_negative_seed_counts_get_one_true_message() {
    let sb = Sandbox::new();
    for (count, expected) in [
        (
            "1000000000",
            "exp.yaml:2:16: key `seeds.count`: 1000000000 seeds is more than the 100000 a plan may hold",
        ),
        (
            "-3",
            "exp.yaml:2:16: key `seeds.count`: must not be negative",
        ),
        (
            "100000000000000000000",
            "exp.yaml:2:16: key `seeds.count`: is too large for a 64-bit integer",
        ),
    ] {
        sb.experiment(&format!(
            "name: t\nseeds: {{count: {count}}}\nenvs: [a]\nmethods: [m]\n{{worker}}\n"
        ));
        let out = sb.run(&["plan", "exp.yaml", "--store", "store"]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(expected), "expected {expected:?} in:\n{err}");
        assert!(!err.contains("missing"), "{err}");
        assert!(!err.contains("found a float"), "{err}");
        assert_eq!(err.matches("error:").count(), 1, "one message: {err}");
    }
}

#[test]
fn a_byte_that_is_not_utf8_is_named_by_line_and_column() {
    let sb = Sandbox::new();
    let path = sb.path().join("exp.yaml");
    std::fs::write(&path, b"name: t\nenvs: [caf\xe9]\n").unwrap();
    let out = sb.run(&["plan", "exp.yaml", "--store", "store"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("exp.yaml:2:11: this byte is not UTF-8"),
        "{err}"
    );
}

/// Issue 15: a typo in a worker parameter passed `sweep plan` and failed
/// only when its job started, possibly hours into a sweep.
#[test]
fn worker_parameters_are_checked_against_the_workers_schema_at_plan_time() {
    rejects(
        "name: t\nenvs: [reacher]\nmethods: [r4, env_reward]\nstages:\n  - {name: collect, over: [env]}\n  - {name: train, needs: [collect]}\noverrides:\n  - when: {method: r4}\n    params:\n      reward: {updates: 10.5}\n      sac: {learning_rat: 0.001}\n  - when: {method: env_reward}\n    params: {sac: {total_steps: many}}\n",
        &[
            "exp.yaml:11:13: key `overrides[0].params.sac.learning_rat`: unknown parameter for method `r4` (stage `train`)",
            "did you mean `learning_rate`?",
            "exp.yaml:10:16: key `overrides[0].params.reward.updates`: expected an integer, found a float",
            "exp.yaml:13:20: key `overrides[1].params.sac.total_steps`: expected an integer, found a string for method `env_reward`",
        ],
    );
}

/// The same typo in three overrides reaches different jobs from each: each
/// error names the override that reached its jobs (all three used to point
/// at the first, which does not apply to env_reward at all). So does a bad
/// mapping, whose keys sit one level below the problem.
#[test]
fn a_bad_parameter_is_named_where_it_reached_its_jobs() {
    let yaml = "name: t\nenvs: [reacher]\nmethods: [r4, env_reward]\nseeds: [0, 1]\nstages:\n  - {name: collect, over: [env]}\n  - {name: train, needs: [collect]}\noverrides:\n  - when: {method: r4}\n    params: {sac: {totl_steps: 10, bogus: {x: 1}}}\n  - when: {method: env_reward}\n    params: {sac: {totl_steps: 20, bogus: {x: 2}}}\n  - when: {method: env_reward, seed: 1}\n    params: {sac: {totl_steps: 30}}\nparams: {sac: {net_arch: [64, x]}}\n";
    let expected = [
        "exp.yaml:10:20: key `overrides[0].params.sac.totl_steps`: unknown parameter for method `r4` (stage `train`), in 2 jobs",
        "exp.yaml:10:36: key `overrides[0].params.sac.bogus`: unknown parameter for method `r4` (stage `train`), in 2 jobs",
        "exp.yaml:12:20: key `overrides[1].params.sac.totl_steps`: unknown parameter for method `env_reward` (stage `train`), in job train.reacher.env_reward.s0-",
        "exp.yaml:12:36: key `overrides[1].params.sac.bogus`: unknown parameter for method `env_reward` (stage `train`), in 2 jobs",
        "exp.yaml:14:20: key `overrides[2].params.sac.totl_steps`: unknown parameter for method `env_reward` (stage `train`), in job train.reacher.env_reward.s1-",
        // A list's element is named down to its index, once per job kind.
        "exp.yaml:15:16: key `params.sac.net_arch[1]`: expected an integer, found a string for stage `collect`",
        "exp.yaml:15:16: key `params.sac.net_arch[1]`: expected an integer, found a string for method `r4`",
        "exp.yaml:15:16: key `params.sac.net_arch[1]`: expected an integer, found a string for method `env_reward`",
    ];
    rejects(yaml, &expected);
    let sb = Sandbox::new();
    sb.experiment(yaml);
    let err = stderr(&sb.run(&["plan", "exp.yaml"]));
    assert_eq!(err.matches("error:").count(), expected.len(), "{err}");
}

/// A typo in a mapping other methods take by a YAML merge key (`<<: *a`)
/// is named where it is written, the anchor's line, once per method it
/// reached.
#[test]
fn a_bad_parameter_merged_in_is_named_at_its_anchor() {
    rejects(
        "name: t\nenvs: [reacher]\nmethods:\n  r4: &common\n    params: {sac: {learning_rat: 0.1}}\n  rbrl:\n    <<: *common\n",
        &[
            "exp.yaml:5:20: key `methods.r4.params.sac.learning_rat`: unknown parameter for method `r4`",
            "exp.yaml:5:20: key `methods.rbrl.params.sac.learning_rat`: unknown parameter for method `rbrl`",
        ],
    );
    rejects(
        "name: t\nenvs: [reacher]\nmethods:\n  r4: {}\n  rbrl:\n    <<: [{}, 3]\n",
        &[
            "exp.yaml:6:14: invalid YAML: a merge key `<<` takes a mapping or a list of mappings (e.g. `<<: *base`), found an integer",
        ],
    );
}

/// A number outside its field's range (`Range` in the workers' params) is
/// refused at plan time, where a worker would refuse it (or torch fail on
/// it) only when its stage runs — after hours of the stages before it.
#[test]
fn a_parameter_out_of_its_range_is_refused_before_anything_runs() {
    rejects(
        "name: t\nenvs: [reacher]\nmethods: [r4, env_reward]\nstages:\n  - {name: collect, over: [env]}\n  - {name: train, needs: [collect]}\nparams:\n  sac: {batch_size: 0, gamma: 1.5, learning_rate: 0, net_arch: [64, 0], gradient_steps: -1}\noverrides:\n  - when: {method: r4}\n    params: {rater: {noise: -0.1, n_classes: 1}}\n",
        &[
            "exp.yaml:8:9: key `params.sac.batch_size`: 0 is out of range: must be at least 1 for stage `collect`",
            "exp.yaml:8:24: key `params.sac.gamma`: 1.5 is out of range: must be between 0 and 1",
            "exp.yaml:8:36: key `params.sac.learning_rate`: 0 is out of range: must be > 0",
            "exp.yaml:8:54: key `params.sac.net_arch[1]`: 0 is out of range: must be at least 1",
            "exp.yaml:11:22: key `overrides[0].params.rater.noise`: -0.1 is out of range: must be between 0 and 1",
            "exp.yaml:11:35: key `overrides[0].params.rater.n_classes`: 1 is out of range: must be at least 2",
        ],
    );
    // A number of the wrong type is one error, not also one of range.
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nenvs: [reacher]\nmethods: [env_reward]\nparams: {sac: {batch_size: 0.5}}\n",
    );
    let err = stderr(&sb.run(&["plan", "exp.yaml"]));
    assert!(err.contains("expected an integer, found a float"), "{err}");
    assert!(!err.contains("out of range"), "{err}");
}

/// A parameter set for every job that only some job kinds take (`rater`:
/// r4 and rbrl, not collect or env_reward) names who takes it and the
/// override that reaches just them.
#[test]
fn a_parameter_only_some_jobs_take_names_them() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nenvs: [reacher]\nmethods: [r4, rbrl, env_reward]\nstages:\n  - {name: collect, over: [env]}\n  - {name: train, needs: [collect]}\n",
    );
    let out = sb.run(&["plan", "exp.yaml", "--set", "params.rater.noise=0.2"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    let hint = "hint: `rater` is a parameter of methods `r4`, `rbrl` only; to give it just to them, set it in an override with `when: {method: [r4, rbrl]}`";
    assert_eq!(err.matches(hint).count(), 2, "{err}");
    assert!(
        err.contains("unknown parameter for stage `collect`"),
        "{err}"
    );
    assert!(
        err.contains("unknown parameter for method `env_reward`"),
        "{err}"
    );
}

/// A parameter named `a.b` could not be told from `a: {b: …}` by `--set`,
/// `--explain` or a message: refused where it is written.
#[test]
fn a_parameter_name_with_a_dot_is_refused() {
    rejects(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nparams: {x: {\"a.b\": 1}}\noverrides:\n  - when: {seed: 0}\n    params: {\"y[0]\": 2}\n{worker}\n",
        &[
            "exp.yaml:5:14: key `params.x.a.b`: the parameter name `a.b` holds `.` or `[`",
            "exp.yaml:8:14: key `overrides[0].params.y[0]`: the parameter name `y[0]` holds",
        ],
    );
}

/// A bad value a `--set` wrote is named as that `--set`: into a method's
/// own params (a key the file has or not), the last of two for one key,
/// and not a later `--set` that merged beside it or one into the file's
/// `params` layer, which every `--set params.…` comes after.
#[test]
fn a_bad_parameter_from_a_set_is_named_as_the_set_that_wrote_it() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nparams: {sac: {total_steps: 3}}\nenvs: [reacher]\nmethods:\n  r4: {params: {sac: {gamma: 0.9}}}\n",
    );
    let cases: &[(&[&str], usize, &str)] = &[
        (
            &["methods.r4.params.sac.total_steps=x"],
            1,
            "methods.r4.params.sac.total_steps",
        ),
        (
            &["methods.r4.params.sac.gamma=x"],
            1,
            "methods.r4.params.sac.gamma",
        ),
        (
            &["methods.r4.params.sac={totl_steps: 1}"],
            1,
            "methods.r4.params.sac.totl_steps",
        ),
        (
            &[
                "methods.r4.params.sac.gamma=x",
                "methods.r4.params.sac.gamma=y",
            ],
            2,
            "methods.r4.params.sac.gamma",
        ),
        (&["params.sac.total_steps.x=1"], 1, "params.sac.total_steps"),
        (
            &["params.sac.total_steps=x", "params.sac={gamma: 0.5}"],
            1,
            "params.sac.total_steps",
        ),
        (
            &["params.sac.total_steps=x", "params={sac: {gamma: 0.1}}"],
            1,
            "params.sac.total_steps",
        ),
        (
            &["params={sac: {totl_steps: 1}}", "params.sac={gamma: 0.5}"],
            1,
            "params.sac.totl_steps",
        ),
    ];
    for (sets, which, key) in cases {
        let mut args = vec!["plan", "exp.yaml"];
        for set in sets.iter() {
            args.extend(["--set", set]);
        }
        let out = sb.run(&args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{err}");
        let set = sets[which - 1];
        assert!(
            err.contains(&format!("error: --set #{which} ({set}): key `{key}`: ")),
            "{sets:?}: {err}"
        );
        assert!(!err.contains("exp.yaml"), "{sets:?}: {err}");
        assert_eq!(err.matches("error:").count(), 1, "{sets:?}: {err}");
    }
}

/// An empty mapping merges nothing into a mapping (as the plan merges
/// params), so a bad mapping under it is named where it was written.
#[test]
fn an_empty_mapping_does_not_take_the_blame() {
    rejects(
        "name: t\nenvs: [reacher]\nmethods:\n  r4:\n    params: {sac: {total_steps: {}}, bogus: {}}\nparams: {sac: {total_steps: {a: 1}}, bogus: {x: 1}}\n",
        &[
            "exp.yaml:6:16: key `params.sac.total_steps`: expected an integer, found a mapping",
            "exp.yaml:6:38: key `params.bogus`: unknown parameter",
        ],
    );
}

#[test]
fn a_bad_parameter_from_set_is_named_as_the_set() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nenvs: [reacher]\nmethods: [env_reward]\n");
    let out = sb.run(&[
        "plan",
        "exp.yaml",
        "--store",
        "store",
        "--set",
        "params.sac.batch_sise=64",
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(
            "--set #1 (params.sac.batch_sise=64): key `params.sac.batch_sise`: unknown parameter for method `env_reward`"
        ),
        "{err}"
    );
    assert!(err.contains("did you mean `batch_size`?"), "{err}");
}

/// Issue 16: `collect` and `env_reward` took their SAC settings at the top
/// of `params`, every other method under `sac:`; now all do under `sac:`.
/// A file (or a `--set`) from before is rejected at plan time, at the key,
/// with the place it moved to.
#[test]
fn a_sac_setting_at_the_top_of_params_is_sent_under_sac() {
    rejects(
        "name: t\nenvs: [reacher]\nmethods: [env_reward]\nstages:\n  - name: collect\n    over: [env]\n    params: {total_steps: 600}\n  - name: train\n    needs: [collect]\noverrides:\n  - when: {method: env_reward}\n    params: {learning_starts: 300}\n",
        &[
            "exp.yaml:7:14: key `stages[0].params.total_steps`: unknown parameter for stage `collect`",
            "hint: did you mean `sac.total_steps`?",
            "exp.yaml:12:14: key `overrides[0].params.learning_starts`: unknown parameter for method `env_reward` (stage `train`)",
            "hint: did you mean `sac.learning_starts`?",
        ],
    );
    let sb = Sandbox::new();
    sb.experiment("name: t\nenvs: [reacher]\nmethods: [env_reward]\n");
    let out = sb.run(&[
        "plan",
        "exp.yaml",
        "--store",
        "store",
        "--set",
        "params.total_steps=1000",
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--set #1 (params.total_steps=1000): key `params.total_steps`: unknown parameter for method `env_reward`")
            && err.contains("did you mean `sac.total_steps`?"),
        "{err}"
    );
}

#[test]
fn a_string_parameter_outside_its_choices_gets_a_suggestion() {
    rejects(
        "name: t\nenvs: [walker_walk]\nmethods: [pebble]\nparams:\n  selection: disagreemnt\n",
        &[
            "exp.yaml:5:3: key `params.selection`: `disagreemnt` is not one of: uniform, disagreement, entropy",
            "did you mean `disagreement`?",
        ],
    );
}

#[test]
fn exclude_names_must_exist_and_must_not_drop_what_a_stage_needs() {
    rejects(
        "name: t\nseeds: [0]\nenvs: [a, b]\nmethods: [m, n]\nexclude:\n  - {env: c, method: m}\n  - {}\n  - {seed: 7}\n{worker}\n",
        &[
            "exp.yaml:6:11: key `exclude[0].env`: `c` is not one of the experiment's envs",
            "exp.yaml:7:5: key `exclude[1]`: empty: it would drop every job",
            "exp.yaml:8:12: key `exclude[2].seed`: seed 7 is not among the experiment's seeds",
        ],
    );
    rejects(
        "name: t\nenvs: [a, b]\nmethods: [m]\nstages:\n  - {name: collect, over: [env, seed]}\n  - {name: train, needs: [collect]}\nexclude:\n  - {env: b}\n{worker}\n",
        &[
            "exp.yaml:8:5: key `exclude[0]`: drops jobs of stage `collect`, which `train` needs",
            "add `stage: train`",
        ],
    );
    // Each exclude drops some jobs; together they drop all of them.
    rejects(
        "name: t\nseeds: [0]\nenvs: [a, b]\nmethods: [m]\nexclude:\n  - {env: a}\n  - {env: b}\n{worker}\n",
        &["exp.yaml:6:3: key `exclude`: drops every job of the plan: nothing would run"],
    );
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\n{worker}\n");
    let out = sb.run(&[
        "run",
        "exp.yaml",
        "--store",
        "store",
        "--set",
        "exclude=[{env: a}]",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("error: --set: key `exclude`: drops every job of the plan"),
        "{}",
        stderr(&out)
    );
    assert!(!sb.store().exists());
}

/// A method no stage runs never reaches a job: found only when its rows
/// are missing from the report, unless said here.
#[test]
fn a_method_no_stage_runs_is_an_error() {
    rejects(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods: [m, n]\nstages:\n  - {name: collect, over: [env]}\n  - {name: train, needs: [collect], methods: [m]}\n{worker}\n",
        &[
            "exp.yaml:4:14: key `methods[1]`: method `n` runs in no stage",
            "hint: list it in the `methods` of a stage over methods, or remove it",
        ],
    );
    rejects(
        "name: t\nseeds: [0]\nenvs: [a]\nmethods:\n  m: {}\n  n-big: {use: n}\nstages:\n  - {name: train, methods: [m]}\n{worker}\n",
        &["exp.yaml:6:3: key `methods.n-big`: method `n-big` runs in no stage"],
    );
    // A typo in a stage's list is said once, as the typo.
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m, n]\nstages:\n  - {name: train, methods: [m, nn]}\n{worker}\n");
    let err = stderr(&sb.run(&["plan", "exp.yaml"]));
    assert!(
        err.contains("`nn` is not one of the experiment's methods"),
        "{err}"
    );
    assert!(!err.contains("runs in no stage"), "{err}");
    // No stage over methods (a file that only collects datasets): its
    // methods run nowhere by design.
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nstages:\n  - {name: collect, over: [env]}\n{worker}\n");
    let out = sb.run(&["plan", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
}

#[test]
fn exclude_drops_exactly_the_jobs_it_matches() {
    let sb = Sandbox::new();
    sb.experiment(
        "name: t\nseeds: [0, 1]\nenvs: [reacher, hopper]\nmethods: [p1, p2, p3]\nexclude:\n  - {env: hopper, method: p3}\n  - {env: reacher, method: [p1, p2], seed: 1}\n{worker}\n",
    );
    let out = sb.run(&["plan", "exp.yaml", "--store", "store"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    let jobs: Vec<&str> = text
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|id| id.starts_with("train."))
        .collect();
    // 2 envs × 3 methods × 2 seeds = 12, less hopper/p3 (2) and reacher/p1,p2 seed 1 (2).
    assert_eq!(jobs.len(), 8, "{text}");
    assert!(!jobs.iter().any(|j| j.starts_with("train.hopper.p3.")));
    assert!(!jobs.iter().any(|j| j.starts_with("train.reacher.p1.s1-")));
    assert!(jobs.iter().any(|j| j.starts_with("train.reacher.p3.s1-")));
}

/// Each `--only` value is known, but together they select nothing (the
/// collect stage has no method): an error, not an empty sweep and a store.
#[test]
fn an_only_that_selects_nothing_is_an_error() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nseeds: [0]\nenvs: [a]\nmethods: [m]\nstages:\n  - {name: collect, over: [env]}\n  - {name: train, needs: [collect]}\n{worker}\n");
    for cmd in ["run", "plan"] {
        let out = sb.run(&[
            cmd,
            "exp.yaml",
            "--store",
            "store",
            "--only",
            "method=m",
            "--only",
            "stage=collect",
        ]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{cmd}: {err}");
        assert!(
            err.contains(
                "error: --only: key `method=m stage=collect`: no job matches all of these"
            ),
            "{cmd}: {err}"
        );
        assert!(!sb.store().exists(), "{cmd} wrote the store");
    }
    // Either alone selects jobs (method=m brings the collect job it needs).
    for only in ["method=m", "stage=collect"] {
        let out = sb.run(&["plan", "exp.yaml", "--store", "store", "--only", only]);
        assert_eq!(out.status.code(), Some(0), "{only}: {}", stderr(&out));
    }
}

/// A store that is not one says why: missing, a file (most often the
/// experiment file given where its store belongs), a directory sweep did
/// not make, or one whose plan.json is gone. `report` and `audit` exit 2
/// for each (`status` shows the runs of a store without its plan).
#[test]
fn a_store_that_is_not_one_says_why() {
    let sb = Sandbox::new();
    sb.experiment("name: t\nenvs: [a]\nmethods: [m]\n{worker}\n");
    std::fs::create_dir(sb.path().join("empty")).unwrap();
    std::fs::create_dir_all(sb.path().join("planless/runs")).unwrap();
    let made = "hint: stores are made by `sweep run`";
    for (store, problem, hint) in [
        ("nowhere", "nowhere does not exist", made),
        (
            "exp.yaml",
            "exp.yaml is a file, not a store directory",
            made,
        ),
        ("empty", "empty is not a sweep store (no plan.json)", made),
        (
            "planless",
            "planless has runs but no plan.json",
            "hint: `sweep run` or `sweep plan`",
        ),
    ] {
        for command in ["report", "audit"] {
            let out = sb.run(&[command, store]);
            let err = stderr(&out);
            assert_eq!(out.status.code(), Some(2), "{command} {store}: {err}");
            assert!(err.contains(problem), "{command} {store}: {err}");
            assert!(err.contains(hint), "{command} {store}: {err}");
        }
    }
    for store in ["nowhere", "exp.yaml", "empty"] {
        let out = sb.run(&["status", store]);
        assert_eq!(
            out.status.code(),
            Some(2),
            "status {store}: {}",
            stderr(&out)
        );
    }
}
