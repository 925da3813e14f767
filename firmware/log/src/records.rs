//! What a log holds: one record type per channel, each with its JSON Schema.
//!
//! Every message is JSON (serde_json writes an `f32` in its shortest round-trip form, so a
//! value reads back bit for bit). Angles are rad, velocities rad/s, positions m, torques N·m,
//! times µs on the controller's clock (the simulator's time for a simulated run).

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

/// The log format's version, in every channel's metadata under [`FORMAT_KEY`]. A reader
/// refuses a log of another version with an error that says which it is.
pub const FORMAT_VERSION: u32 = 1;

/// The channel metadata key holding [`FORMAT_VERSION`].
pub const FORMAT_KEY: &str = "footfall_log_format";

/// One joint's reading as the tick used it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reading {
    /// Angle, rad.
    pub angle_rad: f32,
    /// Velocity, rad/s.
    pub velocity_rad_s: f32,
    /// When it was taken (the simulator) or arrived (a bus), µs.
    pub stamp_us: u64,
}

/// The simulator's true state at a tick's time: what the estimate is measured against. Only a
/// simulated run has it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Each joint, `[angle rad, velocity rad/s]`, in `Joint::ALL` order (hip_l, knee_l, hip_r,
    /// knee_r); absent joints 0.
    pub joints: [[f32; 2]; 4],
    /// The hip: forward position x and height z, m.
    pub hip_m: [f32; 2],
    /// The hip's velocity: ẋ, ż, m/s.
    pub hip_velocity_m_s: [f32; 2],
}

/// One tick (`/tick`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TickRecord {
    /// The tick's time, µs.
    pub t_us: u64,
    /// The cycle, from 0.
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
    pub gate: Cow<'static, str>,
    /// The simulator's true state (simulated runs only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<Truth>,
}

/// One Poincaré section (`/section`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SectionRecord {
    /// µs.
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
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BusRecord {
    /// µs.
    pub t_us: u64,
    /// Frames received.
    pub frames_received: u32,
    /// Frames handed to the driver.
    pub frames_sent: u32,
    /// Frames that did not decode.
    pub malformed: u32,
    /// Frames lost on receive.
    pub receive_lost: u32,
    /// Frames dropped late from the transmit queue.
    pub transmit_late: u32,
    /// The last tick's lateness on its deadline, µs (0 in lockstep and in the simulator).
    pub late_us: u64,
    /// Records the recorder dropped so far.
    pub log_dropped: u64,
}

/// An event (`/event`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// µs.
    pub t_us: u64,
    /// "trial_start", "trial_end", "fault", "touchdown", "clear" (an operator's clear: what
    /// it cleared), "log_end".
    pub kind: Cow<'static, str>,
    /// What it says, in words.
    pub detail: String,
}

/// What the log is of (`/run`, the first message of every file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// µs of the first record.
    pub t_us: u64,
    /// The program that wrote it and its version ("footfall-controller 0.1.0").
    pub writer: String,
    /// The robot: "five-link", "three-link", a robot file's path, or a bus description's.
    pub robot: String,
    /// Ground slope, degrees, positive = downhill (0 when unknown).
    pub slope_deg: f64,
    /// Control period, µs.
    pub period_us: u64,
}

/// One CAN frame as a monitor saw it (`/can`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// µs on the monitor's clock.
    pub t_us: u64,
    /// The interface it was on.
    pub interface: String,
    /// Its standard identifier.
    pub id: u16,
    /// Its data, 0–8 bytes.
    pub data: Vec<u8>,
    /// It decoded through the DBCs (`None`: an identifier no DBC has).
    pub decoded: Option<String>,
}

/// A record for the writer.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// `/tick`.
    Tick(Box<TickRecord>),
    /// `/section`.
    Section(SectionRecord),
    /// `/bus`.
    Bus(BusRecord),
    /// `/event`.
    Event(EventRecord),
    /// `/run`.
    Run(RunRecord),
    /// `/can`.
    Frame(FrameRecord),
}

impl Record {
    /// The record's time, µs.
    pub fn t_us(&self) -> u64 {
        match self {
            Record::Tick(r) => r.t_us,
            Record::Section(r) => r.t_us,
            Record::Bus(r) => r.t_us,
            Record::Event(r) => r.t_us,
            Record::Run(r) => r.t_us,
            Record::Frame(r) => r.t_us,
        }
    }

    /// Its channel, an index into [`CHANNELS`].
    pub fn channel(&self) -> usize {
        match self {
            Record::Tick(_) => 0,
            Record::Section(_) => 1,
            Record::Bus(_) => 2,
            Record::Event(_) => 3,
            Record::Run(_) => 4,
            Record::Frame(_) => 5,
        }
    }

    /// The message's JSON.
    pub fn to_json(&self) -> serde_json::Result<Vec<u8>> {
        match self {
            Record::Tick(r) => serde_json::to_vec(r),
            Record::Section(r) => serde_json::to_vec(r),
            Record::Bus(r) => serde_json::to_vec(r),
            Record::Event(r) => serde_json::to_vec(r),
            Record::Run(r) => serde_json::to_vec(r),
            Record::Frame(r) => serde_json::to_vec(r),
        }
    }
}

/// A channel: its topic, schema name and JSON Schema.
#[derive(Debug, Clone, Copy)]
pub struct Channel {
    /// The topic ("/tick").
    pub topic: &'static str,
    /// The schema's name ("footfall.Tick").
    pub schema_name: &'static str,
    /// The JSON Schema.
    pub schema: &'static str,
}

/// The channels, in [`Record::channel`] order.
pub const CHANNELS: [Channel; 6] = [
    Channel {
        topic: "/tick",
        schema_name: "footfall.Tick",
        schema: TICK_SCHEMA,
    },
    Channel {
        topic: "/section",
        schema_name: "footfall.Section",
        schema: r#"{"type":"object","properties":{"t_us":{"type":"integer"},"trial":{"type":"integer"},"x":{"type":"array","items":{"type":"number"}},"theta_act_rad":{"type":"number"},"value":{"type":"number"},"td_error":{"type":["number","null"]}}}"#,
    },
    Channel {
        topic: "/bus",
        schema_name: "footfall.Bus",
        schema: r#"{"type":"object","properties":{"t_us":{"type":"integer"},"frames_received":{"type":"integer"},"frames_sent":{"type":"integer"},"malformed":{"type":"integer"},"receive_lost":{"type":"integer"},"transmit_late":{"type":"integer"},"late_us":{"type":"integer"},"log_dropped":{"type":"integer"}}}"#,
    },
    Channel {
        topic: "/event",
        schema_name: "footfall.Event",
        schema: r#"{"type":"object","properties":{"t_us":{"type":"integer"},"kind":{"type":"string"},"detail":{"type":"string"}}}"#,
    },
    Channel {
        topic: "/run",
        schema_name: "footfall.Run",
        schema: r#"{"type":"object","properties":{"t_us":{"type":"integer"},"writer":{"type":"string"},"robot":{"type":"string"},"slope_deg":{"type":"number"},"period_us":{"type":"integer"}}}"#,
    },
    Channel {
        topic: "/can",
        schema_name: "footfall.CanFrame",
        schema: r#"{"type":"object","properties":{"t_us":{"type":"integer"},"interface":{"type":"string"},"id":{"type":"integer"},"data":{"type":"array","items":{"type":"integer"}},"decoded":{"type":["string","null"]}}}"#,
    },
];

const TICK_SCHEMA: &str = concat!(
    r#"{"type":"object","properties":{"t_us":{"type":"integer"},"cycle":{"type":"integer"},"readings":{"type":"array","items":"#,
    r#"{"type":["object","null"],"properties":{"angle_rad":{"type":"number"},"velocity_rad_s":{"type":"number"},"stamp_us":{"type":"integer"}}}"#,
    r#"},"contacts":{"type":"array","items":{"type":["boolean","null"]}},"hip_m":{"type":["array","null"],"items":{"type":"number"}},"estimate":{"type":"array","items":{"type":"array","items":{"type":"number"}}},"phase_rad":{"type":"number"},"omega_hat_rad_s":{"type":"number"},"target_rad":{"type":"array","items":{"type":"number"}},"theta_act_rad":{"type":"array","items":{"type":"number"}},"torque_nm":{"type":["array","null"],"items":{"type":"number"}},"gate":{"type":"string"},"truth":{"type":["object","null"],"properties":{"joints":{"type":"array","items":{"type":"array","items":{"type":"number"}}},"hip_m":{"type":"array","items":{"type":"number"}},"hip_velocity_m_s":{"type":"array","items":{"type":"number"}}}}}}"#
);

#[cfg(test)]
mod tests {
    use super::*;

    const READING: &str = r#"{"type":["object","null"],"properties":{"angle_rad":{"type":"number"},"velocity_rad_s":{"type":"number"},"stamp_us":{"type":"integer"}}}"#;

    #[test]
    fn every_schema_is_json_and_the_tick_schema_names_every_field() {
        for c in CHANNELS {
            let v: serde_json::Value = serde_json::from_str(c.schema).unwrap();
            assert_eq!(v["type"], "object", "{}", c.topic);
        }
        let tick: serde_json::Value = serde_json::from_str(CHANNELS[0].schema).unwrap();
        assert_eq!(tick["properties"]["readings"]["items"], {
            let r: serde_json::Value = serde_json::from_str(READING).unwrap();
            r
        });
        let record = TickRecord {
            t_us: 1,
            cycle: 0,
            readings: [None; 4],
            contacts: [None; 2],
            hip_m: None,
            estimate: [[0.0; 2]; 4],
            phase_rad: 0.0,
            omega_hat_rad_s: 0.0,
            target_rad: [0.0; 4],
            theta_act_rad: [0.0; 2],
            torque_nm: None,
            gate: "ok".into(),
            truth: Some(Truth {
                joints: [[0.0; 2]; 4],
                hip_m: [0.0; 2],
                hip_velocity_m_s: [0.0; 2],
            }),
        };
        let json = serde_json::to_value(&record).unwrap();
        let props = tick["properties"].as_object().unwrap();
        for key in json.as_object().unwrap().keys() {
            assert!(props.contains_key(key), "the schema lacks `{key}`");
        }
        assert_eq!(json.as_object().unwrap().len(), props.len());
    }
}
