//! The bus client over a live SocketCAN interface (default `vcan0`, or `FOOTFALL_VCAN`).
//!
//! Needs a kernel with vcan and the interface up (`ip link add dev vcan0 type vcan && ip link
//! set vcan0 up`), so it is behind the `vcan_tests` feature: `cargo test -p footfall-hal
//! --features vcan_tests --test socketcan_vcan`. The HIL VM runs it.
#![cfg(all(feature = "vcan_tests", target_os = "linux"))]

use std::time::{Duration, Instant as WallClock};

use footfall_hal::bus::{BusConfig, BusRobot};
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::ids::Role;
use footfall_hal::protocol::{DriveFeedbackRepr, Message, RawFrame};
use footfall_hal::robot::JointEncoders;
use footfall_hal::robot::JointMotors;
use footfall_hal::socketcan::SocketBus;
use footfall_hal::socketcan::socketcan_crate::CanFrame;
use footfall_hal::types::{Instant, Joint, JointState, JointTorques};

/// The tests share one interface: each holds this while it runs, so that one's frames do not
/// land in another's sockets.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn interface() -> String {
    std::env::var("FOOTFALL_VCAN").unwrap_or_else(|_| "vcan0".to_owned())
}

/// Receives on `bus` until `want` accepts a message or a second passes.
fn receive_until(bus: &mut SocketBus, mut want: impl FnMut(&Message) -> bool) -> Option<Message> {
    let deadline = WallClock::now() + Duration::from_secs(1);
    while WallClock::now() < deadline {
        match bus.receive() {
            Ok(frame) => {
                let Ok(raw) = RawFrame::from_can(&frame) else {
                    continue;
                };
                if let Ok(m) = Message::parse(&raw)
                    && want(&m)
                {
                    return Some(m);
                }
            }
            Err(nb::Error::WouldBlock) => std::thread::sleep(Duration::from_millis(1)),
            Err(nb::Error::Other(e)) => panic!("receive: {e}"),
        }
    }
    None
}

#[test]
fn feedback_and_commands_cross_a_vcan_bus() {
    let _one_at_a_time = one_at_a_time();
    let iface = interface();
    let controller = SocketBus::open(&iface, Role::Controller).expect("open controller socket");
    let mut node = SocketBus::open(&iface, Role::Node).expect("open node socket");
    let mut robot = BusRobot::new(controller, BusConfig::default());

    // A drive answers: the controller sees it, stamped with its arrival (the kernel's stamp).
    let feedback = DriveFeedbackRepr::from_state(
        JointState {
            angle_rad: 0.25,
            velocity_rad_s: -1.5,
        },
        false,
        false,
    )
    .unwrap();
    let frame: CanFrame = Message::DriveFeedback {
        joint: Joint::HipR,
        feedback,
    }
    .emit()
    .to_can()
    .unwrap();
    // An identifier the controller's filters refuse, and one they pass but the codec refuses.
    let foreign: CanFrame = RawFrame::from_parts(0x123, &[1, 2, 3])
        .unwrap()
        .to_can()
        .unwrap();
    let short: CanFrame = RawFrame::from_parts(0x021, &[1, 2])
        .unwrap()
        .to_can()
        .unwrap();
    for f in [&foreign, &short, &frame] {
        node.transmit(f).expect("transmit from the node");
    }
    let deadline = WallClock::now() + Duration::from_secs(1);
    let mut t_us = 0;
    while robot.stats().frames_received < 2 && WallClock::now() < deadline {
        t_us += 1_000;
        robot.poll(Instant::from_ticks(t_us)).expect("poll");
        std::thread::sleep(Duration::from_millis(1));
    }
    let sample = robot.read_joint(Joint::HipR).unwrap();
    assert!(sample.stamp <= Instant::from_ticks(t_us));
    assert!((sample.value.angle_rad - 0.25).abs() < 1e-4);
    assert!((sample.value.velocity_rad_s + 1.5).abs() < 1e-2);
    // The kernel filtered 0x123 away; the short frame arrived and was counted.
    assert_eq!(robot.stats().frames_received, 2);
    assert_eq!(robot.stats().malformed, 1);

    // The controller commands: the node receives one packed COMMAND.
    robot
        .set_torques(&JointTorques([0.5, -0.5, 1.0, -1.0]))
        .unwrap();
    let got = receive_until(&mut node, |m| matches!(m, Message::Command(_)));
    let Some(Message::Command(command)) = got else {
        panic!("no COMMAND on {iface}");
    };
    assert!(!command.is_torque_off());
}

/// A frame that waits in the socket through a stall is as old as its wait: the client stamps it
/// with the kernel's receive time, not the poll's. The reference is the wall clock read around
/// the transmit and the poll: the reading's age lies between the stall and the whole interval.
#[test]
fn a_reading_that_waited_through_a_stall_is_stamped_at_its_arrival() {
    let _one_at_a_time = one_at_a_time();
    let iface = interface();
    let controller = SocketBus::open(&iface, Role::Controller).expect("open controller socket");
    let mut node = SocketBus::open(&iface, Role::Node).expect("open node socket");
    let mut robot = BusRobot::new(controller, BusConfig::default());
    let feedback = DriveFeedbackRepr::from_state(JointState::default(), false, false).unwrap();
    let frame: CanFrame = Message::DriveFeedback {
        joint: Joint::KneeL,
        feedback,
    }
    .emit()
    .to_can()
    .unwrap();
    let stall = Duration::from_millis(40);
    let before = WallClock::now();
    node.transmit(&frame).expect("transmit from the node");
    let sent = WallClock::now();
    std::thread::sleep(stall);
    let now = Instant::from_ticks(10_000_000);
    let polled_after = before.elapsed();
    robot.poll(now).expect("poll");
    let within = before.elapsed();
    assert_eq!(robot.stats().frames_received, 1);
    let age_us = now
        .checked_duration_since(robot.read_joint(Joint::KneeL).unwrap().stamp)
        .expect("a stamp before now")
        .as_ticks();
    let lowest = polled_after.saturating_sub(sent - before).as_micros() as u64;
    let highest = within.as_micros() as u64 + 1;
    assert!(
        (lowest.saturating_sub(1)..=highest).contains(&age_us),
        "age {age_us} µs, expected {lowest}..={highest} µs"
    );
    // The safety gate's 5 ms stale check would see it as the 40 ms old reading it is.
    assert!(age_us > 5_000);
    println!("a reading that waited {stall:?} in the socket: stamped {age_us} µs before the poll");
}

/// A socket that is not read while frames arrive: the kernel drops what its receive queue cannot
/// hold, and says so. The reference is conservation: every frame sent is either read or counted
/// as dropped, and each frame read carries the number of frames missing before it in the
/// sequence it was sent in.
#[test]
fn a_socket_that_falls_behind_counts_every_frame_the_kernel_dropped_and_stamps_arrivals() {
    let _one_at_a_time = one_at_a_time();
    use footfall_hal::socketcan::socketcan_crate::{
        CanFilter, CanSocket, EmbeddedFrame, Socket, SocketOptions, StandardId,
    };
    use footfall_hal::socketcan::{
        Received, enable_receive_meta, receive_with_meta, set_receive_buffer, socket_drops,
    };
    use std::time::SystemTime;

    // An identifier no protocol node uses, so other tests on the interface do not count.
    const ID: u16 = 0x7AB;
    const SENT: u16 = 400;
    let iface = interface();
    let rx = CanSocket::open(&iface).expect("open the receiving socket");
    rx.set_filters(&[CanFilter::new(u32::from(ID), 0x7FF)])
        .unwrap();
    // The smallest queue the kernel grants: a handful of frames.
    let granted = set_receive_buffer(&rx, 1).expect("SO_RCVBUF");
    enable_receive_meta(&rx).expect("SO_TIMESTAMPNS, SO_RXQ_OVFL");
    rx.set_nonblocking(true).unwrap();
    let tx = CanSocket::open(&iface).expect("open the sending socket");

    let before = SystemTime::now();
    let mut read: Vec<Received> = Vec::new();
    // Two bursts, each read after it was sent: the second burst's frames are counted after the
    // first burst's losses.
    for burst in [0..SENT / 2, SENT / 2..SENT] {
        for seq in burst {
            let frame = CanFrame::new(StandardId::new(ID).unwrap(), &seq.to_le_bytes()).unwrap();
            // The sender's own queue may be briefly full (ENOBUFS): retry, the frame must go out.
            while let Err(e) = tx.write_frame(&frame) {
                assert!(
                    e.kind() == std::io::ErrorKind::WouldBlock || e.raw_os_error() == Some(105),
                    "send: {e}"
                );
                std::thread::sleep(Duration::from_micros(100));
            }
        }
        while let Ok(r) = receive_with_meta(&rx) {
            read.push(r);
        }
    }
    let after = SystemTime::now();
    let dropped = socket_drops(&rx).expect("SO_MEMINFO");
    println!(
        "{SENT} sent, {} read, {dropped} dropped by a socket of {granted} B",
        read.len()
    );

    assert!(dropped > 0, "a {granted} B queue held {SENT} frames?");
    assert_eq!(
        read.len() as u32 + dropped,
        u32::from(SENT),
        "frames unaccounted for"
    );
    let mut last = before;
    for (k, r) in read.iter().enumerate() {
        let data = r.frame.data();
        let seq = u16::from_le_bytes([data[0], data[1]]);
        assert_eq!(
            r.dropped_before,
            u32::from(seq) - k as u32,
            "frame {seq}, read {k}th: the frames missing before it"
        );
        let at = r.arrival.expect("SO_TIMESTAMPNS on every frame");
        assert!(
            last <= at && at <= after,
            "arrival {at:?} outside {last:?}..{after:?}"
        );
        last = at;
    }
    assert!(
        read.last().unwrap().dropped_before > 0,
        "the second burst's frames carry the first burst's losses"
    );
}
