//! The bus load of each drive kind's 1 kHz cycle, and of a robot's joints split over buses.
//!
//! The frame lengths are the schedule's ([`crate::protocol::schedule`]): nominal (no stuff bit)
//! and worst case (Davis et al. 2007). What each kind puts on its bus:
//!
//! | kind | every cycle, per joint | shared | heartbeat, per drive | stop, per drive |
//! | --- | --- | --- | --- | --- |
//! | Footfall | `DRIVE_FEEDBACK` 4 B | `COMMAND` 8 B | 4 B, 10 Hz | `EMERGENCY_STOP` 2 B, shared, 10 Hz |
//! | ODrive (CANSimple) | `Set_Input_Torque` 4 B, `Get_Encoder_Estimates` 8 B | — | `Heartbeat` 8 B, 10 Hz | `Estop` 0 B, 10 Hz |
//! | MIT | command 8 B, reply 6 B | — | — | exit motor mode 8 B, 10 Hz |
//!
//! Every bus also carries the controller's heartbeat (4 B, 10 Hz); the bus with the boom board,
//! its `BOOM_FEEDBACK` (6 B, 500 Hz) and heartbeat; the bus with the tool, the tool's heartbeat.
//! With ODrive or MIT drives the boom board also reads the foot switches (7 B, still 500 Hz, on
//! its own clock: a robot with no Footfall drive has no `COMMAND`).
//! A stop is sent while it is latched, at most every 100 ms, whatever the kind.

pub use super::description::DriveKind;
use super::description::{FootSwitches, MAX_BUSES, RobotBus};
use super::mit::{COMMAND_LEN, REPLY_LEN};
use super::odrive::Cmd;
use crate::protocol::schedule::{
    BIT_RATE_BPS, BOOM_PERIOD_US, CYCLE_PERIOD_US, EMERGENCY_STOP_REPEAT_US, HEARTBEAT_PERIOD_US,
    nominal_frame_bits, worst_case_frame_bits,
};

/// A periodic frame: data bytes, how many, period µs.
#[derive(Debug, Clone, Copy)]
struct Periodic {
    data_len: usize,
    count: u32,
    period_us: u32,
}

impl DriveKind {
    // The frames `drives` drives of this kind put on their bus.
    fn frames(self, drives: u32) -> [Periodic; 4] {
        let cycle = |data_len, count| Periodic {
            data_len,
            count,
            period_us: CYCLE_PERIOD_US,
        };
        let heartbeat = |data_len, count| Periodic {
            data_len,
            count,
            period_us: HEARTBEAT_PERIOD_US,
        };
        let stop = |data_len, count| Periodic {
            data_len,
            count,
            period_us: EMERGENCY_STOP_REPEAT_US,
        };
        let any = u32::from(drives > 0);
        match self {
            DriveKind::Footfall => [
                cycle(8, any),
                cycle(4, drives),
                heartbeat(4, drives),
                stop(2, any),
            ],
            DriveKind::ODrive => [
                cycle(Cmd::SetInputTorque.data_len(), drives),
                cycle(Cmd::GetEncoderEstimates.data_len(), drives),
                heartbeat(Cmd::Heartbeat.data_len(), drives),
                stop(Cmd::Estop.data_len(), drives),
            ],
            DriveKind::Mit => [
                cycle(COMMAND_LEN, drives),
                cycle(REPLY_LEN, drives),
                heartbeat(0, 0),
                // Exit motor mode.
                stop(COMMAND_LEN, drives),
            ],
        }
    }
}

/// A bus's load, a fraction of [`BIT_RATE_BPS`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusLoad {
    /// Every frame at its nominal length (no stuff bit).
    pub nominal: f32,
    /// Every frame at its worst-case length.
    pub worst_case: f32,
}

/// What one bus carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BusPlan {
    /// The kind of its drives.
    pub kind: DriveKind,
    /// How many drives.
    pub drives: u32,
    /// Whether the boom board is on it.
    pub boom: bool,
    /// Whether the tool (a PC sending policies and e-stops) is on it.
    pub tool: bool,
}

impl BusPlan {
    /// The load of the 1 kHz cycle's drive frames alone.
    pub fn cycle_load(&self) -> BusLoad {
        let cycle: [Periodic; 2] = {
            let f = self.kind.frames(self.drives);
            [f[0], f[1]]
        };
        load(cycle)
    }

    /// The load of everything on the bus while walking (no blob transfer).
    pub fn load(&self) -> BusLoad {
        let heartbeat = |count| Periodic {
            data_len: 4,
            count,
            period_us: HEARTBEAT_PERIOD_US,
        };
        let boom = u32::from(self.boom);
        // With ODrive or MIT drives the boom board reads the foot switches too (7 B), on its
        // own 2 ms clock: no COMMAND is sent when no joint is a Footfall drive.
        let boom_len = match self.kind {
            DriveKind::Footfall => 6,
            DriveKind::ODrive | DriveKind::Mit => 7,
        };
        let others = [
            // The controller's heartbeat, on every bus.
            heartbeat(1),
            heartbeat(boom + u32::from(self.tool)),
            Periodic {
                data_len: boom_len,
                count: boom,
                period_us: BOOM_PERIOD_US,
            },
        ];
        load(self.kind.frames(self.drives).into_iter().chain(others))
    }
}

/// The load of each bus of a robot's description while walking, bus `i` at `[i]`: every drive
/// kind's frames on it, the controller's heartbeat, and on the boom's bus the boom board (7 B
/// with the foot switches) and the tool's heartbeat.
pub fn loads(robot: &RobotBus) -> heapless::Vec<BusLoad, MAX_BUSES> {
    let mut out = heapless::Vec::new();
    for bus in 0..robot.buses {
        let count = |kind: DriveKind| {
            robot
                .present()
                .filter(|(_, d)| d.bus == bus && d.drive.kind() == kind)
                .count() as u32
        };
        let on_boom_bus = u32::from(robot.boom_bus == bus);
        let boom_len = match robot.foot_switches {
            FootSwitches::Drives => 6,
            FootSwitches::Boom => 7,
        };
        let heartbeat = |count| Periodic {
            data_len: 4,
            count,
            period_us: HEARTBEAT_PERIOD_US,
        };
        let others = [
            heartbeat(1),
            heartbeat(2 * on_boom_bus),
            Periodic {
                data_len: boom_len,
                count: on_boom_bus,
                period_us: BOOM_PERIOD_US,
            },
        ];
        let frames = [DriveKind::Footfall, DriveKind::ODrive, DriveKind::Mit]
            .into_iter()
            .flat_map(|kind| kind.frames(count(kind)))
            .chain(others);
        // At most two buses: the vector cannot fill.
        let _ = out.push(load(frames));
    }
    out
}

fn load(frames: impl IntoIterator<Item = Periodic>) -> BusLoad {
    let (mut nominal, mut worst) = (0.0f64, 0.0f64);
    for f in frames {
        let per_s = f64::from(f.count) * 1e6 / f64::from(f.period_us);
        nominal += per_s * f64::from(nominal_frame_bits(f.data_len));
        worst += per_s * f64::from(worst_case_frame_bits(f.data_len));
    }
    let rate = f64::from(BIT_RATE_BPS);
    BusLoad {
        nominal: (nominal / rate) as f32,
        worst_case: (worst / rate) as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::schedule::{LOAD_BUDGET, LoadReport};
    use crate::types::Topology;

    fn one_bus(kind: DriveKind) -> BusPlan {
        BusPlan {
            kind,
            drives: 4,
            boom: true,
            tool: true,
        }
    }

    #[test]
    fn footfalls_bus_is_the_schedules_bus() {
        // The same robot by the schedule's own message list: 58.0 % while walking.
        let here = one_bus(DriveKind::Footfall).load().worst_case;
        let schedule = LoadReport::of(Topology::HipsAndKnees).without_transfer();
        assert!((here - schedule).abs() < 1e-6, "{here} vs {schedule}");
    }

    #[test]
    fn four_odrives_or_four_mit_drives_at_1_khz_fill_one_bus() {
        // By hand: a command and a reply per joint per millisecond are 76–92 % for
        // ODrive (a 4-byte torque and an 8-byte estimate: 79 + 111 nominal, 95 + 135 worst-case
        // bits) and 82–100 % for MIT (111 + 95, 135 + 115).
        let odrive = one_bus(DriveKind::ODrive).cycle_load();
        assert!((odrive.nominal - 0.760).abs() < 1e-6 && (odrive.worst_case - 0.920).abs() < 1e-6);
        let mit = one_bus(DriveKind::Mit).cycle_load();
        assert!((mit.nominal - 0.824).abs() < 1e-6 && (mit.worst_case - 1.000).abs() < 1e-6);
        for kind in [DriveKind::ODrive, DriveKind::Mit] {
            assert!(one_bus(kind).load().worst_case > LOAD_BUDGET, "{kind:?}");
        }
    }

    #[test]
    fn a_descriptions_loads_are_its_plans_loads() {
        use crate::drives::description::{Drive, JointDrive};
        // Footfall's own robot: the schedule's 58.0 %.
        let builtin = loads(&RobotBus::builtin(Topology::HipsAndKnees));
        assert_eq!(builtin.len(), 1);
        assert!(
            (builtin[0].worst_case - one_bus(DriveKind::Footfall).load().worst_case).abs() < 1e-6
        );
        // ODrive axes, one bus per leg, the boom on bus 0: bus 0 the plan with the boom and the
        // tool, bus 1 the plan without.
        let odrive = |node_id, bus| JointDrive {
            drive: Drive::ODrive { node_id },
            bus,
            ..JointDrive::FOOTFALL
        };
        let robot = RobotBus {
            buses: 2,
            joints: [odrive(2, 0), odrive(3, 0), odrive(4, 1), odrive(5, 1)],
            foot_switches: FootSwitches::Boom,
            ..RobotBus::builtin(Topology::HipsAndKnees)
        };
        let l = loads(&robot);
        let plan = |boom| BusPlan {
            kind: DriveKind::ODrive,
            drives: 2,
            boom,
            tool: boom,
        };
        assert!((l[0].worst_case - plan(true).load().worst_case).abs() < 1e-6);
        assert!((l[1].worst_case - plan(false).load().worst_case).abs() < 1e-6);
    }

    #[test]
    fn one_bus_per_leg_keeps_each_under_the_budget() {
        for kind in [DriveKind::ODrive, DriveKind::Mit] {
            let with_boom = BusPlan {
                kind,
                drives: 2,
                boom: true,
                tool: true,
            };
            let other = BusPlan {
                boom: false,
                tool: false,
                ..with_boom
            };
            let (a, b) = (with_boom.load().worst_case, other.load().worst_case);
            assert!(
                a <= LOAD_BUDGET && b <= LOAD_BUDGET,
                "{kind:?}: {a} and {b}"
            );
            assert!(b < a, "the boom's bus carries more");
        }
    }
}
