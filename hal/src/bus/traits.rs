//! The robot traits over the bus: joint readings, foot contacts, the boom's hip, torques and
//! servo terms, the clock.

use super::*;

impl<C: StampedReceive, B, D: DriveSet> ErrorType for BusRobot<C, B, D> {
    type Error = BusError<C::Error>;
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> JointEncoders
    for BusRobot<C, B, D>
{
    fn topology(&self) -> Topology {
        self.config.topology()
    }

    fn read_joint(&mut self, joint: Joint) -> Result<Sample<JointState>, Self::Error> {
        if !self.config.topology().has(joint) {
            return Err(BusError::Unsupported(joint));
        }
        self.check_stop()?;
        if self.drive_restarted[joint.index()] {
            return Err(BusError::DriveRestarted(joint));
        }
        if self.drive_fault[joint.index()] {
            return Err(BusError::DriveFault(joint));
        }
        if D::ENABLED && self.drive_stuck[joint.index()] {
            return Err(BusError::DriveStuck(joint));
        }
        if D::ENABLED && self.drive_busy[joint.index()] {
            return Err(BusError::DriveBusy(joint));
        }
        Ok(self.joints[joint.index()])
    }
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> FootContacts
    for BusRobot<C, B, D>
{
    fn read_contact(&mut self, leg: Leg) -> Result<Sample<bool>, Self::Error> {
        self.check_stop()?;
        Ok(self.contacts[leg.index()])
    }
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> Boom for BusRobot<C, B, D> {
    fn read_hip(&mut self) -> Result<Sample<HipPosition>, Self::Error> {
        self.check_stop()?;
        Ok(self.hip)
    }
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> JointMotors
    for BusRobot<C, B, D>
{
    /// Sends one `COMMAND` with every torque; joints the robot lacks get torque-off. A torque
    /// that cannot be encoded, or a latched e-stop, sends torque-off instead and fails.
    fn set_torques(&mut self, torques: &JointTorques) -> Result<(), Self::Error> {
        self.begin_cycle()?;
        if let Some(stop) = self.emergency_stop {
            self.send_torque_off()?;
            return Err(BusError::EmergencyStop(stop));
        }
        // Foreign drives take their torques in their own codecs, not through COMMAND's i16.
        if D::ENABLED && self.foreign {
            return self.set_foreign_torques(torques, None);
        }
        // One call of the encoder: inlined here, as the board's tick wants.
        match CommandRepr::from_torques(torques, self.config.topology()) {
            Ok(command) => {
                self.transmit(Message::Command(command).emit())?;
                self.torque_on = true;
                Ok(())
            }
            Err(e) => {
                self.send_torque_off()?;
                Err(BusError::Encode(e))
            }
        }
    }

    /// Sends a `COMMAND` with every drive torque-off.
    fn torque_off(&mut self) -> Result<(), Self::Error> {
        let late = self.begin_cycle();
        self.send_torque_off()?;
        late
    }

    /// [`JointMotors::set_torques`], but a MIT drive with `servo = "drive"` gets the servo's
    /// terms.
    fn set_servo(&mut self, torques: &JointTorques, terms: &ServoTerms) -> Result<(), Self::Error> {
        if !(D::ENABLED && self.foreign) {
            return self.set_torques(torques);
        }
        self.begin_cycle()?;
        if let Some(stop) = self.emergency_stop {
            self.send_torque_off()?;
            return Err(BusError::EmergencyStop(stop));
        }
        self.set_foreign_torques(torques, Some(terms))
    }
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> Robot for BusRobot<C, B, D> {
    /// The `now` of the last [`BusRobot::poll`].
    fn now(&self) -> Instant {
        self.now
    }
}
