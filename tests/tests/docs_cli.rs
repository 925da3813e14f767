//! `docs/cli.md` is every `--help` of the two programs a user starts, `footfall-sim` (with
//! `can-node`, feature `socketcan`) and `footfall-controller`, verbatim: the test builds both
//! programs, runs each `--help`, writes the page it should be and compares.
//!
//! On a difference it fails and says how to rewrite the page:
//! `FOOTFALL_BLESS=1 cargo test -p footfall-tests --test docs_cli`.

mod programs;

use std::path::Path;
use std::process::Command;

use programs::{build_programs, workspace_root};

const PAGE: &str = "docs/cli.md";

const INTRO: &str = "\
# The command line

Every subcommand and option of the two programs, as their `--help` prints it.
`footfall-sim` is the simulator, the experiments and the simulated robot on a CAN bus
(`can-node` needs the feature `socketcan`); `footfall-controller` is the controller on a CAN
bus at 1 kHz and the bring-up tools. From a checkout:

```sh
cargo run --release -p footfall-sim --features socketcan -- <command> --help
cargo run --release -p footfall-controller -- --help
```

This page is generated from the programs (`tests/tests/docs_cli.rs` checks it; rewrite it with
`FOOTFALL_BLESS=1 cargo test -p footfall-tests --test docs_cli`). What the files these commands
read mean, key by key: [robot-file.md](robot-file.md); the path from learning to a walking
robot: the [README](../README.md).

## What the experiments do and write

- `learn` runs the seeds in parallel with a progress bar each, learns on a robot drawn from
  `--envelope` every trial (`default`, `none` for the one robot, or a TOML file of ranges; it
  writes the one it used as `envelope.toml`, and each trial's robot into `trials-<seed>.json`),
  reads the simulated robot as the controller reads the real one (`--sensing bus`, the default:
  Footfall's drives through the CAN codec, one period late, estimated to now; `--sensing noisy`: worse drives, a 12-bit encoder,
  0.1 rad/s velocity noise and a period more delay; `--sensing ideal`: the simulator's exact
  state), resumes from the
  checkpoints in `--out`, and writes `summary.json` (per seed and trial: reward, steps, distance, |λ| of eq. 21;
  first success; acquisition trial; whether the policy, run once more without exploration
  after every tenth trial (`--check-interval`) and after the last, walks 50 steps; the
  settings), `learner-<seed>.bin` (the learner's whole state as a
  checksummed blob; `policy-<seed>.bin`, its old name, is still read, with a warning), `policy-<seed>.fflp` (the policy alone, for a board: the newest checked one that
  walked without exploration, which is the final one unless learning lost the walk; `learn`
  says which trial's it is, and warns when none walked) and
  the paper's figures as SVG and PNG: Fig. 8 (stick figures before, after 30 trials, after
  learning), Fig. 9 (joint angles), Fig. 10 (reward per trial, and beside it the steps of
  the policy walked without exploration at each check), Fig. 11 (value function),
  Fig. 13 (|λ| per trial). At its end it prints the short robustness grid of its board
  policies (`--no-robustness` skips it).
- `estimation` walks every policy of a `learn` directory under each sensing variant with each
  estimator and prints the RMS error of the state the controller used against the simulator's
  true state, the readings' age it found and the walks (`estimation.json`).
- `timing` compares fixed and adapted walking frequency (Sections II-B and IV-B): a table and
  `timing.json`, stick figures (Figs. 3, 4, 12) and the ω̂ trace (Fig. 5).
- `stability` finds the fixed point of the learned Poincaré map under the learned policy, and J
  and its eigenvalues there.
- `robustness` walks every `policy-<seed>.fflp` of a `learn` directory once per cell of a grid:
  sensing (coarser encoders, more velocity noise, more delay than the stamps show) ×
  plant (every link's mass ±20 %, the ground's stiffness and damping ±50 %, friction −50 %) ×
  slope (0°, 1°, 3° downhill); `--short` walks 24 of the 144 cells. It prints how many still walk
  50 steps per cell and the worst cell, and writes `robustness.json` and a heat map
  (`robustness.svg`, `robustness.png`) there; its first cell (as learned, nominal, 0°) is
  `learn`'s own policy check.
- `simulate` runs a scenario file (robot, stand or ground mode, slope, initial state, controller,
  sensors) and writes a CSV of `t`, the coordinates, their rates, the applied torques and the
  foot switches, in SI units; `render` draws it. Examples are in `host-sim/scenarios/`.
";

/// `program args... --help`'s output.
fn help(dir: &Path, program: &str, args: &[&str]) -> String {
    let output = Command::new(dir.join(program))
        .args(args)
        .arg("--help")
        .env("COLUMNS", "100")
        .output()
        .unwrap_or_else(|e| panic!("{program}: {e}"));
    assert!(
        output.status.success(),
        "{program} {} --help: {}",
        args.join(" "),
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout).expect("help is UTF-8")
}

/// The subcommands a top-level help lists under "Commands:", without `help`.
fn subcommands(top: &str) -> Vec<String> {
    top.lines()
        .skip_while(|l| l.trim() != "Commands:")
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter(|l| l.starts_with("  ") && !l.starts_with("   "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|name| *name != "help")
        .map(str::to_string)
        .collect()
}

/// The page as the programs' help makes it.
fn page(dir: &Path) -> String {
    let mut page = String::from(INTRO);
    for program in ["footfall-sim", "footfall-controller"] {
        let top = help(dir, program, &[]);
        page.push_str(&format!("\n## `{program}`\n\n```text\n{top}```\n"));
        for sub in subcommands(&top) {
            let text = help(dir, program, &[&sub]);
            page.push_str(&format!("\n### `{program} {sub}`\n\n```text\n{text}```\n"));
        }
    }
    page
}

#[test]
fn docs_cli_md_is_every_help_verbatim() {
    let dir = build_programs();
    let expected = page(&dir);
    let path = workspace_root().join(PAGE);
    if std::env::var_os("FOOTFALL_BLESS").is_some() {
        std::fs::write(&path, &expected).expect("writing docs/cli.md");
        return;
    }
    let actual = std::fs::read_to_string(&path).unwrap_or_default();
    if actual != expected {
        let line = actual
            .lines()
            .zip(expected.lines())
            .position(|(a, e)| a != e)
            .map_or(actual.lines().count().min(expected.lines().count()), |i| i)
            + 1;
        panic!(
            "{PAGE} is not the programs' --help (first difference at line {line}): rewrite it with \
             `FOOTFALL_BLESS=1 cargo test -p footfall-tests --test docs_cli`"
        );
    }
}

#[test]
fn the_subcommand_list_is_read_from_the_commands_section() {
    let top = "Usage: p <COMMAND>\n\nCommands:\n  learn   Learn to walk\n          and more\n  \
               can-node  On a bus\n  help      Print this message\n\nOptions:\n  -h, --help\n";
    assert_eq!(subcommands(top), ["learn", "can-node"]);
}
