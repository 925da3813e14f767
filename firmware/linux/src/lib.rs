//! The Linux controller runner `footfall-controller`: the firmware controller on a real-time loop
//! over SocketCAN — `can0` on the boom robot, `vcan0` against the simulator's bus nodes.
//!
//! ```text
//!  footfall-controller (cli) ── Runner (runner) ── BusRobot<Queued<SocketBus>> ── can0 ── drives, boom board
//!                                   │
//!                      1 kHz on absolute deadlines (realtime), jitter histogram (jitter)
//! ```
//!
//! - [`runner`]: the loop — pacing, the bus client, the controller, trials, blob loading, the
//!   report. Generic over `embedded_can::nb::Can`, so tests run it on an in-memory bus too.
//! - [`realtime`]: CLOCK_MONOTONIC, `clock_nanosleep` to an absolute deadline, SCHED_FIFO,
//!   `mlockall`.
//! - [`jitter`]: wake-up lateness in a fixed histogram: p50, p99, max, overruns.
//! - [`recorder`]: the flight recorder, every tick in an MCAP log (Foxglove, PlotJuggler).
//! - [`check`]: bring-up of a new robot, `footfall-controller check` and `zero`.
//! - [`tools`]: the operator's `estop` and `send-policy` on a running robot's bus.
//! - [`monitor`]: `footfall-controller monitor`, the live bus decoded through the DBCs.
//! - [`cli`]: `footfall-controller`'s arguments, policy files, signals, `--out` (report.json,
//!   policy.bin saved atomically as learning goes).
//!
//! A crate of its own (std), around the no_std `footfall-firmware`: the controller itself is the same
//! code that runs on a board.

pub mod check;
pub mod cli;
pub mod jitter;
pub mod monitor;
pub mod realtime;
/// The flight recorder (the `footfall-log` crate): every tick in an MCAP log.
pub use footfall_log as recorder;
pub mod runner;
pub mod tools;
