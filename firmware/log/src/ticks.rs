//! Records from the controller's own types: the runner, the board's host tools and the
//! simulator build their `/tick`, `/section` and `/event` messages here, so a robot's log and a
//! simulated one say the same thing in the same words.

use std::borrow::Cow;

use footfall_firmware::controller::{Event, Telemetry};
use footfall_firmware::safety::Fault;
use footfall_hal::types::{Command, Joint, Sensors};

use crate::records::{EventRecord, Reading, Record, SectionRecord, TickRecord, Truth};

/// The gate's verdict for `/tick`: the latched fault's code, "startup" before every node
/// answered, else "ok".
pub fn gate(fault: Option<Fault>, startup: bool) -> Cow<'static, str> {
    match (fault, startup) {
        (Some(f), _) => Cow::Owned(format!("{:?}", f.code)),
        (None, true) => Cow::Borrowed("startup"),
        (None, false) => Cow::Borrowed("ok"),
    }
}

/// One tick's record: `sensors` as the tick read them (`None`: no readings this tick), the
/// controller's telemetry after it, the command it sent.
pub fn tick(
    cycle: u64,
    t_us: u64,
    sensors: Option<&Sensors>,
    telemetry: &Telemetry,
    command: &Command,
    gate: Cow<'static, str>,
    truth: Option<Truth>,
) -> TickRecord {
    let readings = Joint::ALL.map(|j| {
        let s = sensors.filter(|s| s.topology.has(j))?;
        let r = s.joints[j.index()];
        Some(Reading {
            angle_rad: r.value.angle_rad,
            velocity_rad_s: r.value.velocity_rad_s,
            stamp_us: r.stamp.as_ticks(),
        })
    });
    TickRecord {
        t_us,
        cycle,
        readings,
        contacts: [0, 1].map(|i| sensors.map(|s| s.contacts[i].value)),
        hip_m: sensors.map(|s| [s.hip.value.x_m, s.hip.value.z_m]),
        estimate: telemetry.joints.map(|j| [j.angle_rad, j.velocity_rad_s]),
        phase_rad: telemetry.phase_rad,
        omega_hat_rad_s: telemetry.omega_hat_rad_s,
        target_rad: telemetry.desired_rad,
        theta_act_rad: telemetry.theta_act_rad,
        torque_nm: match command {
            Command::Torques(t) => Some(t.0),
            Command::TorqueOff => None,
        },
        gate,
        truth,
    }
}

/// The records of a tick's `events` in trial `trial` (from 1), in order.
pub fn events(t_us: u64, trial: u32, events: &[Event], mut record: impl FnMut(Record)) {
    for event in events {
        record(match *event {
            Event::Section { x, decision, .. } => Record::Section(SectionRecord {
                t_us,
                trial,
                x,
                theta_act_rad: decision.theta_act_rad,
                value: decision.value,
                td_error: decision.td_error,
            }),
            Event::TrialEnded {
                outcome,
                steps,
                total_reward,
            } => Record::Event(EventRecord {
                t_us,
                kind: "trial_end".into(),
                detail: format!(
                    "trial {trial}: {outcome:?} after {steps} steps, reward {total_reward}"
                ),
            }),
            Event::Fault(fault) => Record::Event(EventRecord {
                t_us,
                kind: "fault".into(),
                detail: format!("{:?} from {:?}", fault.code, fault.source),
            }),
            Event::Touchdown { leg, steps, .. } => Record::Event(EventRecord {
                t_us,
                kind: "touchdown".into(),
                detail: format!("{leg:?}, step {steps}"),
            }),
        });
    }
}

/// A trial's start (`/event`).
pub fn trial_start(t_us: u64, trial: u32, detail: impl Into<String>) -> Record {
    let detail = detail.into();
    Record::Event(EventRecord {
        t_us,
        kind: "trial_start".into(),
        detail: if detail.is_empty() {
            format!("trial {trial}")
        } else {
            format!("trial {trial}: {detail}")
        },
    })
}
