//! # Footfall on a NUCLEO-H743ZI2
//!
//! The portable controller (`footfall-firmware`) **learning** on an STM32H743ZI (Cortex-M7 at
//! 480 MHz, 2 MiB flash, 1 MiB SRAM), talking to the robot's drives and boom board over FDCAN1
//! in classic-CAN mode through footfall-hal's bus client. The learner (Section III) runs with a
//! sparse Poincaré map of [`POOL`] fields in the AXI SRAM; between trials its state is saved to
//! flash bank 2 and at power-up the newest sound record is loaded, so the robot learns across
//! power cycles without a computer on its bus.
//!
//! ```text
//! FDCAN1_IT0 (above TIM2) ─► each frame out of its FIFO, stamped with the cycle counter, into
//!                            the urgent / feedback queue (hal::rx); losses counted (can.rs)
//! FDCAN1_IT1 ─► TX buffers refilled from the transmit queue (hal::tx)
//! TIM2 update, 1 kHz ─► tick():
//!   now      DWT cycle counter, extended to 64 bits, in µs
//!   app      footfall_board::App::tick (the code the F446 board and the host's tests run):
//!            BusRobot::poll(now), the losses, the clear, Controller::tick, the COMMAND;
//!            a trial ends at a fall, at the step limit (the controller) or after 60 s; then
//!            torque off: the learner's updates finish, its state is saved (thread mode,
//!            persist.rs), and after 2 s of rest the next trial starts if the fault policy
//!            re-arms
//!   IWDG     fed by the app's tick and nowhere else: a tick that stops coming resets the board
//! thread mode ─► the save between trials (erasing a sector takes about a second), then WFI
//! ```
//!
//! Everything the tick does past the clock is `footfall-board` (firmware/board-app), with the
//! learner, the store's layout and the trials' times of [`footfall_board::h743`]; this crate is
//! the chip: clocks, FDCAN1 and its interrupts, flash bank 2, the IWDG, the models' place.
//!
//! Wiring: FDCAN1 on PD1 (TX) and PD0 (RX), on the ST Zio connector CN9 (UM2407); a
//! 3.3 V CAN transceiver (e.g. SN65HVD230) between them and the bus, 120 Ω at each end.
#![no_std]
#![no_main]

use core::cell::RefCell;
use core::mem::MaybeUninit;
use core::num::{NonZeroU8, NonZeroU16};
use core::ptr::addr_of_mut;

use critical_section::Mutex;
use defmt_rtt as _;
use panic_probe as _;

use fdcan::config::{GlobalFilter, NominalBitTiming};
use fdcan::filter::{Action, FilterType, StandardFilter, StandardFilterSlot};
use fdcan::interrupt::{InterruptLine, Interrupts};
use footfall_board::h743::{BoardFields, BoardModels, POOL};
use footfall_board::{Board, Setup};
use footfall_firmware::controller::Controller;
use footfall_firmware::learner::Learner;
use footfall_firmware::oscillator::OscillatorState;
use footfall_firmware::profile::Profile;
use footfall_firmware::store::{FlashStore, Record, StoreError};
use footfall_hal::bus::{BusConfig, BusRobot, StampedReceive};
#[cfg(footfall_drives)]
use footfall_hal::drives::client::Drives;
#[cfg(not(footfall_drives))]
use footfall_hal::drives::client::FootfallOnly;
use footfall_hal::drives::description::RobotBus;
use footfall_hal::protocol::ids;
use footfall_hal::protocol::ids::Role;
use footfall_hal::rx::{self, CycleClock, RxCounts, RxDrain, RxLosses, RxProducer};
use footfall_hal::tx::{TxQueue, TxStats};
use footfall_hal::types::Instant;
use heapless::spsc::Queue;
use stm32h7xx_hal::flash::FlashExt as _;

use stm32h7xx_hal::can::CanExt as _;
use stm32h7xx_hal::independent_watchdog::IndependentWatchdog;
use stm32h7xx_hal::pac::{self, Interrupt, TIM2, interrupt};
use stm32h7xx_hal::prelude::*;
use stm32h7xx_hal::rcc::PllConfigStrategy;
use stm32h7xx_hal::rcc::rec::FdcanClkSel;
use stm32h7xx_hal::timer::{Event as TimerEvent, Timer};

mod can;
mod flash;
mod models;
mod persist;
use can::CanFrame;
use models::ModelsHandle;

/// Core clock, Hz: 480 MHz (VOS0) from the ST-LINK's 8 MHz clock (HSE bypass).
const SYSCLK_HZ: u32 = 480_000_000;
/// FDCAN kernel clock, Hz: PLL1's Q output.
const FDCAN_HZ: u32 = 80_000_000;
/// Nominal bit timing for 1 Mbit/s at 80 MHz (the protocol's rate): prescaler 5 → 16 MHz, 16
/// time quanta: sync 1 + TSEG1 13 + TSEG2 2, SJW 2, sample point 87.5 % (CiA 301 asks 75–90 %).
const BIT_PRESCALER: u16 = 5;
const BIT_SEG1: u8 = 13;
const BIT_SEG2: u8 = 2;
const BIT_SJW: u8 = 2;
/// Bytes a blob received over the bus may have: a policy-only blob is 19.6 kB.
const BLOB_CAPACITY: usize = 20 * 1024;
/// IWDG timeout, ms: 20 ticks. The tick never waits for the flash: the save runs in thread
/// mode while the tick goes on.
const WATCHDOG_MS: u32 = 20;

/// The learner over the models in the AXI SRAM.
pub type BoardLearner = Learner<ModelsHandle, BoardFields>;

/// The AXI SRAM, 512 KiB.
const AXI_SRAM_BYTES: usize = 512 * 1024;
const _: () = assert!(
    BoardModels::BYTES <= AXI_SRAM_BYTES,
    "the learner's models must fit the AXI SRAM"
);

/// The robot's bus, built in (build.rs, `FOOTFALL_ROBOT_BUS`; every path in it whole).
mod robot_bus {
    include!(concat!(env!("OUT_DIR"), "/robot_bus.rs"));
}

/// The robot this build runs: the built-in description, or Footfall's own robot.
const ROBOT: RobotBus = match robot_bus::ROBOT_BUS {
    Some(robot) => robot,
    None => RobotBus::builtin(footfall_hal::types::Topology::HipsAndKnees),
};

#[cfg(not(footfall_drives))]
type DriveKinds = FootfallOnly;
#[cfg(footfall_drives)]
type DriveKinds = Drives;

// The learner's models (319 kB) in the AXI SRAM: a NOLOAD section (memory.x), zeroed in main
// before anything reads it (all zeros is a valid, never-configured `Models`).
#[allow(
    unsafe_code,
    reason = "the models' place: the AXI SRAM's NOLOAD section"
)]
#[unsafe(link_section = ".axisram")]
static mut MODELS: MaybeUninit<BoardModels> = MaybeUninit::uninit();
// Blob storage for a policy arriving over the bus, in the DTCM's .bss.
static mut BLOB: [u8; BLOB_CAPACITY] = [0; BLOB_CAPACITY];

// Handed from main to the TIM2 handler once.
static APP: Mutex<RefCell<Option<App>>> = Mutex::new(RefCell::new(None));

/// Frames the urgent queue holds (FIFO 1: e-stops, heartbeats, blob segments); as the F446
/// board: two cycles' worst case. (heapless: capacity N − 1.)
const URGENT_QUEUE: usize = 17;
/// Frames the feedback queue holds (FIFO 0): 6 cycles, past the 5 ms stale timeout.
const FEEDBACK_QUEUE: usize = 31;

static RX_COUNTS: RxCounts = RxCounts::new();
static mut URGENT: Queue<(CanFrame, u32), URGENT_QUEUE> = Queue::new();
static mut FEEDBACK: Queue<(CanFrame, u32), FEEDBACK_QUEUE> = Queue::new();

/// The bus client's driver: FDCAN1's transmit queue, and the queues the RX interrupt fills,
/// each frame stamped with its arrival.
struct BoardCan {
    rx: RxDrain<'static, CanFrame, u32>,
    // The tick's time and the cycle counter it was read from.
    tick_us: u64,
    tick_cycles: u32,
}

impl footfall_hal::embedded_can::nb::Can for BoardCan {
    type Frame = CanFrame;
    type Error = can::Never;

    /// Into the queue, and from there into the TX buffers as they free.
    fn transmit(&mut self, frame: &CanFrame) -> nb::Result<Option<CanFrame>, can::Never> {
        can::send(frame).map(|()| None)
    }

    fn receive(&mut self) -> nb::Result<CanFrame, can::Never> {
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
    ) -> nb::Result<(CanFrame, Option<Instant>), can::Never> {
        let (frame, cycles) = self.rx.pop().ok_or(nb::Error::WouldBlock)?;
        let us = rx::arrival_us(
            self.tick_us,
            self.tick_cycles,
            cycles,
            SYSCLK_HZ / 1_000_000,
        );
        Ok((frame, Some(Instant::from_ticks(us))))
    }

    fn frames_lost(&self) -> u32 {
        self.rx.losses().lost()
    }

    fn expire_transmits(&mut self) -> usize {
        can::expire()
    }

    fn discard_transmits(&mut self) {
        can::discard();
    }

    fn transmit_stats(&self) -> Option<TxStats> {
        can::stats()
    }
}

/// The tick over the bus (footfall-board), and what it needs of the chip.
struct App {
    app: footfall_board::App<BoardCan, &'static mut [u8; BLOB_CAPACITY], DriveKinds, BoardLearner>,
    clock: CycleClock<{ SYSCLK_HZ / 1_000_000 }>,
    timer: Timer<TIM2>,
    watchdog: IndependentWatchdog,
}

impl App {
    fn tick(&mut self) {
        let cycles = cortex_m::peripheral::DWT::cycle_count();
        let now = self.clock.at(cycles);
        let can = self.app.bus_mut().can_mut();
        (can.tick_us, can.tick_cycles) = (now.as_ticks(), cycles);
        self.app.tick(
            now,
            &mut Chip {
                watchdog: &mut self.watchdog,
            },
        );
    }
}

/// What the tick needs of the chip: the IWDG, the receive path's counters, the save in
/// thread mode (persist.rs).
struct Chip<'a> {
    watchdog: &'a mut IndependentWatchdog,
}

impl Board<BoardCan, BoardLearner> for Chip<'_> {
    fn feed_watchdog(&mut self) {
        self.watchdog.feed();
    }

    fn rx_losses(&mut self, can: &mut BoardCan) -> RxLosses {
        can.rx.losses()
    }

    fn save_busy(&self) -> bool {
        persist::busy()
    }

    fn take_save_result(&mut self) -> Option<Result<Record, StoreError>> {
        persist::take_result()
    }

    // Thread mode reads the models (persist.rs); the learner is not needed here.
    fn request_save(&mut self, _: &BoardLearner, trials: u32, oscillator: OscillatorState) -> bool {
        persist::request(trials, oscillator)
    }
}

#[cortex_m_rt::entry]
fn main() -> ! {
    let (Some(dp), Some(mut cp)) = (pac::Peripherals::take(), cortex_m::Peripherals::take()) else {
        panic!("peripherals taken twice");
    };
    let pwrcfg = dp.PWR.constrain().vos0(&dp.SYSCFG).freeze();
    let ccdr = dp
        .RCC
        .constrain()
        .use_hse(8.MHz())
        .bypass_hse()
        .sys_ck(SYSCLK_HZ.Hz())
        // PLL1's VCO at 960 MHz: P = 2 gives the core's 480, Q = 12 the FDCAN's 80.
        .pll1_strategy(PllConfigStrategy::Iterative)
        .pll1_q_ck(FDCAN_HZ.Hz())
        .freeze(pwrcfg, &dp.SYSCFG);
    defmt::assert_eq!(
        ccdr.clocks.pll1_q_ck().map(|f| f.raw()),
        Some(FDCAN_HZ),
        "CAN bit timing assumes 80 MHz"
    );
    cp.DCB.enable_trace();
    cp.DWT.enable_cycle_counter();
    // The instruction cache only: with the data cache off, the flash the save programs reads
    // back as it is, and the AXI SRAM needs no cache maintenance.
    cp.SCB.enable_icache();

    // The configuration walking is learned with in the simulator (the fingerprint checks it).
    let profile = Profile::learning();
    let controller_config = profile.controller;
    // The exploration of `learn`'s seed 1 (h743::RUN_SEED).
    let learner_config = profile
        .learner
        .with_run_seed(footfall_board::h743::RUN_SEED);
    let fingerprint = profile.fingerprint();

    let models = models::take();
    let mut learner = match Learner::new(learner_config, models) {
        Ok(learner) => learner,
        Err(_) => panic!("the learning profile's grids are valid"),
    };
    // The learner's state saved in flash bank 2: the newest sound record, else a fresh learner.
    let Some(bank2) = dp.FLASH.split().1 else {
        panic!("the STM32H743ZI has two flash banks");
    };
    let mut store = match FlashStore::new(flash::Bank2::new(bank2), footfall_board::h743::LAYOUT) {
        Ok(store) => store,
        Err(_) => panic!("the store's layout fits bank 2"),
    };
    if let Some(trials) =
        footfall_board::persist::load(&mut store, fingerprint, learner.models_mut())
    {
        learner.set_trials(trials);
    }

    // FDCAN1 on PD1/PD0 at 1 Mbit/s, classic CAN. The controller's filters (Role::Controller)
    // split over the two FIFOs: the e-stop and clear, heartbeats and blob segments into FIFO 1,
    // the drives' and the boom's feedback into FIFO 0; nothing else is kept (remote frames
    // are: a remote frame on the e-stop identifier stops the robot).
    let gpiod = dp.GPIOD.split(ccdr.peripheral.GPIOD);
    let fdcan_prec = ccdr.peripheral.FDCAN.kernel_clk_mux(FdcanClkSel::Pll1Q);
    let mut fd = dp.FDCAN1.fdcan(
        gpiod.pd1.into_alternate(),
        gpiod.pd0.into_alternate(),
        fdcan_prec,
    );
    fd.set_protocol_exception_handling(false);
    let (Some(prescaler), Some(seg1), Some(seg2), Some(sjw)) = (
        NonZeroU16::new(BIT_PRESCALER),
        NonZeroU8::new(BIT_SEG1),
        NonZeroU8::new(BIT_SEG2),
        NonZeroU8::new(BIT_SJW),
    ) else {
        panic!("bit timing constants are non-zero");
    };
    fd.set_nominal_bit_timing(NominalBitTiming {
        prescaler,
        seg1,
        seg2,
        sync_jump_width: sjw,
    });
    fd.set_frame_transmit(fdcan::config::FrameTransmissionConfig::ClassicCanOnly);
    fd.set_global_filter(GlobalFilter {
        handle_standard_frames: fdcan::config::NonMatchingFilter::Reject,
        handle_extended_frames: fdcan::config::NonMatchingFilter::Reject,
        reject_remote_standard_frames: false,
        reject_remote_extended_frames: true,
    });
    let filter = |slot: u8, id: u16, mask: u16, fifo1: bool| {
        let f = StandardFilter {
            filter: FilterType::BitMask { filter: id, mask },
            action: if fifo1 {
                Action::StoreInFifo1
            } else {
                Action::StoreInFifo0
            },
        };
        (StandardFilterSlot::from(slot), f)
    };
    let mut slots = 0u8;
    for (id, mask, fifo1) in [
        // 0x000 and 0x001: the e-stop and the operator's clear.
        (ids::EMERGENCY_STOP, 0x7FE, true),
        (ids::HEARTBEAT_BASE, 0x780, true),
        (ids::BLOB_SEGMENT, 0x7FF, true),
        (ids::DRIVE_FEEDBACK_BASE, 0x7F0, false),
    ] {
        let (slot, f) = filter(slots, id, mask, fifo1);
        fd.set_standard_filter(slot, f);
        slots += 1;
    }
    // The ODrive and MIT drives (their estimates, heartbeats, replies) into FIFO 0, as feedback.
    for f in ROBOT
        .filters(Role::Controller, 0)
        .iter()
        .skip(Role::Controller.filters().len())
    {
        if usize::from(slots) >= fdcan::message_ram::STANDARD_FILTER_MAX as usize {
            defmt::error!("more drive filters than FDCAN1's 28 standard filters: torque off");
            break;
        }
        let (slot, f) = filter(slots, f.id, f.mask, false);
        fd.set_standard_filter(slot, f);
        slots += 1;
    }
    let filters_ok = usize::from(slots)
        == 4 + ROBOT
            .filters(Role::Controller, 0)
            .len()
            .saturating_sub(Role::Controller.filters().len());
    // The receive interrupts on line 0, transmission complete on line 1; every TX buffer
    // raises it (TXBTIE).
    fd.enable_interrupts(
        Interrupts::RX_FIFO0_NEW_MSG | Interrupts::RX_FIFO1_NEW_MSG | Interrupts::TX_COMPLETE,
    );
    fd.select_interrupt_line_1(Interrupts::TX_COMPLETE);
    fd.enable_interrupt_line(InterruptLine::_0, true);
    fd.enable_interrupt_line(InterruptLine::_1, true);
    can::enable_tx_buffer_interrupts();
    let fd = fd.into_normal();
    let (control, tx, fifo0, fifo1) = fd.split();
    critical_section::with(|cs| {
        can::TX.borrow(cs).replace(Some(can::TxSide {
            tx,
            queue: TxQueue::new(),
        }))
    });
    #[allow(
        unsafe_code,
        reason = "the only references to the two receive queues, taken once"
    )]
    // SAFETY: URGENT and FEEDBACK are referenced here only, once, before the interrupts that
    // use their producers are unmasked.
    let (urgent, feedback) = unsafe { (&mut *addr_of_mut!(URGENT), &mut *addr_of_mut!(FEEDBACK)) };
    let (urgent_in, urgent_out) = urgent.split();
    let (feedback_in, feedback_out) = feedback.split();
    critical_section::with(|cs| {
        can::RX.borrow(cs).replace(Some(can::RxSide {
            fifo0,
            fifo1,
            control,
            feedback: RxProducer::new(feedback_in, &RX_COUNTS),
            urgent: RxProducer::new(urgent_in, &RX_COUNTS),
        }))
    });
    let board_can = BoardCan {
        rx: RxDrain::new(urgent_out, feedback_out, &RX_COUNTS),
        tick_us: 0,
        tick_cycles: 0,
    };

    defmt::assert!(ROBOT.topology == controller_config.topology);
    let limits_ok = ROBOT
        .present()
        .all(|(j, d)| d.torque_limit_nm >= controller_config.servo.torque_limit_nm[j.index()]);
    if !limits_ok {
        defmt::error!(
            "a drive of FOOTFALL_ROBOT_BUS gives less torque than the servo's limit: torque off"
        );
    }
    #[allow(unsafe_code, reason = "the only reference to BLOB, taken once")]
    // SAFETY: BLOB is referenced here only, once.
    let blob = unsafe { &mut *addr_of_mut!(BLOB) };
    let bus = BusRobot::with_drive_set(board_can, BusConfig::with_robot(ROBOT), blob);

    let mut timer = dp.TIM2.timer(1.kHz(), ccdr.peripheral.TIM2, &ccdr.clocks);
    timer.listen(TimerEvent::TimeOut);

    let mut watchdog = IndependentWatchdog::new(dp.IWDG);
    watchdog.start(WATCHDOG_MS.millis());

    let setup = Setup {
        timing: footfall_board::h743::TIMING,
        fingerprint,
        config_ok: limits_ok && filters_ok,
        policy_ok: true,
    };
    let app = App {
        app: footfall_board::App::new(bus, Controller::new(controller_config, learner), setup),
        clock: CycleClock::new(),
        timer,
        watchdog,
    };
    critical_section::with(|cs| APP.borrow(cs).replace(Some(app)));
    defmt::info!(
        "footfall: learning, sparse map of {} fields, 1 kHz tick on TIM2",
        POOL
    );
    #[allow(
        unsafe_code,
        reason = "priorities and unmasking after the handlers' state is in place"
    )]
    // SAFETY: every handler's state was handed over above; the priorities are set before the
    // interrupts are unmasked.
    unsafe {
        cp.NVIC.set_priority(Interrupt::FDCAN1_IT0, 0x10);
        cp.NVIC.set_priority(Interrupt::FDCAN1_IT1, 0x30);
        cp.NVIC.set_priority(Interrupt::TIM2, 0x80);
        cortex_m::peripheral::NVIC::unmask(Interrupt::FDCAN1_IT0);
        cortex_m::peripheral::NVIC::unmask(Interrupt::FDCAN1_IT1);
        cortex_m::peripheral::NVIC::unmask(Interrupt::TIM2);
    }
    // Thread mode: the save between trials, when the tick asks for one.
    loop {
        persist::run(&mut store, fingerprint);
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
        app.timer.clear_irq();
        app.tick();
    }
}

#[interrupt]
fn FDCAN1_IT0() {
    static mut STATE: Option<can::RxSide> = None;
    if STATE.is_none() {
        *STATE = critical_section::with(|cs| can::RX.borrow(cs).take());
    }
    if let Some(rx) = STATE {
        rx.on_interrupt();
    }
}

#[interrupt]
fn FDCAN1_IT1() {
    can::refill();
}
