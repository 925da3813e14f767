//! The simulated robot behind the `footfall-hal` traits: motors, encoders, foot switches, boom.
//!
//! [`SimRobot`] runs in lockstep with the controller: a loop reads the sensors, ticks the
//! controller, applies its command, and calls [`SimRobot::step`], which advances the world by one
//! control period with the commanded torques held. Reads never block and never fail (except for a
//! joint the robot does not have, as the HAL requires); they return
//! the sensor snapshot taken at the current simulated time, so reading twice in one tick gives the
//! same values (the sensors sample once per period, like a real robot's at 1 kHz).
//!
//! The hardware boundary converts the physics' f64 to the controller's f32, and models:
//! - motors: torque saturation at the model's limits (the clamped torques are visible in
//!   [`SimRobot::last_applied_torques`]), and torque-off, which leaves the joints free;
//! - encoders: optional seeded Gaussian noise on angle and velocity, quantization of the angle
//!   to the encoder's counts per revolution, the drive's velocity estimate from those counts
//!   ([`VelocityEstimate`]), and readings held back a number of periods;
//! - foot switches: closed while the ground pushes on the foot harder than a threshold;
//! - the boom: hip x (world) and hip height above the ground below it.
//!
//! Time stamps are simulated time in microseconds.

use crate::model::RobotModel;
use crate::world::{State, World, WorldConfig, WorldError};
use footfall_hal::robot::{Boom, ErrorKind, ErrorType, FootContacts, JointEncoders, JointMotors};
use footfall_hal::types::{
    HipPosition, Instant, Joint, JointState, JointTorques, Leg, Sample, Topology,
};
use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// The sensors' imperfections.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    /// Encoder resolution: the angle is rounded to the nearest count. `None`: exact angles.
    pub encoder_counts_per_rev: Option<u32>,
    /// How the drive obtains each joint's velocity.
    #[serde(default)]
    pub velocity_estimate: VelocityEstimate,
    /// Standard deviation of the Gaussian noise on each joint angle, rad.
    pub angle_noise_std_rad: f64,
    /// Standard deviation of the Gaussian noise on each joint velocity, rad/s.
    pub velocity_noise_std_rad_s: f64,
    /// A foot switch closes while the ground's normal force on the foot exceeds this, N.
    pub contact_force_threshold_n: f64,
    /// Seed of the noise generator.
    pub seed: u64,
    /// Whole control periods the readings lag the robot (a slow sensor pipeline), on top of
    /// whatever the bus adds: 0 reads the state of now. Stamped when they come out, as a
    /// reading is stamped at its arrival: the controller cannot see this delay.
    #[serde(default)]
    pub delay_periods: u32,
}

/// How a drive turns its encoder into a velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum VelocityEstimate {
    /// The joint's true velocity (plus the configured noise): a perfect tachometer.
    #[default]
    True,
    /// A tracking loop on the encoder's counts, run `samples_per_period` times per control
    /// period: ODrive's encoder estimator, `pos += h·vel; e = θ_counts − pos; pos += h·kp·e;
    /// vel += h·ki·e` with kp = 2·ω and ki = ω² (critically damped at `bandwidth_rad_s`) and
    /// h = T / `samples_per_period`. Between the simulator's states at the period's ends the
    /// encoder reads the cubic (Hermite) through their angles and velocities. The velocity
    /// lags a changing speed by about 2/ω and smooths the counts' steps; any velocity noise is
    /// added to the estimate, any angle noise only to the angle reported.
    Pll {
        /// ω, rad/s; ω·h must stay below 1 for the loop to be stable.
        bandwidth_rad_s: f64,
        /// Encoder samples per control period (8: 8 kHz at the 1 kHz control rate).
        samples_per_period: u32,
    },
}

/// The drive model of Footfall's own drives (docs/choices.md, "Sensing"): a 14-bit absolute
/// encoder on the joint (16 384 counts per revolution, 0.38 mrad) and a velocity from
/// [`VelocityEstimate::Pll`] as ODrive's defaults run it: 1000 rad/s, at 8 kHz.
pub const FOOTFALL_DRIVE_COUNTS_PER_REV: u32 = 16_384;
/// See [`FOOTFALL_DRIVE_COUNTS_PER_REV`].
pub const FOOTFALL_DRIVE_PLL_BANDWIDTH_RAD_S: f64 = 1000.0;
/// See [`FOOTFALL_DRIVE_COUNTS_PER_REV`].
pub const FOOTFALL_DRIVE_SAMPLES_PER_PERIOD: u32 = 8;

impl SensorConfig {
    /// The readings of Footfall's drives: [`FOOTFALL_DRIVE_COUNTS_PER_REV`] and the velocity
    /// from [`FOOTFALL_DRIVE_PLL_BANDWIDTH_RAD_S`]; no noise beyond the counts' own.
    pub fn footfall_drive() -> Self {
        SensorConfig {
            encoder_counts_per_rev: Some(FOOTFALL_DRIVE_COUNTS_PER_REV),
            velocity_estimate: VelocityEstimate::Pll {
                bandwidth_rad_s: FOOTFALL_DRIVE_PLL_BANDWIDTH_RAD_S,
                samples_per_period: FOOTFALL_DRIVE_SAMPLES_PER_PERIOD,
            },
            ..SensorConfig::default()
        }
    }
}

impl Default for SensorConfig {
    /// Ideal encoders and a 2 N foot switch.
    fn default() -> Self {
        SensorConfig {
            encoder_counts_per_rev: None,
            velocity_estimate: VelocityEstimate::True,
            delay_periods: 0,
            angle_noise_std_rad: 0.0,
            velocity_noise_std_rad_s: 0.0,
            // ~6 % of the robot's 35 N weight: ignores grazing scuffs, closes within ~0.2 ms of a
            // 0.1 m/s landing (the force rises at k v (1 + d v) ≈ 10 N/ms).
            contact_force_threshold_n: 2.0,
            seed: 0,
        }
    }
}

impl SensorConfig {
    /// Checks every field; the error names the field and the allowed values.
    pub fn validate(&self) -> Result<(), WorldError> {
        let invalid = |field, value, allowed| WorldError::Config {
            field,
            value,
            allowed,
        };
        if self.encoder_counts_per_rev == Some(0) {
            return Err(invalid(
                "sensors.encoder_counts_per_rev",
                0.0,
                "a positive integer, or absent",
            ));
        }
        if let VelocityEstimate::Pll {
            bandwidth_rad_s,
            samples_per_period,
        } = self.velocity_estimate
        {
            if !(bandwidth_rad_s.is_finite() && bandwidth_rad_s > 0.0) {
                return Err(invalid(
                    "sensors.velocity_estimate.pll.bandwidth_rad_s",
                    bandwidth_rad_s,
                    "a finite number > 0 (Footfall's drive: 1000)",
                ));
            }
            if !(1..=64).contains(&samples_per_period) {
                return Err(invalid(
                    "sensors.velocity_estimate.pll.samples_per_period",
                    f64::from(samples_per_period),
                    "an integer in 1..=64 (Footfall's drive: 8)",
                ));
            }
        }
        if self.delay_periods > MAX_DELAY_PERIODS {
            return Err(invalid(
                "sensors.delay_periods",
                f64::from(self.delay_periods),
                "an integer in 0..=100",
            ));
        }
        for (field, value) in [
            ("sensors.angle_noise_std_rad", self.angle_noise_std_rad),
            (
                "sensors.velocity_noise_std_rad_s",
                self.velocity_noise_std_rad_s,
            ),
            (
                "sensors.contact_force_threshold_n",
                self.contact_force_threshold_n,
            ),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(invalid(field, value, "a finite number >= 0"));
            }
        }
        Ok(())
    }

    /// Checks what depends on the control period `period_s`, s: a tracking loop must be stable
    /// at it.
    fn validate_at(&self, period_s: f64) -> Result<(), WorldError> {
        if let VelocityEstimate::Pll {
            bandwidth_rad_s,
            samples_per_period,
        } = self.velocity_estimate
            && bandwidth_rad_s * period_s / f64::from(samples_per_period) >= 1.0
        {
            return Err(WorldError::Config {
                field: "sensors.velocity_estimate.pll.bandwidth_rad_s",
                value: bandwidth_rad_s,
                allowed: "below samples_per_period / control period (8000 rad/s at 8 samples \
                          per 1 ms): faster is unstable",
            });
        }
        Ok(())
    }
}

/// The most periods [`SensorConfig::delay_periods`] may hold readings back.
pub const MAX_DELAY_PERIODS: u32 = 100;

/// Everything that defines a simulated robot run: the one constructor's argument.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// The robot.
    pub model: RobotModel,
    /// The world it is in.
    pub world: WorldConfig,
    /// Its sensors.
    pub sensors: SensorConfig,
    /// The state at time zero.
    pub initial: State,
}

/// Errors of the simulated robot's HAL calls.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A torque command held a NaN or infinity; a real drive faults on such a command, so the
    /// simulated one switches to torque-off.
    #[error("torque command for {joint:?} is not finite; motors switched off")]
    NonFiniteTorque {
        /// The joint.
        joint: Joint,
    },
    /// A read asked for a joint the robot does not have (a knee of the 3-link robot).
    #[error("the robot has no joint {joint:?}")]
    NoSuchJoint {
        /// The joint.
        joint: Joint,
    },
}

impl footfall_hal::robot::Error for SimError {
    fn kind(&self) -> ErrorKind {
        match self {
            SimError::NonFiniteTorque { .. } => ErrorKind::OutOfRange,
            SimError::NoSuchJoint { .. } => ErrorKind::Unsupported,
        }
    }
}

/// The snapshot the sensors took at the current time.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Readings {
    joints: [JointState; 4],
    contacts: [bool; 2],
    hip: HipPosition,
    /// When they were taken: the simulated time.
    stamp: Instant,
}

/// A drive's tracking loop per joint: position and velocity estimates, rad and rad/s.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Tracker {
    angle_rad: f64,
    velocity_rad_s: f64,
}

impl Tracker {
    /// One step `h_s` of [`VelocityEstimate::Pll`] at `bandwidth_rad_s` with the encoder
    /// reading `measured_rad`; returns the velocity estimate, rad/s.
    fn update(&mut self, measured_rad: f64, h_s: f64, bandwidth_rad_s: f64) -> f64 {
        let kp = 2.0 * bandwidth_rad_s;
        let ki = bandwidth_rad_s * bandwidth_rad_s;
        self.angle_rad += h_s * self.velocity_rad_s;
        let error = measured_rad - self.angle_rad;
        self.angle_rad += h_s * kp * error;
        self.velocity_rad_s += h_s * ki * error;
        self.velocity_rad_s
    }
}

/// The cubic through (0, `a0`) and (`period`, `a1`) with slopes `v0` and `v1` there, at
/// `s`·`period` (0 ≤ s ≤ 1): a joint's angle within a control period.
// The cubic through (0, `a0`) and (`period`, `a1`) with slopes `v0` and `v1` there, at
// `s`·`period`, in one call.
#[cfg(test)]
fn hermite(a0: f64, v0: f64, a1: f64, v1: f64, period: f64, s: f64) -> f64 {
    HermiteBasis::at(period, s).of(a0, v0, a1, v1)
}

/// The cubic Hermite basis at one `s` within a period: the weights of the angles `a0`, `a1`
/// and the slopes `v0`, `v1` at the period's ends in the cubic through them, the slopes'
/// already times the period. The same at every
/// period, so a period's samples compute them once for every joint.
#[derive(Debug, Clone, Copy, Default)]
struct HermiteBasis([f64; 4]);

impl HermiteBasis {
    fn at(period: f64, s: f64) -> Self {
        let (s2, s3) = (s * s, s * s * s);
        HermiteBasis([
            2.0 * s3 - 3.0 * s2 + 1.0,
            (s3 - 2.0 * s2 + s) * period,
            -2.0 * s3 + 3.0 * s2,
            (s3 - s2) * period,
        ])
    }

    fn of(&self, a0: f64, v0: f64, a1: f64, v1: f64) -> f64 {
        let [h00, h10, h01, h11] = self.0;
        h00 * a0 + h10 * v0 + h01 * a1 + h11 * v1
    }
}

// The encoder's reading of `angle`: the nearest count, or `angle` without an encoder model.
fn counts(angle_rad: f64, counts_per_rev: Option<u32>) -> f64 {
    match counts_per_rev {
        Some(counts) => {
            let count_rad = core::f64::consts::TAU / f64::from(counts);
            round_half_away(angle_rad / count_rad) * count_rad
        }
        None => angle_rad,
    }
}

// `x.round()` (half away from zero), without the library call `f64::round` is on x86-64's
// baseline instructions: below 2⁵² the integer part is exact through an i64, and so is the
// fraction `x − t`; larger, NaN and infinite values are whole already and go to `round`.
#[inline]
fn round_half_away(x: f64) -> f64 {
    const WHOLE: f64 = 4_503_599_627_370_496.0; // 2⁵²
    if x.abs() < WHOLE {
        let t = x as i64 as f64;
        let f = x - t;
        // Without branches: the fraction's side of a half is a coin toss for a moving joint.
        let r = t + f64::from(u8::from(f >= 0.5)) - f64::from(u8::from(f <= -0.5));
        // `round` keeps the sign, also of a zero (−0.4 → −0.0).
        r.copysign(x)
    } else {
        x.round()
    }
}

/// The simulated robot.
#[derive(Debug, Clone)]
pub struct SimRobot {
    world: World,
    sensors: SensorConfig,
    rng: Xoshiro256PlusPlus,
    /// [`VelocityEstimate::Pll`]'s state, per joint in [`Joint::ALL`] order.
    trackers: [Tracker; 4],
    /// The PLL's sample points within a period as Hermite weights, and the (samples, period
    /// bits) they are for.
    pll_basis: (Vec<HermiteBasis>, (u32, u64)),
    /// The true state at the last sample: where the encoder's motion within the next period
    /// starts.
    last_true: State,
    /// The samples of the last `delay_periods + 1` periods, oldest first.
    history: VecDeque<Readings>,
    /// The command as given, `None` for torque-off.
    commanded: Option<[f64; 4]>,
    applied: [f64; 4],
    limited: [bool; 4],
    readings: Readings,
}

impl SimRobot {
    /// A robot at time zero in state `config.initial`, motors torque-off.
    pub fn new(config: SimConfig) -> Result<Self, WorldError> {
        config.sensors.validate()?;
        config.sensors.validate_at(config.world.control_period_s)?;
        let world = World::new(config.model, config.world, config.initial)?;
        let mut robot = SimRobot {
            world,
            sensors: config.sensors,
            rng: Xoshiro256PlusPlus::seed_from_u64(config.sensors.seed),
            trackers: [Tracker::default(); 4],
            pll_basis: (Vec::new(), (0, 0)),
            last_true: State::default(),
            history: VecDeque::new(),
            commanded: None,
            applied: [0.0; 4],
            limited: [false; 4],
            readings: Readings {
                joints: [JointState::default(); 4],
                contacts: [false; 2],
                hip: HipPosition::default(),
                stamp: Instant::from_ticks(0),
            },
        };
        robot.restart_sensors();
        Ok(robot)
    }

    /// This robot read with `sensors` instead (the noise generator reseeded from
    /// `sensors.seed`, the drives' estimators started on the current state), or why `sensors`
    /// will not do.
    pub fn with_sensors(mut self, sensors: SensorConfig) -> Result<Self, WorldError> {
        sensors.validate()?;
        sensors.validate_at(self.world.config().control_period_s)?;
        self.sensors = sensors;
        self.rng = Xoshiro256PlusPlus::seed_from_u64(sensors.seed);
        self.restart_sensors();
        Ok(self)
    }

    /// How the sensors read.
    pub fn sensors(&self) -> &SensorConfig {
        &self.sensors
    }

    /// Advances one control period with the last command held, then samples the sensors.
    pub fn step(&mut self) -> Result<(), WorldError> {
        let limits = self.limits();
        let commanded = self.commanded.unwrap_or([0.0; 4]);
        for j in 0..4 {
            let limit = limits[j];
            self.applied[j] = commanded[j].clamp(-limit, limit);
            self.limited[j] = commanded[j].abs() > limit;
        }
        self.world.step_tick(&self.applied)?;
        self.sample(true);
        Ok(())
    }

    /// [`SimRobot::step`] with the joints of `servo` (`Some(torque)` of their true angle and
    /// velocity, evaluated every substep: a drive's own servo at its rate) in place of the last
    /// command; the others hold it. Each joint saturates at its limit as in `step`.
    pub fn step_with_servo(
        &mut self,
        mut servo: impl FnMut(Joint, JointState) -> Option<f64>,
    ) -> Result<(), WorldError> {
        let limits = self.limits();
        let commanded = self.commanded.unwrap_or([0.0; 4]);
        let topology = self.world.model().topology();
        let mut last = [0.0; 4];
        let mut limited = [false; 4];
        self.world.step_tick_with(|angles, rates| {
            for j in Joint::ALL {
                let i = j.index();
                let state = JointState {
                    angle_rad: angles[i] as f32,
                    velocity_rad_s: rates[i] as f32,
                };
                let t = match topology.has(j).then(|| servo(j, state)).flatten() {
                    Some(t) => t,
                    None => commanded[i],
                };
                last[i] = t.clamp(-limits[i], limits[i]);
                limited[i] |= t.abs() > limits[i];
            }
            last
        })?;
        self.applied = last;
        self.limited = limited;
        self.sample(true);
        Ok(())
    }

    /// Per joint, the largest torque the motor gives; zero for joints the robot lacks.
    fn limits(&self) -> [f64; 4] {
        let model = self.world.model();
        let topology = model.topology();
        Joint::ALL.map(|j| {
            if topology.has(j) {
                model.torque_limit_nm(j)
            } else {
                0.0
            }
        })
    }

    /// The torques applied over the last step, N·m, after saturation (zero when torque-off or
    /// for absent joints), in [`Joint::ALL`] order.
    pub fn last_applied_torques(&self) -> [f64; 4] {
        self.applied
    }

    /// Which joints' commands were clamped at the torque limit in the last step.
    pub fn torque_limited(&self) -> [bool; 4] {
        self.limited
    }

    /// Whether the motors are off.
    pub fn is_torque_off(&self) -> bool {
        self.commanded.is_none()
    }

    /// The joints' true state now, [`Joint::ALL`] order (absent joints default): what an
    /// estimate of the readings is measured against.
    pub fn true_joints(&self) -> [JointState; 4] {
        let state = self.world.state();
        let model = self.world.model();
        Joint::ALL.map(|joint| {
            model
                .coordinate_index(joint)
                .map_or(JointState::default(), |i| JointState {
                    angle_rad: state.q[i] as f32,
                    velocity_rad_s: state.qd[i] as f32,
                })
        })
    }

    /// The simulated world (true state, contact forces, energy).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Replaces the true state (a push, a reset between trials) and re-samples the sensors.
    pub fn set_state(&mut self, state: State) -> Result<(), WorldError> {
        self.world.set_state(state)?;
        self.restart_sensors();
        Ok(())
    }

    // The sensors after a jump of the state (power-up, a reset between trials): each drive's
    // estimator starts on the joint's true angle and velocity, as if it had tracked the motion
    // that led there, and the delay line holds the new state's sample as if it had stood.
    fn restart_sensors(&mut self) {
        let state = self.world.state();
        let model = self.world.model();
        for joint in Joint::ALL {
            self.trackers[joint.index()] = match model.coordinate_index(joint) {
                Some(i) => Tracker {
                    angle_rad: state.q[i],
                    velocity_rad_s: state.qd[i],
                },
                None => Tracker::default(),
            };
        }
        self.last_true = state;
        self.history.clear();
        self.sample(false);
        let now = self.readings;
        self.history.clear();
        for _ in 0..=self.sensors.delay_periods {
            self.history.push_back(now);
        }
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.world.time_s()
    }

    fn stamp(&self) -> Instant {
        let us = (self.world.ticks() as f64 * self.world.config().control_period_s * 1.0e6).round();
        Instant::from_ticks(us as u64)
    }

    /// Takes the sensor snapshot of the current state (noise drawn in a fixed order), runs the
    /// drives' estimators over the period just simulated (if `period_passed`: not after a jump
    /// of the state), and exposes the snapshot of `delay_periods` ago.
    fn sample(&mut self, period_passed: bool) {
        let period_s = self.world.config().control_period_s;
        let state = self.world.state();
        let model = self.world.model();
        let mut joints = [JointState::default(); 4];
        // The encoder's positions within the period just simulated, as weights of its ends.
        if let VelocityEstimate::Pll {
            samples_per_period, ..
        } = self.sensors.velocity_estimate
        {
            let key = (samples_per_period, period_s.to_bits());
            if self.pll_basis.1 != key {
                let n = f64::from(samples_per_period);
                self.pll_basis = (
                    (1..=samples_per_period)
                        .map(|k| HermiteBasis::at(period_s, f64::from(k) / n))
                        .collect(),
                    key,
                );
            }
        }
        for joint in Joint::ALL {
            let Some(i) = model.coordinate_index(joint) else {
                continue;
            };
            let mut angle = state.q[i];
            if self.sensors.angle_noise_std_rad > 0.0 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                angle += self.sensors.angle_noise_std_rad * n;
            }
            let mut velocity_noise = 0.0;
            if self.sensors.velocity_noise_std_rad_s > 0.0 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                velocity_noise = self.sensors.velocity_noise_std_rad_s * n;
            }
            let mut velocity = state.qd[i] + velocity_noise;
            let encoder = self.sensors.encoder_counts_per_rev;
            if let VelocityEstimate::Pll {
                bandwidth_rad_s,
                samples_per_period,
            } = self.sensors.velocity_estimate
            {
                let (a0, v0) = (self.last_true.q[i], self.last_true.qd[i]);
                let (a1, v1) = (state.q[i], state.qd[i]);
                let n = f64::from(samples_per_period);
                let h = period_s / n;
                let tracker = &mut self.trackers[joint.index()];
                let mut estimate = tracker.velocity_rad_s;
                let samples = if period_passed {
                    &self.pll_basis.0[..]
                } else {
                    &[]
                };
                for b in samples {
                    let at = b.of(a0, v0, a1, v1);
                    estimate = tracker.update(counts(at, encoder), h, bandwidth_rad_s);
                }
                velocity = estimate + velocity_noise;
            }
            angle = counts(angle, encoder);
            joints[joint.index()] = JointState {
                angle_rad: angle as f32,
                velocity_rad_s: velocity as f32,
            };
        }
        let feet = self.world.contact_forces();
        let contacts = Leg::BOTH.map(|leg| {
            let f = &feet[leg.index()];
            f.active && f.normal_n > self.sensors.contact_force_threshold_n
        });
        let hip = HipPosition {
            x_m: state.q[0] as f32,
            z_m: self.world.hip_height_above_ground_m() as f32,
        };
        let now = Readings {
            joints,
            contacts,
            hip,
            stamp: self.stamp(),
        };
        self.last_true = state;
        self.history.push_back(now);
        while self.history.len() > self.sensors.delay_periods as usize + 1 {
            self.history.pop_front();
        }
        // A reading held back arrives now, and is stamped so: a reading's time is its arrival
        // (docs/protocol.md), and a delay the sensors add is one the controller cannot see.
        self.readings = Readings {
            stamp: now.stamp,
            ..self.history.front().copied().unwrap_or(now)
        };
    }
}

impl ErrorType for SimRobot {
    type Error = SimError;
}

impl JointEncoders for SimRobot {
    fn topology(&self) -> Topology {
        self.world.model().topology()
    }

    fn read_joint(&mut self, joint: Joint) -> Result<Sample<JointState>, SimError> {
        // The only failing read, as the trait requires: `read_sensors` never asks for it.
        if !self.topology().has(joint) {
            return Err(SimError::NoSuchJoint { joint });
        }
        Ok(Sample {
            value: self.readings.joints[joint.index()],
            stamp: self.readings.stamp,
        })
    }
}

impl FootContacts for SimRobot {
    fn read_contact(&mut self, leg: Leg) -> Result<Sample<bool>, SimError> {
        Ok(Sample {
            value: self.readings.contacts[leg.index()],
            stamp: self.readings.stamp,
        })
    }
}

impl Boom for SimRobot {
    fn read_hip(&mut self) -> Result<Sample<HipPosition>, SimError> {
        Ok(Sample {
            value: self.readings.hip,
            stamp: self.readings.stamp,
        })
    }
}

impl JointMotors for SimRobot {
    fn set_torques(&mut self, torques: &JointTorques) -> Result<(), SimError> {
        let mut command = [0.0; 4];
        // The HAL ignores torques of absent joints (a 3-link robot's knees).
        for &joint in self.world.model().topology().joints() {
            let t = f64::from(torques.get(joint));
            if !t.is_finite() {
                self.commanded = None;
                return Err(SimError::NonFiniteTorque { joint });
            }
            command[joint.index()] = t;
        }
        self.commanded = Some(command);
        Ok(())
    }

    fn torque_off(&mut self) -> Result<(), SimError> {
        self.commanded = None;
        Ok(())
    }
}

impl footfall_hal::robot::Robot for SimRobot {
    fn now(&self) -> Instant {
        // The simulated time, whatever the readings' delay.
        self.stamp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Against the library's rounding: halves, near-halves, signed zeros, the 2⁵² edge, and a
    // spread of random magnitudes.
    #[test]
    fn rounding_half_away_from_zero_is_the_librarys() {
        let mut xs = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            -4_503_599_627_370_497.0,
            1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
            -1e-310,
        ];
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        for _ in 0..200_000 {
            let m: f64 = StandardNormal.sample(&mut rng);
            let n: f64 = StandardNormal.sample(&mut rng);
            let x = n * (20.0 * m).exp2();
            xs.extend([x, x.trunc() + 0.5, x.trunc() - 0.5]);
        }
        for x in xs {
            assert_eq!(round_half_away(x).to_bits(), x.round().to_bits(), "{x:e}");
        }
        assert!(round_half_away(f64::NAN).is_nan());
    }

    // Footfall's drive: 1000 rad/s, 8 samples per 1 ms.
    const T: f64 = 0.001 / FOOTFALL_DRIVE_SAMPLES_PER_PERIOD as f64;
    const W: f64 = FOOTFALL_DRIVE_PLL_BANDWIDTH_RAD_S;

    // A type-2 loop follows a ramp with no velocity error: after the transient the estimate
    // is the ramp's slope.
    #[test]
    fn the_tracking_loop_reads_a_constant_speed_exactly_once_settled() {
        let v = 3.7;
        let mut t = Tracker::default();
        let mut estimate = 0.0;
        for k in 1..=400 {
            estimate = t.update(v * T * f64::from(k), T, W);
        }
        // 400 samples is 50 time constants 1/ω.
        assert!((estimate - v).abs() < 1e-9 * v, "{estimate} against {v}");
    }

    // The continuous critically damped loop answers a position step Δ with the velocity
    // Δ·ω²·t·e^(−ωt): its peak Δ·ω/e at t = 1/ω, and its integral Δ. The discrete loop at
    // ω·h = 0.125 comes within 10 % of the peak and integrates to Δ exactly.
    #[test]
    fn the_tracking_loop_answers_a_step_as_the_critically_damped_loop_does() {
        let step = 0.01;
        let mut t = Tracker::default();
        let velocities: Vec<f64> = (0..2000).map(|_| t.update(step, T, W)).collect();
        let (at, peak) =
            velocities
                .iter()
                .copied()
                .enumerate()
                .fold(
                    (0, f64::MIN),
                    |best, (i, v)| if v > best.1 { (i, v) } else { best },
                );
        let at = at as f64 * T;
        let expected = step * W / std::f64::consts::E;
        assert!(
            (peak - expected).abs() < 0.1 * expected,
            "peak {peak} against {expected}"
        );
        assert!(
            (at - 1.0 / W).abs() <= 2.0 * T,
            "peak at {at} s against {} s",
            1.0 / W
        );
        let moved: f64 = velocities.iter().sum::<f64>() * T;
        assert!(
            (moved - step).abs() < 1e-9,
            "integral {moved} against {step}"
        );
        assert!((t.angle_rad - step).abs() < 1e-12);
    }

    #[test]
    fn a_tracking_loop_too_fast_for_the_period_and_an_absurd_delay_are_refused() {
        let too_fast = SensorConfig {
            velocity_estimate: VelocityEstimate::Pll {
                bandwidth_rad_s: 8000.0,
                samples_per_period: 8,
            },
            ..SensorConfig::default()
        };
        assert!(too_fast.validate().is_ok());
        let err = too_fast.validate_at(0.001).unwrap_err().to_string();
        assert!(err.contains("bandwidth_rad_s"), "{err}");
        let nan = SensorConfig {
            velocity_estimate: VelocityEstimate::Pll {
                bandwidth_rad_s: f64::NAN,
                samples_per_period: 8,
            },
            ..SensorConfig::default()
        };
        assert!(nan.validate().is_err());
        let none = SensorConfig {
            velocity_estimate: VelocityEstimate::Pll {
                bandwidth_rad_s: 100.0,
                samples_per_period: 0,
            },
            ..SensorConfig::default()
        };
        assert!(none.validate().is_err());
        let slow = SensorConfig {
            delay_periods: MAX_DELAY_PERIODS + 1,
            ..SensorConfig::default()
        };
        assert!(slow.validate().is_err());
    }
}

#[cfg(test)]
mod hermite_tests {
    use super::hermite;

    // A cubic is its own Hermite interpolant: the angle within a period of uniformly
    // accelerated (and jerked) motion is exact.
    #[test]
    fn the_motion_within_a_period_is_exact_for_a_cubic() {
        let f = |t: f64| 0.3 - 2.0 * t + 40.0 * t * t + 900.0 * t * t * t;
        let df = |t: f64| -2.0 + 80.0 * t + 2700.0 * t * t;
        let period = 0.001;
        for k in 0..=8 {
            let s = f64::from(k) / 8.0;
            let got = hermite(f(0.0), df(0.0), f(period), df(period), period, s);
            assert!((got - f(s * period)).abs() < 1e-15, "s = {s}: {got}");
        }
    }
}
