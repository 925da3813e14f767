//! The client's send side: what is due each poll (a displaced frame, the heartbeat, a blob
//! status, the drives' stops), torque-off, the e-stop it raises and clears, and the torques of
//! ODrive and MIT drives.

use super::*;

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> BusRobot<C, B, D> {
    pub(super) fn send_due(&mut self, now: Instant) -> Result<(), BusError<C::Error>> {
        if let Some(frame) = self.displaced.take() {
            match self.can.transmit(&frame) {
                Ok(None) => self.count_sent(),
                Ok(Some(other)) => {
                    self.count_sent();
                    self.displaced = Some(other);
                }
                Err(nb::Error::WouldBlock) => self.displaced = Some(frame),
                Err(nb::Error::Other(e)) => {
                    self.stats.transmit_dropped = self.stats.transmit_dropped.saturating_add(1);
                    return Err(BusError::Can(e));
                }
            }
        }
        // The controller's own e-stop is repeated while it is latched, for nodes that start
        // later (another node's e-stop is that node's to repeat).
        if let Some(stop) = self.emergency_stop
            && stop.source == Some(Node::Controller)
            && due(self.last_emergency_stop, now, EMERGENCY_STOP_REPEAT_US)
        {
            match self.transmit(Message::EmergencyStop(stop).emit()) {
                Ok(()) => self.last_emergency_stop = Some(now),
                Err(BusError::TransmitBusy) => {}
                Err(e) => return Err(e),
            }
        }
        // Foreign drives do not hear Footfall's e-stop: while any stop is latched, theirs is
        // sent for them at the same rate.
        if D::ENABLED
            && self.foreign
            && self.emergency_stop.is_some()
            && due(self.last_drive_stop, now, EMERGENCY_STOP_REPEAT_US)
        {
            self.send_drive_stops(now)?;
        }
        if due(self.last_heartbeat, now, self.config.heartbeat_period_us) {
            let heartbeat = Message::Heartbeat {
                node: Node::Controller,
                heartbeat: self.own_heartbeat(),
            };
            match self.transmit(heartbeat.emit()) {
                Ok(()) => {
                    self.last_heartbeat = Some(now);
                    self.heartbeat_sequence = self.heartbeat_sequence.wrapping_add(1);
                }
                // Queue full: try again at the next poll.
                Err(BusError::TransmitBusy) => {}
                Err(e) => return Err(e),
            }
        }
        if let Some(status) = self.pending_status
            && due(self.last_status, now, STATUS_MIN_INTERVAL_US)
        {
            match self.transmit(Message::BlobStatus(status).emit()) {
                Ok(()) => {
                    self.last_status = Some(now);
                    self.pending_status = None;
                }
                Err(BusError::TransmitBusy) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    pub(super) fn own_heartbeat(&self) -> HeartbeatRepr {
        let (state, code) = match (self.emergency_stop, self.fault) {
            (Some(stop), _) => (NodeState::EmergencyStop, stop.reason),
            (None, ErrorCode::None) if self.torque_on => (NodeState::Operational, ErrorCode::None),
            (None, ErrorCode::None) => (NodeState::Ready, ErrorCode::None),
            (None, code) => (NodeState::Fault, code),
        };
        HeartbeatRepr {
            state,
            code,
            sequence: self.heartbeat_sequence,
            rx_lost: u8::try_from(self.stats.receive_lost).unwrap_or(u8::MAX),
        }
    }

    pub(super) fn count_malformed(&mut self, e: protocol::Error) {
        self.stats.malformed = self.stats.malformed.saturating_add(1);
        self.stats.last_malformed = Some(e);
    }

    pub(super) fn count_sent(&mut self) {
        self.stats.frames_sent = self.stats.frames_sent.saturating_add(1);
    }

    pub(super) fn transmit(&mut self, raw: RawFrame) -> Result<(), BusError<C::Error>> {
        let frame: C::Frame = raw.to_can().ok_or(BusError::FrameType)?;
        let result = self.can.transmit(&frame);
        self.transmitted(result)
    }

    // A drive's frame, on its drive's bus: another bus may have a drive of the same identifier.
    pub(super) fn transmit_drive(&mut self, drive: &DriveFrame) -> Result<(), BusError<C::Error>> {
        let frame: C::Frame = drive.frame.to_can().ok_or(BusError::FrameType)?;
        let result = self.can.transmit_on(drive.bus, &frame);
        self.transmitted(result)
    }

    // What the driver said to a frame handed to it.
    #[inline(always)]
    fn transmitted(
        &mut self,
        result: nb::Result<Option<C::Frame>, C::Error>,
    ) -> Result<(), BusError<C::Error>> {
        match result {
            Ok(None) => {}
            Ok(Some(displaced)) => {
                // The driver made room by taking back a lower-priority frame: send it later.
                // If one is already waiting, keep the more urgent (lower identifier).
                if let Some(waiting) = self.displaced.take() {
                    self.stats.transmit_dropped = self.stats.transmit_dropped.saturating_add(1);
                    let keep = if raw_id(&waiting) <= raw_id(&displaced) {
                        waiting
                    } else {
                        displaced
                    };
                    self.displaced = Some(keep);
                } else {
                    self.displaced = Some(displaced);
                }
            }
            Err(nb::Error::WouldBlock) => return Err(BusError::TransmitBusy),
            Err(nb::Error::Other(e)) => return Err(BusError::Can(e)),
        }
        self.count_sent();
        Ok(())
    }

    pub(super) fn send_torque_off(&mut self) -> Result<(), BusError<C::Error>> {
        self.torque_on = false;
        if D::ENABLED && self.foreign {
            return self.send_foreign_torque_off();
        }
        self.transmit(Message::Command(CommandRepr::TORQUE_OFF).emit())
    }

    // The ODrive and MIT drives' torque-off, then the COMMAND if some joints have Footfall
    // drives. Out of line: the frames' buffer stays off the stack of Footfall's own robot.
    #[inline(never)]
    pub(super) fn send_foreign_torque_off(&mut self) -> Result<(), BusError<C::Error>> {
        let Some(drives) = self.drives.drives_mut() else {
            return Ok(());
        };
        let frames = drives.off_frames(self.now);
        let sent = self.transmit_all(&frames);
        // The COMMAND goes even if a drive's frame did not.
        if self.config.robot.any_footfall() {
            self.transmit(Message::Command(CommandRepr::TORQUE_OFF).emit())?;
        }
        sent
    }

    // The ODrive and MIT drives' own stop, for a latched e-stop they do not hear.
    #[cold]
    #[inline(never)]
    pub(super) fn send_drive_stops(&mut self, now: Instant) -> Result<(), BusError<C::Error>> {
        let Some(drives) = self.drives.drives_mut() else {
            return Ok(());
        };
        let frames = drives.stop_frames();
        self.last_drive_stop = Some(now);
        self.transmit_all(&frames)
    }

    // Sends `frames` in order; the first error, after trying them all.
    pub(super) fn transmit_all(&mut self, frames: &Frames) -> Result<(), BusError<C::Error>> {
        let mut first = Ok(());
        for frame in frames {
            if let Err(e) = self.transmit_drive(frame) {
                first = first.and(Err(e));
            }
        }
        first
    }

    /// Sends an `EMERGENCY_STOP` from the controller and torque-off, and latches the stop here
    /// too; [`BusRobot::poll`] repeats the frame every 100 ms while it is latched. If another
    /// stop is already latched, that one is kept (and sent).
    pub fn send_emergency_stop(&mut self, reason: ErrorCode) -> Result<(), BusError<C::Error>> {
        let stop = EmergencyStopRepr {
            source: Some(Node::Controller),
            // An e-stop always has a reason.
            reason: match reason {
                ErrorCode::None => ErrorCode::Gate(FaultCode::EmergencyStop),
                r => r,
            },
        };
        let stop = *self.emergency_stop.get_or_insert(stop);
        self.transmit(Message::EmergencyStop(stop).emit())?;
        self.last_emergency_stop = Some(self.now);
        if D::ENABLED && self.foreign {
            self.send_drive_stops(self.now)?;
        }
        self.send_torque_off()
    }

    /// The latched emergency stop, if any.
    pub fn emergency_stop(&self) -> Option<EmergencyStopRepr> {
        self.emergency_stop
    }

    /// Clears a latched emergency stop and the ODrive axes' latched errors (an operator's
    /// decision): each axis gets `Clear_Errors` before its next closed-loop request. Torque
    /// stays off until the next command.
    pub fn clear_emergency_stop(&mut self) {
        self.can.discard_transmits();
        self.emergency_stop = None;
        self.last_emergency_stop = None;
        self.last_drive_stop = None;
        let now = self.now;
        if let Some(drives) = self.drives.drives_mut() {
            drives.operator_clear();
            for joint in Joint::ALL {
                if let Some(condition) = self
                    .drives
                    .drives()
                    .and_then(|d| d.odrive_condition(joint, now))
                {
                    self.set_condition(joint, condition);
                }
            }
        }
    }

    // A robot with ODrive or MIT drives: their frames (each torque in f32, to its drive's own
    // codec and range), then, if some joints have Footfall drives, the COMMAND with their
    // torques (the others' slots off). A torque one of them cannot take sends torque-off.
    #[inline(never)]
    pub(super) fn set_foreign_torques(
        &mut self,
        torques: &JointTorques,
        terms: Option<&ServoTerms>,
    ) -> Result<(), BusError<C::Error>> {
        let mut footfall = *torques;
        for (joint, d) in self.config.robot.present() {
            if d.drive != crate::drives::description::Drive::Footfall {
                footfall.set(joint, 0.0);
            }
        }
        let mut command = match CommandRepr::from_torques(&footfall, self.config.topology()) {
            Ok(command) => command,
            Err(e) => {
                self.send_torque_off()?;
                return Err(BusError::Encode(e));
            }
        };
        for (joint, d) in self.config.robot.present() {
            if d.drive != crate::drives::description::Drive::Footfall {
                command.joints[joint.index()] = protocol::JointCommand::Off;
            }
        }
        let now = self.now;
        let Some(drives) = self.drives.drives_mut() else {
            return Ok(());
        };
        let frames = match drives.servo_frames(torques, terms, now) {
            Ok(frames) => frames,
            Err(e) => {
                self.send_torque_off()?;
                return Err(BusError::DriveEncode(e));
            }
        };
        self.torque_on = true;
        let sent = self.transmit_all(&frames);
        if self.config.robot.any_footfall() {
            self.transmit(Message::Command(command).emit())?;
        }
        sent
    }

    // A cycle's command is about to go: what the last cycle queued and could not send is
    // dropped and counted; frames late [`crate::tx::LATE_CYCLES_FAULT`] cycles in a row fail
    // the command (torque-off is sent).
    pub(super) fn begin_cycle(&mut self) -> Result<(), BusError<C::Error>> {
        let late = self.can.expire_transmits();
        if late == 0 {
            self.late_run = 0;
            return Ok(());
        }
        self.stats.transmit_late = self.stats.transmit_late.saturating_add(late as u32);
        self.stats.late_cycles = self.stats.late_cycles.saturating_add(1);
        self.late_run = self.late_run.saturating_add(1);
        if self.late_run >= crate::tx::LATE_CYCLES_FAULT {
            self.send_torque_off()?;
            return Err(BusError::TransmitLate(self.late_run));
        }
        Ok(())
    }

    pub(super) fn check_stop(&self) -> Result<(), BusError<C::Error>> {
        match self.emergency_stop {
            Some(stop) => Err(BusError::EmergencyStop(stop)),
            None => Ok(()),
        }
    }
}
