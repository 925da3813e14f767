//! Flight-recorder logs read back: chosen channels drawn over time (`footfall-sim plot`), and a
//! log as a trace for the stick figures (`footfall-sim render LOG.mcap`).
//!
//! A channel is named by its topic and a path into its JSON message, dot-separated:
//! `/tick.phase_rad`, `/section.x.0`, `/bus.frames_received`. Without a topic it is `/tick`'s:
//! `omega_hat_rad_s`, `torque_nm.knee_l`, `estimate.hip_r.1`, `truth.joints.hip_r.1`. An array
//! of the four joints is indexed by number or by joint name (hip_l, knee_l, hip_r, knee_r); a
//! path that ends at an array or an object draws every number under it. Booleans are 0 and 1.
//! Every `--channels` argument is one panel (comma-separated paths share it), panels stacked
//! over one time axis, s.

use std::ops::Range;
use std::path::Path;

use footfall_hal::types::{Joint, Topology};
use footfall_log::{Log, ReadError, reader};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use crate::trace::{Trace, TraceRow, joint_name};

/// What went wrong plotting a log.
#[derive(Debug, thiserror::Error)]
pub enum LogPlotError {
    /// The log could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// A channel the log does not have.
    #[error("`{channel}`: {reason}")]
    Channel {
        /// The channel as given.
        channel: String,
        /// What is wrong, with what there is instead.
        reason: String,
    },
    /// Nothing to draw.
    #[error("{0}")]
    Empty(String),
    /// Drawing or writing the image failed.
    #[error("drawing {path}: {reason}")]
    Draw {
        /// The image.
        path: String,
        /// Why.
        reason: String,
    },
}

/// One line: its label and its points (t s, value), split where the value is absent.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// The channel's full name (`/tick.torque_nm.1`).
    pub label: String,
    /// Runs of points without a gap.
    pub runs: Vec<Vec<(f64, f64)>>,
}

impl Series {
    /// Every point, in order.
    pub fn points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.runs.iter().flatten().copied()
    }
}

// A channel as given: its topic and path.
#[derive(Debug, Clone)]
struct Channel {
    given: String,
    topic: String,
    path: Vec<String>,
}

fn parse_channel(given: &str) -> Channel {
    let given = given.trim();
    let (topic, rest) = match given.strip_prefix('/') {
        Some(rest) => match rest.split_once('.') {
            Some((topic, path)) => (format!("/{topic}"), path),
            None => (format!("/{rest}"), ""),
        },
        None => ("/tick".to_string(), given),
    };
    Channel {
        given: given.to_string(),
        topic,
        path: rest
            .split('.')
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .collect(),
    }
}

// The element a path segment names: an object's key, an array's index or joint name.
fn step<'v>(value: &'v Value, segment: &str) -> Option<&'v Value> {
    match value {
        Value::Object(map) => map.get(segment),
        Value::Array(items) => {
            let index = segment.parse::<usize>().ok().or_else(|| {
                (items.len() == 4)
                    .then(|| Joint::ALL.iter().position(|&j| joint_name(j) == segment))
                    .flatten()
            })?;
            items.get(index)
        }
        _ => None,
    }
}

fn resolve<'v>(value: &'v Value, path: &[String]) -> Option<&'v Value> {
    path.iter().try_fold(value, |v, s| step(v, s))
}

// What there is at the deepest point `path` reaches in `value`, for an error.
fn what_there_is(value: &Value, path: &[String]) -> String {
    let mut at = value;
    for (i, segment) in path.iter().enumerate() {
        match step(at, segment) {
            Some(next) => at = next,
            None => {
                let here = if i == 0 {
                    "the message".to_string()
                } else {
                    format!("`{}`", path[..i].join("."))
                };
                return match at {
                    Value::Object(map) => format!(
                        "{here} has no `{segment}`; it has: {}",
                        map.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                    Value::Array(items) => format!(
                        "{here} is an array of {}: index it 0–{}{}",
                        items.len(),
                        items.len().saturating_sub(1),
                        if items.len() == 4 {
                            " or by joint (hip_l, knee_l, hip_r, knee_r)"
                        } else {
                            ""
                        }
                    ),
                    _ => format!("{here} is a single value: nothing under it"),
                };
            }
        }
    }
    "no number there".to_string()
}

// Every numeric leaf under `value`: (path suffix, value).
fn leaves(value: &Value, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    match value {
        Value::Number(_) | Value::Bool(_) => out.push(prefix.clone()),
        Value::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                // The four joints by name, as a path may name them.
                prefix.push(if items.len() == 4 {
                    joint_name(Joint::ALL[i]).to_string()
                } else {
                    i.to_string()
                });
                leaves(item, prefix, out);
                prefix.pop();
            }
        }
        Value::Object(map) => {
            for (k, item) in map {
                prefix.push(k.clone());
                leaves(item, prefix, out);
                prefix.pop();
            }
        }
        Value::Null | Value::String(_) => {}
    }
}

fn number(value: Option<&Value>) -> Option<f64> {
    match value? {
        Value::Number(n) => n.as_f64(),
        Value::Bool(b) => Some(f64::from(u8::from(*b))),
        _ => None,
    }
}

/// The series of `panels` (each a list of channels) from the log at `path`, between `from_s`
/// and `to_s` (s, inclusive; `None`: the log's ends). Also says if the log was cut short.
pub fn extract(
    path: &Path,
    panels: &[Vec<String>],
    from_s: Option<f64>,
    to_s: Option<f64>,
) -> Result<(Vec<Vec<Series>>, Option<String>), LogPlotError> {
    let channels: Vec<Vec<Channel>> = panels
        .iter()
        .map(|p| p.iter().map(|c| parse_channel(c)).collect())
        .collect();
    // Each channel's leaves, found on the first message of its topic that has its path; the
    // first message of each topic, for errors.
    let mut leaf_paths: Vec<Vec<Option<Vec<Vec<String>>>>> = channels
        .iter()
        .map(|p| p.iter().map(|_| None).collect())
        .collect();
    let mut first: std::collections::BTreeMap<String, Value> = Default::default();
    let mut series: Vec<Vec<Vec<Series>>> = channels
        .iter()
        .map(|p| p.iter().map(|_| Vec::new()).collect())
        .collect();
    let ends_early = reader::for_each_message(path, |topic, index, data| {
        let wanted = channels.iter().flatten().any(|c| c.topic == topic);
        if !wanted {
            return Ok(());
        }
        let value: Value = serde_json::from_slice(data).map_err(|e| ReadError::BadMessage {
            path: path.to_path_buf(),
            topic: topic.to_string(),
            index,
            detail: e.to_string(),
        })?;
        let t_us = value["t_us"].as_u64().unwrap_or(0);
        let t_s = t_us as f64 * 1.0e-6;
        if !first.contains_key(topic) {
            first.insert(topic.to_string(), value.clone());
        }
        // Compared in whole µs: 0.2 s is the tick at 200 000 µs.
        let us = |s: f64| (s * 1.0e6).round() as u64;
        if from_s.is_some_and(|f| t_us < us(f)) || to_s.is_some_and(|t| t_us > us(t)) {
            return Ok(());
        }
        for (p, panel) in channels.iter().enumerate() {
            for (c, channel) in panel.iter().enumerate() {
                if channel.topic != topic {
                    continue;
                }
                let leaves_here = &mut leaf_paths[p][c];
                if leaves_here.is_none()
                    && let Some(at) = resolve(&value, &channel.path)
                    && !at.is_null()
                {
                    let mut found = Vec::new();
                    leaves(at, &mut Vec::new(), &mut found);
                    if !found.is_empty() {
                        series[p][c] = found
                            .iter()
                            .map(|suffix| Series {
                                label: [channel.given.clone()]
                                    .into_iter()
                                    .chain(suffix.iter().cloned())
                                    .collect::<Vec<_>>()
                                    .join("."),
                                runs: vec![Vec::new()],
                            })
                            .collect();
                        *leaves_here = Some(found);
                    }
                }
                let Some(found) = leaves_here else { continue };
                let at = resolve(&value, &channel.path);
                for (suffix, s) in found.iter().zip(&mut series[p][c]) {
                    match number(at.and_then(|v| resolve(v, suffix))) {
                        Some(y) => s.runs.last_mut().unwrap().push((t_s, y)),
                        None if !s.runs.last().unwrap().is_empty() => s.runs.push(Vec::new()),
                        None => {}
                    }
                }
            }
        }
        Ok(())
    })?;
    for (p, panel) in channels.iter().enumerate() {
        for (c, channel) in panel.iter().enumerate() {
            if leaf_paths[p][c].is_some() {
                continue;
            }
            let reason = match first.get(&channel.topic) {
                None => format!(
                    "the log has no {} messages{}",
                    channel.topic,
                    if from_s.is_some() || to_s.is_some() {
                        " in the time asked"
                    } else {
                        ""
                    }
                ),
                Some(v) if resolve(v, &channel.path).is_some() => {
                    "never a number in the time asked".to_string()
                }
                Some(v) => what_there_is(v, &channel.path),
            };
            return Err(LogPlotError::Channel {
                channel: channel.given.clone(),
                reason,
            });
        }
    }
    let panels = series
        .into_iter()
        .map(|p| p.into_iter().flatten().collect())
        .collect();
    Ok((panels, ends_early))
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
    RGBColor(0xe3, 0x77, 0xc2),
    RGBColor(0x7f, 0x7f, 0x7f),
];

fn range(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    // A constant line sits in a band of ±1 % of its value (at least ±0.001).
    let pad = ((hi - lo) * 0.05)
        .max(hi.abs().max(lo.abs()) * 0.01)
        .max(1e-3);
    (lo - pad)..(hi + pad)
}

fn draw_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[Vec<Series>],
    title: Option<&str>,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let root = match title {
        Some(t) => root.titled(t, ("sans-serif", 20)).map_err(e)?,
        None => root.clone(),
    };
    let t = range(
        panels
            .iter()
            .flatten()
            .flat_map(|s| s.points().map(|p| p.0)),
    );
    let areas = root.split_evenly((panels.len(), 1));
    for (i, (area, panel)) in areas.iter().zip(panels).enumerate() {
        let y = range(panel.iter().flat_map(|s| s.points().map(|p| p.1)));
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(if i + 1 == panels.len() { 36 } else { 12 })
            .y_label_area_size(64)
            .build_cartesian_2d(t.clone(), y)
            .map_err(e)?;
        let mut mesh = chart.configure_mesh();
        mesh.light_line_style(WHITE.mix(0.0));
        if i + 1 == panels.len() {
            mesh.x_desc("time (s)");
        } else {
            mesh.x_labels(0);
        }
        mesh.draw().map_err(e)?;
        for (k, s) in panel.iter().enumerate() {
            let style = PALETTE[k % PALETTE.len()].stroke_width(2);
            for (r, run) in s.runs.iter().enumerate() {
                let line = chart
                    .draw_series(LineSeries::new(run.iter().copied(), style))
                    .map_err(e)?;
                if r == 0 {
                    line.label(s.label.clone())
                        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
                }
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

/// Draws `panels` stacked over one time axis into `out` (.svg or .png), `width_px` wide and
/// 220 px a panel; written whole or not at all.
pub fn draw(
    panels: &[Vec<Series>],
    out: &Path,
    width_px: u32,
    title: Option<&str>,
) -> Result<(), LogPlotError> {
    let fail = |reason: String| LogPlotError::Draw {
        path: out.display().to_string(),
        reason,
    };
    if panels
        .iter()
        .all(|p| p.iter().all(|s| s.points().next().is_none()))
    {
        return Err(LogPlotError::Empty(
            "no point to draw: widen --from/--to or choose other channels".into(),
        ));
    }
    let size = (width_px, 220 * panels.len() as u32 + 40);
    let ext = out
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let stem = out.file_stem().unwrap_or_default().to_string_lossy();
    let tmp = out.with_file_name(format!("{stem}.tmp.{ext}"));
    let drawn = match ext.as_str() {
        "svg" => {
            let root = SVGBackend::new(&tmp, size).into_drawing_area();
            draw_panels(&root, panels, title)
                .and_then(|()| root.present().map_err(|e| e.to_string()))
        }
        "png" => {
            let root = BitMapBackend::new(&tmp, size).into_drawing_area();
            draw_panels(&root, panels, title)
                .and_then(|()| root.present().map_err(|e| e.to_string()))
        }
        other => {
            return Err(fail(format!(
                "unknown image format `.{other}`: name the file .svg or .png"
            )));
        }
    };
    if let Err(reason) = drawn {
        let _ = std::fs::remove_file(&tmp);
        return Err(fail(reason));
    }
    std::fs::rename(&tmp, out).map_err(|e| fail(e.to_string()))
}

/// The robot's motion in a log as a trace for [`crate::render`]: the simulator's true state
/// where the log has it, else the hip from the boom and the controller's estimate of the
/// joints; ticks without a hip reading are left out. The torques are those sent (0 when off),
/// the contacts as read. The robot's topology is the log's `/run` robot's, else the joints it
/// has readings of.
pub fn trace(log: &Log) -> Result<Trace, LogPlotError> {
    let topology = match log.run.as_ref().map(|r| r.robot.as_str()) {
        Some("three-link") => Topology::HipsOnly,
        Some("five-link") => Topology::HipsAndKnees,
        _ if log
            .ticks
            .iter()
            .any(|t| t.readings[Joint::KneeL.index()].is_some()) =>
        {
            Topology::HipsAndKnees
        }
        _ => Topology::HipsOnly,
    };
    let joints = topology.joints();
    let rows: Vec<TraceRow> = log
        .ticks
        .iter()
        .filter_map(|t| {
            let (hip, hip_v, angles) = match &t.truth {
                Some(truth) => (truth.hip_m, truth.hip_velocity_m_s, truth.joints),
                None => (t.hip_m?, [0.0; 2], t.estimate),
            };
            let q = [hip[0], hip[1]]
                .into_iter()
                .chain(joints.iter().map(|j| angles[j.index()][0]))
                .map(f64::from)
                .collect();
            let qd = [hip_v[0], hip_v[1]]
                .into_iter()
                .chain(joints.iter().map(|j| angles[j.index()][1]))
                .map(f64::from)
                .collect();
            Some(TraceRow {
                t_s: t.t_us as f64 * 1.0e-6,
                q,
                qd,
                torque_nm: t.torque_nm.unwrap_or_default().map(f64::from),
                contact: t.contacts.map(|c| c.unwrap_or(false)),
            })
        })
        .collect();
    if rows.is_empty() {
        return Err(LogPlotError::Empty(
            "the log has no tick with the hip's position: nothing to draw".into(),
        ));
    }
    Ok(Trace { topology, rows })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_channel_names_its_topic_or_is_the_ticks() {
        let c = parse_channel("/section.x.0");
        assert_eq!(
            (c.topic.as_str(), c.path.as_slice()),
            ("/section", &["x".to_string(), "0".to_string()][..])
        );
        let c = parse_channel("torque_nm.knee_l");
        assert_eq!(c.topic, "/tick");
        let v: Value = serde_json::json!({"torque_nm": [1.0, 2.0, 3.0, 4.0], "gate": "ok"});
        assert_eq!(number(resolve(&v, &c.path)), Some(2.0));
        assert_eq!(
            number(resolve(&v, &parse_channel("torque_nm.3").path)),
            Some(4.0)
        );
        let why = what_there_is(&v, &parse_channel("torques").path);
        assert!(
            why.contains("has no `torques`") && why.contains("torque_nm"),
            "{why}"
        );
        let why = what_there_is(&v, &parse_channel("torque_nm.7").path);
        assert!(why.contains("array of 4"), "{why}");
    }
}
