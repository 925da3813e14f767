//! Smoke test of the HIL chain: a static test binary, run as root where the SocketCAN interfaces
//! `vcan0` and `vcan1` exist (inside the QEMU VM of `.ci/vm/`, or directly on a host with vcan),
//! sends frames through the kernel's CAN core and reads them back on other sockets.
//!
//! The reference is the frames the test itself sent: what arrives must be them, bit for bit, in
//! order, on the bus they were sent on and on no other.
//!
//! `FOOTFALL_VM_SELFTEST_FAIL=1` makes the round trip expect a corrupted payload, so the test fails
//! on real data; `.ci/vm/selftest.sh` uses it to prove that a failing guest test fails the run.
//!
//! Run: `bash .ci/vm/hil.sh`, or by hand
//! `RUSTFLAGS='-C target-feature=+crt-static' cargo test -p footfall-tests --features vcan
//! --test vm_smoke --target x86_64-unknown-linux-gnu` with
//! `CARGO_TARGET_X86_64_UNKNOWN_LINUX_GNU_RUNNER=$PWD/.ci/vm/run-vcan.sh`.

use std::io;
use std::time::Duration;

use socketcan::{
    CanFilter, CanFrame, CanSocket, EmbeddedFrame, ExtendedId, Id, Socket, SocketOptions,
    StandardId,
};

/// How long a reader waits for a frame that must come: vcan delivers within microseconds, but a
/// guest under TCG emulation may be descheduled for a while on a loaded CI machine.
const ARRIVAL_TIMEOUT: Duration = Duration::from_secs(5);

/// How long a reader waits to be sure a frame does not come: far above vcan's microsecond
/// delivery, short enough to keep the test quick.
const ABSENCE_TIMEOUT: Duration = Duration::from_millis(300);

/// `linux/can.h`: the bit of `can_id` that marks a 29-bit identifier.
const CAN_EFF_FLAG: u32 = 0x8000_0000;

fn open(iface: &str) -> CanSocket {
    CanSocket::open(iface).unwrap_or_else(|e| {
        panic!("cannot open {iface} ({e}): run under .ci/vm/run-vcan.sh, or create it as root")
    })
}

/// A socket on `iface` that sees only frames with exactly `id`, so the tests of this binary,
/// which run in parallel on the same buses, do not see one another's frames.
fn open_filtered(iface: &str, id: Id) -> CanSocket {
    let socket = open(iface);
    // CAN_EFF_FLAG in the mask: a standard filter must not match an extended frame, nor the reverse.
    let filter = match id {
        Id::Standard(id) => CanFilter::new(u32::from(id.as_raw()), 0x7ff | CAN_EFF_FLAG),
        Id::Extended(id) => CanFilter::new(id.as_raw() | CAN_EFF_FLAG, 0x1fff_ffff | CAN_EFF_FLAG),
    };
    socket.set_filters(&[filter]).expect("set CAN filter");
    // Frames that arrived between opening and filtering passed the default accept-all filter
    // (the other tests of this binary send in parallel): drop them.
    socket.set_nonblocking(true).expect("non-blocking");
    while socket.read_frame().is_ok() {}
    socket.set_nonblocking(false).expect("blocking again");
    socket
}

fn frame(id: impl Into<Id>, data: &[u8]) -> CanFrame {
    CanFrame::new(id, data).expect("a classic frame carries 0..=8 bytes")
}

fn selftest_fail_requested() -> bool {
    std::env::var("FOOTFALL_VM_SELFTEST_FAIL").is_ok_and(|v| v == "1")
}

#[test]
fn frames_sent_on_vcan0_arrive_on_another_socket_unchanged_and_in_order() {
    let id = StandardId::new(0x123).expect("11-bit id");
    let rx = open_filtered("vcan0", Id::Standard(id));
    rx.set_read_timeout(ARRIVAL_TIMEOUT).expect("read timeout");
    let tx = open("vcan0");

    // Every length 0..=8 and a counter in each payload: a lost, reordered or truncated frame shows.
    let sent: Vec<CanFrame> = (0u8..=8)
        .map(|len| {
            let data: Vec<u8> = (0..len).map(|i| 0xa0 ^ (len << 4) ^ i).collect();
            frame(id, &data)
        })
        .collect();
    for f in &sent {
        tx.write_frame(f).expect("write frame on vcan0");
    }

    for (n, f) in sent.iter().enumerate() {
        let got = rx
            .read_frame()
            .unwrap_or_else(|e| panic!("frame {n} did not arrive: {e}"));
        let mut expected = f.data().to_vec();
        if selftest_fail_requested() && n == 8 {
            // Deliberate failure for .ci/vm/selftest.sh: expect a payload that was never sent.
            expected[0] ^= 0xff;
        }
        assert_eq!(got.id(), Id::Standard(id), "frame {n}: identifier");
        assert_eq!(got.dlc(), f.dlc(), "frame {n}: length");
        assert_eq!(got.data(), expected.as_slice(), "frame {n}: payload");
    }
}

#[test]
fn extended_identifier_survives_the_round_trip() {
    let id = ExtendedId::new(0x1abc_de01).expect("29-bit id");
    let rx = open_filtered("vcan0", Id::Extended(id));
    rx.set_read_timeout(ARRIVAL_TIMEOUT).expect("read timeout");
    let tx = open("vcan0");

    let sent = frame(id, &[0xde, 0xad, 0xbe, 0xef]);
    tx.write_frame(&sent).expect("write frame on vcan0");
    let got = rx.read_frame().expect("extended frame arrives");

    assert!(got.is_extended(), "arrived as a standard frame");
    assert_eq!(got.id(), Id::Extended(id));
    assert_eq!(got.data(), [0xde, 0xad, 0xbe, 0xef]);
}

#[test]
fn vcan0_and_vcan1_are_separate_buses() {
    let id = StandardId::new(0x2a5).expect("11-bit id");
    let rx0 = open_filtered("vcan0", Id::Standard(id));
    let rx1 = open_filtered("vcan1", Id::Standard(id));
    rx0.set_read_timeout(ABSENCE_TIMEOUT).expect("read timeout");
    rx1.set_read_timeout(ARRIVAL_TIMEOUT).expect("read timeout");
    let tx1 = open("vcan1");

    tx1.write_frame(&frame(id, &[1, 2, 3]))
        .expect("write frame on vcan1");

    let got = rx1.read_frame().expect("frame arrives on vcan1");
    assert_eq!(got.data(), [1, 2, 3]);
    match rx0.read_frame() {
        Err(e)
            if matches!(
                e.kind(),
                io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
            ) => {}
        Err(e) => panic!("reading vcan0 failed: {e}"),
        Ok(f) => panic!("a frame sent on vcan1 appeared on vcan0: {f:?}"),
    }
}
