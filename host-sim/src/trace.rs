//! The CSV trajectory log that `footfall-sim simulate` writes and `footfall-sim render` reads.
//!
//! One header row names every column, then one row per control tick (1 ms). The columns, in
//! order, all in SI units:
//!
//! | column                              | unit  | meaning                                                       |
//! |-------------------------------------|-------|---------------------------------------------------------------|
//! | `t`                                 | s     | simulated time at the start of the tick                       |
//! | `x`, `z`                            | m     | hip position in the world frame: forward, up                  |
//! | `hip_l`, `knee_l`, `hip_r`, `knee_r`| rad   | joint angles, Table III convention (knees only on the 5-link) |
//! | `x_dot`, `z_dot`                    | m/s   | hip velocity                                                  |
//! | `hip_l_dot`, … `knee_r_dot`         | rad/s | joint velocities                                              |
//! | `tau_hip_l`, … `tau_knee_r`         | N·m   | torque applied over the tick that starts at `t` (after limits)|
//! | `contact_l`, `contact_r`            | 0/1   | foot switch closed at `t`                                     |
//!
//! The 3-link robot has no knee columns: `t, x, z, hip_l, hip_r, x_dot, z_dot, hip_l_dot,
//! hip_r_dot, tau_hip_l, tau_hip_r, contact_l, contact_r`. Numbers are written in Rust's shortest
//! round-trip form, so reading a trace back gives bit-identical values.
//!
//! CSV has no comment syntax, so what the header cannot say (which robot, which slope) goes into
//! a small TOML file next to the trace, `<trace>.meta.toml` ([`TraceMeta`]); `render` reads it
//! when present.
//!
//! [`TraceReader`] parses a trace back. It finds columns by name (their order and extra columns
//! do not matter), infers the robot's topology from the knee columns, and reports a missing
//! column, a short row or a bad number with its line; it never panics on bad input.

use std::fmt::Write as _;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use footfall_hal::types::{Joint, Topology};
use serde::{Deserialize, Serialize};

/// The time column.
pub const TIME_COLUMN: &str = "t";
/// The contact columns, `[left, right]`.
pub const CONTACT_COLUMNS: [&str; 2] = ["contact_l", "contact_r"];

const FIVE_LINK_COORDINATES: [&str; 6] = ["x", "z", "hip_l", "knee_l", "hip_r", "knee_r"];
const THREE_LINK_COORDINATES: [&str; 4] = ["x", "z", "hip_l", "hip_r"];

/// The name of `joint`'s coordinate (`hip_l`, `knee_l`, `hip_r`, `knee_r`).
pub const fn joint_name(joint: Joint) -> &'static str {
    match joint {
        Joint::HipL => "hip_l",
        Joint::KneeL => "knee_l",
        Joint::HipR => "hip_r",
        Joint::KneeR => "knee_r",
    }
}

/// The generalized coordinates a trace of a robot with `topology` carries, in column order (the
/// simulator's state order).
pub const fn coordinate_names(topology: Topology) -> &'static [&'static str] {
    match topology {
        Topology::HipsOnly => &THREE_LINK_COORDINATES,
        Topology::HipsAndKnees => &FIVE_LINK_COORDINATES,
    }
}

/// The full header of a trace of a robot with `topology`.
pub fn header(topology: Topology) -> Vec<String> {
    let coordinates = coordinate_names(topology);
    let mut columns = Vec::with_capacity(1 + 2 * coordinates.len() + 4 + 2);
    columns.push(TIME_COLUMN.to_string());
    columns.extend(coordinates.iter().map(|c| c.to_string()));
    columns.extend(coordinates.iter().map(|c| format!("{c}_dot")));
    columns.extend(
        topology
            .joints()
            .iter()
            .map(|&j| format!("tau_{}", joint_name(j))),
    );
    columns.extend(CONTACT_COLUMNS.iter().map(|c| c.to_string()));
    columns
}

/// One row of a trace: the state at the start of a tick and the torque held over it.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceRow {
    /// Simulated time, s.
    pub t_s: f64,
    /// Generalized coordinates in [`coordinate_names`] order: hip x, z in m, joint angles in rad.
    pub q: Vec<f64>,
    /// Their time derivatives, m/s and rad/s, same order.
    pub qd: Vec<f64>,
    /// Joint torques, N·m, in [`Joint::ALL`] order; entries of joints the robot lacks are not
    /// written (and read back as 0).
    pub torque_nm: [f64; 4],
    /// Foot switches `[left, right]`, `true` when closed.
    pub contact: [bool; 2],
}

/// What went wrong reading or writing a trace.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The underlying reader or writer failed.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// The CSV layer failed (malformed quoting, a row of the wrong length, bad UTF-8, …).
    #[error("{}", csv_message(*line, source))]
    Csv {
        /// The line of the trace where it happened, when known (1 = header).
        line: Option<u64>,
        /// What the CSV layer said.
        source: csv::Error,
    },
    /// The trace has no header row.
    #[error("the trace is empty: expected a header row starting with `t`")]
    Empty,
    /// A column the trace must have is absent.
    #[error("missing column `{column}` (a {robot} trace has the columns: {expected})")]
    MissingColumn {
        /// The column looked for.
        column: String,
        /// Which robot the other columns suggest.
        robot: &'static str,
        /// Every column such a trace has, comma-separated.
        expected: String,
    },
    /// A column name appears twice.
    #[error("column `{0}` appears twice in the header")]
    DuplicateColumn(String),
    /// A field is not a number.
    #[error("line {line}, column `{column}`: `{text}` is not a number")]
    BadNumber {
        /// The line of the trace (1 = header).
        line: u64,
        /// The column.
        column: String,
        /// The text found.
        text: String,
    },
    /// A contact field is not 0 or 1.
    #[error("line {line}, column `{column}`: `{text}` is not a contact flag (0 or 1)")]
    BadContact {
        /// The line of the trace (1 = header).
        line: u64,
        /// The column.
        column: String,
        /// The text found.
        text: String,
    },
    /// A row given to the writer has the wrong number of coordinates for the robot.
    #[error(
        "a {robot} trace row needs {expected} coordinates and velocities, got {got_q} and {got_qd}"
    )]
    RowShape {
        /// The robot of the trace.
        robot: &'static str,
        /// Coordinates per row.
        expected: usize,
        /// Coordinates in the row.
        got_q: usize,
        /// Velocities in the row.
        got_qd: usize,
    },
}

impl From<csv::Error> for TraceError {
    fn from(source: csv::Error) -> Self {
        TraceError::Csv {
            line: source.position().map(|p| p.line()),
            source,
        }
    }
}

// The CSV layer's own messages name records and bytes; say it in the trace's terms instead.
fn csv_message(line: Option<u64>, source: &csv::Error) -> String {
    let at = line.map(|l| format!("line {l}: ")).unwrap_or_default();
    match source.kind() {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("{at}the row has {len} fields, the header has {expected_len}"),
        csv::ErrorKind::Utf8 { err, .. } => format!("{at}invalid UTF-8: {err}"),
        csv::ErrorKind::Io(e) => e.to_string(),
        _ => format!("{at}{source}"),
    }
}

fn robot_name(topology: Topology) -> &'static str {
    match topology {
        Topology::HipsOnly => "three-link",
        Topology::HipsAndKnees => "five-link",
    }
}

/// Writes a trace: the header on creation, then one [`TraceRow`] at a time.
pub struct TraceWriter<W: Write> {
    csv: csv::Writer<W>,
    topology: Topology,
    fields: Vec<String>,
}

impl<W: Write> TraceWriter<W> {
    /// Starts a trace of a robot with `topology` on `writer` and writes the header row.
    pub fn new(writer: W, topology: Topology) -> Result<Self, TraceError> {
        let mut csv = csv::WriterBuilder::new().from_writer(writer);
        let header = header(topology);
        csv.write_record(&header)?;
        Ok(TraceWriter {
            csv,
            topology,
            fields: vec![String::new(); header.len()],
        })
    }

    /// The topology of the robot this trace is for.
    pub fn topology(&self) -> Topology {
        self.topology
    }

    /// Appends one row.
    pub fn write_row(&mut self, row: &TraceRow) -> Result<(), TraceError> {
        let dof = coordinate_names(self.topology).len();
        if row.q.len() != dof || row.qd.len() != dof {
            return Err(TraceError::RowShape {
                robot: robot_name(self.topology),
                expected: dof,
                got_q: row.q.len(),
                got_qd: row.qd.len(),
            });
        }
        let numbers = std::iter::once(row.t_s)
            .chain(row.q.iter().copied())
            .chain(row.qd.iter().copied())
            .chain(
                self.topology
                    .joints()
                    .iter()
                    .map(|&j| row.torque_nm[j.index()]),
            );
        let contacts = row.contact.iter().map(|&c| if c { 1.0 } else { 0.0 });
        for (field, value) in self.fields.iter_mut().zip(numbers.chain(contacts)) {
            field.clear();
            // Display of f64 is the shortest text that parses back to the same bits.
            let _ = write!(field, "{value}");
        }
        self.csv.write_record(&self.fields)?;
        Ok(())
    }

    /// Flushes the trace and returns the underlying writer.
    pub fn finish(self) -> Result<W, TraceError> {
        self.csv
            .into_inner()
            .map_err(|e| TraceError::Io(std::io::Error::other(e.error().to_string())))
    }
}

/// A trace read back in full.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// The robot's topology, from the knee columns.
    pub topology: Topology,
    /// The rows, in file order.
    pub rows: Vec<TraceRow>,
}

/// Column indices of a trace's fields, found by name in its header.
struct ColumnMap {
    topology: Topology,
    time: usize,
    q: Vec<usize>,
    qd: Vec<usize>,
    torque: Vec<(Joint, usize)>,
    contact: [usize; 2],
    names: Vec<String>,
}

impl ColumnMap {
    fn from_header(names: Vec<String>) -> Result<Self, TraceError> {
        for (i, name) in names.iter().enumerate() {
            if names[..i].contains(name) {
                return Err(TraceError::DuplicateColumn(name.clone()));
            }
        }
        let has_knees = names
            .iter()
            .any(|n| n.starts_with("knee_") || n.starts_with("tau_knee_"));
        let topology = if has_knees {
            Topology::HipsAndKnees
        } else {
            Topology::HipsOnly
        };
        let find = |column: &str| -> Result<usize, TraceError> {
            names
                .iter()
                .position(|n| n == column)
                .ok_or_else(|| TraceError::MissingColumn {
                    column: column.to_string(),
                    robot: robot_name(topology),
                    expected: header(topology).join(", "),
                })
        };
        let coordinates = coordinate_names(topology);
        let time = find(TIME_COLUMN)?;
        let q = coordinates
            .iter()
            .map(|c| find(c))
            .collect::<Result<_, _>>()?;
        let qd = coordinates
            .iter()
            .map(|c| find(&format!("{c}_dot")))
            .collect::<Result<_, _>>()?;
        let torque = topology
            .joints()
            .iter()
            .map(|&j| Ok((j, find(&format!("tau_{}", joint_name(j)))?)))
            .collect::<Result<_, TraceError>>()?;
        let contact = [find(CONTACT_COLUMNS[0])?, find(CONTACT_COLUMNS[1])?];
        Ok(ColumnMap {
            topology,
            time,
            q,
            qd,
            torque,
            contact,
            names,
        })
    }

    fn parse_row(&self, record: &csv::StringRecord) -> Result<TraceRow, TraceError> {
        let line = record.position().map_or(0, |p| p.line());
        let number = |index: usize| -> Result<f64, TraceError> {
            let text = record.get(index).unwrap_or("").trim();
            text.parse::<f64>().map_err(|_| TraceError::BadNumber {
                line,
                column: self.names[index].clone(),
                text: text.to_string(),
            })
        };
        let flag = |index: usize| -> Result<bool, TraceError> {
            match record.get(index).unwrap_or("").trim() {
                "0" | "0.0" | "false" => Ok(false),
                "1" | "1.0" | "true" => Ok(true),
                text => Err(TraceError::BadContact {
                    line,
                    column: self.names[index].clone(),
                    text: text.to_string(),
                }),
            }
        };
        let mut torque_nm = [0.0; 4];
        for &(joint, index) in &self.torque {
            torque_nm[joint.index()] = number(index)?;
        }
        Ok(TraceRow {
            t_s: number(self.time)?,
            q: self
                .q
                .iter()
                .map(|&i| number(i))
                .collect::<Result<_, _>>()?,
            qd: self
                .qd
                .iter()
                .map(|&i| number(i))
                .collect::<Result<_, _>>()?,
            torque_nm,
            contact: [flag(self.contact[0])?, flag(self.contact[1])?],
        })
    }
}

/// Reads a trace row by row.
pub struct TraceReader<R: Read> {
    csv: csv::Reader<R>,
    columns: ColumnMap,
    record: csv::StringRecord,
}

impl<R: Read> TraceReader<R> {
    /// Reads the header of the trace on `reader` and checks that every column is there.
    pub fn new(reader: R) -> Result<Self, TraceError> {
        let mut csv = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(false)
            .from_reader(reader);
        let mut header = csv::StringRecord::new();
        if !csv.read_record(&mut header)? {
            return Err(TraceError::Empty);
        }
        let names = header.iter().map(|n| n.trim().to_string()).collect();
        Ok(TraceReader {
            csv,
            columns: ColumnMap::from_header(names)?,
            record: csv::StringRecord::new(),
        })
    }

    /// The robot's topology, inferred from the knee columns.
    pub fn topology(&self) -> Topology {
        self.columns.topology
    }

    /// The next row, `None` at the end of the trace.
    pub fn next_row(&mut self) -> Result<Option<TraceRow>, TraceError> {
        if !self.csv.read_record(&mut self.record)? {
            return Ok(None);
        }
        self.columns.parse_row(&self.record).map(Some)
    }
}

impl Trace {
    /// Reads a whole trace from `reader`.
    pub fn read<R: Read>(reader: R) -> Result<Trace, TraceError> {
        let mut reader = TraceReader::new(reader)?;
        let mut rows = Vec::new();
        while let Some(row) = reader.next_row()? {
            rows.push(row);
        }
        Ok(Trace {
            topology: reader.topology(),
            rows,
        })
    }

    /// Reads a whole trace from a file.
    pub fn read_path(path: &Path) -> Result<Trace, TraceError> {
        Trace::read(std::io::BufReader::new(std::fs::File::open(path)?))
    }
}

/// Version of the [`TraceMeta`] format.
pub const META_FORMAT: u32 = 1;

/// What a trace's header cannot say, written next to it as `<trace>.meta.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TraceMeta {
    /// Version of this format, [`META_FORMAT`].
    pub format: u32,
    /// The robot: a built-in name (`three-link`, `five-link`) or the absolute path of a robot file.
    pub robot: String,
    /// `"ground"` or `"stand"`.
    pub mode: String,
    /// Ground slope, degrees, positive = downhill in +x; 0 in stand mode.
    pub slope_deg: f64,
    /// The scenario file the trace came from, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<String>,
}

/// What went wrong with a trace's metadata file.
#[derive(Debug, thiserror::Error)]
pub enum MetaError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The metadata file.
        path: PathBuf,
        /// The failure.
        source: std::io::Error,
    },
    /// The file is not a valid metadata file.
    #[error("{path}: {message}")]
    Parse {
        /// The metadata file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

impl TraceMeta {
    /// The metadata file of the trace at `trace`: the same path with `.meta.toml` appended.
    pub fn path_for(trace: &Path) -> PathBuf {
        let mut name = trace.as_os_str().to_os_string();
        name.push(".meta.toml");
        PathBuf::from(name)
    }

    /// Writes the metadata next to the trace at `trace`.
    pub fn write_next_to(&self, trace: &Path) -> Result<PathBuf, MetaError> {
        let path = Self::path_for(trace);
        let text = format!(
            "# footfall-sim trace metadata for {}\n{}",
            trace.display(),
            toml::to_string(self).map_err(|e| MetaError::Parse {
                path: path.clone(),
                message: e.to_string(),
            })?
        );
        std::fs::write(&path, text).map_err(|source| MetaError::Io {
            path: path.clone(),
            source,
        })?;
        Ok(path)
    }

    /// Reads the metadata of the trace at `trace`; `Ok(None)` if there is no metadata file.
    pub fn read_next_to(trace: &Path) -> Result<Option<TraceMeta>, MetaError> {
        let path = Self::path_for(trace);
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(MetaError::Io { path, source }),
        };
        let meta: TraceMeta = toml::from_str(&text).map_err(|e| MetaError::Parse {
            path: path.clone(),
            message: e.message().to_string(),
        })?;
        if meta.format != META_FORMAT {
            return Err(MetaError::Parse {
                path,
                message: format!(
                    "format {} is not supported (this build reads format {META_FORMAT})",
                    meta.format
                ),
            });
        }
        Ok(Some(meta))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(dof: usize, k: u32) -> TraceRow {
        let f = f64::from(k);
        TraceRow {
            t_s: f * 1e-3,
            q: (0..dof).map(|i| 0.1 * f + i as f64 / 3.0).collect(),
            qd: (0..dof).map(|i| -0.7 * f + i as f64 * 1e-9).collect(),
            torque_nm: [0.5 * f, -1.25, 1.0 / 7.0, f64::MIN_POSITIVE],
            contact: [k.is_multiple_of(2), k.is_multiple_of(3)],
        }
    }

    #[test]
    fn the_header_has_no_knees_for_the_three_link_robot() {
        assert_eq!(
            header(Topology::HipsOnly).join(","),
            "t,x,z,hip_l,hip_r,x_dot,z_dot,hip_l_dot,hip_r_dot,tau_hip_l,tau_hip_r,contact_l,contact_r"
        );
        assert_eq!(header(Topology::HipsAndKnees).len(), 1 + 6 + 6 + 4 + 2);
    }

    #[test]
    fn a_row_of_the_wrong_shape_is_refused() {
        let mut w = TraceWriter::new(Vec::new(), Topology::HipsOnly).unwrap();
        let err = w.write_row(&row(6, 1)).unwrap_err();
        assert!(
            matches!(err, TraceError::RowShape { expected: 4, .. }),
            "{err}"
        );
    }

    #[test]
    fn rows_read_back_bit_identical() {
        let mut w = TraceWriter::new(Vec::new(), Topology::HipsAndKnees).unwrap();
        let rows: Vec<_> = (0..5).map(|k| row(6, k)).collect();
        for r in &rows {
            w.write_row(r).unwrap();
        }
        let bytes = w.finish().unwrap();
        let trace = Trace::read(bytes.as_slice()).unwrap();
        assert_eq!(trace.topology, Topology::HipsAndKnees);
        assert_eq!(trace.rows, rows);
    }

    #[test]
    fn the_meta_path_appends_to_the_file_name() {
        assert_eq!(
            TraceMeta::path_for(Path::new("out/traj.csv")),
            PathBuf::from("out/traj.csv.meta.toml")
        );
    }
}
