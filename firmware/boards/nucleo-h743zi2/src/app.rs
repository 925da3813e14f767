//! The tick and the trial manager: the bus, the controller, the fault policy, the trials with
//! the save between them (persist.rs).

use super::*;
use crate::persist;

impl App {
    pub(crate) fn tick(&mut self) {
        let cycles = cortex_m::peripheral::DWT::cycle_count();
        let now = self.clock.at(cycles);
        let can = self.bus.can_mut();
        (can.tick_us, can.tick_cycles) = (now.as_ticks(), cycles);
        if self.bus.poll(now).is_err() {
            self.bus_errors = self.bus_errors.wrapping_add(1);
            if self.bus_errors.is_power_of_two() {
                defmt::warn!("CAN receive errors: {}", self.bus_errors);
            }
        }
        self.load_blob();
        if let Some(clear) = self.bus.take_clear_request() {
            self.on_clear(now, clear);
        }
        let losses = self.bus.can_mut().rx.losses();
        let (start, reported) = self.rx_losses.get_or_insert((losses, losses.lost()));
        if losses.lost() > *reported {
            *reported = losses.lost();
            defmt::warn!(
                "CAN receive since start: {} FIFO overruns, {} frames dropped from full queues",
                losses.fifo_overruns - start.fifo_overruns,
                losses.queue_overflows - start.queue_overflows
            );
            if losses.lost() - start.lost() > RX_LOSS_LIMIT {
                // Readings were lost: the bus is not fit to walk on. The heartbeat says why.
                self.rx_fault = true;
                for event in &self.controller.robot_error(now) {
                    log_event(event);
                }
            }
        }

        let command = match read_sensors_into(&mut self.bus, &mut self.sensors) {
            Ok(()) => {
                if self.clearing.is_some() {
                    self.finish_clear();
                }
                self.controller.tick_into(now, &self.sensors, &mut self.out);
                for event in &self.out.events {
                    log_event(event);
                }
                self.out.command
            }
            Err(_) => {
                if self.clearing.is_some_and(|until| now >= until) {
                    self.clearing = None;
                    defmt::warn!("clear: the readings did not come clean within 20 ms; latched");
                }
                // An emergency stop or a drive's fault: latched by the controller, which ends
                // the trial as at any fault.
                let events = if self.bus.emergency_stop().is_some() {
                    self.controller.emergency_stop(now)
                } else {
                    self.controller.robot_error(now)
                };
                for event in &events {
                    log_event(event);
                }
                Command::TorqueOff
            }
        };
        if apply(&mut self.bus, &command).is_err() {
            for event in &self.controller.robot_error(now) {
                log_event(event);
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
        self.trial_limit(now);
        self.save_between_trials();
        self.next_trial(now, &command);
        self.watchdog.feed();
    }

    // The tool's CLEAR: the bus client's e-stop at once; a fault that waits for an operator, if
    // the clear names it, once the readings are clean (`finish_clear`).
    fn on_clear(&mut self, now: Instant, clear: ClearRepr) {
        if clear.emergency_stop && self.bus.emergency_stop().is_some() {
            self.bus.clear_emergency_stop();
            defmt::info!("clear: emergency stop cleared");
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
            defmt::info!(
                "clear: {} cleared; rest, then a trial",
                fault.code.description()
            );
        }
    }

    // A complete blob from the bus: a policy for the learner to go on from, loaded only
    // between trials and with no save under way, checked before it is written.
    fn load_blob(&mut self) {
        let Some((kind, blob)) = self.bus.blob() else {
            return;
        };
        if self.controller.mode() == Mode::Walking || persist::busy() {
            return;
        }
        if kind == BlobKind::LearnedState {
            let policy = &mut self.controller.placement_mut().models_mut().policy;
            match params::decode(blob, self.fingerprint, Target::Policy(policy)) {
                Ok(loaded) => {
                    // Saved with the next trial's end, as everything the learner holds.
                    self.unsaved = true;
                    defmt::info!(
                        "policy loaded over the bus: {} bytes, {} trials; the learner goes on from it",
                        blob.len(),
                        loaded.trials
                    );
                }
                Err(e) => defmt::error!(
                    "policy over the bus refused ({}), the learner's stays",
                    defmt::Debug2Format(&e)
                ),
            }
        } else {
            defmt::warn!("blob of kind {} ignored", kind.code());
        }
        self.bus.release_blob();
    }

    // A trial that neither falls nor reaches the step limit is stopped after 60 s, as `learn`
    // and the Linux runner stop theirs.
    fn trial_limit(&mut self, now: Instant) {
        if self.controller.mode() != Mode::Walking {
            self.trial_since = None;
            return;
        }
        let since = *self.trial_since.get_or_insert(now);
        if now
            .checked_duration_since(since)
            .is_some_and(|d| d >= Duration::from_ticks(TRIAL_LIMIT_US))
        {
            self.controller.stop_trial();
            self.trial_since = None;
            defmt::info!("trial stopped at the time limit");
        }
    }

    // Between trials (torque off, the learner's updates finished at the trial's end): the
    // learner's state goes to flash, in thread mode (persist.rs); the next trial waits for it.
    fn save_between_trials(&mut self) {
        if self.controller.mode() == Mode::Walking {
            // A trial under way changes what the learner holds.
            self.unsaved = true;
            return;
        }
        if let Some(result) = persist::take_result() {
            match result {
                Ok(record) => defmt::info!(
                    "learner saved: record {} in slot {}, {} bytes",
                    record.sequence,
                    record.slot,
                    record.len
                ),
                Err(e) => defmt::error!(
                    "learner not saved ({}); the last saved state stays",
                    defmt::Debug2Format(&e)
                ),
            }
            return;
        }
        if !self.unsaved || persist::busy() {
            return;
        }
        let learner = self.controller.placement_mut();
        learner.finish_work();
        let usage = learner.map_usage();
        if usage.unstored_updates > 0 {
            defmt::warn!(
                "sparse map full: {} of {} fields, {} field updates skipped",
                usage.stored,
                usage.capacity,
                usage.unstored_updates
            );
        }
        let trials = learner.trials();
        let oscillator = self.controller.oscillator().state();
        if persist::request(trials, oscillator) {
            self.unsaved = false;
        }
    }

    // Torque off for REST_MS between trials; then the fault policy (`Recovery`) decides: a fall
    // or a joint limit clears, anything else (stale or non-finite readings, a drive or bus
    // error, an emergency stop) holds torque off until an operator clears it (the tool's
    // CLEAR) or resets the board.
    fn next_trial(&mut self, now: Instant, command: &Command) {
        if self.controller.mode() == Mode::Walking || !matches!(command, Command::TorqueOff) {
            self.off_since = None;
            return;
        }
        let since = *self.off_since.get_or_insert(now);
        let rested = now
            .checked_duration_since(since)
            .is_some_and(|d| d >= Duration::from_ticks(REST_MS * 1_000));
        if !(rested
            && self.config_ok
            && !self.unsaved
            && !persist::busy()
            && self.bus.emergency_stop().is_none())
        {
            return;
        }
        if self.controller.rearm().is_err() {
            return;
        }
        let start = TrialStart {
            phase_rad: 0.0,
            theta_act_rad: [0.0, 0.0],
        };
        if self.controller.start_trial(start).is_ok() {
            defmt::info!("trial {} starts", self.controller.placement().trials());
        }
        self.off_since = None;
    }
}

pub(crate) fn log_event(event: &Event) {
    match *event {
        Event::Touchdown { leg, steps, .. } => {
            defmt::debug!("touchdown leg {} step {}", leg.index(), steps)
        }
        Event::Section { x, decision, .. } => defmt::debug!(
            "section x = ({}, {}), theta_act {}",
            x[0],
            x[1],
            decision.theta_act_rad
        ),
        Event::TrialEnded { steps, .. } => defmt::info!("trial ended after {} steps", steps),
        Event::Fault(f) => defmt::warn!("fault latched: {}", f.code.description()),
    }
}
