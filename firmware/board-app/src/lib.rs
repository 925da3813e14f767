//! # What a Footfall board runs over its bus, without its hardware
//!
//! Both boards (NUCLEO-F446RE with a policy, NUCLEO-H743ZI2 learning) run the same 1 kHz tick
//! over footfall-hal's bus client; this crate is that tick, with nothing of a chip in it: no
//! interrupt, no peripheral, no heap. A board reads its clock, hands its time to the bus
//! driver and calls [`App::tick`] with its [`Board`]: what differs between boards (the
//! watchdog, the receive path's loss counters, where the learner's state is saved). The host
//! runs the same code against the simulator's bus nodes (tests/tests/board_learns_as_learn.rs).
//!
//! ```text
//! tick(now):
//!   bus      BusRobot::poll(now): the frames received; heartbeat, blob status
//!   blob     a complete policy blob → checked, then loaded (no trial under way, no save)
//!   clear    the tool's CLEAR: the e-stop latch at once, a fault that waits for an operator
//!            once the readings are clean (within 20 ms)
//!   losses   a frame lost on receive since the first tick → fault (BusError), torque off
//!   limit    a trial that has walked Timing::trial_limit_us is stopped (as `learn` stops it)
//!   control  read_sensors → Controller::tick (safety, oscillator, placement, trajectory, servo)
//!   command  apply: one COMMAND frame (packed torques, or torque-off)
//!   save     between trials: the placement's updates finished, its state saved (Board)
//!   trials   after Timing::rest_ms torque-off (the operator re-seats the robot), the next
//!            trial starts if the fault policy re-arms (`Controller::rearm`: after a fall or a
//!            joint limit), on a cycle whose COMMAND the boom board answers
//!   watchdog fed (Board::feed_watchdog): a tick that stops coming resets the board
//! ```
//!
//! [`persist`] saves the learner's state into a `FlashStore` and loads it back.
#![no_std]

pub mod h743;
mod log;
pub mod persist;

use core::borrow::BorrowMut;

use footfall_firmware::controller::{Controller, Event, Mode, Outcome, TickOutput, TrialStart};
use footfall_firmware::learner::{FootPlacement, Learner, Models, Policy};
use footfall_firmware::oscillator::OscillatorState;
use footfall_firmware::params::{self, Target};
use footfall_firmware::profile::TRIAL_TIME_LIMIT_S;
use footfall_firmware::rfwr::{FieldStorage, PoolUsage};
use footfall_firmware::safety::Recovery;
use footfall_firmware::store::{Record, StoreError};
use footfall_hal::bus::{BusRobot, StampedReceive};
use footfall_hal::drives::client::DriveSet;
use footfall_hal::protocol::segmented::BlobKind;
use footfall_hal::protocol::{ClearRepr, ErrorCode};
use footfall_hal::robot::{apply, read_sensors_into};
use footfall_hal::rx::RxLosses;
use footfall_hal::types::{Command, Duration, Instant, Sample, Sensors, Topology};

use crate::log::{debug, debug2, error, info, warning};

/// The trials' times.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    /// Torque-off time between trials, ms: the operator (or the simulator's boom node) puts
    /// the robot back in the initial posture meanwhile.
    pub rest_ms: u64,
    /// The longest trial, µs; `None`: a trial ends only at a fall, a fault or the step limit.
    pub trial_limit_us: Option<u64>,
}

impl Timing {
    /// Learning (the NUCLEO-H743ZI2): 2 s of rest, as the simulator's node waits, and trials
    /// of at most [`TRIAL_TIME_LIMIT_S`], as `learn` and the Linux runner stop theirs.
    pub const LEARNING: Timing = Timing {
        rest_ms: 2_000,
        trial_limit_us: Some(TRIAL_TIME_LIMIT_S as u64 * 1_000_000),
    };
    /// A policy walking (the NUCLEO-F446RE): 2 s of rest, no time limit.
    pub const POLICY: Timing = Timing {
        rest_ms: 2_000,
        trial_limit_us: None,
    };
}

/// How long an operator's clear waits for readings with no e-stop and no drive fault, µs: a
/// drive's feedback computed before it heard the `CLEAR` may still carry its fault bit.
pub const CLEAR_SETTLE_US: u64 = 20_000;
/// Frames lost on receive (FIFO overruns and full queues) a board tolerates before it treats
/// its bus as broken: a fault with torque off, like a bus error (0: every frame counts).
pub const RX_LOSS_LIMIT: u32 = 0;

/// What differs between the boards, for [`App::tick`]: the driver `C` and the placement `P`
/// are the board's.
pub trait Board<C, P> {
    /// Feeds the watchdog: called at the end of every tick, and nowhere else.
    fn feed_watchdog(&mut self);
    /// The receive path's losses so far (FIFO overruns, full queues), over every bus.
    fn rx_losses(&mut self, can: &mut C) -> RxLosses;
    /// Each event of the controller as it happens (the app logs them too).
    fn event(&mut self, _event: &Event) {}
    /// Whether a save asked for is still under way: no trial starts and no blob loads meanwhile.
    fn save_busy(&self) -> bool {
        false
    }
    /// The result of a save finished since the last call, once.
    fn take_save_result(&mut self) -> Option<Result<Record, StoreError>> {
        None
    }
    /// Asks for the placement's state saved as it is after `trials` trials, with the
    /// oscillator's state; its updates are finished. `false`: not taken, ask again. A board
    /// that saves nothing takes it at once.
    fn request_save(&mut self, _placement: &P, _trials: u32, _oscillator: OscillatorState) -> bool {
        true
    }
}

/// A placement a blob from the bus can replace the policy of: the learner, or a board's
/// policy.
pub trait Replaceable: FootPlacement {
    /// The policy a blob is decoded into.
    fn policy_mut(&mut self) -> &mut Policy;
    /// Trials run, if the placement counts them (a learner).
    fn trials(&self) -> Option<u32> {
        None
    }
    /// At a trial's end, before the save: finishes the updates under way; how full a sparse
    /// map is, if there is one.
    fn finish_trial_work(&mut self) -> Option<PoolUsage> {
        None
    }
    /// Before a trial starts: a learner's exploration noise for trial N drawn from (seed,
    /// N − 1) alone, as `learn` and the Linux runner draw it, so that a board that loaded its
    /// state from flash explores as a run that never stopped.
    fn reseed(&mut self) {}
}

impl<S: BorrowMut<Models<F>>, F: FieldStorage<4, 2>> Replaceable for Learner<S, F> {
    fn policy_mut(&mut self) -> &mut Policy {
        &mut self.models_mut().policy
    }

    fn trials(&self) -> Option<u32> {
        Some(Learner::trials(self))
    }

    fn finish_trial_work(&mut self) -> Option<PoolUsage> {
        self.finish_work();
        Some(self.map_usage())
    }

    fn reseed(&mut self) {
        self.set_trials(Learner::trials(self));
    }
}

/// What a board knows at start-up.
#[derive(Debug, Clone, Copy)]
pub struct Setup {
    /// The trials' times.
    pub timing: Timing,
    /// The fingerprint of the configuration, which a blob must carry.
    pub fingerprint: u32,
    /// Whether the board's configuration lets it walk (the drives' torque limits, its
    /// filters): no trial starts otherwise.
    pub config_ok: bool,
    /// Whether the placement has a policy to walk with (a board's embedded policy that
    /// checked); a blob loaded from the bus gives it one.
    pub policy_ok: bool,
}

/// The tick and the trial manager over the bus robot (crate doc).
pub struct App<C: StampedReceive, B, D: DriveSet, P> {
    bus: BusRobot<C, B, D>,
    controller: Controller<P>,
    setup: Setup,
    off_since: Option<Instant>,
    trial_since: Option<Instant>,
    // A trial ended (or a policy loaded) since the last save: saved before the next trial.
    unsaved: bool,
    bus_errors: u32,
    // The receive path's losses at the first tick (what was lost while the board started,
    // before its interrupts ran, does not count) and the count last reported.
    rx_losses: Option<(RxLosses, u32)>,
    // Whether the latched fault came from a frame lost on receive (the heartbeat says BusError).
    rx_fault: bool,
    // An operator's clear waiting for clean readings, until then.
    clearing: Option<Instant>,
    // The hip's newest reading's stamp, and whether it came since the last tick: the boom
    // answered the last COMMAND but one, so it answers the next.
    hip_stamp: Instant,
    boom_fresh: bool,
    // The tick's snapshot and output, kept and filled in place: moving them on each return
    // cost ~800 instructions a tick on a Cortex-M4F (firmware/qemu/count.sh).
    sensors: Sensors,
    out: TickOutput,
}

impl<C, B, D, P> App<C, B, D, P>
where
    C: StampedReceive,
    B: AsRef<[u8]> + AsMut<[u8]>,
    D: DriveSet,
    P: Replaceable,
{
    /// The app over `bus`, torque off; the first trial starts after a rest.
    pub fn new(bus: BusRobot<C, B, D>, controller: Controller<P>, setup: Setup) -> Self {
        App {
            bus,
            controller,
            setup,
            off_since: None,
            trial_since: None,
            unsaved: false,
            bus_errors: 0,
            rx_losses: None,
            rx_fault: false,
            clearing: None,
            hip_stamp: Instant::from_ticks(0),
            boom_fresh: false,
            sensors: Sensors {
                now: Instant::from_ticks(0),
                topology: Topology::HipsAndKnees,
                joints: [Sample::default(); 4],
                contacts: [Sample::default(); 2],
                hip: Sample::default(),
            },
            out: TickOutput::default(),
        }
    }

    /// The bus client.
    pub fn bus(&self) -> &BusRobot<C, B, D> {
        &self.bus
    }

    /// The bus client, mutably (a board stamps its driver with the tick's time).
    pub fn bus_mut(&mut self) -> &mut BusRobot<C, B, D> {
        &mut self.bus
    }

    /// The controller.
    pub fn controller(&self) -> &Controller<P> {
        &self.controller
    }

    /// One tick at `now` (crate doc).
    pub fn tick(&mut self, now: Instant, board: &mut impl Board<C, P>) {
        if self.bus.poll(now).is_err() {
            self.bus_errors = self.bus_errors.wrapping_add(1);
            if self.bus_errors.is_power_of_two() {
                warning!("CAN receive errors: {}", self.bus_errors);
            }
        }
        let hip = self.bus.answer_stamps().1;
        self.boom_fresh = hip != self.hip_stamp;
        self.hip_stamp = hip;
        self.load_blob(board);
        if let Some(clear) = self.bus.take_clear_request() {
            self.on_clear(now, clear);
        }
        self.check_losses(now, board);
        self.trial_limit(now, board);

        let command = match read_sensors_into(&mut self.bus, &mut self.sensors) {
            Ok(()) => {
                if self.clearing.is_some() {
                    self.finish_clear();
                }
                self.controller.tick_into(now, &self.sensors, &mut self.out);
                for event in &self.out.events {
                    report(board, event);
                }
                self.out.command
            }
            Err(_) => {
                if self.clearing.is_some_and(|until| now >= until) {
                    self.clearing = None;
                    warning!("clear: the readings did not come clean within 20 ms; latched");
                }
                // An emergency stop or a drive's fault: latched by the controller, which ends
                // the trial as at any fault.
                let events = if self.bus.emergency_stop().is_some() {
                    self.controller.emergency_stop(now)
                } else {
                    self.controller.robot_error(now)
                };
                for event in &events {
                    report(board, event);
                }
                Command::TorqueOff
            }
        };
        if apply(&mut self.bus, &command).is_err() {
            for event in &self.controller.robot_error(now) {
                report(board, event);
            }
        }
        // The heartbeat says what is latched: a frame lost on receive as BusError, else the
        // gate's fault (what the tool's `clear` reads back).
        let code = match self.controller.fault() {
            None => ErrorCode::None,
            Some(_) if self.rx_fault => ErrorCode::BusError,
            Some(f) => ErrorCode::from(f.code),
        };
        self.bus.set_fault(code);
        self.save_between_trials(board);
        self.next_trial(now, &command, board);
        board.feed_watchdog();
    }

    // Frames lost on receive since the first tick: reported as they grow; beyond the limit
    // the bus is not fit to walk on.
    fn check_losses(&mut self, now: Instant, board: &mut impl Board<C, P>) {
        let losses = board.rx_losses(self.bus.can_mut());
        let (start, reported) = self.rx_losses.get_or_insert((losses, losses.lost()));
        if losses.lost() > *reported {
            *reported = losses.lost();
            warning!(
                "CAN receive since start: {} FIFO overruns, {} frames dropped from full queues",
                losses.fifo_overruns - start.fifo_overruns,
                losses.queue_overflows - start.queue_overflows
            );
            if losses.lost() - start.lost() > RX_LOSS_LIMIT {
                // Readings were lost. The heartbeat says why.
                self.rx_fault = true;
                for event in &self.controller.robot_error(now) {
                    report(board, event);
                }
            }
        }
    }

    // The tool's CLEAR: the bus client's e-stop at once; a fault that waits for an operator, if
    // the clear names it, once the readings are clean (`finish_clear`).
    fn on_clear(&mut self, now: Instant, clear: ClearRepr) {
        if clear.emergency_stop && self.bus.emergency_stop().is_some() {
            self.bus.clear_emergency_stop();
            info!("clear: emergency stop cleared");
        }
        let named = self
            .controller
            .fault()
            .is_some_and(|f| Recovery::of(f.code) == Recovery::Operator && clear.covers(f.code));
        if named {
            self.clearing = Some(now + Duration::from_ticks(CLEAR_SETTLE_US));
        }
    }

    // The readings are clean after a clear: the fault goes, the rest before the next trial
    // begins.
    fn finish_clear(&mut self) {
        self.clearing = None;
        if let Some(fault) = self.controller.fault() {
            self.controller.reset_fault();
            self.rx_fault = false;
            self.off_since = None;
            info!(
                "clear: {} cleared; rest, then a trial",
                fault.code.description()
            );
        }
    }

    // A complete blob from the bus: a policy for the placement (a learner goes on from it),
    // loaded only between trials and with no save under way, checked before it is written.
    fn load_blob(&mut self, board: &impl Board<C, P>) {
        let Some((kind, blob)) = self.bus.blob() else {
            return;
        };
        if self.controller.mode() == Mode::Walking || board.save_busy() {
            return;
        }
        if kind == BlobKind::LearnedState {
            let policy = self.controller.placement_mut().policy_mut();
            match params::decode(blob, self.setup.fingerprint, Target::Policy(policy)) {
                Ok(loaded) => {
                    self.setup.policy_ok = true;
                    // Saved before the next trial, as everything a learner holds.
                    self.unsaved = true;
                    info!(
                        "policy loaded over the bus: {} bytes, {} trials",
                        blob.len(),
                        loaded.trials
                    );
                }
                Err(e) => error!(
                    "policy over the bus refused ({}), the old one stays",
                    debug2(&e)
                ),
            }
        } else {
            warning!("blob of kind {} ignored", kind.code());
        }
        self.bus.release_blob();
    }

    // A trial that has walked the time limit is stopped before this tick's control, as `learn`
    // and the Linux runner stop theirs: it had its ticks.
    fn trial_limit(&mut self, now: Instant, board: &mut impl Board<C, P>) {
        if self.controller.mode() != Mode::Walking {
            self.trial_since = None;
            return;
        }
        let since = *self.trial_since.get_or_insert(now);
        let Some(limit_us) = self.setup.timing.trial_limit_us else {
            return;
        };
        if now
            .checked_duration_since(since)
            .is_some_and(|d| d >= Duration::from_ticks(limit_us))
        {
            self.controller.stop_trial();
            self.trial_since = None;
            info!("trial stopped at the time limit");
            let ended = Event::TrialEnded {
                outcome: Outcome::Stopped,
                steps: self.controller.steps(),
                total_reward: self.controller.total_reward(),
            };
            report(board, &ended);
        }
    }

    // Between trials (torque off, the placement's updates finished at the trial's end): its
    // state is saved (the board's `request_save`); the next trial waits for it.
    fn save_between_trials(&mut self, board: &mut impl Board<C, P>) {
        if self.controller.mode() == Mode::Walking {
            // A trial under way changes what a learner holds.
            self.unsaved = true;
            return;
        }
        if let Some(result) = board.take_save_result() {
            match result {
                Ok(record) => info!(
                    "learner saved: record {} in slot {}, {} bytes",
                    record.sequence, record.slot, record.len
                ),
                Err(e) => error!(
                    "learner not saved ({}); the last saved state stays",
                    debug2(&e)
                ),
            }
            return;
        }
        if !self.unsaved || board.save_busy() {
            return;
        }
        let placement = self.controller.placement_mut();
        if let Some(usage) = placement.finish_trial_work()
            && usage.unstored_updates > 0
        {
            warning!(
                "sparse map full: {} of {} fields, {} field updates skipped",
                usage.stored,
                usage.capacity,
                usage.unstored_updates
            );
        }
        let trials = placement.trials().unwrap_or(0);
        let oscillator = self.controller.oscillator().state();
        if board.request_save(self.controller.placement(), trials, oscillator) {
            self.unsaved = false;
        }
    }

    // Torque off for the rest between trials; then the fault policy (`Recovery`) decides: a
    // fall or a joint limit clears, anything else (stale or non-finite readings, a drive or bus
    // error, an emergency stop) holds torque off until an operator clears it (the tool's
    // CLEAR) or resets the board. A trial starts on a cycle whose COMMAND the boom board
    // answers (it answers every second one): the hip is read fresh in the trial's second tick
    // and every second one after, as on the simulator's nodes powered up for a trial.
    fn next_trial(&mut self, now: Instant, command: &Command, board: &impl Board<C, P>) {
        if self.controller.mode() == Mode::Walking || !matches!(command, Command::TorqueOff) {
            self.off_since = None;
            return;
        }
        let since = *self.off_since.get_or_insert(now);
        let rested = now
            .checked_duration_since(since)
            .is_some_and(|d| d >= Duration::from_ticks(self.setup.timing.rest_ms * 1_000));
        if !(rested
            && self.boom_fresh
            && self.setup.config_ok
            && self.setup.policy_ok
            && !self.unsaved
            && !board.save_busy()
            && self.bus.emergency_stop().is_none())
        {
            return;
        }
        if self.controller.rearm().is_err() {
            return;
        }
        self.controller.placement_mut().reseed();
        let start = TrialStart {
            phase_rad: 0.0,
            theta_act_rad: [0.0, 0.0],
        };
        if self.controller.start_trial(start).is_ok() {
            if let Some(n) = self.controller.placement().trials() {
                info!("trial {} starts", n);
            } else {
                info!("trial starts");
            }
        }
        self.off_since = None;
    }
}

// An event to the board, and to the log.
fn report<C, P>(board: &mut impl Board<C, P>, event: &Event) {
    board.event(event);
    match *event {
        Event::Touchdown { leg, steps, .. } => {
            debug!("touchdown leg {} step {}", leg.index(), steps)
        }
        Event::Section { x, decision, .. } => debug!(
            "section x = ({}, {}), theta_act {}",
            x[0], x[1], decision.theta_act_rad
        ),
        Event::TrialEnded { steps, .. } => info!("trial ended after {} steps", steps),
        Event::Fault(f) => warning!("fault latched: {}", f.code.description()),
    }
}
