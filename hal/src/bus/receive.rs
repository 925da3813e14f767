//! The client's receive side: [`BusRobot::poll`] drains the driver, stamps every reading with
//! its arrival and keeps the newest of each node; heartbeats, e-stops and blob segments.

use super::*;
use crate::protocol::ids::{BOOM_FEEDBACK, DRIVE_FEEDBACK_BASE};
use crate::protocol::messages::{BoomFeedbackPacket, DriveFeedbackPacket};
use crate::protocol::{BoomFeedbackRepr, DriveFeedbackRepr};

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> BusRobot<C, B, D> {
    /// Drains received frames (at most [`BusConfig::max_frames_per_poll`]), stamping every
    /// reading with its frame's arrival as the driver tells it (`now` if it cannot, and never
    /// later than `now`), and sends what is due: a frame the driver displaced earlier, the
    /// heartbeat, a blob status. Returns the number of frames drained, or the first driver
    /// error met (the frames around it are still processed).
    pub fn poll(&mut self, now: Instant) -> Result<usize, BusError<C::Error>> {
        self.poll_stamping(now, None)
    }

    /// [`BusRobot::poll`] on a simulated clock (lockstep): every frame drained counts as arrived
    /// at `arrival` (at most `now`), whatever the driver says. The caller knows when the nodes
    /// sent what is there (in lockstep, at the COMMAND they answer), and the driver's stamps
    /// are on the wall clock, not the simulated one.
    pub fn poll_arrived(
        &mut self,
        now: Instant,
        arrival: Instant,
    ) -> Result<usize, BusError<C::Error>> {
        self.poll_stamping(now, Some(arrival))
    }

    pub(super) fn poll_stamping(
        &mut self,
        now: Instant,
        arrival: Option<Instant>,
    ) -> Result<usize, BusError<C::Error>> {
        self.now = now;
        // A stamp from the future is a clock bug of the driver: it counts as now.
        let arrival = arrival.map(|at| at.min(now));
        let mut first_error = None;
        let mut drained = 0;
        while drained < self.config.max_frames_per_poll {
            match self.can.receive_stamped(now) {
                Ok((frame, stamp)) => {
                    drained += 1;
                    let at = match arrival {
                        Some(at) => at,
                        None => stamp.map_or(now, |at| at.min(now)),
                    };
                    self.handle(&frame, at);
                }
                Err(nb::Error::WouldBlock) => break,
                Err(nb::Error::Other(e)) => {
                    drained += 1;
                    self.stats.receive_errors = self.stats.receive_errors.saturating_add(1);
                    first_error.get_or_insert(BusError::Can(e));
                }
            }
        }
        self.stats.receive_lost = self.can.frames_lost();
        // A joint described with a drive this client does not run never has a reading (the
        // gate finds it stale): every poll says why.
        if !D::ENABLED && self.unrun_bits != 0 {
            let joint = Joint::ALL[self.unrun_bits.trailing_zeros() as usize & 3];
            first_error.get_or_insert(BusError::DriveKindUnsupported(joint));
        }
        if let Err(e) = self.send_due(now) {
            first_error.get_or_insert(e);
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(drained),
        }
    }

    // Out of line, and so are the arms of the frames that come a few times a second: the poll
    // loop keeps its registers, and a feedback frame, four or five of every cycle, is decoded
    // and stored without spilling them (on a Cortex-M4F ~70 instructions a tick fewer,
    // firmware/qemu/count.sh).
    #[inline(never)]
    pub(super) fn handle(&mut self, frame: &C::Frame, stamp: Instant) {
        self.stats.frames_received = self.stats.frames_received.saturating_add(1);
        // The frames of every cycle, the drives' and the boom's feedback, are decoded straight
        // into their slots; anything else, or one of them that does not decode, takes the
        // general path below, which decides as it would have.
        if let Ok((id, data)) = protocol::classic_data(frame) {
            let raw = id.as_raw();
            let i = usize::from(raw.wrapping_sub(DRIVE_FEEDBACK_BASE));
            if i < 4 {
                if self.reads_feedback[i]
                    && let Ok(packet) = DriveFeedbackPacket::new_checked(data)
                    && let Ok(feedback) = DriveFeedbackRepr::parse(&packet)
                {
                    self.store_feedback(i, &feedback, stamp);
                    return;
                }
            } else if raw == BOOM_FEEDBACK
                && let Ok(packet) = BoomFeedbackPacket::new_checked(data)
                && let Ok(boom) = BoomFeedbackRepr::parse(&packet)
            {
                self.store_boom(&boom, stamp);
                return;
            }
        }
        let message = match Message::from_can(frame) {
            Ok(m) => m,
            Err(e) => {
                // Any frame on the e-stop's identifier is a stop: a malformed one is obeyed
                // (with the reason "unknown") and counted as malformed as well.
                match protocol::emergency_stop_of(frame) {
                    Some(stop) => {
                        self.count_malformed(e);
                        Message::EmergencyStop(stop)
                    }
                    None => {
                        if !(D::ENABLED && self.foreign && self.on_drive_frame(frame, stamp)) {
                            self.count_malformed(e);
                        }
                        return;
                    }
                }
            }
        };
        match message {
            Message::DriveFeedback { joint, feedback } if self.reads_feedback[joint.index()] => {
                self.store_feedback(joint.index(), &feedback, stamp);
            }
            Message::BoomFeedback(boom) => self.store_boom(&boom, stamp),
            Message::Heartbeat { node, heartbeat } => self.on_heartbeat(node, heartbeat, stamp),
            Message::EmergencyStop(stop) => self.on_emergency_stop(stop),
            Message::Clear(clear) => self.on_clear(clear),
            Message::BlobSegment(segment) => self.on_segment(&segment),
            // Feedback of a joint this robot lacks, another node's COMMAND (a second
            // controller?) or a status meant for the tool: valid, not ours.
            Message::DriveFeedback { .. } | Message::Command(_) | Message::BlobStatus(_) => {}
        }
    }

    // Joint `i`'s feedback, as of `stamp`.
    #[inline(always)]
    fn store_feedback(&mut self, i: usize, feedback: &DriveFeedbackRepr, stamp: Instant) {
        self.joints[i] = Sample {
            value: feedback.state(),
            stamp,
        };
        self.drive_fault[i] = feedback.fault;
        if self.switch_in_feedback[i] {
            self.contacts[Joint::ALL[i].leg().index()] = Sample {
                value: feedback.foot_switch,
                stamp,
            };
        }
    }

    // The boom's feedback, as of `stamp`.
    #[inline(always)]
    fn store_boom(&mut self, boom: &BoomFeedbackRepr, stamp: Instant) {
        self.hip = Sample {
            value: boom.hip(),
            stamp,
        };
        if self.switches_from_boom
            && let Some(switches) = boom.foot_switches
        {
            self.contacts = switches.map(|value| Sample { value, stamp });
        }
    }

    // A frame of an ODrive or MIT drive: true if it was one of theirs (read, or counted
    // malformed here).
    #[inline(never)]
    pub(super) fn on_drive_frame(&mut self, frame: &C::Frame, stamp: Instant) -> bool {
        let Ok((id, data)) = protocol::classic_data(frame) else {
            return false;
        };
        // A drive is known by its bus and identifier together.
        let bus = self.can.received_bus();
        let Some(drives) = self.drives.drives_mut() else {
            return false;
        };
        match drives.receive(bus, id.as_raw(), data, stamp) {
            Received::NotOurs => return false,
            Received::State(joint, state) => {
                self.joints[joint.index()] = Sample {
                    value: state,
                    stamp,
                };
            }
            Received::MitState {
                joint,
                state,
                fault,
            } => {
                self.joints[joint.index()] = Sample {
                    value: state,
                    stamp,
                };
                // As a Footfall drive's fault bit: each reply says.
                self.drive_fault[joint.index()] = fault;
            }
            Received::Heartbeat {
                joint,
                condition,
                dropped_out,
            } => {
                self.set_condition(joint, condition);
                if dropped_out && self.torque_on && !self.drive_restarted[joint.index()] {
                    self.stats.node_restarts = self.stats.node_restarts.saturating_add(1);
                    self.drive_restarted[joint.index()] = true;
                }
            }
            Received::Ignored => {}
            Received::Malformed(_) => {
                self.stats.malformed = self.stats.malformed.saturating_add(1);
            }
        }
        true
    }

    pub(super) fn set_condition(&mut self, joint: Joint, condition: AxisCondition) {
        let i = joint.index();
        self.drive_fault[i] = condition == AxisCondition::Fault;
        self.drive_busy[i] = condition == AxisCondition::Busy;
        self.drive_stuck[i] = condition == AxisCondition::Stuck;
    }

    #[inline(never)]
    pub(super) fn on_heartbeat(&mut self, node: Node, heartbeat: HeartbeatRepr, stamp: Instant) {
        let slot = &mut self.heartbeats[node_slot(node)];
        if restarted(slot.map(|last| last.value), heartbeat) {
            self.stats.node_restarts = self.stats.node_restarts.saturating_add(1);
            if let Node::Drive(joint) = node
                && self.config.topology().has(joint)
            {
                self.drive_restarted[joint.index()] = true;
            }
        }
        *slot = Some(Sample {
            value: heartbeat,
            stamp,
        });
    }

    #[cold]
    #[inline(never)]
    pub(super) fn on_emergency_stop(&mut self, stop: EmergencyStopRepr) {
        self.emergency_stop.get_or_insert(stop);
        if D::ENABLED && self.foreign && self.last_drive_stop.is_none() {
            let _ = self.send_drive_stops(self.now);
        }
        // The drives stop on the e-stop frame themselves; this makes sure that the next
        // COMMAND they see says the same. A failure shows at the next command.
        let _ = self.send_torque_off();
    }

    // An operator's clear is the tool's alone: from anyone else it is counted and ignored.
    #[cold]
    #[inline(never)]
    pub(super) fn on_clear(&mut self, clear: ClearRepr) {
        if clear.source == Node::Tool {
            self.clear_request = Some(clear);
        } else {
            self.stats.clears_ignored = self.stats.clears_ignored.saturating_add(1);
        }
    }

    #[inline(never)]
    pub(super) fn on_segment(&mut self, segment: &SegmentRepr) {
        let outcome = self.reassembler.receive(segment);
        if let Some(status) = self.reassembler.status_for(&outcome) {
            self.pending_status = Some(status);
        }
    }
}
