//! A sensor log recorded from the simulator, and its replay through the controller.
//!
//! The same file is compiled three times: into the recorder (`host-sim/examples/
//! fixtures/record_sensor_log.rs`, which writes logs), into the QEMU target (which replays one on the
//! Cortex-M4F) and into the host test `tests/tests/qemu_replay.rs` (which replays it on the host
//! and compares the two, bit for bit). Sharing the file, not a crate, keeps the QEMU crate out
//! of the host workspace.
//!
//! ```text
//! offset  size  field (little-endian)
//! 0       4     magic "FFSL"
//! 4       2     format version (1)
//! 6       1     topology: 1 hips only, 2 hips and knees
//! 7       1     reserved, 0
//! 8       4     tick count n
//! 12      4     trial start: phase φ, rad (f32)
//! 16      8     trial start: θ_act per leg, rad (2 × f32)
//! 24      n×49  ticks: now µs (u32), stamp µs of every reading (u32), per joint in Joint::ALL
//!               order angle rad and velocity rad/s (8 × f32), hip x and z m (2 × f32),
//!               contacts (u8: bit 0 left, bit 1 right)
//! ```
//!
//! One stamp serves every reading because the simulator samples all its sensors at once; the
//! recorder refuses a tick where they differ.

use core::borrow::{Borrow, BorrowMut};

use footfall_firmware::controller::{Controller, Event, TickOutput, TrialStart};
use footfall_firmware::learner::{
    FootPlacement, Learner, LearnerConfig, MAP_FIELDS, Models, Policy, PolicyOnly, STATE_FIELDS,
    SparseModels,
};
use footfall_firmware::profile::{LoadError, Profile};
use footfall_firmware::rfwr::{ConfigError, Field, FieldStorage, RfwrWith};
use footfall_hal::types::{Command, HipPosition, Instant, JointState, Sample, Sensors, Topology};

/// The first four bytes of a log.
pub const MAGIC: [u8; 4] = *b"FFSL";
/// The format written and read here.
pub const VERSION: u16 = 1;
/// Bytes before the first tick.
pub const HEADER_LEN: usize = 24;
/// Bytes per tick.
pub const TICK_LEN: usize = 49;

/// Why a log was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogError {
    /// Shorter than its header, or than its tick count says.
    Truncated,
    /// Longer than its tick count says.
    TrailingBytes,
    /// Not "FFSL".
    BadMagic,
    /// Another format version.
    UnsupportedVersion(u16),
    /// An unknown topology code.
    BadTopology(u8),
    /// The readings of one tick carry different stamps (recorder side).
    MixedStamps,
    /// A time does not fit the format's 32-bit microseconds (recorder side).
    TimeOutOfRange,
}

/// A parsed log: the header, and the ticks as a view over the bytes.
#[derive(Debug, Clone, Copy)]
pub struct Log<'a> {
    /// The robot the log was recorded on.
    pub topology: Topology,
    /// How the recorded trial started.
    pub start: TrialStart,
    ticks: &'a [u8],
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn f32_at(b: &[u8], at: usize) -> f32 {
    f32::from_bits(u32_at(b, at))
}

impl<'a> Log<'a> {
    /// Checks the framing of `bytes`; never panics.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, LogError> {
        if bytes.len() < HEADER_LEN {
            return Err(LogError::Truncated);
        }
        if bytes[..4] != MAGIC {
            return Err(LogError::BadMagic);
        }
        let version = u16::from_le_bytes([bytes[4], bytes[5]]);
        if version != VERSION {
            return Err(LogError::UnsupportedVersion(version));
        }
        let topology = match bytes[6] {
            1 => Topology::HipsOnly,
            2 => Topology::HipsAndKnees,
            other => return Err(LogError::BadTopology(other)),
        };
        let n = u32_at(bytes, 8) as usize;
        let needed = n
            .checked_mul(TICK_LEN)
            .and_then(|b| b.checked_add(HEADER_LEN))
            .ok_or(LogError::Truncated)?;
        if bytes.len() < needed {
            return Err(LogError::Truncated);
        }
        if bytes.len() > needed {
            return Err(LogError::TrailingBytes);
        }
        Ok(Log {
            topology,
            start: TrialStart {
                phase_rad: f32_at(bytes, 12),
                theta_act_rad: [f32_at(bytes, 16), f32_at(bytes, 20)],
            },
            ticks: &bytes[HEADER_LEN..],
        })
    }

    /// Ticks in the log.
    pub fn len(&self) -> usize {
        self.ticks.len() / TICK_LEN
    }

    /// Whether the log has no ticks.
    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }

    /// Tick `i`'s sensor snapshot, if there is one.
    pub fn sensors(&self, i: usize) -> Option<Sensors> {
        let b = self.ticks.get(i * TICK_LEN..(i + 1) * TICK_LEN)?;
        let now = Instant::from_ticks(u64::from(u32_at(b, 0)));
        let stamp = Instant::from_ticks(u64::from(u32_at(b, 4)));
        let joint = |j: usize| Sample {
            value: JointState {
                angle_rad: f32_at(b, 8 + 8 * j),
                velocity_rad_s: f32_at(b, 12 + 8 * j),
            },
            stamp,
        };
        let contact = |bit: u8| Sample {
            value: b[48] & bit != 0,
            stamp,
        };
        Some(Sensors {
            now,
            topology: self.topology,
            joints: [joint(0), joint(1), joint(2), joint(3)],
            contacts: [contact(1), contact(2)],
            hip: Sample {
                value: HipPosition {
                    x_m: f32_at(b, 40),
                    z_m: f32_at(b, 44),
                },
                stamp,
            },
        })
    }
}

/// Writes the header of a log of `ticks` ticks into `out[..HEADER_LEN]`.
pub fn write_header(out: &mut [u8], topology: Topology, start: &TrialStart, ticks: u32) {
    out[..4].copy_from_slice(&MAGIC);
    out[4..6].copy_from_slice(&VERSION.to_le_bytes());
    out[6] = match topology {
        Topology::HipsOnly => 1,
        Topology::HipsAndKnees => 2,
    };
    out[7] = 0;
    out[8..12].copy_from_slice(&ticks.to_le_bytes());
    out[12..16].copy_from_slice(&start.phase_rad.to_le_bytes());
    out[16..20].copy_from_slice(&start.theta_act_rad[0].to_le_bytes());
    out[20..24].copy_from_slice(&start.theta_act_rad[1].to_le_bytes());
}

/// Writes one tick into `out[..TICK_LEN]`.
pub fn write_tick(out: &mut [u8], sensors: &Sensors) -> Result<(), LogError> {
    let stamp = sensors.hip.stamp;
    if sensors.joints.iter().any(|s| s.stamp != stamp)
        || sensors.contacts.iter().any(|s| s.stamp != stamp)
    {
        return Err(LogError::MixedStamps);
    }
    let us = |t: Instant| {
        u32::try_from(t.duration_since_epoch().as_ticks()).map_err(|_| LogError::TimeOutOfRange)
    };
    out[0..4].copy_from_slice(&us(sensors.now)?.to_le_bytes());
    out[4..8].copy_from_slice(&us(stamp)?.to_le_bytes());
    for (j, s) in sensors.joints.iter().enumerate() {
        out[8 + 8 * j..12 + 8 * j].copy_from_slice(&s.value.angle_rad.to_le_bytes());
        out[12 + 8 * j..16 + 8 * j].copy_from_slice(&s.value.velocity_rad_s.to_le_bytes());
    }
    out[40..44].copy_from_slice(&sensors.hip.value.x_m.to_le_bytes());
    out[44..48].copy_from_slice(&sensors.hip.value.z_m.to_le_bytes());
    out[48] = u8::from(sensors.contacts[0].value) | (u8::from(sensors.contacts[1].value) << 1);
    Ok(())
}

/// What a replayed tick commanded, as bits: `None` for torque-off, else the four torques'
/// `f32::to_bits` in `Joint::ALL` order.
pub fn command_bits(out: &TickOutput) -> Option<[u32; 4]> {
    match out.command {
        Command::Torques(t) => Some(t.0.map(f32::to_bits)),
        Command::TorqueOff => None,
    }
}

/// Replays `log` through `controller`: starts the recorded trial, then one tick per record.
/// `each` sees every tick's index and output.
pub fn replay<P: FootPlacement>(
    log: &Log<'_>,
    controller: &mut Controller<P>,
    mut each: impl FnMut(usize, &TickOutput),
) {
    // A fresh controller has no fault latched, so the start cannot be refused.
    let _ = controller.start_trial(log.start);
    for i in 0..log.len() {
        if let Some(sensors) = log.sensors(i) {
            let out = controller.tick(sensors.now, &sensors);
            each(i, &out);
        }
    }
}

/// The seed of the replay's learner: any fixed value; host and target use the same.
pub const LEARNER_SEED: u64 = 7;

/// The configuration the replay runs: the `learning` profile, what `footfall-sim learn` and the
/// board run ([`footfall_firmware::profile`]).
pub fn profile() -> Profile {
    Profile::learning()
}

/// The learner the replay runs: the profile's, seeded with [`LEARNER_SEED`].
pub fn learner_config() -> LearnerConfig {
    LearnerConfig {
        seed: LEARNER_SEED,
        ..profile().learner
    }
}

/// Why a replay could not be set up.
#[derive(Debug, Clone, Copy)]
pub enum SetupError {
    /// The learner's grids are invalid.
    Grid(ConfigError),
    /// The policy blob was refused.
    Load(LoadError),
}

/// Loads the policy of `blob` (learned with [`profile`]) into `policy`
/// ([`Profile::load_policy`]).
pub fn load_policy(blob: &[u8], policy: &mut Policy) -> Result<(), SetupError> {
    profile()
        .load_policy(blob, policy)
        .map_err(SetupError::Load)?;
    Ok(())
}

/// The 5-link controller running `policy` as is (what a small board runs).
pub fn policy_controller<P: Borrow<Policy>>(policy: P) -> Controller<PolicyOnly<P>> {
    let placement = PolicyOnly::new(policy, learner_config().action_range_rad());
    Controller::new(profile().controller, placement)
}

/// The 5-link controller learning from fresh `models` (reset here), the map's fields kept in
/// `F` (the dense map, or [`SparseReplayModels`]' pool).
pub fn learner_controller<S: BorrowMut<Models<F>>, F: FieldStorage<4, 2>>(
    models: S,
) -> Result<Controller<Learner<S, F>>, SetupError> {
    let learner = Learner::new(learner_config(), models).map_err(SetupError::Grid)?;
    Ok(Controller::new(profile().controller, learner))
}

/// The sparse map's pool for the Cortex-M7 replay: the fields at which every default seed learns
/// as the dense map does, bit for bit (docs/measurements.md, "A sparse map").
pub const MAP_POOL: usize = 3_524;
/// The models of the Cortex-M7 replay: the map in a pool of [`MAP_POOL`] fields.
pub type SparseReplayModels = SparseModels<MAP_POOL>;
/// Trials the Cortex-M7 replay runs through one learner, the fixture log replayed in each.
pub const LEARNER_TRIALS: usize = 3;

// FNV-1a, 64 bits, over 32-bit words.
fn fnv(hash: u64, word: u32) -> u64 {
    (hash ^ u64::from(word)).wrapping_mul(0x0000_0100_0000_01b3)
}

fn digest<const N: usize, const NA: usize, const M: usize, S: FieldStorage<NA, M>>(
    rfwr: &RfwrWith<N, NA, M, S>,
    grid_fields: usize,
) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325;
    for k in 0..grid_fields {
        if let Some(Field { w, p, .. }) = rfwr.trained_field(k) {
            hash = fnv(hash, k as u32);
            for v in w.iter().chain(p.iter()) {
                hash = fnv(hash, v.to_bits());
            }
        }
    }
    hash
}

/// The learned state of `models` as text, one line a model: `state map <fields trained>
/// <updates skipped for want of room> <digest>`, then `state value` and `state policy` with
/// their fields trained and digests. The digest is FNV-1a over every trained field's index, its
/// weights and its RLS matrix as bits, so two builds that learned the same print the same lines.
pub fn write_state<F: FieldStorage<4, 2>>(
    out: &mut impl core::fmt::Write,
    models: &Models<F>,
) -> core::fmt::Result {
    let usage = models.map.usage();
    writeln!(
        out,
        "state map {} {} {:016x}",
        models.map.trained_count(),
        usage.unstored_updates,
        digest(&models.map, MAP_FIELDS)
    )?;
    writeln!(
        out,
        "state value {} {:016x}",
        models.value.trained_count(),
        digest(&models.value, STATE_FIELDS)
    )?;
    writeln!(
        out,
        "state policy {} {:016x}",
        models.policy.trained_count(),
        digest(&models.policy, STATE_FIELDS)
    )
}

/// What kind of tick an output is: `b'S'` a Poincaré section, `b'T'` a touchdown without one,
/// `b'E'` the trial's end, `b'-'` an ordinary tick.
pub fn tick_kind(out: &TickOutput) -> u8 {
    let has = |f: fn(&Event) -> bool| out.events.iter().any(f);
    if has(|e| matches!(e, Event::Section { .. })) {
        b'S'
    } else if has(|e| matches!(e, Event::TrialEnded { .. })) {
        b'E'
    } else if has(|e| matches!(e, Event::Touchdown { .. })) {
        b'T'
    } else {
        b'-'
    }
}

/// One output line: `index kind torques`, the torques as four 8-digit hex `f32` bit patterns
/// (`Joint::ALL` order) or `off`. The target prints these; the host builds the same.
pub fn format_line(i: usize, out: &TickOutput, line: &mut [u8; LINE_MAX]) -> usize {
    fn hex(v: u32, out: &mut [u8]) {
        for (k, o) in out.iter_mut().enumerate().take(8) {
            let nibble = ((v >> (28 - 4 * k)) & 0xf) as u8;
            *o = if nibble < 10 {
                b'0' + nibble
            } else {
                b'a' + nibble - 10
            };
        }
    }
    let mut at = 0;
    let mut digits = [0u8; 10];
    let mut n = i;
    let mut len = 0;
    loop {
        digits[len] = b'0' + (n % 10) as u8;
        len += 1;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    for k in (0..len).rev() {
        line[at] = digits[k];
        at += 1;
    }
    line[at] = b' ';
    line[at + 1] = tick_kind(out);
    line[at + 2] = b' ';
    at += 3;
    match command_bits(out) {
        Some(bits) => {
            for (j, b) in bits.iter().enumerate() {
                if j > 0 {
                    line[at] = b' ';
                    at += 1;
                }
                hex(*b, &mut line[at..at + 8]);
                at += 8;
            }
        }
        None => {
            line[at..at + 3].copy_from_slice(b"off");
            at += 3;
        }
    }
    line[at] = b'\n';
    at + 1
}

/// The longest line [`format_line`] writes, bytes.
pub const LINE_MAX: usize = 64;
