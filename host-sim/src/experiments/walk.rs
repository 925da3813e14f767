//! One trial in closed loop: the firmware controller against the simulated robot, in lockstep.
//!
//! read the sensors → `Controller::tick` → apply the command → advance the world one period.
//! The same loop serves the learning runs, the timing comparisons and the tests.

use footfall_firmware::controller::{
    Controller, ControllerConfig, Event, Mode, Outcome, StartError, Telemetry, TrialStart,
};
use footfall_firmware::learner::FootPlacement;
use footfall_hal::robot::{apply, read_sensors};
use footfall_hal::types::{Command, JointState, Leg, Sensors, ServoTerms};

use crate::can_node::BusPlant;
use crate::model::RobotModel;
use crate::robot::{SensorConfig, SimError, SimRobot};
/// The robot a trial starts with and how it is read: [`crate::setup`]'s, named here too.
pub use crate::setup::{
    InitialStep, NOISY_COUNTS_PER_REV, NOISY_DELAY_PERIODS, NOISY_VELOCITY_NOISE_RAD_S, Sensing,
    drive_sim, drive_sim_varied, ground_sim,
};
use crate::world::{State, WorldError};

/// Why a trial could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrialError {
    /// The simulated world refused a state or a command.
    #[error(transparent)]
    World(#[from] WorldError),
    /// The simulated robot refused a read or a command.
    #[error(transparent)]
    Robot(#[from] SimError),
    /// The controller refused to start (a latched fault).
    #[error("the controller refused to start the trial: {0:?}")]
    Start(StartError),
    /// The bus between the controller and the simulated robot failed.
    #[error("the in-memory bus failed: {0}")]
    Bus(String),
}

/// What happened in one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRecord {
    /// Why it ended; `None` if the time limit came first.
    pub outcome: Option<Outcome>,
    /// Steps (touchdowns).
    pub steps: u32,
    /// Accumulated reward.
    pub total_reward: f32,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// How far the hip moved forward (+x, the walking direction), m: 50 steps of walking
    /// cover metres, 50 steps of marching on the spot centimetres.
    pub distance_m: f64,
    /// Every touchdown.
    pub touchdowns: Vec<Touchdown>,
    /// Section states x = (d, ḋ) and the actions chosen there.
    pub sections: Vec<([f32; 2], f32)>,
}

/// A touchdown and the oscillator after it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touchdown {
    /// Simulated time, s.
    pub time_s: f64,
    /// The foot that landed.
    pub leg: Leg,
    /// ω̂, rad/s.
    pub omega_hat_rad_s: f32,
    /// The phase φ, rad in [0, 2π): after the reset of eq. (4) when phase resetting is on, the
    /// phase the touchdown came at when it is off.
    pub phase_rad: f32,
}

/// Per-tick observation for traces and plots.
pub struct TickView<'a> {
    /// The robot after the tick's step.
    pub robot: &'a SimRobot,
    /// The command applied during the step.
    pub command: &'a Command,
    /// The controller's phase in that tick, rad.
    pub phase_rad: f32,
    /// The controller's ω̂, rad/s.
    pub omega_hat_rad_s: f32,
    /// The joints' true state at the tick's time (before the step), [`Joint::ALL`] order:
    /// what the controller's estimate (its telemetry's `joints`) is measured against.
    pub truth_at_tick: [JointState; 4],
    /// The controller's estimate of the joints at the tick's time.
    pub estimate_at_tick: [JointState; 4],
    /// The hip's true state at the tick's time: x, z (m), ẋ, ż (m/s).
    pub hip_at_tick: [f32; 4],
    /// The readings the tick used.
    pub sensors: &'a Sensors,
    /// What happened in the tick.
    pub events: &'a [Event],
    /// The controller's telemetry after the tick.
    pub telemetry: &'a Telemetry,
}

impl TickView<'_> {
    /// The tick as the flight recorder's `/tick` (tick `cycle` of the trial, at `t_us`), with
    /// the simulator's true state.
    pub fn log_record(&self, cycle: u64, t_us: u64) -> footfall_log::TickRecord {
        let truth = footfall_log::Truth {
            joints: self.truth_at_tick.map(|j| [j.angle_rad, j.velocity_rad_s]),
            hip_m: [self.hip_at_tick[0], self.hip_at_tick[1]],
            hip_velocity_m_s: [self.hip_at_tick[2], self.hip_at_tick[3]],
        };
        footfall_log::ticks::tick(
            cycle,
            t_us,
            Some(self.sensors),
            self.telemetry,
            self.command,
            footfall_log::ticks::gate(None, false),
            Some(truth),
        )
    }
}

/// What a trial runs on: the simulated robot read directly (ideal sensing), or through the bus
/// ([`BusPlant`]: the codec's resolution, readings one period old).
pub trait Plant {
    /// The controller's readings now.
    fn sense(&mut self) -> Result<Sensors, TrialError>;
    /// Applies the controller's command.
    fn command(&mut self, command: &Command) -> Result<(), TrialError>;
    /// Applies the controller's command, with the servo's terms for drives that run eq. (8)
    /// themselves ([`footfall_hal::robot::apply_servo`]); torque-only plants apply `command`.
    fn command_servo(&mut self, command: &Command, terms: &ServoTerms) -> Result<(), TrialError> {
        let _ = terms;
        self.command(command)
    }
    /// One control period.
    fn step(&mut self) -> Result<(), TrialError>;
    /// The simulated robot (for records and figures).
    fn sim(&self) -> &SimRobot;
}

impl Plant for SimRobot {
    fn sense(&mut self) -> Result<Sensors, TrialError> {
        Ok(read_sensors(self)?)
    }
    fn command(&mut self, command: &Command) -> Result<(), TrialError> {
        Ok(apply(self, command)?)
    }
    fn step(&mut self) -> Result<(), TrialError> {
        Ok(SimRobot::step(self)?)
    }
    fn sim(&self) -> &SimRobot {
        self
    }
}

impl Plant for BusPlant {
    fn sense(&mut self) -> Result<Sensors, TrialError> {
        read_sensors(self.robot()).map_err(|e| TrialError::Bus(format!("{e:?}")))
    }
    fn command(&mut self, command: &Command) -> Result<(), TrialError> {
        apply(self.robot(), command).map_err(|e| TrialError::Bus(format!("{e:?}")))
    }
    fn command_servo(&mut self, command: &Command, terms: &ServoTerms) -> Result<(), TrialError> {
        footfall_hal::robot::apply_servo(self.robot(), command, terms)
            .map_err(|e| TrialError::Bus(format!("{e:?}")))
    }
    fn step(&mut self) -> Result<(), TrialError> {
        BusPlant::step(self).map_err(|e| TrialError::Bus(e.to_string()))
    }
    fn sim(&self) -> &SimRobot {
        BusPlant::sim(self)
    }
}

/// A simulated robot and the way the controller reads it.
pub enum Testbed {
    /// Read directly.
    Ideal(Box<SimRobot>),
    /// Read through the in-memory bus.
    Bus(Box<BusPlant>),
}

impl Testbed {
    /// `sim` read with `sensing` (its sensors replaced by [`Sensing::sensors`]`(noise_seed)`),
    /// in its current state.
    pub fn new(sim: SimRobot, sensing: Sensing, noise_seed: u64) -> Result<Testbed, TrialError> {
        Self::with_sensors(sim, sensing.over_the_bus(), sensing.sensors(noise_seed))
    }

    /// `sim` read with `sensors`, through the bus if `over_the_bus`.
    pub fn with_sensors(
        sim: SimRobot,
        over_the_bus: bool,
        sensors: SensorConfig,
    ) -> Result<Testbed, TrialError> {
        let sim = sim.with_sensors(sensors)?;
        let mut bed = if over_the_bus {
            Testbed::Bus(Box::new(BusPlant::new(sim)))
        } else {
            Testbed::Ideal(Box::new(sim))
        };
        let state = bed.sim().world().state();
        bed.reset(state)?;
        Ok(bed)
    }

    /// Puts the robot in `state` (and, through the bus, gives the controller its readings).
    pub fn reset(&mut self, state: State) -> Result<(), TrialError> {
        match self {
            Testbed::Ideal(sim) => Ok(sim.set_state(state)?),
            Testbed::Bus(plant) => plant
                .reset(state)
                .map_err(|e| TrialError::Bus(e.to_string())),
        }
    }

    /// The simulated robot.
    pub fn sim(&self) -> &SimRobot {
        match self {
            Testbed::Ideal(sim) => sim.as_ref(),
            Testbed::Bus(plant) => plant.sim(),
        }
    }

    /// What the trial runs on.
    pub fn plant(&mut self) -> &mut dyn Plant {
        match self {
            Testbed::Ideal(sim) => sim.as_mut(),
            Testbed::Bus(plant) => plant.as_mut(),
        }
    }
}

/// Runs one trial from the robot's current state until it ends or `max_duration_s` passes:
/// at most [`trial_ticks`]`(max_duration_s, period)` control ticks, counted, so that the limit
/// does not depend on how long the robot has run before (the Linux runner's
/// `max_trial_cycles` is the same count).
pub fn run_trial<P: FootPlacement, R: Plant + ?Sized>(
    robot: &mut R,
    controller: &mut Controller<P>,
    start: TrialStart,
    max_duration_s: f64,
    mut observe: impl FnMut(TickView<'_>),
) -> Result<TrialRecord, TrialError> {
    controller.start_trial(start).map_err(TrialError::Start)?;
    let t0 = robot.sim().time_s();
    let x0_m = robot.sim().world().state().q[0];
    let mut record = TrialRecord {
        outcome: None,
        steps: 0,
        total_reward: 0.0,
        duration_s: 0.0,
        distance_m: 0.0,
        touchdowns: Vec::new(),
        sections: Vec::new(),
    };
    let max_ticks = trial_ticks(
        max_duration_s,
        robot.sim().world().config().control_period_s,
    );
    let mut ticks = 0u64;
    while ticks < max_ticks {
        ticks += 1;
        let sensors = robot.sense()?;
        let out = controller.tick(sensors.now, &sensors);
        for event in &out.events {
            match *event {
                Event::Touchdown { leg, .. } => {
                    let oscillator = controller.oscillator();
                    record.touchdowns.push(Touchdown {
                        time_s: robot.sim().time_s(),
                        leg,
                        omega_hat_rad_s: oscillator.omega_hat_rad_s(),
                        phase_rad: oscillator.phase_rad(),
                    });
                }
                Event::Section { x, decision, .. } => {
                    record.sections.push((x, decision.theta_act_rad));
                }
                Event::TrialEnded { outcome, .. } => record.outcome = Some(outcome),
                Event::Fault(_) => {}
            }
        }
        robot.command_servo(&out.command, &controller.servo_terms())?;
        if record.outcome.is_some() {
            break;
        }
        let phase_rad = controller.telemetry().phase_rad;
        let omega_hat_rad_s = controller.telemetry().omega_hat_rad_s;
        let estimate_at_tick = controller.telemetry().joints;
        let truth_at_tick = robot.sim().true_joints();
        let state = robot.sim().world().state();
        let hip_at_tick = [state.q[0], state.q[1], state.qd[0], state.qd[1]].map(|v| v as f32);
        robot.step()?;
        observe(TickView {
            robot: robot.sim(),
            command: &out.command,
            phase_rad,
            omega_hat_rad_s,
            truth_at_tick,
            estimate_at_tick,
            hip_at_tick,
            sensors: &sensors,
            events: &out.events,
            telemetry: controller.telemetry(),
        });
    }
    TICKS_RUN.fetch_add(ticks, std::sync::atomic::Ordering::Relaxed);
    if controller.mode() == Mode::Walking {
        controller.stop_trial();
    }
    record.steps = controller.steps();
    record.total_reward = controller.total_reward();
    record.duration_s = robot.sim().time_s() - t0;
    record.distance_m = robot.sim().world().state().q[0] - x0_m;
    Ok(record)
}

// Control ticks run by every [`run_trial`] of the process.
static TICKS_RUN: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// The control ticks every [`run_trial`] of this process has run so far, on every thread: the
/// simulated milliseconds (at 1 ms) a benchmark divides by its CPU time.
pub fn ticks_run() -> u64 {
    TICKS_RUN.load(std::sync::atomic::Ordering::Relaxed)
}

/// The control ticks a trial of at most `max_duration_s` runs with a control period of
/// `period_s` (both s): the duration in whole periods, rounded (60 s at 1 ms: 60 000). 0 for a
/// duration or period that is not a positive number.
pub fn trial_ticks(max_duration_s: f64, period_s: f64) -> u64 {
    let ticks = (max_duration_s / period_s).round();
    // `as` saturates; NaN gives 0.
    if ticks > 0.0 { ticks as u64 } else { 0 }
}

/// A fresh robot and a trial with `placement`, for one-off walks.
pub fn walk_once<P: FootPlacement>(
    model: RobotModel,
    slope_rad: f64,
    config: ControllerConfig,
    placement: P,
    step: &InitialStep,
    max_duration_s: f64,
) -> Result<(TrialRecord, Controller<P>, SimRobot), TrialError> {
    let initial = step.state(&model, slope_rad);
    let mut robot = SimRobot::new(ground_sim(model, slope_rad, initial))?;
    let mut controller = Controller::new(config, placement);
    let record = run_trial(
        &mut robot,
        &mut controller,
        step.trial_start(),
        max_duration_s,
        |_| {},
    )?;
    Ok((record, controller, robot))
}
