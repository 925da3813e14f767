//! The 1 kHz tick: safety, gait events, oscillator, Poincaré sections, trajectory, servo.
//!
//! [`Controller::tick`] is a plain state machine: it takes the time and one sensor snapshot and
//! returns one command and the events of this tick. No clock, no I/O, no allocation — so the
//! same code runs in the simulator's lockstep, over a CAN bus, and on a board.
//!
//! ```text
//! tick(now, sensors)
//!   1. safety gate          bad, stale, out-of-limit readings, a fall → TorqueOff (latched)
//!   2. gait events          debounced contact edge → touchdown: oscillator eqs. (1)–(4), step count
//!   3. oscillator           φ += ω̂·dt
//!   4. trial termination    hip below 0.35 m → reward −1, trial over; step limit → success
//!   5. Poincaré section     φ crosses π/2 or 3π/2 → x = (d, ḋ), reward, learner, θ_act of the swing leg;
//!                           other ticks: a slice of the learner's deferred updates
//!   6. trajectory           θ_d(φ; θ_act), Table III or eqs. (5)–(6)
//!   7. servo                τ = k(θ_d − θ) − bθ̇, saturated, eq. (8)
//! ```
//!
//! The mid-step state (Section III-A.1, Fig. 7): d is the horizontal distance from the hip to the
//! stance foot, positive when the foot is ahead, computed from the stance leg's joint angles
//! (the boom gives no foot position), and ḋ its rate from the joint velocities. With the hip
//! angle θ_h from the downward vertical (positive with the foot behind) and the knee flexion θ_k,
//! the foot lies at x_hip − l₁ sin θ_h − l₂ sin(θ_h + θ_k).

use footfall_hal::types::{
    Command, Instant, Joint, JointState, JointTorques, Leg, Sensors, ServoTerms, Topology,
};
use heapless::Vec;

use crate::estimator::{Estimate, Estimator, EstimatorConfig};
use crate::learner::{Decision, FootPlacement, State, TrialEnd};
use crate::oscillator::{Oscillator, OscillatorConfig, Section};
use crate::safety::{Fault, FaultCode, Recovery, SafetyConfig, SafetyGate, Source, Stage};
use crate::servo::ServoConfig;
use crate::trajectory::{FiveLinkPattern, ThreeLinkPattern};

/// The leg's link lengths, for d and ḋ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegGeometry {
    /// Hip to knee (the whole leg on the 3-link robot), m.
    pub thigh_m: f32,
    /// Knee to foot (0 on the 3-link robot), m.
    pub shin_m: f32,
}

/// The desired-trajectory generator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pattern {
    /// Table III with θ_act from the policy (the 5-link robot).
    FiveLink(FiveLinkPattern),
    /// Eqs. (5)–(6) (the 3-link robot); no foot placement.
    ThreeLink(ThreeLinkPattern),
}

/// Gait-level settings: contact debouncing, trials and rewards.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitConfig {
    /// A foot switch must read closed this many consecutive ticks before a touchdown counts
    /// (and open as many before lift-off counts). 3 ticks = 3 ms: longer than switch bounce,
    /// short against a 0.39 s half cycle.
    pub contact_debounce_ticks: u8,
    /// A touchdown is a step only if that foot was off the ground (debounced) at least this
    /// long, s; shorter lifts are feet chattering in double support, not swings. 0.1 s is a
    /// quarter of the 5-link robot's nominal half cycle and a third of the 3-link robot's.
    pub min_air_time_s: f32,
    /// A trial succeeds after this many steps (touchdowns); `None` walks on. The paper: 50.
    pub steps_per_trial: Option<u32>,
    /// Reward per half cycle with the hip above `min_hip_height_m` (the paper: 0.1).
    pub reward_per_half_cycle: f32,
    /// Reward when the hip goes below `min_hip_height_m`; the trial ends (the paper: −1).
    pub fall_reward: f32,
    /// The hip height below which the robot has fallen for learning, m (the paper: 0.35).
    pub min_hip_height_m: f32,
    /// The longest tick interval accepted, s; a longer gap (a stalled loop) advances the phase
    /// by this much only.
    pub max_tick_interval_s: f32,
}

impl Default for GaitConfig {
    fn default() -> Self {
        GaitConfig {
            contact_debounce_ticks: 3,
            min_air_time_s: 0.1,
            steps_per_trial: Some(50),
            reward_per_half_cycle: 0.1,
            fall_reward: -1.0,
            min_hip_height_m: 0.35,
            max_tick_interval_s: 0.01,
        }
    }
}

/// Everything the controller is configured with (persisted with the robot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    /// Which joints the robot has.
    pub topology: Topology,
    /// Link lengths for d and ḋ.
    pub geometry: LegGeometry,
    /// The nominal control period, s (1 ms); the first tick of a trial advances by this.
    pub control_period_s: f32,
    /// How readings become the state a tick uses: the joints' and the hip's estimate at the
    /// tick's time, from readings that arrive a period or more after they were measured
    /// ([`crate::estimator`]). Its `reading_delay_s` is how old a reading is known to be beyond
    /// its stamp (a reading's stamp is its arrival, docs/protocol.md): 0 by default, since
    /// Footfall's drives sample when a `COMMAND` arrives and answer at once, so their feedback
    /// is a frame time old (~0.1 ms, neglected) plus the wait until the next tick, which the
    /// stamp measures; what else a real robot adds, the estimator estimates.
    pub estimator: EstimatorConfig,
    /// The phase oscillator.
    pub oscillator: OscillatorConfig,
    /// The trajectory generator.
    pub pattern: Pattern,
    /// The PD servo.
    pub servo: ServoConfig,
    /// The safety gate.
    pub safety: SafetyConfig,
    /// Gait events, trials, rewards.
    pub gait: GaitConfig,
}

impl ControllerConfig {
    /// The 5-link robot of Table II learning foot placement (Section IV-A): ω = 8 rad/s fixed.
    pub fn five_link() -> Self {
        ControllerConfig {
            topology: Topology::HipsAndKnees,
            geometry: LegGeometry {
                thigh_m: 0.2,
                shin_m: 0.2,
            },
            control_period_s: 0.001,
            estimator: EstimatorConfig::kalman(),
            oscillator: OscillatorConfig::five_link_fixed(),
            pattern: Pattern::FiveLink(FiveLinkPattern::default()),
            servo: ServoConfig::five_link(),
            safety: SafetyConfig::default(),
            gait: GaitConfig::default(),
        }
    }

    /// The 3-link robot of Table I with the sinusoidal pattern (Section II-B), fixed ω̂ = 10 rad/s.
    pub fn three_link() -> Self {
        ControllerConfig {
            topology: Topology::HipsOnly,
            geometry: LegGeometry {
                thigh_m: 0.4,
                shin_m: 0.0,
            },
            control_period_s: 0.001,
            estimator: EstimatorConfig::kalman(),
            oscillator: OscillatorConfig::three_link_fixed(),
            pattern: Pattern::ThreeLink(ThreeLinkPattern::default()),
            servo: ServoConfig::three_link(),
            safety: SafetyConfig::default(),
            gait: GaitConfig::default(),
        }
    }
}

/// How a trial starts: the phase the oscillator starts at and the knee targets of the first
/// step, before the policy has spoken (the "manually generated initial step" of IV-A).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialStart {
    /// The initial phase φ, rad.
    pub phase_rad: f32,
    /// θ_act per leg until the first section sets it, rad, [`Leg::BOTH`] order.
    pub theta_act_rad: [f32; 2],
}

/// Why a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The step limit was reached.
    Success,
    /// The hip went below the minimum height.
    Fell,
    /// The safety gate latched a fault.
    Fault(FaultCode),
    /// [`Controller::stop_trial`] was called.
    Stopped,
}

/// Something that happened in a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// A foot touched down (debounced).
    Touchdown {
        /// Which foot.
        leg: Leg,
        /// Time since the previous touchdown, s (`None` for the first of a trial).
        half_period_s: Option<f32>,
        /// Steps so far in this trial, this one included.
        steps: u32,
    },
    /// A Poincaré section was crossed and foot placement decided.
    Section {
        /// Which section.
        section: Section,
        /// The mid-step state x = (d, ḋ), m and m/s.
        x: [f32; 2],
        /// What the foot placement chose (for the 3-link robot, nothing learned: θ_act 0).
        decision: Decision,
    },
    /// The trial ended.
    TrialEnded {
        /// Why.
        outcome: Outcome,
        /// Steps taken.
        steps: u32,
        /// Accumulated reward.
        total_reward: f32,
    },
    /// The safety gate latched a fault (reported once).
    Fault(Fault),
}

/// What a tick returns.
#[derive(Debug, Clone, PartialEq)]
pub struct TickOutput {
    /// The command for the motors.
    pub command: Command,
    /// What happened in this tick, in order.
    pub events: Vec<Event, 4>,
}

/// Torque-off, nothing happened: a tick's output before it is filled.
impl Default for TickOutput {
    fn default() -> Self {
        TickOutput {
            command: Command::TorqueOff,
            events: Vec::new(),
        }
    }
}

/// The controller's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// No trial running: torque off.
    Idle,
    /// Walking a trial.
    Walking,
    /// A trial ended: torque off until the next [`Controller::start_trial`].
    Ended(Outcome),
}

/// Intermediates of the last tick, for logs and plots.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Telemetry {
    /// Phase φ, rad.
    pub phase_rad: f32,
    /// Frequency estimate ω̂, rad/s.
    pub omega_hat_rad_s: f32,
    /// Desired joint angles, rad, [`Joint::ALL`] order.
    pub desired_rad: [f32; 4],
    /// Commanded torques, N·m.
    pub torques: JointTorques,
    /// Joints whose torque was limited.
    pub saturated: [bool; 4],
    /// θ_act per leg in force, rad.
    pub theta_act_rad: [f32; 2],
    /// The joints as the tick estimated them for its time, [`Joint::ALL`] order.
    pub joints: [JointState; 4],
}

/// Why [`Controller::start_trial`] refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartError {
    /// A fault is latched; [`Controller::reset_fault`] first.
    Faulted(FaultCode),
}

// Debounced foot switch.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Debounce {
    initialised: bool,
    state: bool,
    run: u8,
}

// A debounced foot-switch event.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ContactEdge {
    // The first reading of a trial: the state, with no edge.
    Initial(bool),
    // Open → closed.
    Closed,
    // Closed → open.
    Opened,
}

impl Debounce {
    // The debounced edge this reading completes, if any.
    fn update(&mut self, raw: bool, ticks: u8) -> Option<ContactEdge> {
        if !self.initialised {
            *self = Debounce {
                initialised: true,
                state: raw,
                run: 0,
            };
            return Some(ContactEdge::Initial(raw));
        }
        if raw == self.state {
            self.run = 0;
            return None;
        }
        self.run = self.run.saturating_add(1);
        if self.run >= ticks.max(1) {
            self.state = raw;
            self.run = 0;
            return Some(if raw {
                ContactEdge::Closed
            } else {
                ContactEdge::Opened
            });
        }
        None
    }
}

/// The controller, generic over its foot placement (a [`crate::learner::Learner`], a
/// [`crate::learner::PolicyOnly`], or [`FixedPlacement`]).
pub struct Controller<P> {
    config: ControllerConfig,
    placement: P,
    gate: SafetyGate,
    oscillator: Oscillator,
    mode: Mode,
    theta_act_rad: [f32; 2],
    debounce: [Debounce; 2],
    // When each foot last left the ground (debounced), `None` while it is down or unknown.
    lifted_at: [Option<Instant>; 2],
    last_tick: Option<Instant>,
    last_touchdown: Option<Instant>,
    // The leg of the last counted touchdown: the next one must be the other leg's.
    last_touchdown_leg: Option<Leg>,
    steps: u32,
    total_reward: f32,
    sections_in_trial: u32,
    telemetry: Telemetry,
    // The joints' and the hip's state at the tick's time, from the readings.
    estimator: Estimator,
}

impl<P: FootPlacement> Controller<P> {
    /// A controller in [`Mode::Idle`].
    pub fn new(config: ControllerConfig, placement: P) -> Self {
        Controller {
            config,
            placement,
            gate: SafetyGate::new(config.safety),
            oscillator: Oscillator::new(config.oscillator),
            mode: Mode::Idle,
            theta_act_rad: [0.0; 2],
            debounce: [Debounce::default(); 2],
            lifted_at: [None; 2],
            last_tick: None,
            last_touchdown: None,
            last_touchdown_leg: None,
            steps: 0,
            total_reward: 0.0,
            sections_in_trial: 0,
            telemetry: Telemetry::default(),
            estimator: Estimator::new(config.estimator, config.control_period_s),
        }
    }

    /// The state estimator (its age estimate, its gains).
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// The foot placement (the learner).
    pub fn placement(&self) -> &P {
        &self.placement
    }

    /// The foot placement, mutably (loading parameters between trials).
    pub fn placement_mut(&mut self) -> &mut P {
        &mut self.placement
    }

    /// The oscillator.
    pub fn oscillator(&self) -> &Oscillator {
        &self.oscillator
    }

    /// The oscillator, mutably (restoring its learned state).
    pub fn oscillator_mut(&mut self) -> &mut Oscillator {
        &mut self.oscillator
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<Fault> {
        self.gate.fault()
    }

    /// Steps in the current (or last) trial.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Reward accumulated in the current (or last) trial.
    pub fn total_reward(&self) -> f32 {
        self.total_reward
    }

    /// Intermediates of the last tick.
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    /// The terms of eq. (8) of the last tick that commanded torques: θ_d, and k and b for the
    /// stance of its phase. For a drive that runs the servo itself (`hal::robot::apply_servo`):
    /// the same law, the same gains in the same units, at the drive's rate.
    pub fn servo_terms(&self) -> ServoTerms {
        let stance = FiveLinkPattern::stance_leg(self.telemetry.phase_rad);
        let gains = Joint::ALL.map(|j| self.config.servo.gains(j, stance));
        ServoTerms {
            target_rad: self.telemetry.desired_rad,
            k_nm_per_rad: gains.map(|g| g.k_nm_per_rad),
            b_nm_s_per_rad: gains.map(|g| g.b_nm_s_per_rad),
        }
    }

    /// Starts a trial. Refused while a fault is latched.
    pub fn start_trial(&mut self, start: TrialStart) -> Result<(), StartError> {
        if let Some(fault) = self.gate.fault() {
            return Err(StartError::Faulted(fault.code));
        }
        self.oscillator.restart(start.phase_rad);
        self.placement.start_trial();
        self.theta_act_rad = start.theta_act_rad;
        self.debounce = [Debounce::default(); 2];
        self.lifted_at = [None; 2];
        self.last_tick = None;
        self.last_touchdown = None;
        // The trial starts in the stance of the leg the start phase says: its touchdown is
        // behind us, the other leg's is the next.
        self.last_touchdown_leg = Some(FiveLinkPattern::stance_leg(start.phase_rad));
        self.steps = 0;
        self.total_reward = 0.0;
        self.sections_in_trial = 0;
        self.estimator.restart();
        self.mode = Mode::Walking;
        Ok(())
    }

    /// Ends the current trial without a fall (an operator's stop, or the host's time limit).
    pub fn stop_trial(&mut self) {
        if self.mode == Mode::Walking {
            self.placement.end_trial(TrialEnd::Stopped);
            self.mode = Mode::Ended(Outcome::Stopped);
        }
    }

    /// Latches an emergency stop: torque off from the next tick until an operator clears it
    /// ([`reset_fault`](Self::reset_fault)). A trial under way ends, as at any fault: the
    /// events say so (the fault, then the trial's end), as a tick's would.
    #[must_use = "the fault and the trial's end are events to report"]
    pub fn emergency_stop(&mut self, now: Instant) -> Vec<Event, 4> {
        self.fault_from_outside(FaultCode::EmergencyStop, Source::Robot, now)
    }

    /// Latches a fault of the robot implementation (a drive fault, a bus error), as
    /// [`emergency_stop`](Self::emergency_stop) does.
    #[must_use = "the fault and the trial's end are events to report"]
    pub fn robot_error(&mut self, now: Instant) -> Vec<Event, 4> {
        self.fault_from_outside(FaultCode::RobotError, Source::Robot, now)
    }

    fn fault_from_outside(
        &mut self,
        code: FaultCode,
        source: Source,
        now: Instant,
    ) -> Vec<Event, 4> {
        let mut events = Vec::new();
        self.latch(code, source, now, &mut events);
        events
    }

    // Latches `code` (the first fault stays the one reported) and, if it is the first, reports
    // it and ends a trial under way: a fall or a joint limit is the gait failing, and the
    // learner is punished as for a fall; anything else is not the policy's doing and the
    // option is dropped.
    fn latch(&mut self, code: FaultCode, source: Source, now: Instant, events: &mut Vec<Event, 4>) {
        if self.gate.fault().is_some() {
            return;
        }
        let fault = self.gate.trip(code, source, now);
        let _ = events.push(Event::Fault(fault));
        if self.mode == Mode::Walking {
            let end = if Recovery::of(code) == Recovery::AfterRest {
                let reward = self.config.gait.fall_reward;
                self.total_reward += reward;
                TrialEnd::Fell { reward }
            } else {
                TrialEnd::Stopped
            };
            self.end_trial(Outcome::Fault(code), end, events);
        }
    }

    /// Clears a latched fault, whatever it is: an operator's act (the runner's restart, the
    /// board's reset). The robot stays torque-off until a trial starts.
    pub fn reset_fault(&mut self) {
        self.gate.reset();
        if matches!(self.mode, Mode::Ended(Outcome::Fault(_))) {
            self.mode = Mode::Idle;
        }
    }

    /// After the rest between trials: clears a fault that the fault policy clears then
    /// ([`Recovery::AfterRest`]: a fall, a joint limit), so the next trial may start; refuses,
    /// and keeps latched, one that needs an operator. `Ok` with nothing latched.
    pub fn rearm(&mut self) -> Result<(), Fault> {
        self.gate.rearm()?;
        if matches!(self.mode, Mode::Ended(Outcome::Fault(_))) {
            self.mode = Mode::Idle;
        }
        Ok(())
    }

    /// One control tick at time `now`.
    pub fn tick(&mut self, now: Instant, sensors: &Sensors) -> TickOutput {
        let mut out = TickOutput::default();
        self.tick_into(now, sensors, &mut out);
        out
    }

    /// [`Controller::tick`] into the caller's `out` (its events cleared first), for a loop
    /// that keeps one: the output is not moved on return. On a Cortex-M4F that saves copying
    /// it (~170 instructions a tick; `firmware/qemu/count.sh`), as the board does.
    pub fn tick_into(&mut self, now: Instant, sensors: &Sensors, out: &mut TickOutput) {
        out.command = Command::TorqueOff;
        out.events.clear();
        let events = &mut out.events;

        // 1. Safety gate.
        if self.gate.fault().is_some() {
            return self.torque_off();
        }
        if let Some((code, source)) = self.gate.problem(now, sensors) {
            self.latch(code, source, now, events);
            return self.torque_off();
        }
        if self.mode != Mode::Walking {
            return self.torque_off();
        }
        // The state of now from readings measured earlier (over the bus: one period, at the
        // next tick, and whatever the robot adds).
        let Estimate { joints, hip } = self.estimator.estimate(now, sensors);

        let dt_s = match self.last_tick {
            Some(prev) => now
                .checked_duration_since(prev)
                .map_or(0.0, |d| seconds_f32(d.as_ticks()))
                .min(self.config.gait.max_tick_interval_s),
            None => self.config.control_period_s,
        };
        self.last_tick = Some(now);

        // 2. Gait events: touchdowns reset the oscillator (eqs. 1–4).
        let mut section = None;
        for leg in Leg::BOTH {
            let raw = sensors.contact(leg);
            let ticks = self.config.gait.contact_debounce_ticks;
            let lifted_at = match self.debounce[leg.index()].update(raw, ticks) {
                None | Some(ContactEdge::Initial(true)) => continue,
                // A foot in the air when the trial starts is in its swing from then on.
                Some(ContactEdge::Initial(false)) | Some(ContactEdge::Opened) => {
                    self.lifted_at[leg.index()] = Some(now);
                    continue;
                }
                Some(ContactEdge::Closed) => self.lifted_at[leg.index()].take(),
            };
            // A step needs a swing: a foot that lifts for a moment in double support and
            // comes down again has not stepped.
            let air_s = lifted_at.and_then(|t| {
                now.checked_duration_since(t)
                    .map(|d| seconds_f32(d.as_ticks()))
            });
            if air_s.is_none_or(|air| air < self.config.gait.min_air_time_s) {
                continue;
            }
            // Gait events alternate: a stance foot that bounces or slides and lands again is
            // not a step.
            if self.last_touchdown_leg == Some(leg) {
                continue;
            }
            self.last_touchdown_leg = Some(leg);
            let half_period_s = self.last_touchdown.and_then(|t| {
                now.checked_duration_since(t)
                    .map(|d| seconds_f32(d.as_ticks()))
            });
            self.last_touchdown = Some(now);
            self.steps += 1;
            let update = self.oscillator.on_touchdown(leg, half_period_s);
            section = section.or(update.section);
            let _ = events.push(Event::Touchdown {
                leg,
                half_period_s,
                steps: self.steps,
            });
        }

        // 3. Oscillator.
        section = self.oscillator.advance(dt_s).or(section);

        // 4. Trial termination: the reward's fall (Section III-A.3), then the step limit.
        if hip.z_m < self.config.gait.min_hip_height_m {
            let reward = self.config.gait.fall_reward;
            self.total_reward += reward;
            self.end_trial(Outcome::Fell, TrialEnd::Fell { reward }, events);
            return self.torque_off();
        }
        if self
            .config
            .gait
            .steps_per_trial
            .is_some_and(|limit| self.steps >= limit)
        {
            self.end_trial(Outcome::Success, TrialEnd::Stopped, events);
            return self.torque_off();
        }

        // 5. Poincaré section: choose θ_act for the swing leg, queue the transition to learn.
        if let Some(section) = section {
            let x = self.mid_step_state_of(&joints, section.stance_leg());
            let decision = match self.config.pattern {
                Pattern::FiveLink(_) => {
                    let reward = if self.sections_in_trial == 0 {
                        None
                    } else {
                        let r = self.config.gait.reward_per_half_cycle;
                        self.total_reward += r;
                        Some(r)
                    };
                    let d = self.placement.section(x, reward);
                    if !d.theta_act_rad.is_finite() {
                        self.latch(
                            FaultCode::NonFinite,
                            Source::Stage(Stage::Placement),
                            now,
                            events,
                        );
                        return self.torque_off();
                    }
                    self.theta_act_rad[section.swing_leg().index()] = d.theta_act_rad;
                    d
                }
                Pattern::ThreeLink(_) => Decision::fixed(0.0),
            };
            self.sections_in_trial += 1;
            let _ = events.push(Event::Section {
                section,
                x: [x[0], x[1]],
                decision,
            });
        } else {
            // A tick without a section: a bounded slice of the learner's deferred updates.
            self.placement.work();
        }

        // 6. Trajectory.
        let phase_rad = self.oscillator.phase_rad();
        let desired_rad = match &self.config.pattern {
            Pattern::FiveLink(p) => p.desired(phase_rad, self.theta_act_rad),
            Pattern::ThreeLink(p) => p.desired(phase_rad),
        };

        let topology = self.config.topology;
        if any_present_non_finite(&desired_rad, topology) {
            self.latch(
                FaultCode::NonFinite,
                Source::Stage(Stage::Trajectory),
                now,
                events,
            );
            return self.torque_off();
        }

        // 7. Servo.
        let stance = FiveLinkPattern::stance_leg(phase_rad);
        let servo = self
            .config
            .servo
            .torques(desired_rad, &joints, stance, topology);
        if servo.any_non_finite()
            || any_present_non_finite(&Joint::ALL.map(|j| servo.torques.get(j)), topology)
        {
            self.latch(
                FaultCode::NonFinite,
                Source::Stage(Stage::Servo),
                now,
                events,
            );
            return self.torque_off();
        }
        self.telemetry = Telemetry {
            phase_rad,
            omega_hat_rad_s: self.oscillator.omega_hat_rad_s(),
            desired_rad,
            torques: servo.torques,
            saturated: servo.saturated,
            theta_act_rad: self.theta_act_rad,
            joints,
        };
        self.estimator
            .commanded(Joint::ALL.map(|j| servo.torques.get(j)));
        out.command = Command::Torques(servo.torques);
    }

    /// x = (d, ḋ) from the stance leg's joints (module doc).
    pub fn mid_step_state(&self, sensors: &Sensors, stance: Leg) -> State {
        self.mid_step_state_of(&sensors.joints.map(|s| s.value), stance)
    }

    // x = (d, ḋ) from `joints` in [`Joint::ALL`] order.
    fn mid_step_state_of(&self, joints: &[JointState; 4], stance: Leg) -> State {
        let g = self.config.geometry;
        let hip = joints[Joint::hip(stance).index()];
        let knee = if self.config.topology.has(Joint::knee(stance)) {
            joints[Joint::knee(stance).index()]
        } else {
            JointState::default()
        };
        let shin_angle = hip.angle_rad + knee.angle_rad;
        let shin_rate = hip.velocity_rad_s + knee.velocity_rad_s;
        let d = -(g.thigh_m * libm::sinf(hip.angle_rad) + g.shin_m * libm::sinf(shin_angle));
        let d_dot = -(g.thigh_m * libm::cosf(hip.angle_rad) * hip.velocity_rad_s
            + g.shin_m * libm::cosf(shin_angle) * shin_rate);
        crate::learner::state(d, d_dot)
    }

    fn end_trial(&mut self, outcome: Outcome, end: TrialEnd, events: &mut Vec<Event, 4>) {
        self.placement.end_trial(end);
        self.mode = Mode::Ended(outcome);
        let _ = events.push(Event::TrialEnded {
            outcome,
            steps: self.steps,
            total_reward: self.total_reward,
        });
    }

    // The tick ends torque-off (its output's command is torque-off until the servo's torques
    // are all good).
    fn torque_off(&mut self) {
        self.telemetry.torques = JointTorques::ZERO;
        self.estimator.commanded([0.0; 4]);
    }
}

/// Whether a value of a joint `topology` has, in [`Joint::ALL`] order, is NaN or infinite.
/// Over all four without stopping early: a fixed count, no branch per joint.
fn any_present_non_finite(values: &[f32; 4], topology: Topology) -> bool {
    Joint::ALL.iter().fold(false, |bad, &j| {
        bad | (topology.has(j) & !values[j.index()].is_finite())
    })
}

/// `us` microseconds in seconds, as `us as f32 * 1e-6`. Below 2³² µs (71 minutes) the
/// conversion goes through `u32`, one instruction on a Cortex-M4F, where a `u64` takes a
/// soft-float call (~33 instructions); the value is the same, both conversions rounding the
/// same integer to the nearest f32.
#[inline]
fn seconds_f32(us: u64) -> f32 {
    let value = match u32::try_from(us) {
        Ok(small) => small as f32,
        Err(_) => u64_to_f32(us),
    };
    value * 1.0e-6
}

// Out of line, so that the compiler does not compute the soft-float conversion on every call
// and pick its result only when needed (it did: a `select` of both).
#[cold]
#[inline(never)]
fn u64_to_f32(value: u64) -> f32 {
    value as f32
}

/// Foot placement by a constant knee target: no learning. For the 3-link robot (which has no
/// knees) and for hand-tuned gaits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixedPlacement {
    /// θ_act, rad.
    pub theta_act_rad: f32,
}

impl FootPlacement for FixedPlacement {
    fn start_trial(&mut self) {}
    fn section(&mut self, _x: State, _reward: Option<f32>) -> Decision {
        Decision::fixed(self.theta_act_rad)
    }
    fn end_trial(&mut self, _end: TrialEnd) {}
    fn policy_mean(&self, _x: State) -> f32 {
        self.theta_act_rad
    }
    // Nothing is learned.
    fn work(&mut self) {}
}

#[cfg(test)]
mod tests;
