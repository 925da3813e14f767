//! The writer: records from the control loop into MCAP files, on a thread of its own.
//!
//! Writing never blocks a 1 kHz loop ([`Backpressure::Drop`]): records go into a bounded queue
//! that a writer thread empties; a full queue drops the record and counts it (the count is in
//! the log's last `/event`). A simulator, which has no deadline, waits instead
//! ([`Backpressure::Wait`]) and loses nothing. The writer closes a chunk (zstd-compressed)
//! every [`FLUSH_EVERY_MS`] of log time and flushes it to the file, so a killed process leaves
//! a file readable up to its last complete chunk. A file past [`Limits::max_bytes`] is
//! finished and the next one begun (`run.mcap`, `run.1.mcap`, …), each with the `/run` record
//! first.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

use serde::Serialize;

use crate::records::{CHANNELS, EventRecord, FORMAT_KEY, FORMAT_VERSION, Record, RunRecord};

/// Records the queue holds: two seconds of ticks.
pub const QUEUE_RECORDS: usize = 2_000;

/// A chunk is closed and flushed to the file at least this often, ms of log time.
pub const FLUSH_EVERY_MS: u64 = 500;

/// How much to log in one file.
#[derive(Debug, Clone)]
pub struct Limits {
    /// A file is finished and the next begun past this many bytes of messages.
    pub max_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { max_bytes: 1 << 30 }
    }
}

/// What a full queue does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backpressure {
    /// Drops the record, counted: a control loop never waits on a disk.
    Drop,
    /// Waits for room: a simulator, which has no deadline.
    Wait,
}

/// What the writer did.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct LogSummary {
    /// The files written, in order.
    pub files: Vec<PathBuf>,
    /// Messages written per channel, [`CHANNELS`] order: tick, section, bus, event, run, can.
    pub messages: [u64; 6],
    /// Records dropped because the queue was full.
    pub dropped: u64,
}

/// The runner's side of the recorder.
#[derive(Debug)]
pub struct Recorder {
    tx: Option<SyncSender<Record>>,
    backpressure: Backpressure,
    dropped: Arc<AtomicU64>,
    writer: Option<JoinHandle<io::Result<LogSummary>>>,
}

impl Recorder {
    /// Starts a writer thread logging to `path` (and, past `limits.max_bytes`, to the next
    /// files beside it), dropping records when its queue is full.
    pub fn start(path: &Path, limits: Limits) -> io::Result<Recorder> {
        Self::start_with(path, limits, Backpressure::Drop)
    }

    /// As [`Recorder::start`], with a choice of what a full queue does.
    pub fn start_with(
        path: &Path,
        limits: Limits,
        backpressure: Backpressure,
    ) -> io::Result<Recorder> {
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
            backpressure,
            dropped,
            writer: Some(writer),
        })
    }

    /// Queues `record`. With [`Backpressure::Drop`] it never waits: a full queue drops it,
    /// counted; with [`Backpressure::Wait`] it waits for room. A writer that has stopped (its
    /// disk full, say) counts every record after as dropped; [`Recorder::finish`] says why.
    pub fn record(&self, record: Record) {
        let Some(tx) = &self.tx else {
            return;
        };
        let lost = match self.backpressure {
            Backpressure::Drop => matches!(
                tx.try_send(record),
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_))
            ),
            Backpressure::Wait => tx.send(record).is_err(),
        };
        if lost {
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
    channels: [u16; 6],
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
        .library(concat!("footfall-log ", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))
        .map_err(mcap_error)?;
    let mut channels = [0u16; 6];
    let metadata = BTreeMap::from([(FORMAT_KEY.to_string(), FORMAT_VERSION.to_string())]);
    for (slot, c) in channels.iter_mut().zip(CHANNELS) {
        let schema_id = writer
            .add_schema(c.schema_name, "jsonschema", c.schema.as_bytes())
            .map_err(mcap_error)?;
        *slot = writer
            .add_channel(schema_id, c.topic, "json", &metadata)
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
    // The `/run` record, written again first in every file after the first.
    let mut run: Option<RunRecord> = None;
    while let Ok(record) = rx.recv() {
        let t_us = record.t_us();
        last_t_us = t_us;
        if let Record::Run(r) = &record {
            run = Some(r.clone());
        }
        bytes += write(&mut out, &mut sequence, &record, &mut summary)?;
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
            if let Some(run) = &run {
                let again = Record::Run(RunRecord {
                    t_us,
                    ..run.clone()
                });
                bytes += write(&mut out, &mut sequence, &again, &mut summary)?;
            }
        }
    }
    // The queue is closed: the drops so far, then the file finished.
    summary.dropped = dropped.load(Ordering::Relaxed);
    let end = Record::Event(EventRecord {
        t_us: last_t_us,
        kind: "log_end".into(),
        detail: format!("{} records dropped (queue full)", summary.dropped),
    });
    write(&mut out, &mut sequence, &end, &mut summary)?;
    out.writer.finish().map_err(mcap_error)?;
    summary.files.push(out.path);
    Ok(summary)
}

// Writes one record as a message on its channel; its size in bytes.
fn write(
    out: &mut Open,
    sequence: &mut u32,
    record: &Record,
    summary: &mut LogSummary,
) -> io::Result<u64> {
    let data = record.to_json().map_err(io::Error::other)?;
    *sequence = sequence.wrapping_add(1);
    let t_ns = record.t_us().saturating_mul(1_000);
    let header = mcap::records::MessageHeader {
        channel_id: out.channels[record.channel()],
        sequence: *sequence,
        log_time: t_ns,
        publish_time: t_ns,
    };
    out.writer
        .write_to_known_channel(&header, &data)
        .map_err(mcap_error)?;
    summary.messages[record.channel()] += 1;
    Ok(data.len() as u64)
}
