//! The Footfall flight recorder: every tick of a controller in an MCAP log that Foxglove and
//! PlotJuggler open, written off the control loop and read back with clear errors.
//!
//! ```text
//!  runner / simulator ── ticks (records from the controller's types) ── Recorder ──▶ run.mcap
//!                                                                       (writer thread)
//!  footfall-sim plot / render, tests ◀── reader (Log::read, for_each_message) ◀──┘
//! ```
//!
//! Channels (JSON messages, each channel with its JSON Schema, [`records::CHANNELS`]):
//! - `/tick`, every tick: the stamped readings the tick used, the controller's estimate of the
//!   joints, phase φ and ω̂, the via-point targets, the torques sent and the gate's verdict; in
//!   a simulated run, also the simulator's true state;
//! - `/section`, every Poincaré section: x = (d, ḋ), θ_act, V̂(x) and the TD error learned there;
//! - `/bus`, at 10 Hz: the bus client's counters and the loop's lateness;
//! - `/event`: trial starts and ends, faults, touchdowns, the log's end;
//! - `/run`, first in every file: which program, which robot, the slope, the period;
//! - `/can`: CAN frames as `footfall-controller monitor` saw them, decoded.
//!
//! - [`records`]: the record types and their schemas.
//! - [`writer`]: [`Recorder`], the bounded queue and its writer thread; rotation by size.
//! - [`ticks`]: records from `Sensors`, `Telemetry`, `Command` and `Event`.
//! - [`reader`]: [`Log::read`] and [`reader::for_each_message`].

pub mod reader;
pub mod records;
pub mod ticks;
pub mod writer;

pub use reader::{Log, ReadError};
pub use records::{
    BusRecord, EventRecord, FrameRecord, Reading, Record, RunRecord, SectionRecord, TickRecord,
    Truth,
};
pub use writer::{Backpressure, Limits, LogSummary, Recorder};
