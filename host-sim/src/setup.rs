//! The robot a trial starts with, and how the controller reads it: the manual initial step
//! ([`InitialStep`]), the simulator on the ground ([`ground_sim`]) and behind Footfall's drives
//! ([`drive_sim`], [`drive_sim_varied`]), and the ways of sensing it ([`Sensing`]).
//!
//! The walking trials ([`crate::experiments::walk`]) and the simulator's CAN nodes
//! ([`crate::can_node`]) both start from here, so that the node plays the robot `learn` learned
//! on.

use footfall_firmware::controller::TrialStart;
use serde::{Deserialize, Serialize};

use crate::envelope::Variation;
use crate::model::RobotModel;
use crate::robot::{SensorConfig, SimConfig, SimRobot};
use crate::world::{FootClearance, Mode as WorldMode, State, WorldConfig, WorldError};

/// The manually designed step that starts every trial (Section IV-A; docs/choices.md): double
/// support just after the right foot's touchdown, legs straight and `inter_leg_angle_rad` apart,
/// the body rolling forward at `forward_velocity_m_s`; the controller starts at φ = 0 with
/// straight knees planned for the first touchdown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialStep {
    /// Angle between the legs at the start, rad (Table III's hips at φ = 0: 20°).
    pub inter_leg_angle_rad: f64,
    /// Horizontal hip velocity at the start, m/s.
    pub forward_velocity_m_s: f64,
    /// Phase the oscillator starts at, rad.
    pub phase_rad: f32,
    /// θ_act per leg before the first section, rad.
    pub theta_act_rad: [f32; 2],
}

impl Default for InitialStep {
    fn default() -> Self {
        InitialStep {
            inter_leg_angle_rad: 20f64.to_radians(),
            forward_velocity_m_s: 0.3,
            phase_rad: 0.0,
            theta_act_rad: [0.0, 0.0],
        }
    }
}

impl InitialStep {
    /// The world state at the start of a trial.
    pub fn state(&self, model: &RobotModel, slope_rad: f64) -> State {
        State::double_support(
            model,
            slope_rad,
            self.inter_leg_angle_rad,
            self.forward_velocity_m_s,
        )
    }

    /// The controller's start.
    pub fn trial_start(&self) -> TrialStart {
        TrialStart {
            phase_rad: self.phase_rad,
            theta_act_rad: self.theta_act_rad,
        }
    }
}

/// A robot on the ground for walking: the world of the experiments.
pub fn ground_sim(model: RobotModel, slope_rad: f64, initial: State) -> SimConfig {
    let foot_clearance = match model.topology() {
        footfall_hal::types::Topology::HipsOnly => FootClearance::CompassGait,
        footfall_hal::types::Topology::HipsAndKnees => FootClearance::Off,
    };
    SimConfig {
        model,
        world: WorldConfig {
            slope_rad,
            mode: WorldMode::Ground,
            foot_clearance,
            ..WorldConfig::default()
        },
        sensors: SensorConfig::default(),
        initial,
    }
}

/// The robot of [`ground_sim`] as Footfall's drives read it ([`Sensing::Bus`]'s sensors): what
/// `footfall-sim can-node` plays, so that the runner over the bus reads what `learn` learned
/// with.
pub fn drive_sim(
    model: RobotModel,
    slope_rad: f64,
    initial: State,
) -> Result<SimRobot, WorldError> {
    drive_sim_varied(model, slope_rad, initial, &Variation::NOMINAL, 0)
}

/// [`drive_sim`]'s robot made `variation`'s ([`Variation::sim_config`]): its links' masses, its
/// ground, its slope (added to `slope_rad`), and Footfall's drives read as `variation` says,
/// their noise seeded with `noise_seed`. `initial` stands on the slope the robot walks on,
/// `slope_rad` plus the variation's (the caller's: [`InitialStep::state`] of
/// [`Variation::model`]`(&model)` there). [`Variation::NOMINAL`] and seed 0 give [`drive_sim`].
pub fn drive_sim_varied(
    model: RobotModel,
    slope_rad: f64,
    initial: State,
    variation: &Variation,
    noise_seed: u64,
) -> Result<SimRobot, WorldError> {
    let mut config = ground_sim(model, slope_rad, initial);
    config.sensors = Sensing::Bus.sensors(noise_seed);
    config.sensors.seed = noise_seed;
    SimRobot::new(variation.sim_config(config))
}

/// How the controller reads the simulated robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Sensing {
    /// The simulator's exact state, with no delay (docs/choices.md, "Sensing").
    Ideal,
    /// Through the bus, as on the robot ([`BusPlant`]) from Footfall's drives
    /// ([`SensorConfig::footfall_drive`]: 16 384 counts per revolution, the velocity from a
    /// 200 rad/s tracking loop on them); the codec's resolution (angles 0.1 mrad, velocities
    /// 0.01 rad/s, hip x 10 µm, z 0.1 mm), the drives' readings one period old, the boom's at
    /// 500 Hz; the controller predicts the joints to now. The default: what learns is what the
    /// robot will read.
    #[default]
    Bus,
    /// `bus` from worse drives ([`Sensing::noisy_sensors`]): 4 096 counts per revolution,
    /// 0.1 rad/s of velocity noise, and the readings one period older than the controller
    /// predicts for.
    Noisy,
}

/// [`Sensing::Noisy`]'s encoder, counts per revolution (12 bits: 1.5 mrad).
pub const NOISY_COUNTS_PER_REV: u32 = 4_096;
/// [`Sensing::Noisy`]'s velocity noise, rad/s (standard deviation, Gaussian, per reading).
pub const NOISY_VELOCITY_NOISE_RAD_S: f64 = 0.1;
/// [`Sensing::Noisy`]'s extra delay, control periods.
pub const NOISY_DELAY_PERIODS: u32 = 1;

impl Sensing {
    /// The simulated sensors this way of reading has, their noise seeded with `seed`.
    pub fn sensors(self, seed: u64) -> SensorConfig {
        match self {
            Sensing::Ideal => SensorConfig::default(),
            Sensing::Bus => SensorConfig::footfall_drive(),
            Sensing::Noisy => Self::noisy_sensors(seed),
        }
    }

    /// [`Sensing::Noisy`]'s sensors.
    pub fn noisy_sensors(seed: u64) -> SensorConfig {
        SensorConfig {
            encoder_counts_per_rev: Some(NOISY_COUNTS_PER_REV),
            velocity_noise_std_rad_s: NOISY_VELOCITY_NOISE_RAD_S,
            delay_periods: NOISY_DELAY_PERIODS,
            seed,
            ..SensorConfig::footfall_drive()
        }
    }

    /// Whether the readings come through the bus.
    pub fn over_the_bus(self) -> bool {
        self != Sensing::Ideal
    }
}
