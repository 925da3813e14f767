//! A rehearsal over vcan: the simulator as the robot's CAN nodes (`footfall-sim can-node`) and
//! the controller against them (`footfall-controller`), on a virtual CAN interface, in lockstep,
//! walking the policy `learn` wrote. The same two programs then run on a real robot's `can0`.
//!
//! `cargo run --release -p footfall-sim --example rehearse_vcan -- [--iface vcan0]
//! [--policy out/learn/policy-1.fflp] [--trials 3] [--out out/rehearsal]`
//!
//! It needs the interface up (as root: `modprobe vcan && ip link add dev vcan0 type vcan && ip
//! link set up vcan0`; docs/testing.md, "Rehearsing by hand") and a policy (`footfall-sim
//! learn` writes `out/learn/policy-1.fflp`). It builds the two programs (release, the simulator
//! with its `socketcan` feature) unless `FOOTFALL_SIM` and `FOOTFALL_CONTROLLER` name them,
//! starts the node, runs the controller for `--trials` trials, stops the node as Ctrl-C would,
//! and prints each trial from the controller's `report.json`.
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};

use clap::Parser;

/// A rehearsal over vcan: `footfall-sim can-node` and `footfall-controller` on one interface.
#[derive(Debug, Parser)]
struct Args {
    /// The virtual CAN interface.
    #[arg(long, default_value = "vcan0")]
    iface: String,
    /// The policy to walk (a `.fflp`, or a `learner-<seed>.bin`).
    #[arg(long, default_value = "out/learn/policy-1.fflp")]
    policy: PathBuf,
    /// Trials to run.
    #[arg(long, default_value_t = 3)]
    trials: u32,
    /// Where the controller writes its `report.json`, its log and the node's output.
    #[arg(long, default_value = "out/rehearsal")]
    out: PathBuf,
}

fn main() -> ExitCode {
    match rehearse(&Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rehearse_vcan: {e}");
            ExitCode::FAILURE
        }
    }
}

fn rehearse(args: &Args) -> Result<(), String> {
    check_interface(&args.iface)?;
    if !args.policy.is_file() {
        return Err(format!(
            "no policy at {}: learn one first (`cargo run --release -p footfall-sim -- learn` \
             writes out/learn/policy-1.fflp), or name one with --policy FILE",
            args.policy.display()
        ));
    }
    std::fs::create_dir_all(&args.out)
        .map_err(|e| format!("cannot create {}: {e}", args.out.display()))?;
    let (sim, controller) = programs()?;

    let log = |name: &str| {
        std::fs::File::create(args.out.join(name))
            .map_err(|e| format!("cannot create {}: {e}", args.out.join(name).display()))
    };
    println!(
        "rehearse_vcan: footfall-sim can-node on {} (lockstep, the 5-link robot behind Footfall's drives)",
        args.iface
    );
    let mut node = Command::new(&sim)
        .args([
            "can-node",
            "--iface",
            &args.iface,
            "--robot",
            "five-link",
            "--lockstep",
        ])
        .stdout(log("can-node.stdout")?)
        .stderr(log("can-node.stderr")?)
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", sim.display()))?;
    println!(
        "rehearse_vcan: footfall-controller walks {} for {} trials",
        args.policy.display(),
        args.trials
    );
    let status = Command::new(&controller)
        .args(["--iface", &args.iface, "--policy"])
        .arg(&args.policy)
        .args(["--lockstep", "--trials", &args.trials.to_string(), "--out"])
        .arg(&args.out)
        .stdout(Stdio::null())
        // A file, not a pipe: a pipe nobody reads could stall the controller.
        .stderr(log("controller.stderr")?)
        .status();
    // Ctrl-C for the node, as a user stops it (SIGTERM: it sends torque-off and exits).
    let _ = Command::new("kill")
        .args(["-TERM", &node.id().to_string()])
        .status();
    let _ = node.wait();
    let status = status.map_err(|e| format!("cannot start {}: {e}", controller.display()))?;
    if !status.success() {
        let stderr =
            std::fs::read_to_string(args.out.join("controller.stderr")).unwrap_or_default();
        return Err(format!("footfall-controller: {status}\n{stderr}"));
    }
    print_report(&args.out.join("report.json"))
}

/// Whether `iface` is a network interface that is up, or what to do about it.
fn check_interface(iface: &str) -> Result<(), String> {
    let create = format!(
        "as root: `modprobe vcan && ip link add dev {iface} type vcan && ip link set up {iface}` \
         (docs/testing.md, \"Rehearsing by hand\"); or name another with --iface"
    );
    if !cfg!(target_os = "linux") {
        return Err("SocketCAN, and so vcan, is Linux only".into());
    }
    let dir = Path::new("/sys/class/net").join(iface);
    if !dir.exists() {
        return Err(format!("no CAN interface `{iface}`: create it {create}"));
    }
    // IFF_UP is bit 0 of the interface's flags.
    let flags = std::fs::read_to_string(dir.join("flags")).unwrap_or_default();
    let flags = u32::from_str_radix(flags.trim().trim_start_matches("0x"), 16).unwrap_or(0);
    if flags & 1 == 0 {
        return Err(format!(
            "the interface `{iface}` is down: as root, `ip link set up {iface}`"
        ));
    }
    Ok(())
}

/// The two programs: `FOOTFALL_SIM` and `FOOTFALL_CONTROLLER` if set, else built here.
fn programs() -> Result<(PathBuf, PathBuf), String> {
    if let (Some(sim), Some(controller)) = (
        std::env::var_os("FOOTFALL_SIM"),
        std::env::var_os("FOOTFALL_CONTROLLER"),
    ) {
        return Ok((sim.into(), controller.into()));
    }
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("host-sim is in the workspace");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    for build in [
        &[
            "-p",
            "footfall-sim",
            "--features",
            "socketcan",
            "--bin",
            "footfall-sim",
        ][..],
        &["-p", "footfall-controller", "--bin", "footfall-controller"][..],
    ] {
        println!("rehearse_vcan: cargo build --release {}", build.join(" "));
        let status = Command::new(&cargo)
            .current_dir(workspace)
            .args(["build", "--release", "--quiet"])
            .args(build)
            .status()
            .map_err(|e| format!("cannot run cargo: {e}"))?;
        if !status.success() {
            return Err(format!(
                "cargo build --release {}: {status}",
                build.join(" ")
            ));
        }
    }
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map_or_else(|| workspace.join("target"), PathBuf::from)
        .join("release");
    Ok((
        target.join("footfall-sim"),
        target.join("footfall-controller"),
    ))
}

/// Each trial of the controller's `report.json`: how it ended and its steps.
fn print_report(path: &Path) -> Result<(), String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let report: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    for (i, trial) in report["trials"]
        .as_array()
        .into_iter()
        .flatten()
        .enumerate()
    {
        println!(
            "trial {}: {} after {} steps",
            i + 1,
            trial["outcome"],
            trial["steps"]
        );
    }
    println!(
        "rehearse_vcan: the controller's report is {}",
        path.display()
    );
    Ok(())
}
