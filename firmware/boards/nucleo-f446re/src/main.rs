//! # Footfall on a NUCLEO-F446RE
//!
//! The portable controller (`footfall-firmware`) on an STM32F446RE (Cortex-M4F, 168 MHz,
//! 512 KiB flash, 128 KiB RAM), talking to the robot's drives and boom board over CAN1 through
//! footfall-hal's bus client. The learner's Poincaré map (8000 fields, ~0.8 MB) does not fit
//! 128 KiB: this board runs a learned policy only (`PolicyOnly`: θ_act = A(x), no exploration,
//! no learning); learning stays on the Linux runner and in the simulator.
//!
//! ```text
//! TIM2 update, 1 kHz ─► tick():
//!   now      DWT cycle counter, extended to 64 bits, in µs
//!   bus      BusRobot::poll(now): drain CAN1's FIFO, heartbeat, blob status
//!   blob     a complete policy blob received over the bus → checked, then loaded (torque off)
//!   control  read_sensors → Controller::tick (safety, oscillator, policy, trajectory, servo)
//!   command  apply: one COMMAND frame (packed torques, or torque-off)
//!   trials   after REST_MS torque-off (the operator re-seats the robot), the next trial starts
//!            if the fault policy re-arms (`Controller::rearm`: after a fall or a joint limit)
//!   IWDG     fed here and nowhere else: a tick that stops coming resets the board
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
#![no_std]
#![no_main]

use core::cell::RefCell;
use core::ptr::addr_of_mut;

use bxcan::Fifo;
use bxcan::filter::Mask32;
use critical_section::Mutex;
use defmt_rtt as _;
use panic_probe as _;

use footfall_firmware::controller::{Controller, Event, Mode, TrialStart};
use footfall_firmware::learner::{Decision, FootPlacement, Policy, PolicyOnly, State, TrialEnd};
use footfall_firmware::params::{self, Contents, Target};
use footfall_firmware::profile::Profile;
use footfall_hal::bus::{BusConfig, BusRobot, Unstamped};
use footfall_hal::protocol::segmented::BlobKind;
use footfall_hal::robot::{apply, read_sensors};
use footfall_hal::types::{Command, Duration, Instant};

use stm32f4xx_hal::can::Can;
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
/// Torque-off time between trials, ms: the operator (or the simulator's boom node) puts the
/// robot back in the initial posture meanwhile. 2 s, as the simulator's node waits.
const REST_MS: u64 = 2_000;
/// IWDG timeout, ms: 20 ticks; long enough for loading a blob between trials (~2 ms).
const WATCHDOG_MS: u32 = 20;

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

// bxCAN's FIFO is drained in the tick, with no time of its own for a frame (issue #14: RX
// interrupts that stamp each frame are to come); see `App::tick`.
type CanBus = Unstamped<bxcan::Can<Can<CAN1>>>;

/// The policy run as is, over storage a blob from the bus can overwrite between trials.
struct ReplaceablePolicy {
    policy: &'static mut Policy,
    action_range_rad: (f32, f32),
}

impl ReplaceablePolicy {
    fn run(&self) -> PolicyOnly<&Policy> {
        PolicyOnly::new(&*self.policy, self.action_range_rad)
    }
}

impl FootPlacement for ReplaceablePolicy {
    fn start_trial(&mut self) {}

    fn section(&mut self, x: State, reward: Option<f32>) -> Decision {
        self.run().section(x, reward)
    }

    fn end_trial(&mut self, _end: TrialEnd) {}

    fn policy_mean(&self, x: State) -> f32 {
        self.run().policy_mean(x)
    }
    fn work(&mut self) {}
}

/// Microseconds since boot from the DWT cycle counter, which wraps every 25.6 s at 168 MHz;
/// read every millisecond, so at most one wrap lies between two reads.
struct Clock {
    last: u32,
    high: u64,
}

impl Clock {
    fn now(&mut self) -> Instant {
        let c = cortex_m::peripheral::DWT::cycle_count();
        if c < self.last {
            self.high += 1 << 32;
        }
        self.last = c;
        Instant::from_ticks((self.high | u64::from(c)) / u64::from(SYSCLK_HZ / 1_000_000))
    }
}

struct App {
    bus: BusRobot<CanBus, &'static mut [u8; BLOB_CAPACITY]>,
    controller: Controller<ReplaceablePolicy>,
    fingerprint: u32,
    policy_ok: bool,
    clock: Clock,
    timer: CounterHz<TIM2>,
    watchdog: IndependentWatchdog,
    off_since: Option<Instant>,
    bus_errors: u32,
    last_tick: Option<Instant>,
}

impl App {
    fn tick(&mut self) {
        let now = self.clock.now();
        // What the FIFO holds came in since the last tick: the drives' and the boom's answers
        // to its COMMAND, sent at once, so they count as arrived then. (The FIFO holds 3
        // frames and is read every tick: nothing in it is older.)
        let arrived = self.last_tick.unwrap_or(now);
        self.last_tick = Some(now);
        if self.bus.poll_arrived(now, arrived).is_err() {
            self.bus_errors = self.bus_errors.wrapping_add(1);
            if self.bus_errors.is_power_of_two() {
                defmt::warn!("CAN receive errors: {}", self.bus_errors);
            }
        }
        self.load_blob();

        let command = match read_sensors(&mut self.bus) {
            Ok(sensors) => {
                let out = self.controller.tick(now, &sensors);
                for event in &out.events {
                    log_event(event);
                }
                out.command
            }
            Err(_) => {
                // An emergency stop or a drive's fault: latched by the controller, which ends
                // the trial as at any fault.
                let events = if self.bus.emergency_stop().is_some() {
                    self.controller.emergency_stop(now)
                } else {
                    self.controller.robot_error(now)
                };
                for event in &events {
                    log_event(event);
                }
                Command::TorqueOff
            }
        };
        if apply(&mut self.bus, &command).is_err() {
            for event in &self.controller.robot_error(now) {
                log_event(event);
            }
        }
        self.next_trial(now, &command);
        self.watchdog.feed();
    }

    // A complete blob from the bus: loaded only between trials, checked before it is written.
    fn load_blob(&mut self) {
        let Some((kind, blob)) = self.bus.blob() else {
            return;
        };
        if self.controller.mode() == Mode::Walking {
            return;
        }
        if kind == BlobKind::LearnedState {
            let policy = &mut *self.controller.placement_mut().policy;
            match params::decode(blob, self.fingerprint, Target::Policy(policy)) {
                Ok(loaded) => {
                    self.policy_ok = true;
                    defmt::info!(
                        "policy loaded over the bus: {} bytes, {} trials",
                        blob.len(),
                        loaded.trials
                    );
                }
                Err(e) => defmt::error!(
                    "policy over the bus refused ({}), the old one stays",
                    defmt::Debug2Format(&e)
                ),
            }
        } else {
            defmt::warn!("blob of kind {} ignored", kind.code());
        }
        self.bus.release_blob();
    }

    // Torque off for REST_MS between trials; then the fault policy (`Recovery`) decides: a fall
    // or a joint limit clears, anything else (stale or non-finite readings, a drive or bus
    // error, an emergency stop) holds torque off until the board is reset.
    fn next_trial(&mut self, now: Instant, command: &Command) {
        if self.controller.mode() == Mode::Walking || !matches!(command, Command::TorqueOff) {
            self.off_since = None;
            return;
        }
        let since = *self.off_since.get_or_insert(now);
        let rested = now
            .checked_duration_since(since)
            .is_some_and(|d| d >= Duration::from_ticks(REST_MS * 1_000));
        if !(rested && self.policy_ok && self.bus.emergency_stop().is_none()) {
            return;
        }
        if self.controller.rearm().is_err() {
            return;
        }
        let start = TrialStart {
            phase_rad: 0.0,
            theta_act_rad: [0.0, 0.0],
        };
        if self.controller.start_trial(start).is_ok() {
            defmt::info!("trial starts");
        }
        self.off_since = None;
    }
}

fn log_event(event: &Event) {
    match *event {
        Event::Touchdown { leg, steps, .. } => {
            defmt::debug!("touchdown leg {} step {}", leg.index(), steps)
        }
        Event::Section { x, decision, .. } => defmt::debug!(
            "section x = ({}, {}), theta_act {}",
            x[0],
            x[1],
            decision.theta_act_rad
        ),
        Event::TrialEnded { steps, .. } => defmt::info!("trial ended after {} steps", steps),
        Event::Fault(f) => defmt::warn!("fault latched: {}", f.code.description()),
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

    // CAN1 on PA12/PA11 at 1 Mbit/s, every frame into FIFO 0 (the bus client filters).
    let gpioa = dp.GPIOA.split(&mut rcc);
    let can = dp.CAN1.can((gpioa.pa12, gpioa.pa11), &mut rcc);
    let mut can = bxcan::Can::builder(can).set_bit_timing(CAN_BTR).enable();
    can.modify_filters()
        .enable_bank(0, Fifo::Fifo0, Mask32::accept_all());
    let bus = BusRobot::with_blob_storage(
        Unstamped(can),
        BusConfig::new(controller_config.topology),
        blob,
    );

    let mut timer = dp.TIM2.counter_hz(&mut rcc);
    if timer.start(1.kHz()).is_err() {
        panic!("TIM2 cannot tick at 1 kHz");
    }
    timer.listen(TimerEvent::Update);

    let mut watchdog = IndependentWatchdog::new(dp.IWDG);
    watchdog.start(WATCHDOG_MS.millis());

    let app = App {
        bus,
        controller: Controller::new(
            controller_config,
            ReplaceablePolicy {
                policy,
                action_range_rad: learner_config.action_range_rad(),
            },
        ),
        fingerprint,
        policy_ok,
        clock: Clock { last: 0, high: 0 },
        timer,
        watchdog,
        off_since: None,
        bus_errors: 0,
        last_tick: None,
    };
    critical_section::with(|cs| APP.borrow(cs).replace(Some(app)));
    defmt::info!("footfall: policy only, 1 kHz tick on TIM2");
    #[allow(unsafe_code, reason = "unmasking TIM2 after its state is in place")]
    unsafe {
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
