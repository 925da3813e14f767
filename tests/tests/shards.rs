//! A sweep of seeds split with `footfall-sim learn --shard K/N` and joined with
//! `footfall-sim merge`, against one `learn` of every seed; and the cluster examples of
//! docs/cluster/ (a Slurm job array, a Kubernetes indexed Job), parsed.
//!
//! The merged summary.json equals the whole run's but for `wall_time` (the run's and each
//! seed's wall time, which differ between any two runs). Each seed's learner-<seed>.bin and
//! policy-<seed>.fflp are byte for byte the whole run's; its trials-<seed>.json is byte for
//! byte its part's and equals the whole run's but for `wall_s`.
//!
//! The robustness grid of the same policies walked as parts (`robustness --shard K/N`) and
//! joined with `footfall-sim merge --robustness` is the robustness.json of one run of the whole
//! grid, equal in every field (it has no field of the run).

mod programs;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use clap::Parser;
use footfall_sim::experiments::learn::{LearnArgs, MergeArgs};
use serde_json::Value;

fn sim() -> Command {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    Command::new(
        DIR.get_or_init(programs::build_programs)
            .join("footfall-sim"),
    )
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("footfall-shards-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("footfall-sim runs");
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn learn(out: &Path, trials: u32, shard: Option<&str>) {
    let mut cmd = sim();
    cmd.args(["learn", "--seeds", "3", "--trials"])
        .arg(trials.to_string())
        .args(["--no-plots", "--no-robustness", "--out"])
        .arg(out);
    if let Some(shard) = shard {
        cmd.args(["--shard", shard]);
    }
    run(&mut cmd);
}

fn json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

// `value` without the keys of the run rather than of the seeds.
fn without(mut value: Value, keys: &[&str]) -> Value {
    for key in keys {
        value.as_object_mut().unwrap().remove(*key);
    }
    value
}

fn merge(dirs: &[&Path], out: &Path) -> Output {
    sim()
        .arg("merge")
        .args(dirs)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn shards_merged_are_one_run_of_every_seed() {
    let whole = dir("whole");
    let one = dir("one");
    let two = dir("two");
    let merged = dir("merged").join("out");
    learn(&whole, 3, None);
    learn(&one, 3, Some("1/2"));
    learn(&two, 3, Some("2/2"));

    let part = json(&one.join("summary.json"));
    assert_eq!(
        part["shard"],
        serde_json::json!({"index": 1, "count": 2, "sweep_seed_base": 1, "sweep_seeds": 3})
    );
    let seeds: Vec<u64> = part["seeds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["seed"].as_u64().unwrap())
        .collect();
    assert_eq!(seeds, [1, 3], "part 1 of 2 is the seeds 1 + i, i mod 2 = 0");

    let out = merge(&[&two, &one], &merged);
    assert!(
        out.status.success(),
        "merge failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let merged_summary = json(&merged.join("summary.json"));
    assert!(merged_summary.get("shard").is_none());
    assert_eq!(
        without(merged_summary, &["wall_time"]),
        without(json(&whole.join("summary.json")), &["wall_time"]),
        "the merged summary.json is the whole run's but for wall_time"
    );
    for (seed, part) in [(1, &one), (2, &two), (3, &one)] {
        for name in [format!("learner-{seed}.bin"), format!("policy-{seed}.fflp")] {
            assert_eq!(
                std::fs::read(merged.join(&name)).unwrap(),
                std::fs::read(whole.join(&name)).unwrap(),
                "{name}"
            );
        }
        let trials = format!("trials-{seed}.json");
        assert_eq!(
            std::fs::read(merged.join(&trials)).unwrap(),
            std::fs::read(part.join(&trials)).unwrap(),
            "{trials} is copied"
        );
        assert_eq!(
            without(json(&merged.join(&trials)), &["wall_s"]),
            without(json(&whole.join(&trials)), &["wall_s"]),
            "{trials}"
        );
    }
    assert_eq!(
        std::fs::read(merged.join("envelope.toml")).unwrap(),
        std::fs::read(whole.join("envelope.toml")).unwrap()
    );

    // A part missing, a seed twice: refused, named.
    let refused = merge(&[&one], &dir("missing"));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success());
    assert!(
        stderr.contains("seeds 2 are missing") && stderr.contains("--shard 2/2"),
        "{stderr}"
    );
    let refused = merge(&[&one, &one, &two], &dir("twice"));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success());
    assert!(stderr.contains("seed 1 is in both"), "{stderr}");

    // Parts of different --trials: refused, the field and the option named.
    let other = dir("other-trials");
    learn(&other, 2, Some("2/2"));
    let refused = merge(&[&one, &other], &dir("refused"));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success());
    assert!(
        stderr.contains("settings.trials is 3") && stderr.contains("--trials"),
        "{stderr}"
    );

    robustness_parts_merged_are_one_run_of_the_grid(&whole, &one);
}

// `robustness --short` of `from`'s policies, the whole grid into `from` or part `shard` into
// `out`.
fn robustness(from: &Path, shard: Option<&str>, out: Option<&Path>) {
    let mut cmd = sim();
    cmd.args(["robustness", "--short", "--threads", "2", "--from"])
        .arg(from);
    if let Some(shard) = shard {
        cmd.args(["--shard", shard]);
    }
    if let Some(out) = out {
        cmd.arg("--out").arg(out);
    }
    run(&mut cmd);
}

fn merge_robustness(parts: &[&Path], out: &Path) -> Output {
    sim()
        .args(["merge", "--robustness"])
        .args(parts)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

// `whole`: a learn directory of seeds 1 to 3; `other`: of seeds 1 and 3.
fn robustness_parts_merged_are_one_run_of_the_grid(whole: &Path, other: &Path) {
    let parts = dir("robustness-parts");
    robustness(whole, None, None);
    robustness(whole, Some("2/2"), Some(&parts));
    robustness(whole, Some("1/2"), Some(&parts));
    assert!(
        !parts.join("robustness.json").exists(),
        "a part writes robustness-K-of-N.json only"
    );
    let part = json(&parts.join("robustness-1-of-2.json"));
    assert_eq!(part["shard"], serde_json::json!({"index": 1, "count": 2}));
    assert_eq!(
        part["cells"].as_array().unwrap().len(),
        12,
        "24 cells, every other"
    );

    let merged = dir("robustness-merged");
    let out = merge_robustness(&[&parts], &merged);
    assert!(
        out.status.success(),
        "merge --robustness failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let merged_json = json(&merged.join("robustness.json"));
    assert!(merged_json.get("shard").is_none());
    assert_eq!(
        merged_json,
        json(&whole.join("robustness.json")),
        "the merged robustness.json is the whole run's"
    );
    for file in ["robustness.svg", "robustness.png"] {
        assert!(merged.join(file).exists(), "{file}");
    }
    let out = merge_robustness(&[&parts], &merged);
    assert!(
        !out.status.success(),
        "a robustness.json is not overwritten"
    );

    // A part missing, a part twice: refused, named.
    let one_part = parts.join("robustness-1-of-2.json");
    let refused = merge_robustness(&[&one_part], &dir("robustness-missing"));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success());
    assert!(
        stderr.contains("parts 2/2 of the grid are missing") && stderr.contains("--shard 2/2"),
        "{stderr}"
    );
    let refused = merge_robustness(&[&parts, &one_part], &dir("robustness-twice"));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success());
    assert!(stderr.contains("part 1/2 is both"), "{stderr}");

    // A part of other policies: refused, the field and the fix named.
    let elsewhere = dir("robustness-elsewhere");
    robustness(other, Some("2/2"), Some(&elsewhere));
    let refused = merge_robustness(&[&one_part, &elsewhere], &dir("robustness-refused"));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success());
    assert!(
        stderr.contains("seeds is [1,2,3]") && stderr.contains("the same learn directory"),
        "{stderr}"
    );
}

/// `footfall-sim`'s `learn` and `merge` as the program parses them.
#[derive(Debug, Parser)]
#[command(name = "footfall-sim")]
struct Cli {
    #[command(subcommand)]
    command: Sub,
}

#[derive(Debug, clap::Subcommand)]
enum Sub {
    Learn(LearnArgs),
    #[allow(dead_code)]
    Merge(MergeArgs),
}

// The arguments `footfall-sim` is started with when `shell` runs `script` (with `env`): a
// stand-in footfall-sim on the PATH writes them down.
fn footfall_sim_args(shell: &[&str], env: &[(&str, &str)], name: &str) -> Vec<String> {
    let bin = dir(name);
    let record = bin.join("args");
    let stub = bin.join("footfall-sim");
    std::fs::write(
        &stub,
        format!(
            "#!/bin/sh\nprintf '%s\\n' \"$@\" > '{}'\n",
            record.display()
        ),
    )
    .unwrap();
    let mut perms = std::fs::metadata(&stub).unwrap().permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perms, 0o755);
    std::fs::set_permissions(&stub, perms).unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap());
    let status = Command::new(shell[0])
        .args(&shell[1..])
        .envs(env.iter().copied())
        .env("PATH", path)
        .current_dir(&bin)
        .status()
        .unwrap();
    assert!(status.success(), "{shell:?}");
    let text = std::fs::read_to_string(record).unwrap();
    std::iter::once("footfall-sim".to_string())
        .chain(text.lines().map(str::to_string))
        .collect()
}

fn learn_args(argv: &[String]) -> LearnArgs {
    match Cli::try_parse_from(argv) {
        Ok(Cli {
            command: Sub::Learn(args),
        }) => args,
        other => panic!("{argv:?} is not a footfall-sim learn command line: {other:?}"),
    }
}

#[test]
fn the_slurm_job_array_learns_its_task_s_part() {
    let script = programs::workspace_root().join("docs/cluster/slurm-learn.sh");
    let status = Command::new("bash")
        .arg("-n")
        .arg(&script)
        .status()
        .unwrap();
    assert!(status.success(), "bash -n {}", script.display());
    let text = std::fs::read_to_string(&script).unwrap();
    let tasks: u32 = text
        .lines()
        .find_map(|l| l.strip_prefix("#SBATCH --array=1-"))
        .expect("#SBATCH --array=1-N")
        .trim()
        .parse()
        .unwrap();
    for task in [1, tasks] {
        let argv = footfall_sim_args(
            &["bash", script.to_str().unwrap()],
            &[("SLURM_ARRAY_TASK_ID", &task.to_string())],
            &format!("slurm-{task}"),
        );
        let args = learn_args(&argv);
        let shard = args.shard.expect("--shard");
        assert_eq!((shard.index, shard.count), (task, tasks), "{argv:?}");
        assert_eq!(args.out, Path::new(&format!("shards/{task}")));
    }
}

#[test]
fn the_kubernetes_indexed_job_learns_its_index_s_part() {
    use yaml_rust2::YamlLoader;
    let path = programs::workspace_root().join("docs/cluster/k8s-learn.yaml");
    let docs = YamlLoader::load_from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let [job] = docs.as_slice() else {
        panic!("one document in {}", path.display());
    };
    assert_eq!(job["kind"].as_str(), Some("Job"));
    assert_eq!(job["apiVersion"].as_str(), Some("batch/v1"));
    let spec = &job["spec"];
    assert_eq!(spec["completionMode"].as_str(), Some("Indexed"));
    let completions = spec["completions"].as_i64().expect("completions") as u32;
    let containers = spec["template"]["spec"]["containers"].as_vec().unwrap();
    let command: Vec<&str> = containers[0]["command"]
        .as_vec()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    for index in [0, completions - 1] {
        let argv = footfall_sim_args(
            &command,
            &[("JOB_COMPLETION_INDEX", &index.to_string())],
            &format!("k8s-{index}"),
        );
        let args = learn_args(&argv);
        let shard = args.shard.expect("--shard");
        assert_eq!(
            (shard.index, shard.count),
            (index + 1, completions),
            "{argv:?}"
        );
        assert_eq!(
            args.out,
            Path::new(&format!("/results/shards/{}", index + 1))
        );
    }
}
