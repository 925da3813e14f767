//! MIT actuators that answer with 8 bytes (newer CubeMars AK firmware: the state, then the
//! motor's temperature and an error code), against the bus client the runner and the board use,
//! on the in-memory bus, with the simulator's actuators.
//!
//! References: the reply's bit layout by hand for the state the actuators report (AK10-9
//! ranges, from the AK series manual's table); an error code other than 0 is the drive's fault,
//! as a Footfall drive's fault bit is.

use footfall_hal::bus::{BusConfig, BusError, BusRobot};
use footfall_hal::drives::description::{Drive, FootSwitches, JointDrive, RobotBus};
use footfall_hal::drives::mit::{MitModel, MitStatus};
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::RawFrame;
use footfall_hal::robot::{JointEncoders, JointMotors};
use footfall_hal::types::{Instant, Joint, JointState, JointTorques, Topology};
use footfall_sim::can_node::drives::SimDrives;
use footfall_sim::can_node::{MemoryBus, MemoryBusError, MemoryPort};

const WATCHDOG_PERIODS: u32 = 10;
const STATE: JointState = JointState {
    angle_rad: 0.1,
    velocity_rad_s: 0.0,
};

fn robot() -> RobotBus {
    let mit = |drive_id: u16| JointDrive {
        drive: Drive::Mit {
            drive_id,
            reply_id: 0x0F0 + drive_id,
            ranges: MitModel::from_name("AK10-9").unwrap().ranges(),
        },
        ..JointDrive::FOOTFALL
    };
    let robot = RobotBus {
        joints: [mit(2), mit(3), mit(4), mit(5)],
        foot_switches: FootSwitches::Boom,
        ..RobotBus::builtin(Topology::HipsAndKnees)
    };
    assert_eq!(robot.validate(), Ok(()));
    robot
}

struct Rig {
    _bus: MemoryBus,
    port: MemoryPort,
    actuators: SimDrives,
    controller: BusRobot<MemoryPort>,
    ms: u64,
}

impl Rig {
    fn new() -> Rig {
        let bus = MemoryBus::new();
        let port = bus.port();
        let controller = BusRobot::new(bus.port(), BusConfig::with_robot(robot()));
        Rig {
            _bus: bus,
            port,
            actuators: SimDrives::new(robot()),
            controller,
            ms: 0,
        }
    }

    /// `n` cycles: the controller polls and sends zero torque, the actuators answer.
    fn cycles(&mut self, n: u32) {
        for _ in 0..n {
            self.ms += 1;
            let _ = self.controller.poll(Instant::from_ticks(self.ms * 1_000));
            let _ = self.controller.set_torques(&JointTorques::ZERO);
            let mut replies = Vec::new();
            while let Ok(frame) = self.port.receive() {
                let raw = RawFrame::from_can(&frame).unwrap();
                self.actuators
                    .hear(0, raw.raw_id(), raw.data(), |_| Some(STATE), &mut replies);
            }
            self.actuators.advance(WATCHDOG_PERIODS);
            for frame in replies {
                self.port.transmit(&frame.to_can().unwrap()).unwrap();
            }
        }
    }

    fn read(&mut self, joint: Joint) -> Result<JointState, BusError<MemoryBusError>> {
        self.controller.read_joint(joint).map(|s| s.value)
    }
}

#[test]
fn eight_byte_replies_with_code_zero_read_as_six_byte_ones_and_keep_the_temperature() {
    let mut six = Rig::new();
    let mut eight = Rig::new();
    for j in Joint::ALL {
        eight.actuators.set_mit_status(
            j,
            Some(MitStatus {
                temperature_c: 35,
                error_code: 0,
            }),
        );
    }
    six.cycles(50);
    eight.cycles(50);
    // By hand: θ = 0.1 rad at the motor (sign 1, gear 1) over ±12.5 rad in 16 bits is
    // ⌊12.6·65535/25⌋ = 33029, read back 33029·25/65535 − 12.5; θ̇ = 0 over ±50 rad/s in 12
    // bits is ⌊50·4095/100⌋ = 2047, read back 2047·100/4095 − 50.
    let angle = 33_029.0 * 25.0 / 65_535.0 - 12.5;
    let velocity = 2_047.0 * 100.0 / 4_095.0 - 50.0;
    for j in Joint::ALL {
        let a = six.read(j).unwrap();
        let b = eight.read(j).unwrap();
        assert_eq!(a, b, "{j:?}");
        assert!(
            (f64::from(b.angle_rad) - angle).abs() < 1e-6,
            "{j:?}: {b:?}"
        );
        assert!(
            (f64::from(b.velocity_rad_s) - velocity).abs() < 1e-5,
            "{j:?}: {b:?}"
        );
        let drives = eight.controller.drives().unwrap();
        assert_eq!(drives.temperature_c(j), Some(35), "{j:?}");
        assert_eq!(six.controller.drives().unwrap().temperature_c(j), None);
    }
}

#[test]
fn an_error_code_other_than_zero_fails_that_joints_reads_as_a_drive_fault() {
    let mut rig = Rig::new();
    rig.cycles(50);
    assert!(Joint::ALL.iter().all(|&j| rig.read(j).is_ok()));
    // The left knee's drive reports error code 1 (CubeMars: over temperature) at 90 °C.
    rig.actuators.set_mit_status(
        Joint::KneeL,
        Some(MitStatus {
            temperature_c: 90,
            error_code: 1,
        }),
    );
    rig.cycles(5);
    assert_eq!(
        rig.read(Joint::KneeL),
        Err(BusError::DriveFault(Joint::KneeL))
    );
    assert_eq!(
        rig.controller.drives().unwrap().temperature_c(Joint::KneeL),
        Some(90)
    );
    for j in [Joint::HipL, Joint::HipR, Joint::KneeR] {
        assert!(rig.read(j).is_ok(), "{j:?}");
    }
    // Its replies say no error again: the joint reads.
    rig.actuators.set_mit_status(
        Joint::KneeL,
        Some(MitStatus {
            temperature_c: 60,
            error_code: 0,
        }),
    );
    rig.cycles(5);
    assert!(rig.read(Joint::KneeL).is_ok());
}
