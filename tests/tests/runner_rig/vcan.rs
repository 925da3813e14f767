//! What the vcan tests share: an interface of each test's own, and a monitor socket.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use footfall_hal::protocol::RawFrame;
use socketcan::{CanInterface, CanSocket, Socket};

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

/// Every frame on the bus, in order, from a socket of its own.
pub struct Monitor {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<Vec<RawFrame>>,
}

impl Monitor {
    /// Starts logging `iface`.
    pub fn start(iface: &str) -> Monitor {
        let socket = CanSocket::open(iface).expect("monitor socket");
        socket
            .set_read_timeout(Duration::from_millis(50))
            .expect("read timeout");
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let handle = std::thread::spawn(move || {
            let mut log = Vec::new();
            while !flag.load(Ordering::Relaxed) {
                if let Ok(frame) = socket.read_frame() {
                    log.push(RawFrame::from_can(&frame).expect("a classic data frame"));
                }
            }
            // What is still queued.
            while let Ok(frame) = socket.read_frame() {
                log.push(RawFrame::from_can(&frame).expect("a classic data frame"));
            }
            log
        });
        Monitor { stop, handle }
    }

    /// Stops and returns every frame seen, in order.
    pub fn finish(self) -> Vec<RawFrame> {
        std::thread::sleep(Duration::from_millis(100));
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().expect("monitor thread")
    }
}

/// `footfall-sim can-node`'s code path in a thread on `iface` (the five-link robot on flat
/// ground, the rig's trial reset), in lockstep or in real time; [`NodeCli::finish`] stops it.
pub struct NodeCli {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<footfall_sim::can_node::ServeReport>,
}

impl NodeCli {
    /// Starts the node.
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
        };
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let handle = std::thread::spawn(move || {
            footfall_sim::can_node::cli::run(&args, &flag).expect("can-node")
        });
        NodeCli { stop, handle }
    }

    /// Stops the node and gives its report.
    pub fn finish(self) -> footfall_sim::can_node::ServeReport {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().expect("can-node thread")
    }
}
