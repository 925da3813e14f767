//! What the vcan tests share: an interface of each test's own, a monitor socket, and the
//! programs a user starts.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use footfall_hal::protocol::RawFrame;
use footfall_hal::socketcan::{
    enable_receive_meta, receive_buffer, receive_with_meta, set_receive_buffer, socket_drops,
};
use socketcan::{CanFrame, CanInterface, CanSocket, EmbeddedFrame, ExtendedId, Frame, Socket};

/// A vcan interface of this test's own, deleted at the end.
pub struct Vcan(String);

impl Vcan {
    /// Creates `name` (root only) and brings it up.
    pub fn new(name: &str) -> Vcan {
        // A leftover from an aborted run.
        if let Ok(old) = CanInterface::open(name) {
            let _ = old.delete();
        }
        let iface = CanInterface::create_vcan(name, None).unwrap_or_else(|e| {
            panic!("cannot create vcan {name} ({e}): run as root under .ci/vm/run-vcan.sh")
        });
        iface.bring_up().expect("bring the vcan interface up");
        Vcan(name.to_string())
    }

    /// Its name.
    pub fn name(&self) -> &str {
        &self.0
    }
}

impl Drop for Vcan {
    fn drop(&mut self) {
        if let Ok(iface) = CanInterface::open(&self.0) {
            let _ = iface.delete();
        }
    }
}

/// The monitor's receive buffer, in bytes of the kernel's accounting, unless
/// `FOOTFALL_MONITOR_RCVBUF` says otherwise (0: the kernel's default, `net.core.rmem_default`).
///
/// A lockstep walk puts ~112,000 frames on the bus as fast as two emulated CPUs can, and the
/// monitor's thread competes with the runner's and the node's (and, with the binary's tests side
/// by side, with theirs). At the default 208 KiB a socket holds ~250 frames (each costs its socket
/// buffer, ~0.8 KiB): a monitor descheduled for ~40 cycles loses frames. 64 MiB holds the whole
/// walk.
const MONITOR_RCVBUF_BYTES: usize = 64 << 20;

/// Every frame on the bus, in order, from a socket of its own; a frame the kernel had to drop
/// because the monitor fell behind is counted (`SO_RXQ_OVFL`, `SO_MEMINFO`) and fails the test as
/// the rig's fault, never as a frame the programs did not send.
pub struct Monitor {
    iface: String,
    /// Set by [`Monitor::finish`]: the number of flush markers sent in all.
    expect: Arc<Mutex<Option<usize>>>,
    /// Flush markers the monitor's thread has received.
    markers_seen: Arc<AtomicUsize>,
    /// Flush markers sent ([`Monitor::sync`], [`Monitor::finish`]).
    markers_sent: usize,
    handle: JoinHandle<(Vec<RawFrame>, u32)>,
    socket: Arc<CanSocket>,
    rcvbuf: usize,
    backlog_drops_at_start: Option<u64>,
    device_at_start: DeviceCounts,
}

/// The kernel's own counts for one interface (`/sys/class/net/IF/statistics`), kept by the vcan
/// driver under its transmit lock: with the driver's echo off (the default), every frame a
/// socket's `write` handed to the interface is one `tx_packets`, and the CAN core's local
/// loopback of it, which is what every other socket receives, one `rx_packets`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeviceCounts {
    /// Frames the interface carried.
    pub tx_packets: u64,
    /// Frames looped back to the interface's receivers.
    pub rx_packets: u64,
    /// Frames the driver refused (invalid).
    pub tx_dropped: u64,
    /// Frames dropped on their way in (the input backlog full).
    pub rx_dropped: u64,
}

impl DeviceCounts {
    /// Reads `iface`'s counters; panics if the kernel has none (not a network interface).
    pub fn read(iface: &str) -> DeviceCounts {
        let read = |name: &str| -> u64 {
            let path = format!("/sys/class/net/{iface}/statistics/{name}");
            let text = std::fs::read_to_string(&path)
                .unwrap_or_else(|e| panic!("{path}: {e} (is {iface} up, and sysfs mounted?)"));
            text.trim()
                .parse()
                .unwrap_or_else(|e| panic!("{path}: {text:?} is not a count ({e})"))
        };
        DeviceCounts {
            tx_packets: read("tx_packets"),
            rx_packets: read("rx_packets"),
            tx_dropped: read("tx_dropped"),
            rx_dropped: read("rx_dropped"),
        }
    }

    /// The counts since `start`.
    pub fn since(self, start: DeviceCounts) -> DeviceCounts {
        DeviceCounts {
            tx_packets: self.tx_packets - start.tx_packets,
            rx_packets: self.rx_packets - start.rx_packets,
            tx_dropped: self.tx_dropped - start.tx_dropped,
            rx_dropped: self.rx_dropped - start.rx_dropped,
        }
    }
}

/// What [`Monitor::finish_counted`] gives: the bus's frames, and what the kernel counted.
pub struct MonitorLog {
    /// Every frame on the bus while the monitor ran, in order (the rig's flush markers left out).
    pub frames: Vec<RawFrame>,
    /// The interface's counts while the monitor ran, the rig's flush markers left out: its
    /// `tx_packets` is the number of frames the programs' successful writes put on the bus.
    pub device: DeviceCounts,
}

/// The frames the kernel's per-CPU input backlog has dropped since boot (the second column of
/// `/proc/net/softnet_stat`, summed over the CPUs): a frame dropped there reaches no socket.
pub fn backlog_drops() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/net/softnet_stat").ok()?;
    text.lines()
        .map(|l| {
            l.split_whitespace()
                .nth(1)
                .and_then(|h| u64::from_str_radix(h, 16).ok())
        })
        .sum()
}

impl Monitor {
    /// Starts logging `iface`.
    pub fn start(iface: &str) -> Monitor {
        let socket = CanSocket::open(iface).expect("monitor socket");
        // Read after the socket is bound: every frame counted from here on reaches it.
        let device_at_start = DeviceCounts::read(iface);
        let wanted = match std::env::var("FOOTFALL_MONITOR_RCVBUF") {
            Ok(v) => v.parse().unwrap_or_else(|_| {
                panic!("FOOTFALL_MONITOR_RCVBUF={v:?}: give a size in bytes, or 0 for the kernel's default")
            }),
            Err(_) => MONITOR_RCVBUF_BYTES,
        };
        let rcvbuf = if wanted > 0 {
            set_receive_buffer(&socket, wanted).expect("the monitor's receive buffer")
        } else {
            receive_buffer(&socket).expect("the monitor's receive buffer")
        };
        enable_receive_meta(&socket).expect("SO_TIMESTAMPNS and SO_RXQ_OVFL on the monitor");
        socket
            .set_read_timeout(Duration::from_millis(50))
            .expect("read timeout");
        let socket = Arc::new(socket);
        let expect = Arc::new(Mutex::new(None));
        let markers_seen = Arc::new(AtomicUsize::new(0));
        let reader = Arc::clone(&socket);
        let expected = Arc::clone(&expect);
        let seen = Arc::clone(&markers_seen);
        let handle = std::thread::spawn(move || {
            let mut log = Vec::new();
            let mut dropped = 0;
            let mut take = |r: footfall_hal::socketcan::Received| {
                dropped = dropped.max(r.dropped_before);
                if is_marker(&r.frame) {
                    seen.fetch_add(1, Ordering::Release);
                } else {
                    log.push(RawFrame::from_can(&r.frame).expect("a classic data frame"));
                }
            };
            // Until finish() has sent its markers, then until each has come back: every frame
            // sent before them is then in the log, whatever the kernel's delay.
            let deadline = loop {
                if let Ok(r) = receive_with_meta(&reader) {
                    take(r);
                }
                if let Some(n) = *expected.lock().unwrap() {
                    break (n, std::time::Instant::now() + FLUSH_TIMEOUT);
                }
            };
            let (wanted, deadline) = deadline;
            while seen.load(Ordering::Acquire) < wanted && std::time::Instant::now() < deadline {
                if let Ok(r) = receive_with_meta(&reader) {
                    take(r);
                }
            }
            let markers = seen.load(Ordering::Acquire);
            assert_eq!(
                markers, wanted,
                "the monitor's flush markers did not come back within {FLUSH_TIMEOUT:?}: the \
                 rig's kernel stopped delivering frames"
            );
            (log, dropped)
        });
        Monitor {
            iface: iface.to_string(),
            expect,
            markers_seen,
            markers_sent: 0,
            handle,
            socket,
            rcvbuf,
            backlog_drops_at_start: backlog_drops(),
            device_at_start,
        }
    }

    /// Returns once every frame sent on the interface so far has reached every socket on it
    /// (the flush of [`Monitor::finish_counted`], without ending the log): call it before
    /// stopping a program whose count of received frames is checked, so that it has been handed
    /// everything the others sent.
    pub fn sync(&mut self) {
        self.markers_sent += send_flush_markers(&self.iface);
        let deadline = std::time::Instant::now() + FLUSH_TIMEOUT;
        while self.markers_seen.load(Ordering::Acquire) < self.markers_sent {
            assert!(
                std::time::Instant::now() < deadline,
                "the monitor's flush markers did not come back within {FLUSH_TIMEOUT:?}: the \
                 rig's kernel stopped delivering frames"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Stops and returns every frame seen, in order ([`Monitor::finish_counted`] without the
    /// kernel's counts).
    pub fn finish(self) -> Vec<RawFrame> {
        self.finish_counted().frames
    }

    /// Stops and returns every frame seen, in order, with the interface's counts. Call it once
    /// the programs under test have stopped sending. Panics if the log is not the bus: if the
    /// kernel dropped a frame before the monitor could read it, or if the interface carried a
    /// frame the monitor never received.
    ///
    /// The end of the log is not a matter of time. A frame written to vcan waits in the input
    /// backlog of the CPU that wrote it until that CPU's softirq delivers it, which a loaded guest
    /// can delay past any fixed wait. So a marker frame is sent from a thread pinned to each CPU
    /// this process may run on, after the programs' last frame; each backlog is first in, first
    /// out, so when every marker has reached the monitor, every earlier frame has too.
    pub fn finish_counted(self) -> MonitorLog {
        let markers = self.markers_sent + send_flush_markers(&self.iface);
        *self.expect.lock().unwrap() = Some(markers);
        let (log, seen_dropped) = self.handle.join().expect("monitor thread");
        let mut device = DeviceCounts::read(&self.iface).since(self.device_at_start);
        let dropped = socket_drops(&self.socket).expect("SO_MEMINFO of the monitor");
        let backlog = match (self.backlog_drops_at_start, backlog_drops()) {
            (Some(a), Some(b)) => b.saturating_sub(a),
            _ => 0,
        };
        println!(
            "monitor: {} frames logged, {dropped} dropped by its socket (SO_MEMINFO; \
             SO_RXQ_OVFL said {seen_dropped}), {backlog} by the kernel's input backlog; \
             receive buffer {} B; {}: {} frames carried ({} flush markers), {} looped back, \
             {} dropped in, {} refused out",
            log.len(),
            self.rcvbuf,
            self.iface,
            device.tx_packets,
            markers,
            device.rx_packets,
            device.rx_dropped,
            device.tx_dropped,
        );
        assert!(
            dropped == 0 && seen_dropped == 0,
            "the rig lost frames, not the programs: the monitor's socket dropped {dropped} \
             (SO_RXQ_OVFL: {seen_dropped}) because its receive queue of {} B was full while its \
             thread was descheduled; raise FOOTFALL_MONITOR_RCVBUF (now {} B asked)",
            self.rcvbuf,
            MONITOR_RCVBUF_BYTES
        );
        assert_eq!(
            backlog, 0,
            "the rig lost frames, not the programs: the kernel's input backlog dropped {backlog} \
             frames while this test ran (/proc/net/softnet_stat; raise net.core.netdev_max_backlog)"
        );
        let carried = device.tx_packets;
        assert_eq!(
            carried,
            (log.len() + markers) as u64,
            "the rig lost frames, not the programs: {} carried {carried} frames but the monitor \
             received {} (and {markers} flush markers) with no drop counted anywhere: the kernel \
             failed to deliver some after the interface took them (in the test VM, an allocation \
             the CAN core makes for each receiver; the guest kernel's log follows the test's \
             output). Give the VM more memory (FOOTFALL_VM_MEM) or run fewer tests at once",
            self.iface,
            log.len(),
        );
        device.tx_packets -= markers as u64;
        device.rx_packets = device.rx_packets.saturating_sub(markers as u64);
        MonitorLog {
            frames: log,
            device,
        }
    }
}

/// How long the flush markers may take to come back before the rig is declared broken.
const FLUSH_TIMEOUT: Duration = Duration::from_secs(60);

/// The flush marker's identifier: an extended frame, which the protocol never sends and every
/// protocol role's kernel filter refuses, so only monitors see it.
const MARKER_ID: u32 = 0x1F0F_F10F;

fn is_marker(frame: &CanFrame) -> bool {
    frame.is_extended() && frame.raw_id() == MARKER_ID
}

/// Sends one flush marker on `iface` from a thread pinned to each CPU of this process's affinity
/// mask; returns how many were sent.
fn send_flush_markers(iface: &str) -> usize {
    use nix::sched::{CpuSet, sched_getaffinity, sched_setaffinity};
    use nix::unistd::Pid;
    let mine = sched_getaffinity(Pid::from_raw(0)).expect("sched_getaffinity");
    let cpus: Vec<usize> = (0..CpuSet::count())
        .filter(|&c| mine.is_set(c).unwrap_or(false))
        .collect();
    std::thread::scope(|s| {
        for &cpu in &cpus {
            s.spawn(move || {
                let mut only = CpuSet::new();
                only.set(cpu).expect("a CPU index");
                sched_setaffinity(Pid::from_raw(0), &only).expect("pin the marker thread");
                let socket = CanSocket::open(iface).expect("marker socket");
                let id = ExtendedId::new(MARKER_ID).expect("a 29-bit id");
                let frame = CanFrame::new(id, &(cpu as u32).to_le_bytes()).expect("a frame");
                socket.write_frame(&frame).expect("send a flush marker");
            });
        }
    });
    cpus.len()
}

/// `footfall-sim can-node`'s code path in a thread on `iface` (the five-link robot on flat
/// ground, the rig's trial reset), in lockstep or in real time; [`NodeCli::finish`] stops it.
pub struct NodeCli {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<footfall_sim::can_node::ServeReport>,
}

impl NodeCli {
    /// Starts the node, its socket open on return.
    pub fn spawn(iface: &str, lockstep: bool) -> NodeCli {
        let args = footfall_sim::can_node::cli::CanNodeArgs {
            iface: iface.to_string(),
            robot: "five-link".into(),
            lockstep,
            realtime: !lockstep,
            slope: 0.0,
            reset_after_ms: super::RESET_AFTER_PERIODS,
            no_reset: false,
            duration_s: None,
            bus: None,
            variation: Default::default(),
        };
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        // The socket is open before this returns: a controller started next cannot send a
        // COMMAND the node never receives (which a count of its COMMANDs would see).
        let node = footfall_sim::can_node::cli::prepare(&args).expect("can-node");
        let handle = std::thread::spawn(move || node.serve(&flag).expect("can-node"));
        NodeCli { stop, handle }
    }

    /// Stops the node and gives its report.
    pub fn finish(self) -> footfall_sim::can_node::ServeReport {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().expect("can-node thread")
    }
}

/// Where cargo put the programs a user starts (`footfall-controller`, `footfall-sim`): the
/// folder above this test's `deps/`, where `.ci/vm/hil.sh` builds them.
pub fn program(name: &str) -> std::path::PathBuf {
    let exe = std::env::current_exe().expect("the test's path");
    let dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("target/<profile>/deps/<test>");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: build the programs with the vcan features first (`cargo build --workspace \
         --features footfall-hal/vcan_tests,footfall-tests/vcan --bins`, as .ci/vm/hil.sh does)",
        path.display()
    );
    path
}

/// Waits for the controller's process to exit. The controller waits at start-up for nodes that
/// may never come: a node that died first ends the test (`what` names the run), with the
/// node's word for why on its stderr, instead of hanging it.
pub fn wait_for_controller(
    controller: &mut std::process::Child,
    node: &mut std::process::Child,
    what: &str,
) -> std::process::ExitStatus {
    loop {
        if let Some(status) = controller.try_wait().expect("footfall-controller") {
            return status;
        }
        if let Some(status) = node.try_wait().expect("can-node") {
            let _ = controller.kill();
            panic!("{what}: footfall-sim can-node exited first ({status}): see its stderr above");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}
