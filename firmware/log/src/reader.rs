//! Reading a log back: every message in order, checked for the log's format, with errors that
//! say what the file is and what to do.
//!
//! A file cut short (a process killed, a disk full) reads up to its last complete chunk:
//! [`Log::ends_early`] says where it stopped and why, and what was before is kept. A file that
//! is not MCAP, an MCAP file not written by Footfall, or one of another format version is an
//! error naming it.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

use crate::records::{
    BusRecord, CHANNELS, EventRecord, FORMAT_KEY, FORMAT_VERSION, FrameRecord, RunRecord,
    SectionRecord, TickRecord,
};

/// What went wrong reading a log.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not an MCAP file at all.
    #[error(
        "{} is not an MCAP log ({detail}): pass a `.mcap` file that footfall-controller or footfall-sim wrote",
        path.display()
    )]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What the MCAP reader said.
        detail: String,
    },
    /// An MCAP file without Footfall's channels.
    #[error(
        "{} is an MCAP file but not a Footfall log (its topics: {topics}): open it in Foxglove or PlotJuggler instead",
        path.display()
    )]
    NotFootfall {
        /// The file.
        path: PathBuf,
        /// The topics it has.
        topics: String,
    },
    /// A Footfall log of another format version.
    #[error(
        "{} is a Footfall log of format {found}; this program reads format {FORMAT_VERSION}: read it with the footfall-sim that wrote it, or open it in Foxglove or PlotJuggler (JSON Schema)",
        path.display()
    )]
    OtherFormat {
        /// The file.
        path: PathBuf,
        /// The version it says.
        found: String,
    },
    /// A message that does not parse as its channel's record.
    #[error("{}: message {index} on {topic} does not read as a {topic} record: {detail}", path.display())]
    BadMessage {
        /// The file.
        path: PathBuf,
        /// The channel.
        topic: String,
        /// Its place in the file, from 0.
        index: u64,
        /// What the JSON parser said.
        detail: String,
    },
}

/// A log, read.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Log {
    /// What the log is of (`None`: a log that has no `/run` record).
    pub run: Option<RunRecord>,
    /// `/tick`, in order.
    pub ticks: Vec<TickRecord>,
    /// `/section`.
    pub sections: Vec<SectionRecord>,
    /// `/bus`.
    pub bus: Vec<BusRecord>,
    /// `/event`.
    pub events: Vec<EventRecord>,
    /// `/can`: the frames a monitor saw.
    pub frames: Vec<FrameRecord>,
    /// `Some(why)`: the file stops before its end (cut short), after what is here.
    pub ends_early: Option<String>,
}

impl Log {
    /// Reads the log at `path`.
    pub fn read(path: &Path) -> Result<Log, ReadError> {
        let mut log = Log::default();
        let ends_early = for_each_message(path, |topic, index, data| {
            let bad = |e: serde_json::Error| ReadError::BadMessage {
                path: path.to_path_buf(),
                topic: topic.to_string(),
                index,
                detail: e.to_string(),
            };
            match topic {
                "/tick" => log.ticks.push(parse(data).map_err(bad)?),
                "/section" => log.sections.push(parse(data).map_err(bad)?),
                "/bus" => log.bus.push(parse(data).map_err(bad)?),
                "/event" => log.events.push(parse(data).map_err(bad)?),
                "/can" => log.frames.push(parse(data).map_err(bad)?),
                "/run" if log.run.is_none() => log.run = Some(parse(data).map_err(bad)?),
                _ => {}
            }
            Ok(())
        })?;
        log.ends_early = ends_early;
        Ok(log)
    }
}

fn parse<T: DeserializeOwned>(data: &[u8]) -> serde_json::Result<T> {
    serde_json::from_slice(data)
}

/// Calls `visit(topic, index, json)` for every message of the log at `path`, in file order,
/// after checking that it is a Footfall log of this format. Returns `Some(why)` if the file
/// stops before its end (what was before it was visited), `None` if it reads to its end.
pub fn for_each_message(
    path: &Path,
    mut visit: impl FnMut(&str, u64, &[u8]) -> Result<(), ReadError>,
) -> Result<Option<String>, ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let not_mcap = |detail: String| ReadError::NotMcap {
        path: path.to_path_buf(),
        detail,
    };
    // A file cut short has no end magic: read what is there, and say so below.
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| not_mcap(e.to_string()))?;
    let complete = bytes.len() >= 8 && bytes.ends_with(mcap::MAGIC);
    let mut topics: Vec<String> = Vec::new();
    let mut checked = false;
    let mut index = 0u64;
    for message in stream {
        let message = match message {
            Ok(m) => m,
            Err(e) if index == 0 && !checked => return Err(not_mcap(e.to_string())),
            Err(e) => return Ok(Some(format!("after {index} messages: {e}"))),
        };
        let channel = &message.channel;
        if !CHANNELS.iter().any(|c| c.topic == channel.topic) {
            if !topics.contains(&channel.topic) {
                topics.push(channel.topic.clone());
            }
            index += 1;
            continue;
        }
        match channel.metadata.get(FORMAT_KEY) {
            Some(v) if *v == FORMAT_VERSION.to_string() => {}
            found => {
                return Err(ReadError::OtherFormat {
                    path: path.to_path_buf(),
                    found: found.cloned().unwrap_or_else(|| "0 (unversioned)".into()),
                });
            }
        }
        checked = true;
        visit(&channel.topic, index, &message.data)?;
        index += 1;
    }
    if !checked && index > 0 {
        return Err(ReadError::NotFootfall {
            path: path.to_path_buf(),
            topics: topics.join(", "),
        });
    }
    Ok((!complete).then(|| format!("after {index} messages: the file has no end (cut short)")))
}
