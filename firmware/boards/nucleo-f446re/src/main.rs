//! # Footfall on a NUCLEO-F446RE
//!
//! The portable controller (`footfall-firmware`) on an STM32F446RE (Cortex-M4F, 168 MHz,
//! 512 KiB flash, 128 KiB RAM), talking to the robot's drives and boom board over CAN1 through
//! footfall-hal's bus client. The learner's Poincaré map (8000 fields, ~0.8 MB) does not fit
//! 128 KiB: this board runs a learned policy only (`PolicyOnly`: θ_act = A(x), no exploration,
//! no learning); learning stays on the Linux runner and in the simulator.
//!
//! ```text
//! CAN1_RX1, CAN1_RX0 (above TIM2) ─► each frame out of its FIFO, stamped with the cycle counter,
//!                                    into the urgent / feedback queue (hal::rx); losses counted
//! TIM2 update, 1 kHz ─► tick():
//!   now      DWT cycle counter, extended to 64 bits, in µs
//!   app      footfall_board::App::tick (the code the H7 board and the host's tests run),
//!            with this board's IWDG and receive losses:
//!   bus      BusRobot::poll(now): drain the queues (urgent first), each reading stamped with its
//!            arrival; heartbeat (with the frames lost), blob status
//!   losses   a frame lost on receive since the first tick → fault (BusError), torque off
//!   blob     a complete policy blob received over the bus → checked, then loaded (torque off)
//!   control  read_sensors → Controller::tick (safety, oscillator, policy, trajectory, servo)
//!   command  apply: one COMMAND frame (packed torques, or torque-off)
//!   trials   after 2 s torque-off (the operator re-seats the robot), the next trial starts
//!            if the fault policy re-arms (`Controller::rearm`: after a fall or a joint limit),
//!            on a cycle whose COMMAND the boom board answers
//!   clear    the tool's CLEAR: the e-stop latch at once, a fault that waits for an operator
//!            once the readings are clean; then the rest, then the next trial
//!   IWDG     fed by the app's tick and nowhere else: a tick that stops coming resets the board
//! ```
//!
//! The policy is embedded at build time (`FOOTFALL_POLICY=path`, else `policy/default.fflp`;
//! see build.rs) and can be replaced over the bus by a segmented transfer of an FFLP blob
//! (`BlobKind::LearnedState`). A blob is loaded only while no trial runs; a refused blob (CRC,
//! version, fingerprint, values) leaves the running policy as it was. Logging is defmt over
//! RTT; `cargo run --release` flashes through probe-rs.
//!
//! Wiring: CAN1 on PA12 (TX) and PA11 (RX), on the ST morpho header; a 3.3 V CAN transceiver
//! (e.g. SN65HVD230) between them and the bus, 120 Ω at each end of the bus.
//!
//! The robot: Footfall's own by default (Footfall drives, one bus). `FOOTFALL_ROBOT_BUS=FILE`
//! builds in a `robot-bus.toml` (build.rs): ODrive or MIT drives, and a second bus on CAN2
//! (PB13 TX, PB12 RX) with its own RX interrupts and queues; each frame goes on its receiver's
//! bus (`footfall_hal::drives::routed`).
#![no_std]
#![no_main]

use core::cell::RefCell;
use core::ptr::addr_of_mut;

use bxcan::filter::Mask32;
use bxcan::{Fifo, Interrupts, Rx0, Rx1, StandardId, Tx};
use critical_section::Mutex;
use defmt_rtt as _;
use panic_probe as _;

use footfall_board::{Board, Setup, Timing};
use footfall_firmware::controller::Controller;
use footfall_firmware::learner::Policy;
use footfall_firmware::params::{self, Contents, Target};
use footfall_firmware::profile::Profile;
use footfall_hal::bus::{BusConfig, BusRobot, StampedReceive};
#[cfg(footfall_drives)]
use footfall_hal::drives::client::Drives;
#[cfg(not(footfall_drives))]
use footfall_hal::drives::client::FootfallOnly;
use footfall_hal::drives::description::RobotBus;
#[cfg(footfall_two_buses)]
use footfall_hal::drives::routed::Routed;
use footfall_hal::protocol::ids;
use footfall_hal::protocol::ids::Role;
use footfall_hal::rx::{self, CycleClock, RxCounts, RxDrain, RxLosses, RxProducer};
use footfall_hal::tx::{QUEUE_FRAMES, TxQueue, TxStats};
use footfall_hal::types::Instant;
use heapless::spsc::Queue;

use stm32f4xx_hal::can::Can;
#[cfg(footfall_two_buses)]
use stm32f4xx_hal::pac::CAN2;
use stm32f4xx_hal::pac::{self, CAN1, Interrupt, TIM2, interrupt};
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::rcc::Config;
use stm32f4xx_hal::timer::{CounterHz, Event as TimerEvent};
use stm32f4xx_hal::watchdog::IndependentWatchdog;

/// Core clock, Hz: 168 MHz from the ST-LINK's 8 MHz clock (HSE bypass).
const SYSCLK_HZ: u32 = 168_000_000;
/// APB1 clock, Hz, CAN1's clock.
const PCLK1_HZ: u32 = 42_000_000;
/// CAN bit timing for 1 Mbit/s at 42 MHz (the protocol's rate): prescaler 3 → 14 MHz, 14 time
/// quanta: sync 1 + TS1 11 + TS2 2, SJW 1, sample point 85.7 % (CiA 301 asks 75–90 %).
/// BTR = (SJW−1)<<24 | (TS2−1)<<20 | (TS1−1)<<16 | (BRP−1).
const CAN_BTR: u32 = (1 << 20) | (10 << 16) | 2;
/// Bytes a blob received over the bus may have: a policy-only blob is 19.6 kB.
const BLOB_CAPACITY: usize = 20 * 1024;
/// IWDG timeout, ms: 20 ticks; long enough for loading a blob between trials (~2 ms).
const WATCHDOG_MS: u32 = 20;

/// The robot's bus, built in (build.rs, `FOOTFALL_ROBOT_BUS`; every path in it whole).
mod robot_bus {
    include!(concat!(env!("OUT_DIR"), "/robot_bus.rs"));
}

/// The robot this build runs: the built-in description, or Footfall's own robot.
const ROBOT: RobotBus = match robot_bus::ROBOT_BUS {
    Some(robot) => robot,
    None => RobotBus::builtin(footfall_hal::types::Topology::HipsAndKnees),
};

/// The bus client's state for drives that are not Footfall's: none unless the robot has some.
#[cfg(not(footfall_drives))]
type DriveKinds = FootfallOnly;
#[cfg(footfall_drives)]
type DriveKinds = Drives;

/// The policy embedded at build time (build.rs).
static EMBEDDED_POLICY: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/policy.fflp"));

// The policy (19 kB) and the blob storage (20 kB) live in .bss, not on the stack.
#[allow(
    unsafe_code,
    reason = "all zeros is a valid, never-configured Policy (its doc)"
)]
static mut POLICY: Policy = unsafe { core::mem::zeroed() };
static mut BLOB: [u8; BLOB_CAPACITY] = [0; BLOB_CAPACITY];

// Handed from main to the TIM2 handler once.
static APP: Mutex<RefCell<Option<App>>> = Mutex::new(RefCell::new(None));

type Can1 = Can<CAN1>;

/// A received frame and the cycle counter when its RX interrupt took it from the FIFO.
type Stamped = (bxcan::Frame, u32);

/// Frames the urgent queue holds (FIFO 1: e-stops, heartbeats, blob segments). Worst case per
/// 1 ms cycle: 6 heartbeats (if every node's 100 ms phase met), one segment, e-stops: 8; the
/// queue holds two such cycles. (heapless: capacity N − 1.)
const URGENT_QUEUE: usize = 17;
/// Frames the feedback queue holds (FIFO 0: drive and boom feedback). Per cycle: 4 drives and
/// the boom every second: 5 at most; the queue holds 6 cycles, past the 5 ms stale timeout, so a
/// stalled tick loses no reading it could still use.
const FEEDBACK_QUEUE: usize = 31;

static RX_COUNTS: RxCounts = RxCounts::new();
static mut URGENT: Queue<Stamped, URGENT_QUEUE> = Queue::new();
static mut FEEDBACK: Queue<Stamped, FEEDBACK_QUEUE> = Queue::new();
/// An RX interrupt's state: its FIFO and its queue's producer.
type RxState<Fifo> = Option<(Fifo, RxProducer<'static, bxcan::Frame, u32>)>;

/// A receive FIFO's hand-over static and its interrupt: `main` puts the FIFO and its queue's
/// producer in `$shared` once; the interrupt `$handler` takes them on its first run and, on
/// every run, empties the FIFO into the queue ([`drain_fifo`]).
macro_rules! rx_interrupt {
    ($(#[$cfg:meta])* $shared:ident: $fifo:ty => $handler:ident) => {
        $(#[$cfg])*
        static $shared: Mutex<RefCell<RxState<$fifo>>> = Mutex::new(RefCell::new(None));

        $(#[$cfg])*
        #[interrupt]
        fn $handler() {
            static mut STATE: RxState<$fifo> = None;
            if STATE.is_none() {
                *STATE = critical_section::with(|cs| $shared.borrow(cs).take());
            }
            if let Some((fifo, queue)) = STATE {
                drain_fifo(|| fifo.receive(), queue);
            }
        }
    };
}

// CAN2's: the same, with queues and counts of its own.
#[cfg(footfall_two_buses)]
type Can2 = Can<CAN2>;
#[cfg(footfall_two_buses)]
static RX_COUNTS_2: RxCounts = RxCounts::new();
#[cfg(footfall_two_buses)]
static mut URGENT_2: Queue<Stamped, URGENT_QUEUE> = Queue::new();
#[cfg(footfall_two_buses)]
static mut FEEDBACK_2: Queue<Stamped, FEEDBACK_QUEUE> = Queue::new();

// The four receive FIFOs: feedback into FIFO 0, the urgent frames into FIFO 1, on each bus.
rx_interrupt!(RX0: Rx0<Can1> => CAN1_RX0);
rx_interrupt!(RX1: Rx1<Can1> => CAN1_RX1);
rx_interrupt!(#[cfg(footfall_two_buses)] RX0_2: Rx0<Can2> => CAN2_RX0);
rx_interrupt!(#[cfg(footfall_two_buses)] RX1_2: Rx1<Can2> => CAN2_RX1);

/// A bus's transmit side: bxCAN's three mailboxes and the queue in front of them, shared by the
/// tick (which queues a cycle's frames) and the bus's transmit-mailbox-empty interrupt (which
/// refills the mailboxes as frames go out). bxcan takes a frame only if it is more urgent than
/// every pending one, so the mailboxes hold the cycle's frames one after another in the
/// queue's order.
struct TxSide<I: bxcan::Instance> {
    tx: Tx<I>,
    queue: TxQueue<bxcan::Frame, QUEUE_FRAMES>,
}

type TxShared<I> = Mutex<RefCell<Option<TxSide<I>>>>;

static TX1: TxShared<Can1> = Mutex::new(RefCell::new(None));
#[cfg(footfall_two_buses)]
static TX2: TxShared<Can2> = Mutex::new(RefCell::new(None));

/// bxCAN's mailboxes as embedded-can's transmit, for the queue to fill.
struct Mailboxes<'a, I: bxcan::Instance>(&'a mut Tx<I>);

impl<I: bxcan::Instance> footfall_hal::embedded_can::nb::Can for Mailboxes<'_, I> {
    type Frame = bxcan::Frame;
    type Error = Never;

    fn transmit(&mut self, frame: &bxcan::Frame) -> nb::Result<Option<bxcan::Frame>, Never> {
        // A lower-priority frame bxCAN took out of a mailbox for this one comes back to the
        // queue.
        match self.0.transmit(frame) {
            Ok(status) => Ok(status.dequeued_frame().cloned()),
            Err(nb::Error::WouldBlock) => Err(nb::Error::WouldBlock),
            Err(nb::Error::Other(never)) => match never {},
        }
    }

    fn receive(&mut self) -> nb::Result<bxcan::Frame, Never> {
        Err(nb::Error::WouldBlock)
    }
}

/// Runs `f` on a bus's transmit side (nothing before `main` put it in place).
fn with_tx<I: bxcan::Instance, R>(
    side: &TxShared<I>,
    f: impl FnOnce(&mut TxSide<I>) -> R,
) -> Option<R> {
    critical_section::with(|cs| side.borrow_ref_mut(cs).as_mut().map(f))
}

/// Which bus's transmit side a driver uses.
#[derive(Clone, Copy)]
enum BoardTx {
    Can1,
    #[cfg(footfall_two_buses)]
    Can2,
}

impl BoardTx {
    fn send(self, frame: &bxcan::Frame) -> nb::Result<(), Never> {
        fn send<I: bxcan::Instance>(
            side: &TxShared<I>,
            frame: &bxcan::Frame,
        ) -> nb::Result<(), Never> {
            with_tx(side, |s| {
                s.queue.send(&mut Mailboxes(&mut s.tx), frame.clone())
            })
            .unwrap_or(Err(nb::Error::WouldBlock))
        }
        match self {
            BoardTx::Can1 => send(&TX1, frame),
            #[cfg(footfall_two_buses)]
            BoardTx::Can2 => send(&TX2, frame),
        }
    }

    fn expire(self) -> usize {
        fn expire<I: bxcan::Instance>(side: &TxShared<I>) -> usize {
            with_tx(side, |s| {
                let _ = s.queue.pump(&mut Mailboxes(&mut s.tx));
                s.queue.expire()
            })
            .unwrap_or(0)
        }
        match self {
            BoardTx::Can1 => expire(&TX1),
            #[cfg(footfall_two_buses)]
            BoardTx::Can2 => expire(&TX2),
        }
    }

    fn discard(self) {
        fn discard<I: bxcan::Instance>(side: &TxShared<I>) {
            with_tx(side, |s| s.queue.discard());
        }
        match self {
            BoardTx::Can1 => discard(&TX1),
            #[cfg(footfall_two_buses)]
            BoardTx::Can2 => discard(&TX2),
        }
    }

    fn stats(self) -> Option<TxStats> {
        fn stats<I: bxcan::Instance>(side: &TxShared<I>) -> Option<TxStats> {
            with_tx(side, |s| s.queue.stats())
        }
        match self {
            BoardTx::Can1 => stats(&TX1),
            #[cfg(footfall_two_buses)]
            BoardTx::Can2 => stats(&TX2),
        }
    }
}

/// A transmit-mailbox-empty interrupt: the flags cleared, the mailboxes refilled from the queue.
fn refill<I: bxcan::Instance>(side: &TxShared<I>) {
    with_tx(side, |s| {
        s.tx.clear_interrupt_flags();
        let _ = s.queue.pump(&mut Mailboxes(&mut s.tx));
    });
}

/// The bus client's driver for one bus: bxCAN's transmit mailboxes, and the queues the RX
/// interrupts fill, each frame stamped with its arrival.
struct BoardCan {
    tx: BoardTx,
    rx: RxDrain<'static, bxcan::Frame, u32>,
    // The tick's time and the cycle counter it was read from.
    tick_us: u64,
    tick_cycles: u32,
}

/// bxCAN's transmit cannot fail (its error type is `Infallible`); this is what `Can` needs.
#[derive(Debug)]
enum Never {}

impl footfall_hal::embedded_can::Error for Never {
    fn kind(&self) -> footfall_hal::embedded_can::ErrorKind {
        match *self {}
    }
}

impl footfall_hal::embedded_can::nb::Can for BoardCan {
    type Frame = bxcan::Frame;
    type Error = Never;

    /// Into the bus's queue, and from there into the mailboxes as they free: never refused
    /// unless the queue is full.
    fn transmit(&mut self, frame: &bxcan::Frame) -> nb::Result<Option<bxcan::Frame>, Never> {
        self.tx.send(frame).map(|()| None)
    }

    fn receive(&mut self) -> nb::Result<bxcan::Frame, Never> {
        self.rx
            .pop()
            .map(|(frame, _)| frame)
            .ok_or(nb::Error::WouldBlock)
    }
}

impl StampedReceive for BoardCan {
    fn receive_stamped(
        &mut self,
        _now: Instant,
    ) -> nb::Result<(bxcan::Frame, Option<Instant>), Never> {
        let (frame, cycles) = self.rx.pop().ok_or(nb::Error::WouldBlock)?;
        let us = rx::arrival_us(
            self.tick_us,
            self.tick_cycles,
            cycles,
            SYSCLK_HZ / 1_000_000,
        );
        Ok((frame, Some(Instant::from_ticks(us))))
    }

    /// FIFO overruns and full queues: the board's heartbeat carries them.
    fn frames_lost(&self) -> u32 {
        self.rx.losses().lost()
    }

    fn expire_transmits(&mut self) -> usize {
        self.tx.expire()
    }

    fn discard_transmits(&mut self) {
        self.tx.discard();
    }

    fn transmit_stats(&self) -> Option<TxStats> {
        self.tx.stats()
    }
}

/// One bus: its driver; two: both, each frame on its receiver's bus.
#[cfg(not(footfall_two_buses))]
type CanBus = BoardCan;
#[cfg(footfall_two_buses)]
type CanBus = Routed<BoardCan>;

/// The buses' drivers.
#[cfg(not(footfall_two_buses))]
fn boards(can: &mut CanBus) -> &mut [BoardCan] {
    core::slice::from_mut(can)
}
#[cfg(footfall_two_buses)]
fn boards(can: &mut CanBus) -> &mut [BoardCan] {
    can.buses_mut()
}

/// The receive path's losses over every bus.
fn losses(can: &mut CanBus) -> RxLosses {
    boards(can).iter().fold(
        RxLosses {
            fifo_overruns: 0,
            queue_overflows: 0,
            received: 0,
        },
        |sum, b| {
            let l = b.rx.losses();
            RxLosses {
                fifo_overruns: sum.fifo_overruns.saturating_add(l.fifo_overruns),
                queue_overflows: sum.queue_overflows.saturating_add(l.queue_overflows),
                received: sum.received.saturating_add(l.received),
            }
        },
    )
}

mod placement;
use placement::ReplaceablePolicy;

/// The tick over the bus (footfall-board), and what it needs of the chip.
struct App {
    // Footfall's own robot: no state or test in the tick for ODrive or MIT drives.
    app: footfall_board::App<
        CanBus,
        &'static mut [u8; BLOB_CAPACITY],
        DriveKinds,
        ReplaceablePolicy,
    >,
    clock: CycleClock<{ SYSCLK_HZ / 1_000_000 }>,
    timer: CounterHz<TIM2>,
    watchdog: IndependentWatchdog,
}

impl App {
    fn tick(&mut self) {
        let cycles = cortex_m::peripheral::DWT::cycle_count();
        let now = self.clock.at(cycles);
        for can in boards(self.app.bus_mut().can_mut()) {
            (can.tick_us, can.tick_cycles) = (now.as_ticks(), cycles);
        }
        self.app.tick(
            now,
            &mut Chip {
                watchdog: &mut self.watchdog,
            },
        );
    }
}

/// What the tick needs of the chip: the IWDG and the receive path's counters. Nothing is
/// saved between trials: the policy does not learn.
struct Chip<'a> {
    watchdog: &'a mut IndependentWatchdog,
}

impl Board<CanBus, ReplaceablePolicy> for Chip<'_> {
    fn feed_watchdog(&mut self) {
        self.watchdog.feed();
    }

    fn rx_losses(&mut self, can: &mut CanBus) -> RxLosses {
        losses(can)
    }
}

#[cortex_m_rt::entry]
fn main() -> ! {
    let (Some(dp), Some(mut cp)) = (pac::Peripherals::take(), cortex_m::Peripherals::take()) else {
        panic!("peripherals taken twice");
    };
    let mut rcc = dp.RCC.freeze(
        Config::hse(8.MHz())
            .bypass_hse_oscillator()
            .sysclk(SYSCLK_HZ.Hz())
            .pclk1(PCLK1_HZ.Hz()),
    );
    defmt::assert_eq!(
        rcc.clocks.pclk1().raw(),
        PCLK1_HZ,
        "CAN bit timing assumes 42 MHz"
    );
    cp.DCB.enable_trace();
    cp.DWT.enable_cycle_counter();

    // The statics, each referenced once, here.
    #[allow(
        unsafe_code,
        reason = "the only references to POLICY and BLOB, taken once"
    )]
    let (policy, blob) = unsafe { (&mut *addr_of_mut!(POLICY), &mut *addr_of_mut!(BLOB)) };
    // The configuration walking is learned with in the simulator (the fingerprint checks it).
    let profile = Profile::learning();
    // Over the bus, the readings are stamped at arrival and predicted to now.
    let controller_config = profile.controller;
    let learner_config = profile.learner;
    let fingerprint = profile.fingerprint();
    defmt::assert!(params::max_encoded_len(Contents::POLICY) <= BLOB_CAPACITY);
    let policy_ok = policy.reset(learner_config.state_grid).is_ok()
        && match params::decode(EMBEDDED_POLICY, fingerprint, Target::Policy(policy)) {
            Ok(loaded) => {
                defmt::info!("embedded policy: {} trials", loaded.trials);
                true
            }
            Err(e) => {
                defmt::error!(
                    "embedded policy refused ({}): torque off until one comes over the bus",
                    defmt::Debug2Format(&e)
                );
                false
            }
        };

    // CAN1 on PA12/PA11 at 1 Mbit/s. The controller's filters (Role::Controller) split over the
    // two FIFOs: the e-stop, heartbeats and blob segments into FIFO 1 (its interrupt first),
    // the drives' and the boom's feedback into FIFO 0. Each FIFO's interrupt empties it into
    // its queue, stamping every frame.
    let gpioa = dp.GPIOA.split(&mut rcc);
    let can = dp.CAN1.can((gpioa.pa12, gpioa.pa11), &mut rcc);
    let mut can = bxcan::Can::builder(can).set_bit_timing(CAN_BTR).enable();
    let std = |id: u16| StandardId::new(id).unwrap_or(StandardId::ZERO);
    can.modify_filters()
        // 0x000 and 0x001: the e-stop and the operator's clear, in one bank.
        .enable_bank(
            0,
            Fifo::Fifo1,
            Mask32::frames_with_std_id(std(ids::EMERGENCY_STOP), std(0x7FE)),
        )
        .enable_bank(
            1,
            Fifo::Fifo1,
            Mask32::frames_with_std_id(std(ids::HEARTBEAT_BASE), std(0x780)),
        )
        .enable_bank(
            2,
            Fifo::Fifo1,
            Mask32::frames_with_std_id(std(ids::BLOB_SEGMENT), std(0x7FF)),
        )
        .enable_bank(
            3,
            Fifo::Fifo0,
            Mask32::frames_with_std_id(std(ids::DRIVE_FEEDBACK_BASE), std(0x7F0)),
        );
    // The ODrive and MIT drives on CAN1 (their estimates, heartbeats, replies) into FIFO 0, as
    // feedback; the protocol's own filters, in the banks above, come first in
    // `RobotBus::filters`.
    {
        let mut filters = can.modify_filters();
        for (k, f) in ROBOT
            .filters(Role::Controller, 0)
            .iter()
            .skip(Role::Controller.filters().len())
            .enumerate()
        {
            filters.enable_bank(
                4 + k as u8,
                Fifo::Fifo0,
                Mask32::frames_with_std_id(std(f.id), std(f.mask)),
            );
        }
    }
    // CAN2 takes its filters from CAN1's banks 14 and up (its master), and starts after CAN1.
    #[cfg(footfall_two_buses)]
    let can2 = {
        let gpiob = dp.GPIOB.split(&mut rcc);
        let can2 = dp.CAN2.can((gpiob.pb13, gpiob.pb12), &mut rcc);
        let mut filters = can.modify_filters();
        filters.set_split(14);
        let mut slave = filters.slave_filters();
        slave.enable_bank(
            14,
            Fifo::Fifo1,
            Mask32::frames_with_std_id(std(ids::EMERGENCY_STOP), std(0x7FE)),
        );
        slave.enable_bank(
            15,
            Fifo::Fifo1,
            Mask32::frames_with_std_id(std(ids::HEARTBEAT_BASE), std(0x780)),
        );
        for (k, f) in ROBOT
            .filters(Role::Controller, 1)
            .iter()
            .skip(Role::Controller.filters().len())
            .enumerate()
        {
            slave.enable_bank(
                16 + k as u8,
                Fifo::Fifo0,
                Mask32::frames_with_std_id(std(f.id), std(f.mask)),
            );
        }
        drop(filters);
        let mut can2 = bxcan::Can::builder(can2).set_bit_timing(CAN_BTR).enable();
        can2.enable_interrupts(
            Interrupts::FIFO0_MESSAGE_PENDING
                | Interrupts::FIFO1_MESSAGE_PENDING
                | Interrupts::TRANSMIT_MAILBOX_EMPTY,
        );
        can2
    };
    can.enable_interrupts(
        Interrupts::FIFO0_MESSAGE_PENDING
            | Interrupts::FIFO1_MESSAGE_PENDING
            | Interrupts::TRANSMIT_MAILBOX_EMPTY,
    );
    let (tx, rx0, rx1) = can.split();
    critical_section::with(|cs| {
        TX1.borrow(cs).replace(Some(TxSide {
            tx,
            queue: TxQueue::new(),
        }))
    });
    #[allow(
        unsafe_code,
        reason = "the only references to the two receive queues, taken once"
    )]
    let (urgent, feedback) = unsafe { (&mut *addr_of_mut!(URGENT), &mut *addr_of_mut!(FEEDBACK)) };
    let (urgent_in, urgent_out) = urgent.split();
    let (feedback_in, feedback_out) = feedback.split();
    critical_section::with(|cs| {
        RX0.borrow(cs)
            .replace(Some((rx0, RxProducer::new(feedback_in, &RX_COUNTS))));
        RX1.borrow(cs)
            .replace(Some((rx1, RxProducer::new(urgent_in, &RX_COUNTS))));
    });
    let board_can = BoardCan {
        tx: BoardTx::Can1,
        rx: RxDrain::new(urgent_out, feedback_out, &RX_COUNTS),
        tick_us: 0,
        tick_cycles: 0,
    };
    #[cfg(not(footfall_two_buses))]
    let can_bus: CanBus = board_can;
    #[cfg(footfall_two_buses)]
    let can_bus: CanBus = {
        let (tx2, rx0_2, rx1_2) = can2.split();
        critical_section::with(|cs| {
            TX2.borrow(cs).replace(Some(TxSide {
                tx: tx2,
                queue: TxQueue::new(),
            }))
        });
        #[allow(
            unsafe_code,
            reason = "the only references to CAN2's two receive queues, taken once"
        )]
        let (urgent, feedback) =
            unsafe { (&mut *addr_of_mut!(URGENT_2), &mut *addr_of_mut!(FEEDBACK_2)) };
        let (urgent_in, urgent_out) = urgent.split();
        let (feedback_in, feedback_out) = feedback.split();
        critical_section::with(|cs| {
            RX0_2
                .borrow(cs)
                .replace(Some((rx0_2, RxProducer::new(feedback_in, &RX_COUNTS_2))));
            RX1_2
                .borrow(cs)
                .replace(Some((rx1_2, RxProducer::new(urgent_in, &RX_COUNTS_2))));
        });
        let second = BoardCan {
            tx: BoardTx::Can2,
            rx: RxDrain::new(urgent_out, feedback_out, &RX_COUNTS_2),
            tick_us: 0,
            tick_cycles: 0,
        };
        match Routed::new([board_can, second], ROBOT, Role::Controller) {
            Some(routed) => routed,
            None => panic!("the built-in description has two buses"),
        }
    };
    defmt::assert!(ROBOT.topology == controller_config.topology);
    // A drive that gives less torque than the servo may command would clip what the controller
    // does not know about (the Linux runner refuses such a description the same way).
    let limits_ok = ROBOT
        .present()
        .all(|(j, d)| d.torque_limit_nm >= controller_config.servo.torque_limit_nm[j.index()]);
    if !limits_ok {
        defmt::error!(
            "a drive of FOOTFALL_ROBOT_BUS gives less torque than the servo's limit: torque off"
        );
    }
    let bus = BusRobot::with_drive_set(can_bus, BusConfig::with_robot(ROBOT), blob);

    let mut timer = dp.TIM2.counter_hz(&mut rcc);
    if timer.start(1.kHz()).is_err() {
        panic!("TIM2 cannot tick at 1 kHz");
    }
    timer.listen(TimerEvent::Update);

    let mut watchdog = IndependentWatchdog::new(dp.IWDG);
    watchdog.start(WATCHDOG_MS.millis());

    let controller = Controller::new(
        controller_config,
        ReplaceablePolicy {
            policy,
            action_range_rad: learner_config.action_range_rad(),
        },
    );
    let setup = Setup {
        timing: Timing::POLICY,
        fingerprint,
        config_ok: limits_ok,
        policy_ok,
    };
    let app = App {
        app: footfall_board::App::new(bus, controller, setup),
        clock: CycleClock::new(),
        timer,
        watchdog,
    };
    critical_section::with(|cs| APP.borrow(cs).replace(Some(app)));
    defmt::info!("footfall: policy only, 1 kHz tick on TIM2");
    // The RX interrupts preempt the tick (a lower number is a higher priority), FIFO 1's
    // (the e-stop's) first: a frame waits in its FIFO for microseconds, never for a tick. The
    // TX interrupts too: a mailbox that frees mid-tick is refilled from the queue at once.
    #[allow(
        unsafe_code,
        reason = "priorities and unmasking after the handlers' state is in place"
    )]
    unsafe {
        cp.NVIC.set_priority(Interrupt::CAN1_RX1, 0x10);
        cp.NVIC.set_priority(Interrupt::CAN1_RX0, 0x20);
        cp.NVIC.set_priority(Interrupt::CAN1_TX, 0x30);
        cp.NVIC.set_priority(Interrupt::TIM2, 0x80);
        cortex_m::peripheral::NVIC::unmask(Interrupt::CAN1_RX1);
        cortex_m::peripheral::NVIC::unmask(Interrupt::CAN1_RX0);
        cortex_m::peripheral::NVIC::unmask(Interrupt::CAN1_TX);
        #[cfg(footfall_two_buses)]
        {
            cp.NVIC.set_priority(Interrupt::CAN2_RX1, 0x10);
            cp.NVIC.set_priority(Interrupt::CAN2_RX0, 0x20);
            cp.NVIC.set_priority(Interrupt::CAN2_TX, 0x30);
            cortex_m::peripheral::NVIC::unmask(Interrupt::CAN2_RX1);
            cortex_m::peripheral::NVIC::unmask(Interrupt::CAN2_RX0);
            cortex_m::peripheral::NVIC::unmask(Interrupt::CAN2_TX);
        }
        cortex_m::peripheral::NVIC::unmask(Interrupt::TIM2);
    }
    loop {
        cortex_m::asm::wfi();
    }
}

#[interrupt]
fn TIM2() {
    static mut STATE: Option<App> = None;
    if STATE.is_none() {
        *STATE = critical_section::with(|cs| APP.borrow(cs).take());
    }
    if let Some(app) = STATE {
        let _ = app.timer.wait();
        app.tick();
    }
}

/// Empties a receive FIFO into its queue, each frame stamped with the cycle counter. An overrun
/// (a frame came with the FIFO full) is counted, and the FIFO read on.
fn drain_fifo(
    mut receive: impl FnMut() -> nb::Result<bxcan::Frame, bxcan::OverrunError>,
    queue: &mut RxProducer<'static, bxcan::Frame, u32>,
) {
    loop {
        match receive() {
            Ok(frame) => {
                queue.push(frame, cortex_m::peripheral::DWT::cycle_count());
            }
            Err(nb::Error::Other(_overrun)) => queue.counts().fifo_overrun(),
            Err(nb::Error::WouldBlock) => break,
        }
    }
}

#[interrupt]
fn CAN1_TX() {
    refill(&TX1);
}

#[cfg(footfall_two_buses)]
#[interrupt]
fn CAN2_TX() {
    refill(&TX2);
}
