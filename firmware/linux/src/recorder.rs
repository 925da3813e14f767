//! The flight recorder: every tick of the runner in an MCAP log that Foxglove and PlotJuggler
//! open (JSON messages, each channel with its JSON Schema).
//!
//! Channels:
//! - `/tick`, every tick: the stamped readings the tick used, the controller's estimate of the
//!   joints, phase φ and ω̂, the via-point targets, the torques sent and the gate's verdict;
//! - `/section`, every Poincaré section: x = (d, ḋ), θ_act, V̂(x) and the TD error learned there;
//! - `/bus`, at 10 Hz: the bus client's counters and the loop's lateness;
//! - `/event`: trial starts and ends, faults, touchdowns.
//!
//! Writing never blocks the 1 kHz loop: records go into a bounded queue that a writer thread
//! empties; a full queue drops the record and counts it (the count is in `report.json` and in
//! the log's last `/event`). The writer closes a chunk (zstd-compressed) every
//! [`FLUSH_EVERY_MS`] of log time and flushes it to the file, so a killed process leaves a file
//! readable up to its last complete chunk. A file past [`Limits::max_bytes`] is finished and the
//! next one begun (`run.mcap`, `run.1.mcap`, …).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

use serde::Serialize;

/// Records the queue holds: two seconds of ticks.
pub const QUEUE_RECORDS: usize = 2_000;

/// A chunk is closed and flushed to the file at least this often, ms of log time.
pub const FLUSH_EVERY_MS: u64 = 500;

/// Where and how much to log.
#[derive(Debug, Clone)]
pub struct Limits {
    /// A file is finished and the next begun past this size, bytes.
    pub max_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { max_bytes: 1 << 30 }
    }
}

/// One joint's reading as the tick used it.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Reading {
    /// Angle, rad.
    pub angle_rad: f32,
    /// Velocity, rad/s.
    pub velocity_rad_s: f32,
    /// When it arrived, µs on the controller's clock.
    pub stamp_us: u64,
}

/// One tick (`/tick`).
#[derive(Debug, Clone, Serialize)]
pub struct TickRecord {
    /// The tick's time, µs on the controller's clock.
    pub t_us: u64,
    /// The cycle.
    pub cycle: u64,
    /// The joints' readings, `Joint::ALL` order (hip_l, knee_l, hip_r, knee_r); absent joints
    /// and failed reads are `None`.
    pub readings: [Option<Reading>; 4],
    /// The foot switches (left, right), as read.
    pub contacts: [Option<bool>; 2],
    /// The hip's horizontal position and height from the boom, m.
    pub hip_m: Option<[f32; 2]>,
    /// The controller's estimate of each joint at the tick's time: angle rad, velocity rad/s.
    pub estimate: [[f32; 2]; 4],
    /// Phase φ, rad.
    pub phase_rad: f32,
    /// ω̂, rad/s.
    pub omega_hat_rad_s: f32,
    /// The via-point targets, rad.
    pub target_rad: [f32; 4],
    /// θ_act per leg, rad.
    pub theta_act_rad: [f32; 2],
    /// The torques sent, N·m (`None`: torque off).
    pub torque_nm: Option<[f32; 4]>,
    /// The gate's verdict: "ok", the fault latched, or "startup" (a cycle before every node
    /// answered: no controller tick, torque off).
    pub gate: String,
}

/// One Poincaré section (`/section`).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SectionRecord {
    /// µs on the controller's clock.
    pub t_us: u64,
    /// The trial, from 1.
    pub trial: u32,
    /// x = (d, ḋ): m, m/s.
    pub x: [f32; 2],
    /// The foot placement chosen, rad.
    pub theta_act_rad: f32,
    /// V̂(x), the learned value at x.
    pub value: f32,
    /// The TD error of the transition learned here, if one was.
    pub td_error: Option<f32>,
}

/// The bus and the loop, at 10 Hz (`/bus`).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BusRecord {
    /// µs on the controller's clock.
    pub t_us: u64,
    /// Frames received and sent.
    pub frames_received: u32,
    /// Frames handed to the driver.
    pub frames_sent: u32,
    /// Frames that did not decode.
    pub malformed: u32,
    /// Frames lost on receive.
    pub receive_lost: u32,
    /// Frames dropped late from the transmit queue.
    pub transmit_late: u32,
    /// The last tick's lateness on its deadline, µs (0 in lockstep).
    pub late_us: u64,
    /// Records the recorder dropped so far.
    pub log_dropped: u64,
}

/// An event (`/event`).
#[derive(Debug, Clone, Serialize)]
pub struct EventRecord {
    /// µs on the controller's clock.
    pub t_us: u64,
    /// "trial_start", "trial_end", "fault", "touchdown", "log_end".
    pub kind: &'static str,
    /// What it says, in words.
    pub detail: String,
}

/// A record for the writer thread.
#[derive(Debug, Clone)]
pub enum Record {
    /// `/tick`.
    Tick(Box<TickRecord>),
    /// `/section`.
    Section(SectionRecord),
    /// `/bus`.
    Bus(BusRecord),
    /// `/event`.
    Event(EventRecord),
}

impl Record {
    fn t_us(&self) -> u64 {
        match self {
            Record::Tick(r) => r.t_us,
            Record::Section(r) => r.t_us,
            Record::Bus(r) => r.t_us,
            Record::Event(r) => r.t_us,
        }
    }
}

/// The channels: topic, schema name, JSON Schema.
const CHANNELS: [(&str, &str, &str); 4] = [
    (
        "/tick",
        "footfall.Tick",
        r#"{"type":"object","properties":{"t_us":{"type":"integer"},"cycle":{"type":"integer"},"readings":{"type":"array","items":{"type":["object","null"],"properties":{"angle_rad":{"type":"number"},"velocity_rad_s":{"type":"number"},"stamp_us":{"type":"integer"}}}},"contacts":{"type":"array","items":{"type":["boolean","null"]}},"hip_m":{"type":["array","null"],"items":{"type":"number"}},"estimate":{"type":"array","items":{"type":"array","items":{"type":"number"}}},"phase_rad":{"type":"number"},"omega_hat_rad_s":{"type":"number"},"target_rad":{"type":"array","items":{"type":"number"}},"theta_act_rad":{"type":"array","items":{"type":"number"}},"torque_nm":{"type":["array","null"],"items":{"type":"number"}},"gate":{"type":"string"}}}"#,
    ),
    (
        "/section",
        "footfall.Section",
        r#"{"type":"object","properties":{"t_us":{"type":"integer"},"trial":{"type":"integer"},"x":{"type":"array","items":{"type":"number"}},"theta_act_rad":{"type":"number"},"value":{"type":"number"},"td_error":{"type":["number","null"]}}}"#,
    ),
    (
        "/bus",
        "footfall.Bus",
        r#"{"type":"object","properties":{"t_us":{"type":"integer"},"frames_received":{"type":"integer"},"frames_sent":{"type":"integer"},"malformed":{"type":"integer"},"receive_lost":{"type":"integer"},"transmit_late":{"type":"integer"},"late_us":{"type":"integer"},"log_dropped":{"type":"integer"}}}"#,
    ),
    (
        "/event",
        "footfall.Event",
        r#"{"type":"object","properties":{"t_us":{"type":"integer"},"kind":{"type":"string"},"detail":{"type":"string"}}}"#,
    ),
];

/// What the writer did.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct LogSummary {
    /// The files written, in order.
    pub files: Vec<PathBuf>,
    /// Messages written per channel: tick, section, bus, event.
    pub messages: [u64; 4],
    /// Records dropped because the queue was full.
    pub dropped: u64,
}

/// The runner's side of the recorder.
#[derive(Debug)]
pub struct Recorder {
    tx: Option<SyncSender<Record>>,
    dropped: Arc<AtomicU64>,
    writer: Option<JoinHandle<io::Result<LogSummary>>>,
}

impl Recorder {
    /// Starts a writer thread logging to `path` (and, past `limits.max_bytes`, to the next
    /// files beside it).
    pub fn start(path: &Path, limits: Limits) -> io::Result<Recorder> {
        let first = open(path, 0, &limits)?;
        let (tx, rx) = sync_channel(QUEUE_RECORDS);
        let dropped = Arc::new(AtomicU64::new(0));
        let path = path.to_path_buf();
        let counted = Arc::clone(&dropped);
        let writer = std::thread::Builder::new()
            .name("footfall-log".into())
            .spawn(move || write_all(&path, first, &rx, &limits, &counted))?;
        Ok(Recorder {
            tx: Some(tx),
            dropped,
            writer: Some(writer),
        })
    }

    /// Queues `record`; never waits. A full queue drops it, counted.
    pub fn record(&self, record: Record) {
        if let Some(tx) = &self.tx
            && let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = tx.try_send(record)
        {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Ends the log: the queue is emptied into the file, which is finished (its summary and
    /// index written).
    pub fn finish(mut self) -> io::Result<LogSummary> {
        self.close()
    }

    fn close(&mut self) -> io::Result<LogSummary> {
        drop(self.tx.take());
        match self.writer.take() {
            Some(handle) => handle
                .join()
                .map_err(|_| io::Error::other("the log's writer thread panicked"))?,
            None => Ok(LogSummary::default()),
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.close();
    }
}

struct Open {
    writer: mcap::Writer<BufWriter<File>>,
    channels: [u16; 4],
    path: PathBuf,
}

fn file_name(path: &Path, index: u32) -> PathBuf {
    if index == 0 {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .map_or_else(Default::default, |s| s.to_string_lossy());
    path.with_file_name(format!("{stem}.{index}.mcap"))
}

fn open(path: &Path, index: u32, _limits: &Limits) -> io::Result<Open> {
    let path = file_name(path, index);
    let file = File::create(&path)
        .map_err(|e| io::Error::new(e.kind(), format!("cannot create {}: {e}", path.display())))?;
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library(concat!("footfall-controller ", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))
        .map_err(mcap_error)?;
    let mut channels = [0u16; 4];
    for (slot, (topic, name, schema)) in channels.iter_mut().zip(CHANNELS) {
        let schema_id = writer
            .add_schema(name, "jsonschema", schema.as_bytes())
            .map_err(mcap_error)?;
        *slot = writer
            .add_channel(schema_id, topic, "json", &BTreeMap::new())
            .map_err(mcap_error)?;
    }
    Ok(Open {
        writer,
        channels,
        path,
    })
}

fn mcap_error(e: mcap::McapError) -> io::Error {
    io::Error::other(format!("writing the log: {e}"))
}

fn write_all(
    path: &Path,
    mut out: Open,
    rx: &Receiver<Record>,
    limits: &Limits,
    dropped: &AtomicU64,
) -> io::Result<LogSummary> {
    let mut summary = LogSummary::default();
    let mut sequence = 0u32;
    let mut index = 0;
    let mut last_flush_us = 0;
    let mut bytes = 0u64;
    let mut last_t_us = 0;
    while let Ok(record) = rx.recv() {
        let t_us = record.t_us();
        last_t_us = t_us;
        let (slot, data) = match &record {
            Record::Tick(r) => (0, serde_json::to_vec(r)),
            Record::Section(r) => (1, serde_json::to_vec(r)),
            Record::Bus(r) => (2, serde_json::to_vec(r)),
            Record::Event(r) => (3, serde_json::to_vec(r)),
        };
        let data = data.map_err(io::Error::other)?;
        bytes += data.len() as u64;
        sequence = sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: out.channels[slot],
            sequence,
            log_time: t_us * 1_000,
            publish_time: t_us * 1_000,
        };
        out.writer
            .write_to_known_channel(&header, &data)
            .map_err(mcap_error)?;
        summary.messages[slot] += 1;
        if t_us.saturating_sub(last_flush_us) >= FLUSH_EVERY_MS * 1_000 {
            out.writer.flush().map_err(mcap_error)?;
            last_flush_us = t_us;
        }
        if bytes > limits.max_bytes {
            out.writer.finish().map_err(mcap_error)?;
            summary.files.push(out.path.clone());
            index += 1;
            out = open(path, index, limits)?;
            bytes = 0;
        }
    }
    // The queue is closed: the drops so far, then the file finished.
    summary.dropped = dropped.load(Ordering::Relaxed);
    let end = EventRecord {
        t_us: last_t_us,
        kind: "log_end",
        detail: format!("{} records dropped (queue full)", summary.dropped),
    };
    let data = serde_json::to_vec(&end).map_err(io::Error::other)?;
    let header = mcap::records::MessageHeader {
        channel_id: out.channels[3],
        sequence: sequence.wrapping_add(1),
        log_time: last_t_us * 1_000,
        publish_time: last_t_us * 1_000,
    };
    out.writer
        .write_to_known_channel(&header, &data)
        .map_err(mcap_error)?;
    summary.messages[3] += 1;
    out.writer.finish().map_err(mcap_error)?;
    summary.files.push(out.path);
    Ok(summary)
}
