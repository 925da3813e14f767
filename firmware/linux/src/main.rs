//! `footfall-controller`: the firmware controller on a CAN bus at 1 kHz.
//!
//! The logic is the library `footfall_controller` (so tests run it in a thread); this is the process:
//! arguments, signals, the report, the exit status.

use std::process::ExitCode;

use clap::Parser;
use footfall_controller::cli::{self, Cli, Tool};

fn main() -> ExitCode {
    let cli = Cli::parse();
    let stop = match cli::stop_on_signals() {
        Ok(stop) => stop,
        Err(e) => {
            eprintln!("footfall-controller: error: installing the signal handlers: {e}");
            return ExitCode::FAILURE;
        }
    };
    match &cli.tool {
        Some(Tool::Check(args)) => {
            return match cli::run_check(args, &stop) {
                Ok(true) => ExitCode::SUCCESS,
                Ok(false) => ExitCode::FAILURE,
                Err(e) => {
                    eprintln!("footfall-controller check: error: {e}");
                    ExitCode::FAILURE
                }
            };
        }
        Some(Tool::Zero(args)) => {
            return match cli::run_zero(args, &stop) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("footfall-controller zero: error: {e}");
                    ExitCode::FAILURE
                }
            };
        }
        Some(Tool::Estop(args)) => {
            return match cli::run_estop(args, &stop) {
                Ok(n) => {
                    eprintln!("footfall-controller estop: {n} e-stop frames sent");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("footfall-controller estop: error: {e}");
                    ExitCode::FAILURE
                }
            };
        }
        Some(Tool::Clear(args)) => {
            return match cli::run_clear(args, &stop) {
                Ok(outcome) => {
                    eprintln!("footfall-controller clear: {outcome}");
                    if outcome.is_cleared() {
                        ExitCode::SUCCESS
                    } else {
                        ExitCode::FAILURE
                    }
                }
                Err(e) => {
                    eprintln!("footfall-controller clear: error: {e}");
                    ExitCode::FAILURE
                }
            };
        }
        Some(Tool::Monitor(args)) => {
            return match cli::run_monitor(args, &stop) {
                Ok(stats) => {
                    eprintln!(
                        "footfall-controller monitor: {} frames, {} on identifiers no DBC has, {} lost by the kernel",
                        stats.frames,
                        stats.unknown.values().sum::<u64>(),
                        stats.lost
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("footfall-controller monitor: error: {e}");
                    ExitCode::FAILURE
                }
            };
        }
        Some(Tool::SendPolicy(args)) => {
            return match cli::run_send_policy(args, &stop) {
                Ok(outcome @ footfall_controller::tools::SendOutcome::Complete) => {
                    eprintln!("footfall-controller send-policy: {outcome}");
                    ExitCode::SUCCESS
                }
                Ok(outcome) => {
                    eprintln!("footfall-controller send-policy: {outcome}");
                    ExitCode::FAILURE
                }
                Err(e) => {
                    eprintln!("footfall-controller send-policy: error: {e}");
                    ExitCode::FAILURE
                }
            };
        }
        None => {}
    }
    match cli::run(&cli.args, &stop) {
        Ok(report) => {
            eprintln!("footfall-controller: {}", cli::summary(&report));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("footfall-controller: error: {e}");
            ExitCode::FAILURE
        }
    }
}
