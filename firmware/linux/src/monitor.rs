//! `footfall-controller monitor`: a live bus decoded through the DBC files of the robot's
//! description, each node's latest messages and the bus load, and the frames written to
//! candump's log format or an MCAP log.
//!
//! The DBCs are the repository's own (`hal/footfall.dbc`, `hal/odrive-cansimple.dbc`,
//! `hal/mit.dbc`, built into the program) and any the operator adds with `--dbc`. A drive's
//! DBC describes its messages once, for the node ids it names; the monitor puts them on the
//! identifiers of each joint of the description (an ODrive's `node_id`, a MIT actuator's
//! command and reply identifiers, its model's ranges as the scale), named for the joint.
//!
//! Generic over embedded-can's `Can`, so tests watch the in-memory bus of a walk too.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use footfall_hal::embedded_can::nb::Can;

use footfall_hal::dbc::{self, Decoder, can_dbc};
use footfall_hal::drives::description::{Drive, RobotBus};
use footfall_hal::protocol::RawFrame;
use footfall_hal::protocol::schedule::frame_bits;
use footfall_hal::types::Joint;

/// Footfall's protocol.
pub const FOOTFALL_DBC: &str = include_str!("../../../hal/footfall.dbc");
/// ODrive's CANSimple, as the repository describes it for axes 2–5.
pub const ODRIVE_DBC: &str = include_str!("../../../hal/odrive-cansimple.dbc");
/// The MIT protocol, at the mini-cheetah's ranges, for drives 2–5.
pub const MIT_DBC: &str = include_str!("../../../hal/mit.dbc");

// The template node of the drive DBCs: their messages for axis or drive 2.
const TEMPLATE_NODE: u16 = 2;
const ODRIVE_CMD_BITS: u16 = 5;

fn joint_name(joint: Joint) -> &'static str {
    match joint {
        Joint::HipL => "hip_l",
        Joint::KneeL => "knee_l",
        Joint::HipR => "hip_r",
        Joint::KneeR => "knee_r",
    }
}

/// The decoder for `robot`'s bus: Footfall's messages, each ODrive and MIT joint's messages on
/// its identifiers, then every `extra` DBC (text) on its own identifiers.
pub fn decoder_for(robot: &RobotBus, extra: &[String]) -> Result<Decoder, dbc::ParseError> {
    let mut decoder = Decoder::new();
    decoder.add_all(&dbc::parse(FOOTFALL_DBC)?);
    let odrive = dbc::parse(ODRIVE_DBC)?;
    let mit = dbc::parse(MIT_DBC)?;
    for &joint in robot.topology.joints() {
        let drive = robot.joint(joint).drive;
        let name = joint_name(joint);
        match drive {
            Drive::Footfall => {}
            Drive::ODrive { node_id } => {
                for m in &odrive.messages {
                    let Some(id) = dbc::standard_id(m.id) else {
                        continue;
                    };
                    if id >> ODRIVE_CMD_BITS != TEMPLATE_NODE {
                        continue;
                    }
                    let command = id & ((1 << ODRIVE_CMD_BITS) - 1);
                    let suffix = m.name.split_once('_').map_or(m.name.as_str(), |(_, s)| s);
                    decoder.add_as(
                        &odrive,
                        m,
                        u16::from(node_id) << ODRIVE_CMD_BITS | command,
                        format!("{name}_{suffix}"),
                        |_| {},
                    );
                }
            }
            Drive::Mit {
                drive_id,
                reply_id,
                ranges,
            } => {
                for m in &mit.messages {
                    let (id, suffix) = match m.name.split_once('_') {
                        Some((node, suffix)) if node == format!("Drive{TEMPLATE_NODE}") => (
                            if suffix == "Reply" {
                                reply_id
                            } else {
                                drive_id
                            },
                            suffix,
                        ),
                        _ => continue,
                    };
                    // The model's ranges in place of the mini-cheetah's: x = raw · 2R/(2ⁿ−1) − R
                    // for the signed fields, raw · R/(2ⁿ−1) for the gains.
                    let scale = |s: &mut can_dbc::Signal| {
                        let steps = ((1u64 << s.size) - 1) as f64;
                        let symmetric = match s.name.as_str() {
                            "P_des" | "Position" => Some(ranges.position_rad),
                            "V_des" | "Velocity" => Some(ranges.velocity_rad_s),
                            "T_ff" | "Torque" => Some(ranges.torque_nm),
                            _ => None,
                        };
                        if let Some(r) = symmetric {
                            let r = f64::from(r);
                            s.factor = 2.0 * r / steps;
                            s.offset = -r;
                        }
                        match s.name.as_str() {
                            "Kp" => s.factor = f64::from(ranges.kp_max_nm_per_rad) / steps,
                            "Kd" => s.factor = f64::from(ranges.kd_max_nm_s_per_rad) / steps,
                            _ => {}
                        }
                    };
                    decoder.add_as(&mit, m, id, format!("{name}_{suffix}"), scale);
                }
            }
        }
    }
    for text in extra {
        decoder.add_all(&dbc::parse(text)?);
    }
    Ok(decoder)
}

/// The latest frame of one identifier.
#[derive(Debug, Clone)]
struct Latest {
    line: String,
    transmitter: String,
    at_us: u64,
    count: u64,
}

/// What a monitor has seen.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MonitorStats {
    /// Frames seen.
    pub frames: u64,
    /// Frames on an identifier no DBC has, by identifier.
    pub unknown: BTreeMap<u16, u64>,
    /// Frames shorter than their DBC message, whose last signals are not there: the shorter
    /// forms some messages have (a torque-off COMMAND, a 6-byte MIT reply).
    pub partial: u64,
    /// Their time on the wire, stuff bits included, bits.
    pub bits: u64,
    /// Frames the kernel dropped because the monitor fell behind (SocketCAN's count).
    pub lost: u64,
}

/// A live bus, decoded.
#[derive(Debug)]
pub struct Monitor {
    decoder: Decoder,
    latest: BTreeMap<u16, Latest>,
    stats: MonitorStats,
    window_start_us: u64,
    window_bits: u64,
    window_frames: u64,
}

impl Monitor {
    /// A monitor decoding with `decoder`.
    pub fn new(decoder: Decoder) -> Monitor {
        Monitor {
            decoder,
            latest: BTreeMap::new(),
            stats: MonitorStats::default(),
            window_start_us: 0,
            window_bits: 0,
            window_frames: 0,
        }
    }

    /// Counts `n` frames the driver lost before the monitor saw them.
    pub fn note_lost(&mut self, n: u64) {
        self.stats.lost += n;
    }

    /// Its decoder.
    pub fn decoder(&self) -> &Decoder {
        &self.decoder
    }

    /// What it has seen.
    pub fn stats(&self) -> &MonitorStats {
        &self.stats
    }

    /// Takes in `frame`, seen at `t_us`; its decoded line, or `None` for an unknown identifier.
    pub fn observe(&mut self, t_us: u64, frame: &RawFrame) -> Option<String> {
        let id = frame.raw_id();
        let bits = u64::from(frame_bits(frame));
        self.stats.frames += 1;
        self.stats.bits += bits;
        self.window_bits += bits;
        self.window_frames += 1;
        let Some(decoded) = self.decoder.decode(id, frame.data()) else {
            *self.stats.unknown.entry(id).or_default() += 1;
            return None;
        };
        if decoded.signals.iter().any(|s| s.value.is_none()) {
            self.stats.partial += 1;
        }
        let line = decoded.line();
        let transmitter = decoded.transmitter.to_string();
        let entry = self.latest.entry(id).or_insert(Latest {
            line: String::new(),
            transmitter,
            at_us: t_us,
            count: 0,
        });
        entry.line.clone_from(&line);
        entry.at_us = t_us;
        entry.count += 1;
        Some(line)
    }

    /// The table of every identifier seen, grouped by the node that sends it: its latest
    /// frame decoded, how long ago and how many; then the bus load since the last table (of
    /// `bitrate` bit/s) at `now_us`.
    pub fn table(&mut self, now_us: u64, bitrate: u32) -> String {
        let mut out = String::new();
        let mut by_node: BTreeMap<&str, Vec<(u16, &Latest)>> = BTreeMap::new();
        for (&id, latest) in &self.latest {
            by_node
                .entry(latest.transmitter.as_str())
                .or_default()
                .push((id, latest));
        }
        for (node, rows) in by_node {
            let node = if node.is_empty() { "(no sender)" } else { node };
            let _ = writeln!(out, "{node}");
            for (id, latest) in rows {
                let age_ms = now_us.saturating_sub(latest.at_us) / 1_000;
                let _ = writeln!(
                    out,
                    "  0x{id:03X} {:>8} frames, {age_ms:>5} ms ago  {}",
                    latest.count, latest.line
                );
            }
        }
        let span_us = now_us.saturating_sub(self.window_start_us).max(1);
        let load = self.window_bits as f64 / (span_us as f64 * 1e-6 * f64::from(bitrate.max(1)));
        let _ = writeln!(
            out,
            "bus: {:.0} frames/s, {:.1} % of {} kbit/s; {} frames, {} on unknown identifiers, {} of a shorter form",
            self.window_frames as f64 / (span_us as f64 * 1e-6),
            100.0 * load,
            bitrate / 1_000,
            self.stats.frames,
            self.stats.unknown.values().sum::<u64>(),
            self.stats.partial,
        );
        if !self.stats.unknown.is_empty() {
            let ids: Vec<String> = self
                .stats
                .unknown
                .keys()
                .take(8)
                .map(|id| format!("0x{id:03X}"))
                .collect();
            let _ = writeln!(
                out,
                "  unknown: {} (a DBC with them: --dbc FILE)",
                ids.join(" ")
            );
        }
        self.window_start_us = now_us;
        self.window_bits = 0;
        self.window_frames = 0;
        out
    }
}

/// One frame in candump's log format (`candump -L`, what `canplayer` replays):
/// `(seconds.micros) iface ID#DATA`.
pub fn candump_line(unix_us: u64, iface: &str, frame: &RawFrame) -> String {
    let mut data = String::with_capacity(2 * frame.len());
    for b in frame.data() {
        let _ = write!(data, "{b:02X}");
    }
    format!(
        "({}.{:06}) {iface} {:03X}#{data}",
        unix_us / 1_000_000,
        unix_us % 1_000_000,
        frame.raw_id()
    )
}

/// Where the frames go, besides the screen.
#[derive(Default)]
pub struct Sinks {
    /// candump's log format.
    pub candump: Option<Box<dyn Write + Send>>,
    /// The flight recorder's `/can` channel.
    pub log: Option<footfall_log::Recorder>,
    /// Every frame decoded on stdout, one line each.
    pub print: bool,
}

impl std::fmt::Debug for Sinks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sinks")
            .field("candump", &self.candump.is_some())
            .field("log", &self.log.is_some())
            .field("print", &self.print)
            .finish()
    }
}

impl Sinks {
    /// Writes `frame` (seen at `t_us` on the monitor's clock, `unix_us` on the wall clock, on
    /// `iface`), decoded as `line`.
    pub fn write(
        &mut self,
        t_us: u64,
        unix_us: u64,
        iface: &str,
        frame: &RawFrame,
        line: Option<&str>,
    ) -> std::io::Result<()> {
        if let Some(out) = self.candump.as_mut() {
            writeln!(out, "{}", candump_line(unix_us, iface, frame))?;
        }
        if self.print {
            println!(
                "{:>12.6} {iface} {:03X} {}",
                t_us as f64 * 1e-6,
                frame.raw_id(),
                line.unwrap_or("(no DBC has this identifier)")
            );
        }
        if let Some(log) = &self.log {
            log.record(footfall_log::Record::Frame(footfall_log::FrameRecord {
                t_us,
                interface: iface.to_string(),
                id: frame.raw_id(),
                data: frame.data().to_vec(),
                decoded: line.map(str::to_string),
            }));
        }
        Ok(())
    }
}

/// How [`watch`] ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Until {
    /// When `stop` is set (Ctrl-C).
    Stopped,
    /// After this many frames, or when `stop` is set.
    Frames(u64),
}

/// How to watch.
#[derive(Debug, Clone, Copy)]
pub struct WatchOptions {
    /// The buses' bit rate, bit/s (for the load).
    pub bitrate: u32,
    /// How often the table is printed.
    pub every: Duration,
    /// When to stop.
    pub until: Until,
}

/// Watches `buses` (each an interface's name and its driver) until `options.until`: every
/// frame decoded into `monitor` and written to `sinks`; `table` gets the monitor's table every
/// `options.every` and once at the end. Frames are stamped with the time since the watch began.
pub fn watch<C: Can>(
    buses: &mut [(String, C)],
    monitor: &mut Monitor,
    sinks: &mut Sinks,
    options: WatchOptions,
    stop: &AtomicBool,
    mut table: impl FnMut(String),
) -> std::io::Result<()> {
    let WatchOptions {
        bitrate,
        every,
        until,
    } = options;
    let started = Instant::now();
    let unix0_us = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64);
    let mut next_table = every;
    loop {
        let mut idle = true;
        for (iface, can) in buses.iter_mut() {
            while let Ok(frame) = can.receive() {
                idle = false;
                let Ok(raw) = RawFrame::from_can(&frame) else {
                    continue;
                };
                let t_us = started.elapsed().as_micros() as u64;
                let line = monitor.observe(t_us, &raw);
                sinks.write(t_us, unix0_us + t_us, iface, &raw, line.as_deref())?;
            }
        }
        let done = stop.load(Ordering::Relaxed)
            || matches!(until, Until::Frames(n) if monitor.stats().frames >= n);
        let elapsed = started.elapsed();
        if done || elapsed >= next_table {
            table(monitor.table(elapsed.as_micros() as u64, bitrate));
            next_table = elapsed + every;
        }
        if done {
            if let Some(out) = sinks.candump.as_mut() {
                out.flush()?;
            }
            return Ok(());
        }
        if idle {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use footfall_hal::drives::description::RobotBus;
    use footfall_hal::embedded_can::StandardId;
    use footfall_hal::types::Topology;

    #[test]
    fn the_builtin_dbcs_parse_and_footfall_messages_decode() {
        let decoder = decoder_for(&RobotBus::builtin(Topology::HipsAndKnees), &[]).unwrap();
        assert!(decoder.knows(0x000) && decoder.knows(0x010) && decoder.knows(0x781));
        // The codec's own e-stop from the tool, read back through footfall.dbc.
        let frame = footfall_hal::protocol::Message::EmergencyStop(
            footfall_hal::protocol::EmergencyStopRepr {
                source: Some(footfall_hal::protocol::ids::Node::Tool),
                reason: footfall_hal::protocol::ErrorCode::Unknown,
            },
        )
        .emit();
        let line = decoder.decode(0x000, frame.data()).unwrap().line();
        assert!(line.starts_with("EmergencyStop Source=Tool"), "{line}");
    }

    #[test]
    fn a_candump_line_is_what_canplayer_reads() {
        let frame = RawFrame::new(StandardId::new(0x123).unwrap(), &[0xDE, 0xAD, 0x01]).unwrap();
        assert_eq!(
            candump_line(1_700_000_000_000_042, "vcan0", &frame),
            "(1700000000.000042) vcan0 123#DEAD01"
        );
    }
}
