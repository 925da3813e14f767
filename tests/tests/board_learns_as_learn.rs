//! The board's code learns over the bus as `footfall-sim learn --sensing bus --envelope none`
//! does.
//!
//! `footfall_board::App`, the tick and trial manager the NUCLEO-H743ZI2 runs, in the board's
//! configuration (`footfall_board::h743`: the learner over `SparseModels<3_524>`, 2 s of rest,
//! trials of at most 60 s, the learner saved into a `FlashStore` of bank 2's layout after each
//! trial, here in RAM), learns against the simulator's bus nodes (`footfall-sim can-node`'s
//! code, with its trial reset) on the in-memory bus, in lockstep: each tick's COMMAND is
//! answered before the next tick, and a frame is stamped with the time of the tick before it,
//! as the board's receive interrupt stamps a frame at its arrival. The reference is `learn`'s
//! own run of seed 1 through the bus's sensing (`SeedRun`), trial by trial: the steps, the
//! outcome, the reward, the trial's length in control periods, and at every Poincaré section
//! the state x = (d, ḋ) and the action θ_act, as f32 bits. The learner state saved in the
//! store loads back into a fresh pool with every field of `learn`'s learner, bit for bit.
//!
//! What is not the same, and why it does not matter (as for the Linux runner,
//! runner_learns_as_learn.rs): the board rests 2 s between trials with torque off while the
//! node puts the robot back on its initial step, and its clock runs on across trials; the
//! controller sees neither. The trial starts on a cycle whose COMMAND the boom board answers,
//! as on `learn`'s fresh nodes.

mod learn_reference;
mod runner_rig;

use embedded_storage::nor_flash::{ErrorType, NorFlash, NorFlashErrorKind, ReadNorFlash};
use footfall_board::h743::{self, BoardFields, BoardModels};
use footfall_board::persist::{self, MappedFlash};
use footfall_board::{App, Board, Setup, Timing};
use footfall_firmware::controller::{Controller, Event, Mode, Outcome};
use footfall_firmware::learner::Learner;
use footfall_firmware::oscillator::OscillatorState;
use footfall_firmware::profile::Profile;
use footfall_firmware::safety::Recovery;
use footfall_firmware::store::{FlashStore, Record, StoreError};
use footfall_hal::bus::{BusConfig, BusRobot, StampedReceive};
use footfall_hal::drives::client::FootfallOnly;
use footfall_hal::drives::description::RobotBus;
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::rx::RxLosses;
use footfall_hal::types::{Instant, Topology};
use footfall_sim::can_node::{CanNode, MemoryBus, MemoryBusError, MemoryFrame, MemoryPort};

use learn_reference::{Trial, assert_learned_something, bits, learn_trials, models_bits};

/// The seed: `learn`'s first default seed, the board's (`h743::RUN_SEED`).
const SEED: u64 = h743::RUN_SEED;
/// Trials compared: enough for the learner to have learned from several falls, few enough for
/// seconds of test.
const TRIALS: u32 = 10;
/// The control period, µs.
const PERIOD_US: u64 = 1_000;

/// The board's receive path on the host: the in-memory bus, each frame stamped with the time
/// of the tick before the one that reads it (the COMMAND it answers went out then), as the
/// board's receive interrupt stamps a frame at its arrival between two ticks.
struct HostCan {
    port: MemoryPort,
    previous_tick: Instant,
}

impl Can for HostCan {
    type Frame = MemoryFrame;
    type Error = MemoryBusError;

    fn transmit(&mut self, frame: &MemoryFrame) -> nb::Result<Option<MemoryFrame>, Self::Error> {
        self.port.transmit(frame)
    }

    fn receive(&mut self) -> nb::Result<MemoryFrame, Self::Error> {
        self.port.receive()
    }
}

impl StampedReceive for HostCan {
    fn receive_stamped(
        &mut self,
        now: Instant,
    ) -> nb::Result<(MemoryFrame, Option<Instant>), Self::Error> {
        let (frame, _) = self.port.receive_stamped(now)?;
        Ok((frame, Some(self.previous_tick)))
    }
}

/// Flash bank 2 of the STM32H743ZI in RAM: 32-byte words, each programmed once after an
/// erase (programming only clears bits), 128 KiB sectors erased whole.
struct RamBank(Vec<u8>);

impl ErrorType for RamBank {
    type Error = NorFlashErrorKind;
}

impl ReadNorFlash for RamBank {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), Self::Error> {
        let at = offset as usize;
        let src = self
            .0
            .get(at..at + bytes.len())
            .ok_or(NorFlashErrorKind::OutOfBounds)?;
        bytes.copy_from_slice(src);
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.0.len()
    }
}

impl NorFlash for RamBank {
    const WRITE_SIZE: usize = h743::WORD_BYTES;
    const ERASE_SIZE: usize = h743::SECTOR_BYTES;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), Self::Error> {
        let (from, to) = (from as usize, to as usize);
        if !from.is_multiple_of(Self::ERASE_SIZE) || !to.is_multiple_of(Self::ERASE_SIZE) {
            return Err(NorFlashErrorKind::NotAligned);
        }
        self.0
            .get_mut(from..to)
            .ok_or(NorFlashErrorKind::OutOfBounds)?
            .fill(0xFF);
        Ok(())
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), Self::Error> {
        let at = offset as usize;
        if !at.is_multiple_of(Self::WRITE_SIZE) || !bytes.len().is_multiple_of(Self::WRITE_SIZE) {
            return Err(NorFlashErrorKind::NotAligned);
        }
        let dst = self
            .0
            .get_mut(at..at + bytes.len())
            .ok_or(NorFlashErrorKind::OutOfBounds)?;
        for word in dst.chunks(Self::WRITE_SIZE) {
            // A word is programmed once after an erase (the H7's ECC refuses a second).
            assert!(word.iter().all(|&b| b == 0xFF), "a word programmed twice");
        }
        dst.copy_from_slice(bytes);
        Ok(())
    }
}

impl MappedFlash for RamBank {
    fn mapped(&self) -> &[u8] {
        &self.0
    }
}

type HostLearner = Learner<Box<BoardModels>, BoardFields>;

/// A trial under way: the cycle of its first tick, its sections (x, θ_act).
struct Running {
    start: u64,
    sections: Vec<([f32; 2], f32)>,
}

/// What the test's board does for the app: no watchdog, no losses; the save between trials at
/// once into the store; the trials as they run, from the events.
struct HostBoard {
    store: FlashStore<RamBank>,
    fingerprint: u32,
    saved: Option<Result<Record, StoreError>>,
    saves: u32,
    // The tick under way (its cycle, counted from 0).
    cycle: u64,
    running: Option<Running>,
    trials: Vec<Trial>,
}

impl Board<HostCan, HostLearner> for HostBoard {
    fn feed_watchdog(&mut self) {}

    fn rx_losses(&mut self, _: &mut HostCan) -> RxLosses {
        RxLosses {
            fifo_overruns: 0,
            queue_overflows: 0,
            received: 0,
        }
    }

    fn event(&mut self, event: &Event) {
        match *event {
            Event::Section { x, decision, .. } => {
                let running = self.running.as_mut().expect("a section in a trial");
                running.sections.push((x, decision.theta_act_rad));
            }
            Event::TrialEnded {
                outcome,
                steps,
                total_reward,
            } => {
                let Running { start, sections } =
                    self.running.take().expect("a trial ends that started");
                self.trials.push(Trial {
                    steps,
                    outcome: match outcome {
                        Outcome::Success => "Success".into(),
                        Outcome::Fell => "Fell".into(),
                        Outcome::Fault(code) => format!("{code:?}"),
                        Outcome::Stopped => "TimeLimit".into(),
                    },
                    reward_bits: total_reward.to_bits(),
                    periods: self.cycle - start,
                    sections: bits(sections.into_iter()),
                });
            }
            Event::Touchdown { .. } | Event::Fault(_) => {}
        }
    }

    fn take_save_result(&mut self) -> Option<Result<Record, StoreError>> {
        self.saved.take()
    }

    fn request_save(
        &mut self,
        learner: &HostLearner,
        trials: u32,
        oscillator: OscillatorState,
    ) -> bool {
        let result = persist::save(
            &mut self.store,
            learner.models(),
            oscillator,
            trials,
            self.fingerprint,
        );
        assert!(result.is_ok(), "save after trial {trials}: {result:?}");
        self.saved = Some(result);
        self.saves += 1;
        true
    }
}

/// What a board run leaves: its trials, the store it saved into, its learner's models as bits.
struct BoardRun {
    trials: Vec<Trial>,
    store: FlashStore<RamBank>,
    models: Vec<Option<Vec<u32>>>,
    fingerprint: u32,
}

/// The board's app in the H7's configuration (with `timing`, exploring as `learn`'s `seed`)
/// against the node, until `trials` trials have ended and been saved.
fn board_trials(seed: u64, trials: u32, timing: Timing) -> BoardRun {
    let profile = Profile::learning();
    let learner_config = profile.learner.with_run_seed(seed);
    let fingerprint = profile.fingerprint();
    let models = BoardModels::boxed(&learner_config).unwrap();
    let learner = Learner::new(learner_config, models).unwrap();
    let bus = MemoryBus::new();
    let can = HostCan {
        port: bus.port(),
        previous_tick: Instant::from_ticks(0),
    };
    let mut node: CanNode<MemoryPort> = runner_rig::node(bus.port());
    // Footfall's own robot, as the board's default build; blob storage as the board's.
    let robot: BusRobot<HostCan, Vec<u8>, FootfallOnly> = BusRobot::with_drive_set(
        can,
        BusConfig::with_robot(RobotBus::builtin(Topology::HipsAndKnees)),
        vec![0u8; 20 * 1024],
    );
    let setup = Setup {
        timing,
        fingerprint,
        config_ok: true,
        policy_ok: true,
    };
    let mut app = App::new(robot, Controller::new(profile.controller, learner), setup);
    let mut board = HostBoard {
        store: FlashStore::new(RamBank(vec![0xFF; h743::BANK_BYTES]), h743::LAYOUT).unwrap(),
        fingerprint,
        saved: None,
        saves: 0,
        cycle: 0,
        running: None,
        trials: Vec::new(),
    };
    // At most 60 s a trial and the rest, and the start.
    let max_cycles = u64::from(trials) * 65_000 + 5_000;
    for cycle in 0..max_cycles {
        if board.trials.len() == trials as usize && board.saves == trials {
            break;
        }
        board.cycle = cycle;
        let now = Instant::from_ticks((cycle + 1) * PERIOD_US);
        app.bus_mut().can_mut().previous_tick = Instant::from_ticks(cycle * PERIOD_US);
        let walking = app.controller().mode() == Mode::Walking;
        app.tick(now, &mut board);
        if !walking && app.controller().mode() == Mode::Walking {
            // The trial's first tick is the next one.
            board.running = Some(Running {
                start: cycle + 1,
                sections: Vec::new(),
            });
        }
        // Lockstep: the node answers this tick's COMMAND before the next tick.
        let mut answered = 0;
        for _ in 0..3 {
            answered += node.poll().unwrap();
            if answered > 0 {
                break;
            }
        }
        assert_eq!(answered, 1, "cycle {cycle}: the node answered no COMMAND");
    }
    assert_eq!(board.saves, trials, "a save after every trial");
    assert!(
        app.controller()
            .fault()
            .is_none_or(|f| Recovery::of(f.code) == Recovery::AfterRest),
        "the board latched {:?}",
        app.controller().fault()
    );
    BoardRun {
        models: models_bits(app.controller().placement().models()),
        trials: board.trials,
        store: board.store,
        fingerprint,
    }
}

/// Asserts that the board's trials are learn's, trial for trial; gives learn's trials and the
/// board's run.
fn same_trials(
    seed: u64,
    trials: u32,
    timing: Timing,
    time_limit_s: Option<f64>,
) -> (Vec<Trial>, BoardRun) {
    let started = std::time::Instant::now();
    let board = board_trials(seed, trials, timing);
    let board_s = started.elapsed().as_secs_f64();
    let (reference, learned) = learn_trials(seed, trials, time_limit_s);
    println!(
        "seed {seed}, {trials} trials: the board's code on the bus {board_s:.1} s, learn {:.1} s",
        started.elapsed().as_secs_f64() - board_s
    );
    for (n, (got, want)) in board.trials.iter().zip(&reference).enumerate() {
        assert_eq!(got, want, "trial {}: the board, then learn", n + 1);
    }
    assert_eq!(board.trials.len(), reference.len());
    assert!(
        board.models == learned,
        "the board's learner differs from learn's after {trials} trials"
    );
    (reference, board)
}

#[test]
fn the_board_learning_on_the_bus_runs_the_trials_learn_runs_and_saves_its_learner() {
    let (reference, mut board) = same_trials(SEED, TRIALS, h743::TIMING, None);
    assert_learned_something(&reference, SEED);

    // What the board saved after the last trial loads, as at its power-up, into a fresh pool:
    // learn's learner, every field, and the trial count.
    let config = Profile::learning().learner.with_run_seed(SEED);
    let mut loaded = BoardModels::boxed(&config).unwrap();
    let trials = persist::load(&mut board.store, board.fingerprint, &mut loaded);
    assert_eq!(trials, Some(TRIALS));
    assert!(
        models_bits(&loaded) == board.models,
        "the saved learner is not the board's"
    );
    let newest = board.store.newest().unwrap().unwrap();
    assert_eq!(newest.sequence, TRIALS, "a record per trial");
    assert!(newest.len <= h743::MAX_BLOB);
}

/// With a time limit shorter than most trials (1 s; three steps take about 1.1 s), trials end
/// by it, on both sides after the same number of periods, and learning goes on the same.
#[test]
fn trials_that_reach_the_time_limit_end_alike_on_the_board_and_in_learn() {
    const LIMITED: u32 = 6;
    let timing = Timing {
        trial_limit_us: Some(1_000_000),
        ..h743::TIMING
    };
    let (reference, _) = same_trials(SEED, LIMITED, timing, Some(1.0));
    let limited: Vec<_> = reference
        .iter()
        .filter(|t| t.outcome == "TimeLimit")
        .collect();
    assert!(
        limited.len() >= 2,
        "only {} trials reached the limit",
        limited.len()
    );
    assert!(limited.iter().all(|t| t.periods == 1000));
}

/// The target in full: the board's code learns each of `learn`'s five default seeds, 150
/// trials, as `learn --sensing bus --envelope none` does, trial for trial and field for field
/// (the pool of 3,524 lasts), and acquires where it does. Minutes even optimised, so not in the
/// ordinary run: `cargo test --release -p footfall-tests --test board_learns_as_learn --
/// --ignored --nocapture` (docs/measurements.md).
#[test]
#[ignore = "minutes: run with --release -- --ignored"]
fn the_board_learns_the_default_seeds_as_learn_does() {
    use footfall_sim::experiments::records::{ACQUISITION_RUN, first_run_of_successes};
    for seed in 1..=5 {
        let (reference, _) = same_trials(seed, 150, h743::TIMING, None);
        let succeeded: Vec<bool> = reference.iter().map(|t| t.outcome == "Success").collect();
        let acquisition = first_run_of_successes(&succeeded, ACQUISITION_RUN).map(|i| i + 1);
        println!(
            "seed {seed}: {} of 150 trials succeed, acquisition trial {acquisition:?}, on the board's code as in learn",
            succeeded.iter().filter(|&&s| s).count()
        );
        assert!(acquisition.is_some(), "seed {seed} does not acquire");
    }
}
