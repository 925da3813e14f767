//! Who is on the bus, and the 11-bit identifier of every message.
//!
//! | id            | message          | sender     | priority                         |
//! | ------------- | ---------------- | ---------- | -------------------------------- |
//! | 0x000         | `EMERGENCY_STOP` | any node   | highest: wins every arbitration  |
//! | 0x001         | `CLEAR`          | tool       | before every cycle frame         |
//! | 0x010         | `COMMAND`        | controller | starts the cycle                 |
//! | 0x020 + joint | `DRIVE_FEEDBACK` | drive      | joints in [`Joint::ALL`] order   |
//! | 0x028         | `BOOM_FEEDBACK`  | boom board |                                  |
//! | 0x700 + node  | `HEARTBEAT`      | every node | node ids 1 ..= 7                 |
//! | 0x780         | `BLOB_SEGMENT`   | tool       | lowest: uses what is left        |
//! | 0x781         | `BLOB_STATUS`    | controller |                                  |
//!
//! The gaps (0x002–0x00F, 0x011–0x01F, 0x024–0x027, 0x029–0x6FF) are free for later messages
//! at the right priority; a node never sends an identifier this table does not list.

use embedded_can::StandardId;

use crate::types::Joint;

/// A node on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Node {
    /// The controller (id 1).
    Controller,
    /// The drive of a joint (ids 2 ..= 5 in [`Joint::ALL`] order).
    Drive(Joint),
    /// The boom board: hip x and z (id 6).
    Boom,
    /// A PC tool: sends policies, e-stops and the operator's clear (id 7).
    Tool,
}

impl Node {
    /// Every node, in id order.
    pub const ALL: [Node; 7] = [
        Node::Controller,
        Node::Drive(Joint::HipL),
        Node::Drive(Joint::KneeL),
        Node::Drive(Joint::HipR),
        Node::Drive(Joint::KneeR),
        Node::Boom,
        Node::Tool,
    ];

    /// The node id, 1 ..= 7 (0 is never a node: a zeroed byte is not mistaken for one).
    pub const fn id(self) -> u8 {
        match self {
            Node::Controller => 1,
            Node::Drive(joint) => 2 + joint.index() as u8,
            Node::Boom => 6,
            Node::Tool => 7,
        }
    }

    /// The node with id `id`, if there is one.
    pub const fn from_id(id: u8) -> Option<Node> {
        Some(match id {
            1 => Node::Controller,
            2..=5 => Node::Drive(Joint::ALL[(id - 2) as usize]),
            6 => Node::Boom,
            7 => Node::Tool,
            _ => return None,
        })
    }

    /// The node's name in `footfall.dbc` (`BU_`).
    pub const fn name(self) -> &'static str {
        match self {
            Node::Controller => "Controller",
            Node::Drive(Joint::HipL) => "DriveHipL",
            Node::Drive(Joint::KneeL) => "DriveKneeL",
            Node::Drive(Joint::HipR) => "DriveHipR",
            Node::Drive(Joint::KneeR) => "DriveKneeR",
            Node::Boom => "Boom",
            Node::Tool => "Tool",
        }
    }
}

/// The identifier of `EMERGENCY_STOP`.
pub const EMERGENCY_STOP: u16 = 0x000;
/// The identifier of `CLEAR`.
pub const CLEAR: u16 = 0x001;
/// The identifier of `COMMAND`.
pub const COMMAND: u16 = 0x010;
/// The identifier of the first `DRIVE_FEEDBACK`; joint `j` sends `DRIVE_FEEDBACK_BASE + j`.
pub const DRIVE_FEEDBACK_BASE: u16 = 0x020;
/// The identifier of `BOOM_FEEDBACK`.
pub const BOOM_FEEDBACK: u16 = 0x028;
/// The base of `HEARTBEAT`; node `n` sends `HEARTBEAT_BASE + n` (the CANopen convention).
pub const HEARTBEAT_BASE: u16 = 0x700;
/// The identifier of `BLOB_SEGMENT`.
pub const BLOB_SEGMENT: u16 = 0x780;
/// The identifier of `BLOB_STATUS`.
pub const BLOB_STATUS: u16 = 0x781;

/// A message of the protocol, as its identifier names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageId {
    /// `EMERGENCY_STOP`, 0x000.
    EmergencyStop,
    /// `CLEAR`, 0x001.
    Clear,
    /// `COMMAND`, 0x010.
    Command,
    /// `DRIVE_FEEDBACK`, 0x020 + joint index.
    DriveFeedback(Joint),
    /// `BOOM_FEEDBACK`, 0x028.
    BoomFeedback,
    /// `HEARTBEAT`, 0x700 + node id.
    Heartbeat(Node),
    /// `BLOB_SEGMENT`, 0x780.
    BlobSegment,
    /// `BLOB_STATUS`, 0x781.
    BlobStatus,
}

impl MessageId {
    /// Every message, in identifier order.
    pub const ALL: [MessageId; 17] = [
        MessageId::EmergencyStop,
        MessageId::Clear,
        MessageId::Command,
        MessageId::DriveFeedback(Joint::HipL),
        MessageId::DriveFeedback(Joint::KneeL),
        MessageId::DriveFeedback(Joint::HipR),
        MessageId::DriveFeedback(Joint::KneeR),
        MessageId::BoomFeedback,
        MessageId::Heartbeat(Node::Controller),
        MessageId::Heartbeat(Node::Drive(Joint::HipL)),
        MessageId::Heartbeat(Node::Drive(Joint::KneeL)),
        MessageId::Heartbeat(Node::Drive(Joint::HipR)),
        MessageId::Heartbeat(Node::Drive(Joint::KneeR)),
        MessageId::Heartbeat(Node::Boom),
        MessageId::Heartbeat(Node::Tool),
        MessageId::BlobSegment,
        MessageId::BlobStatus,
    ];

    /// The 11-bit identifier.
    pub const fn raw(self) -> u16 {
        match self {
            MessageId::EmergencyStop => EMERGENCY_STOP,
            MessageId::Clear => CLEAR,
            MessageId::Command => COMMAND,
            MessageId::DriveFeedback(joint) => DRIVE_FEEDBACK_BASE + joint.index() as u16,
            MessageId::BoomFeedback => BOOM_FEEDBACK,
            MessageId::Heartbeat(node) => HEARTBEAT_BASE + node.id() as u16,
            MessageId::BlobSegment => BLOB_SEGMENT,
            MessageId::BlobStatus => BLOB_STATUS,
        }
    }

    /// The identifier as embedded-can's type.
    pub const fn standard_id(self) -> StandardId {
        // Every raw id above is ≤ 0x781 < 0x800.
        match StandardId::new(self.raw()) {
            Some(id) => id,
            None => StandardId::ZERO,
        }
    }

    /// The message with identifier `raw`, if the protocol has one.
    pub const fn from_raw(raw: u16) -> Option<MessageId> {
        Some(match raw {
            EMERGENCY_STOP => MessageId::EmergencyStop,
            CLEAR => MessageId::Clear,
            COMMAND => MessageId::Command,
            0x020..=0x023 => {
                MessageId::DriveFeedback(Joint::ALL[(raw - DRIVE_FEEDBACK_BASE) as usize])
            }
            BOOM_FEEDBACK => MessageId::BoomFeedback,
            0x701..=0x707 => match Node::from_id((raw - HEARTBEAT_BASE) as u8) {
                Some(node) => MessageId::Heartbeat(node),
                None => return None,
            },
            BLOB_SEGMENT => MessageId::BlobSegment,
            BLOB_STATUS => MessageId::BlobStatus,
            _ => return None,
        })
    }

    /// The allowed data lengths, bytes, `(min, max)`.
    pub const fn len_range(self) -> (u8, u8) {
        match self {
            MessageId::EmergencyStop => (2, 2),
            MessageId::Clear => (2, 2),
            MessageId::Command => (8, 8),
            MessageId::DriveFeedback(_) => (4, 4),
            // 7 with the foot switches.
            MessageId::BoomFeedback => (6, 7),
            MessageId::Heartbeat(_) => (4, 4),
            // START 8, DATA 2 ..= 8, ABORT 1.
            MessageId::BlobSegment => (1, 8),
            MessageId::BlobStatus => (5, 5),
        }
    }

    /// The node that sends it (`None`: any node may).
    pub const fn sender(self) -> Option<Node> {
        match self {
            MessageId::EmergencyStop => None,
            MessageId::Command | MessageId::BlobStatus => Some(Node::Controller),
            MessageId::DriveFeedback(joint) => Some(Node::Drive(joint)),
            MessageId::BoomFeedback => Some(Node::Boom),
            MessageId::Heartbeat(node) => Some(node),
            MessageId::Clear | MessageId::BlobSegment => Some(Node::Tool),
        }
    }

    /// The message's name in `footfall.dbc` (`BO_`).
    pub const fn name(self) -> &'static str {
        match self {
            MessageId::EmergencyStop => "EmergencyStop",
            MessageId::Clear => "Clear",
            MessageId::Command => "Command",
            MessageId::DriveFeedback(Joint::HipL) => "DriveFeedbackHipL",
            MessageId::DriveFeedback(Joint::KneeL) => "DriveFeedbackKneeL",
            MessageId::DriveFeedback(Joint::HipR) => "DriveFeedbackHipR",
            MessageId::DriveFeedback(Joint::KneeR) => "DriveFeedbackKneeR",
            MessageId::BoomFeedback => "BoomFeedback",
            MessageId::Heartbeat(Node::Controller) => "HeartbeatController",
            MessageId::Heartbeat(Node::Drive(Joint::HipL)) => "HeartbeatDriveHipL",
            MessageId::Heartbeat(Node::Drive(Joint::KneeL)) => "HeartbeatDriveKneeL",
            MessageId::Heartbeat(Node::Drive(Joint::HipR)) => "HeartbeatDriveHipR",
            MessageId::Heartbeat(Node::Drive(Joint::KneeR)) => "HeartbeatDriveKneeR",
            MessageId::Heartbeat(Node::Boom) => "HeartbeatBoom",
            MessageId::Heartbeat(Node::Tool) => "HeartbeatTool",
            MessageId::BlobSegment => "BlobSegment",
            MessageId::BlobStatus => "BlobStatus",
        }
    }
}

/// An acceptance filter: a frame passes when `raw_id & mask == id & mask` (the rule of
/// SocketCAN's `can_filter` and of most CAN controllers' mask registers).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Filter {
    /// The identifier bits to match.
    pub id: u16,
    /// Which bits must match.
    pub mask: u16,
}

impl Filter {
    /// Matches `id` only.
    pub const fn exact(id: u16) -> Filter {
        Filter { id, mask: 0x7FF }
    }

    /// Whether a frame with identifier `raw_id` passes.
    pub const fn matches(&self, raw_id: u16) -> bool {
        raw_id & self.mask == self.id & self.mask
    }
}

/// What a node listens to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// The controller: e-stops, clears, all feedback, heartbeats, blob segments.
    Controller,
    /// A drive or the boom board: e-stops, clears, commands, the controller's heartbeat.
    Node,
    /// A logger or monitor: everything, unknown identifiers included (to count them).
    Monitor,
}

impl Role {
    /// The receive filters of the role; a frame passes if any filter matches.
    pub const fn filters(self) -> &'static [Filter] {
        // The e-stop's filter is the first of each role, and the clear's the next: a board
        // that puts them in one bank of its own takes them so (id 0x000, mask 0x7FE).
        const CONTROLLER: [Filter; 5] = [
            Filter::exact(EMERGENCY_STOP),
            Filter::exact(CLEAR),
            // 0x020 ..= 0x02F: the four drives and the boom board.
            Filter {
                id: DRIVE_FEEDBACK_BASE,
                mask: 0x7F0,
            },
            // 0x700 ..= 0x77F: heartbeats.
            Filter {
                id: HEARTBEAT_BASE,
                mask: 0x780,
            },
            Filter::exact(BLOB_SEGMENT),
        ];
        const NODE: [Filter; 4] = [
            Filter::exact(EMERGENCY_STOP),
            Filter::exact(CLEAR),
            Filter::exact(COMMAND),
            Filter::exact(HEARTBEAT_BASE + 1),
        ];
        const MONITOR: [Filter; 1] = [Filter { id: 0, mask: 0 }];
        match self {
            Role::Controller => &CONTROLLER,
            Role::Node => &NODE,
            Role::Monitor => &MONITOR,
        }
    }

    /// Whether the role's filters let `raw_id` through.
    pub fn accepts(self, raw_id: u16) -> bool {
        self.filters().iter().any(|f| f.matches(raw_id))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_identifier_maps_back_to_its_message() {
        for id in MessageId::ALL {
            assert_eq!(MessageId::from_raw(id.raw()), Some(id), "{id:?}");
            assert_eq!(id.standard_id().as_raw(), id.raw());
        }
        let known = (0..=0x7FFu16)
            .filter(|&r| MessageId::from_raw(r).is_some())
            .count();
        assert_eq!(known, MessageId::ALL.len());
    }

    #[test]
    fn identifiers_order_priorities_as_designed() {
        use MessageId::*;
        let worst_feedback = DriveFeedback(Joint::KneeR).raw().max(BoomFeedback.raw());
        assert!(EmergencyStop.raw() < Clear.raw());
        assert!(Clear.raw() < Command.raw());
        assert!(Command.raw() < DriveFeedback(Joint::HipL).raw());
        assert!(worst_feedback < Heartbeat(Node::Controller).raw());
        assert!(Heartbeat(Node::Tool).raw() < BlobSegment.raw());
        assert!(BlobSegment.raw() < BlobStatus.raw());
    }

    #[test]
    fn node_ids_round_trip_and_zero_is_no_node() {
        for node in Node::ALL {
            assert_eq!(Node::from_id(node.id()), Some(node));
        }
        assert_eq!(Node::from_id(0), None);
        assert_eq!(Node::from_id(8), None);
    }

    #[test]
    fn the_controller_filters_pass_exactly_what_it_parses() {
        // What the controller consumes: e-stop, clear, feedback, heartbeats, blob segments.
        for id in MessageId::ALL {
            let wanted = matches!(
                id,
                MessageId::EmergencyStop
                    | MessageId::Clear
                    | MessageId::DriveFeedback(_)
                    | MessageId::BoomFeedback
                    | MessageId::Heartbeat(_)
                    | MessageId::BlobSegment
            );
            assert_eq!(Role::Controller.accepts(id.raw()), wanted, "{id:?}");
        }
        assert!(Role::Node.accepts(COMMAND));
        assert!(Role::Node.accepts(CLEAR) && Role::Node.accepts(EMERGENCY_STOP));
        assert!(!Role::Node.accepts(DRIVE_FEEDBACK_BASE));
        assert!((0..=0x7FF).all(|r| Role::Monitor.accepts(r)));
    }
}
