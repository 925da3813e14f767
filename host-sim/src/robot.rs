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
//! - encoders: optional seeded Gaussian noise on angle and velocity, and quantization of the
//!   angle to the encoder's counts per revolution;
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

/// The sensors' imperfections.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    /// Encoder resolution: the angle is rounded to the nearest count. `None`: exact angles.
    pub encoder_counts_per_rev: Option<u32>,
    /// Standard deviation of the Gaussian noise on each joint angle, rad.
    pub angle_noise_std_rad: f64,
    /// Standard deviation of the Gaussian noise on each joint velocity, rad/s.
    pub velocity_noise_std_rad_s: f64,
    /// A foot switch closes while the ground's normal force on the foot exceeds this, N.
    pub contact_force_threshold_n: f64,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Default for SensorConfig {
    /// Ideal encoders and a 2 N foot switch.
    fn default() -> Self {
        SensorConfig {
            encoder_counts_per_rev: None,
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
}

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

/// The simulated robot.
#[derive(Debug, Clone)]
pub struct SimRobot {
    world: World,
    sensors: SensorConfig,
    rng: Xoshiro256PlusPlus,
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
        let world = World::new(config.model, config.world, config.initial)?;
        let mut robot = SimRobot {
            world,
            sensors: config.sensors,
            rng: Xoshiro256PlusPlus::seed_from_u64(config.sensors.seed),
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
        robot.sample();
        Ok(robot)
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
        self.sample();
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

    /// The simulated world (true state, contact forces, energy).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Replaces the true state (a push, a reset between trials) and re-samples the sensors.
    pub fn set_state(&mut self, state: State) -> Result<(), WorldError> {
        self.world.set_state(state)?;
        self.sample();
        Ok(())
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.world.time_s()
    }

    fn stamp(&self) -> Instant {
        let us = (self.world.ticks() as f64 * self.world.config().control_period_s * 1.0e6).round();
        Instant::from_ticks(us as u64)
    }

    /// Takes the sensor snapshot of the current state (noise drawn in a fixed order).
    fn sample(&mut self) {
        let state = self.world.state();
        let model = self.world.model();
        let mut joints = [JointState::default(); 4];
        for joint in Joint::ALL {
            let Some(i) = model.coordinate_index(joint) else {
                continue;
            };
            let mut angle = state.q[i];
            let mut velocity = state.qd[i];
            if self.sensors.angle_noise_std_rad > 0.0 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                angle += self.sensors.angle_noise_std_rad * n;
            }
            if self.sensors.velocity_noise_std_rad_s > 0.0 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                velocity += self.sensors.velocity_noise_std_rad_s * n;
            }
            if let Some(counts) = self.sensors.encoder_counts_per_rev {
                let count_rad = core::f64::consts::TAU / f64::from(counts);
                angle = (angle / count_rad).round() * count_rad;
            }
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
        self.readings = Readings {
            joints,
            contacts,
            hip,
            stamp: self.stamp(),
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
        self.readings.stamp
    }
}
