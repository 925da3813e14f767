//! The safety gate: the first thing every tick does.
//!
//! A reading that cannot be trusted, a joint beyond its mechanical limit, or a fall puts the robot
//! in torque-off, and it stays there — *latched* — until someone calls [`SafetyGate::reset`].
//! The gate is deliberately dumb: it knows nothing about gait or learning, only about what a
//! sensor snapshot may look like on a robot that is safe to drive.
//!
//! Checks, in order (the first that fails is the fault reported):
//! 1. every reading present on this robot is finite ([`FaultCode::NonFinite`]);
//! 2. every reading is physically plausible for a sensor — outside that it is a broken sensor or
//!    a corrupt frame, not a robot state ([`FaultCode::OutOfRange`]);
//! 3. every reading is fresh: measured no longer than `stale_timeout_us` before `now`
//!    ([`FaultCode::Stale`]) — a bus node that stopped answering shows up here;
//! 4. every joint is inside its mechanical limits ([`FaultCode::JointLimit`]);
//! 5. the hip is above `fall_height_m` ([`FaultCode::Fall`]).

use footfall_hal::types::{Instant, Joint, Sensors};

/// Why the gate latched torque-off: defined with the wire protocol, whose codes 1–7 it is.
pub use footfall_hal::protocol::FaultCode;

/// Which reading caused a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// A joint encoder.
    Joint(Joint),
    /// A foot switch, by leg index (0 left, 1 right).
    Contact(u8),
    /// The boom's hip position.
    Hip,
    /// Not a reading: the robot itself, or an operator.
    Robot,
    /// Not a reading: what the controller computed from them was not finite.
    Stage(Stage),
}

/// The controller's stages after the gate, for a fault in what they computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    /// The foot placement's θ_act.
    Placement,
    /// The trajectory's joint targets.
    Trajectory,
    /// The servo's torques.
    Servo,
}

/// What it takes to walk again after a fault: the one fault policy, asked by every program that
/// runs the controller (the runner, the board, the simulator; docs/protocol.md, "Faults").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Recovery {
    /// The gait failed (a fall, a joint driven past its limit): the robot lies where it fell,
    /// nothing is broken. The fault clears after the rest between trials, when the robot has
    /// been put back on its initial step, and the next trial may start.
    AfterRest,
    /// Something cannot be trusted (a reading non-finite, out of range or stale, a computed
    /// value non-finite, a drive or bus error, an emergency stop): torque stays off until an
    /// operator clears the fault ([`SafetyGate::reset`]: the runner's restart, the board's
    /// reset button or power cycle).
    Operator,
}

impl Recovery {
    /// The recovery of `code`.
    pub const fn of(code: FaultCode) -> Recovery {
        match code {
            FaultCode::Fall | FaultCode::JointLimit => Recovery::AfterRest,
            FaultCode::NonFinite
            | FaultCode::OutOfRange
            | FaultCode::Stale
            | FaultCode::RobotError
            | FaultCode::EmergencyStop => Recovery::Operator,
        }
    }
}

/// A latched fault: what and where, and when it was seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fault {
    /// What went wrong.
    pub code: FaultCode,
    /// Which reading.
    pub source: Source,
    /// When the gate saw it.
    pub at: Instant,
}

/// A closed interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Lower bound (inclusive).
    pub min: f32,
    /// Upper bound (inclusive).
    pub max: f32,
}

impl Range {
    /// `[min, max]`.
    pub const fn new(min: f32, max: f32) -> Range {
        Range { min, max }
    }

    /// Whether `v` is inside.
    pub fn contains(&self, v: f32) -> bool {
        v >= self.min && v <= self.max
    }

    /// The finite values inside both `self` and `other`: `meet(a, b).contains(v)` exactly when
    /// `a.contains(v) && b.contains(v) && v.is_finite()`. A NaN bound contains nothing, as in
    /// [`Range::contains`].
    fn meet(self, other: Range) -> Range {
        const NOTHING: Range = Range::new(f32::INFINITY, f32::NEG_INFINITY);
        if [self.min, self.max, other.min, other.max]
            .iter()
            .any(|b| b.is_nan())
        {
            return NOTHING;
        }
        Range::new(
            self.min.max(other.min).max(-f32::MAX),
            self.max.min(other.max).min(f32::MAX),
        )
    }
}

/// Every check of the gate on one value folded into one interval per reading, worked out once
/// from the limits: a snapshot passes when each reading is inside its interval and fresh.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Accepted {
    /// Per joint, in [`Joint::ALL`] order: finite, in the sensor's range and in its limits.
    angle_rad: [Range; 4],
    /// Finite and in the sensor's range.
    velocity_rad_s: Range,
    /// Finite and in the sensor's range.
    hip_x_m: Range,
    /// Finite, in the sensor's range and not fallen.
    hip_z_m: Range,
}

impl Accepted {
    fn of(c: &SafetyConfig) -> Accepted {
        let finite = Range::new(f32::NEG_INFINITY, f32::INFINITY);
        let angle = |j: Joint| {
            let limit = if j.is_knee() {
                c.knee_limit_rad
            } else {
                c.hip_limit_rad
            };
            c.angle_sensor_range_rad.meet(limit)
        };
        // `z < fall_height_m` is a fall: a NaN height makes nothing one.
        let standing = if c.fall_height_m.is_nan() {
            finite
        } else {
            Range::new(c.fall_height_m, f32::INFINITY)
        };
        Accepted {
            angle_rad: Joint::ALL.map(angle),
            velocity_rad_s: c.velocity_sensor_range_rad_s.meet(finite),
            hip_x_m: c.hip_x_sensor_range_m.meet(finite),
            hip_z_m: c.hip_z_sensor_range_m.meet(standing),
        }
    }
}

/// Limits of the safety gate. The defaults fit both of the paper's robots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// A reading older than this is stale, µs. 5 ms: five control periods, long enough to ride
    /// out one lost CAN frame, short enough that a falling leg moves < 1 cm in it.
    pub stale_timeout_us: u32,
    /// Joint angles a sensor can report at all, rad; outside is a sensor fault.
    pub angle_sensor_range_rad: Range,
    /// Joint velocities a sensor can report, rad/s; outside is a sensor fault.
    pub velocity_sensor_range_rad_s: Range,
    /// Hip heights the boom can report, m.
    pub hip_z_sensor_range_m: Range,
    /// Hip x positions the boom can report, m (a boom of a few metres radius, unwound).
    pub hip_x_sensor_range_m: Range,
    /// Mechanical limits of the hips, rad. ±70°: far beyond the ±10° pattern, before the thigh
    /// hits the boom mount.
    pub hip_limit_rad: Range,
    /// Mechanical limits of the knees, rad. −50° … 130°: the policy may ask for θ_act down to
    /// −0.7 rad (−40°), the swing flexes to 60°.
    pub knee_limit_rad: Range,
    /// Below this hip height the robot has fallen, m. 0.25 m: under the 0.35 m at which a trial
    /// ends, so a trial ends (a learning event) before the gate trips (a fault).
    pub fall_height_m: f32,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            stale_timeout_us: 5_000,
            angle_sensor_range_rad: Range::new(-core::f32::consts::PI, core::f32::consts::PI),
            velocity_sensor_range_rad_s: Range::new(-200.0, 200.0),
            hip_z_sensor_range_m: Range::new(-0.5, 2.0),
            hip_x_sensor_range_m: Range::new(-1000.0, 1000.0),
            hip_limit_rad: Range::new(-70f32.to_radians(), 70f32.to_radians()),
            knee_limit_rad: Range::new(-50f32.to_radians(), 130f32.to_radians()),
            fall_height_m: 0.25,
        }
    }
}

/// The gate: checks each snapshot, latches the first fault.
#[derive(Debug, Clone)]
pub struct SafetyGate {
    config: SafetyConfig,
    accepted: Accepted,
    latched: Option<Fault>,
}

impl SafetyGate {
    /// A gate with no fault latched.
    pub fn new(config: SafetyConfig) -> Self {
        SafetyGate {
            config,
            accepted: Accepted::of(&config),
            latched: None,
        }
    }

    /// The limits in force.
    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<Fault> {
        self.latched
    }

    /// Clears a latched fault, whatever its [`Recovery`]: an operator's act. The next
    /// [`check`](Self::check) decides afresh.
    pub fn reset(&mut self) {
        self.latched = None;
    }

    /// Clears a latched fault that clears after the rest ([`Recovery::AfterRest`]); refuses,
    /// and keeps, one that needs an operator. `Ok` with nothing latched.
    pub fn rearm(&mut self) -> Result<(), Fault> {
        match self.latched {
            Some(fault) if Recovery::of(fault.code) == Recovery::Operator => Err(fault),
            _ => {
                self.latched = None;
                Ok(())
            }
        }
    }

    /// Latches `code` from outside the sensor checks (a robot error, an e-stop). An earlier
    /// fault stays the one reported.
    pub fn trip(&mut self, code: FaultCode, source: Source, at: Instant) -> Fault {
        *self.latched.get_or_insert(Fault { code, source, at })
    }

    /// Checks a snapshot. `Err` with the latched fault if this or an earlier check failed.
    pub fn check(&mut self, now: Instant, sensors: &Sensors) -> Result<(), Fault> {
        if let Some(fault) = self.latched {
            return Err(fault);
        }
        match self.problem(now, sensors) {
            None => Ok(()),
            Some((code, source)) => Err(self.trip(code, source, now)),
        }
    }

    /// What is wrong with a snapshot, by the checks of the module doc (the first that fails),
    /// without latching it.
    pub fn problem(&self, now: Instant, s: &Sensors) -> Option<(FaultCode, Source)> {
        if self.all_good(now, s) {
            return None;
        }
        self.first_problem(now, s)
    }

    // Every check of `first_problem` at once, in one pass and without its order: true when
    // none fails, the case of nearly every tick. Each reading is compared with one interval
    // (`Accepted`) and each stamp with the oldest still fresh; on a Cortex-M4F that is about a
    // third of the ordered checks' instructions (firmware/qemu/count.sh). A failing snapshot
    // is then named by them.
    fn all_good(&self, now: Instant, s: &Sensors) -> bool {
        let a = &self.accepted;
        // Fresh: measured at most the timeout before `now`, or later (a stamp from the future
        // counts as fresh, as in `first_problem`).
        let oldest_us = now
            .as_ticks()
            .saturating_sub(u64::from(self.config.stale_timeout_us));
        let fresh = |stamp: Instant| stamp.as_ticks() >= oldest_us;
        let mut good = true;
        // All four joints, an absent one passing: a fixed count the compiler unrolls.
        for j in Joint::ALL {
            let i = j.index();
            let sample = s.joints[i];
            good &= !s.topology.has(j)
                | (a.angle_rad[i].contains(sample.value.angle_rad)
                    & a.velocity_rad_s.contains(sample.value.velocity_rad_s)
                    & fresh(sample.stamp));
        }
        let hip = s.hip.value;
        good & a.hip_x_m.contains(hip.x_m)
            & a.hip_z_m.contains(hip.z_m)
            & fresh(s.hip.stamp)
            & fresh(s.contacts[0].stamp)
            & fresh(s.contacts[1].stamp)
    }

    // The checks in the module doc's order: the first that fails.
    fn first_problem(&self, now: Instant, s: &Sensors) -> Option<(FaultCode, Source)> {
        let c = &self.config;
        let joints = s.topology.joints();
        let hip = s.hip.value;

        // 1. Finite.
        for &j in joints {
            let v = s.joints[j.index()].value;
            if !v.angle_rad.is_finite() || !v.velocity_rad_s.is_finite() {
                return Some((FaultCode::NonFinite, Source::Joint(j)));
            }
        }
        if !hip.x_m.is_finite() || !hip.z_m.is_finite() {
            return Some((FaultCode::NonFinite, Source::Hip));
        }

        // 2. Physically plausible for the sensor.
        for &j in joints {
            let v = s.joints[j.index()].value;
            if !c.angle_sensor_range_rad.contains(v.angle_rad)
                || !c.velocity_sensor_range_rad_s.contains(v.velocity_rad_s)
            {
                return Some((FaultCode::OutOfRange, Source::Joint(j)));
            }
        }
        if !c.hip_x_sensor_range_m.contains(hip.x_m) || !c.hip_z_sensor_range_m.contains(hip.z_m) {
            return Some((FaultCode::OutOfRange, Source::Hip));
        }

        // 3. Fresh. A stamp from the future (clock skew between nodes) counts as fresh.
        let stale = |stamp: Instant| {
            now.checked_duration_since(stamp)
                .is_some_and(|age| age.as_ticks() > u64::from(c.stale_timeout_us))
        };
        for &j in joints {
            if stale(s.joints[j.index()].stamp) {
                return Some((FaultCode::Stale, Source::Joint(j)));
            }
        }
        for (i, contact) in s.contacts.iter().enumerate() {
            if stale(contact.stamp) {
                return Some((FaultCode::Stale, Source::Contact(i as u8)));
            }
        }
        if stale(s.hip.stamp) {
            return Some((FaultCode::Stale, Source::Hip));
        }

        // 4. Mechanical limits.
        for &j in joints {
            let limit = if j.is_knee() {
                c.knee_limit_rad
            } else {
                c.hip_limit_rad
            };
            if !limit.contains(s.joints[j.index()].value.angle_rad) {
                return Some((FaultCode::JointLimit, Source::Joint(j)));
            }
        }

        // 5. Fall.
        if hip.z_m < c.fall_height_m {
            return Some((FaultCode::Fall, Source::Hip));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use footfall_hal::types::{HipPosition, JointState, Sample, Topology};

    fn at(us: u64) -> Instant {
        Instant::from_ticks(us)
    }

    fn healthy(now: Instant, topology: Topology) -> Sensors {
        let stamp = now;
        Sensors {
            now,
            topology,
            joints: [Sample {
                value: JointState {
                    angle_rad: 0.1,
                    velocity_rad_s: 0.5,
                },
                stamp,
            }; 4],
            contacts: [Sample { value: true, stamp }; 2],
            hip: Sample {
                value: HipPosition {
                    x_m: 0.0,
                    z_m: 0.39,
                },
                stamp,
            },
        }
    }

    // A value a check may take either way: the edges of the default limits, non-finite, or
    // anything in between.
    // Mostly `usual` (a healthy value), so that whole snapshots pass as often as they fail.
    fn edgy(usual: f32, edges: &'static [f32]) -> impl proptest::strategy::Strategy<Value = f32> {
        use proptest::prelude::*;
        prop_oneof![
            24 => Just(usual),
            1 => proptest::sample::select(edges),
            1 => Just(f32::NAN),
            1 => Just(f32::INFINITY),
            1 => Just(f32::NEG_INFINITY),
            1 => -4.0f32..4.0,
        ]
    }

    // A limit: mostly the default, sometimes an edge (unbounded, NaN, one that meets another).
    fn limit(usual: f32) -> impl proptest::strategy::Strategy<Value = f32> {
        use proptest::prelude::*;
        prop_oneof![
            12 => Just(usual),
            1 => Just(f32::NAN),
            1 => Just(f32::INFINITY),
            1 => Just(f32::NEG_INFINITY),
            1 => Just(0.1),
            1 => -4.0f32..4.0,
        ]
    }

    fn config() -> impl proptest::strategy::Strategy<Value = SafetyConfig> {
        use proptest::prelude::*;
        let d = SafetyConfig::default();
        let range =
            move |r: Range| (limit(r.min), limit(r.max)).prop_map(|(a, b)| Range::new(a, b));
        (
            prop_oneof![8 => Just(d.stale_timeout_us), 1 => 0u32..2_000_000],
            (
                range(d.angle_sensor_range_rad),
                range(d.velocity_sensor_range_rad_s),
            ),
            (range(d.hip_x_sensor_range_m), range(d.hip_z_sensor_range_m)),
            (range(d.hip_limit_rad), range(d.knee_limit_rad)),
            limit(d.fall_height_m),
        )
            .prop_map(
                |(stale_timeout_us, (angle, velocity), (x, z), (hip, knee), fall)| SafetyConfig {
                    stale_timeout_us,
                    angle_sensor_range_rad: angle,
                    velocity_sensor_range_rad_s: velocity,
                    hip_x_sensor_range_m: x,
                    hip_z_sensor_range_m: z,
                    hip_limit_rad: hip,
                    knee_limit_rad: knee,
                    fall_height_m: fall,
                },
            )
    }

    proptest::proptest! {
        // About one snapshot in ten passes every check.
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(4_000))]
        #[test]
        fn the_one_pass_check_passes_exactly_what_the_ordered_checks_pass(
            angles in proptest::collection::vec(edgy(0.1, &[-1.5, 1.5, -0.2, 2.5, -3.2, 3.2]), 4),
            velocities in proptest::collection::vec(edgy(0.5, &[-50.0, 50.0, 0.0]), 4),
            hip in proptest::collection::vec(edgy(0.39, &[0.0, 0.1, 0.15, 0.39, -5.0, 5.0, 2.0]), 2),
            // Age µs: a period, near the timeout, or from the future (negative).
            ages in proptest::collection::vec(proptest::prop_oneof![
                8 => proptest::strategy::Just(1_000i64),
                1 => 4_990i64..5_010,
                1 => -5_000i64..0,
            ], 7),
            knees in proptest::bool::ANY,
            config in config(),
            // Early (before a whole timeout has passed) or late.
            now_us in proptest::prop_oneof![3 => proptest::strategy::Just(1_000_000u64), 1 => 0u64..10_000],
        ) {
            let gate = SafetyGate::new(config);
            let now = at(now_us);
            let stamp = |age: i64| at(now_us.saturating_add_signed(-age));
            let topology = if knees { Topology::HipsAndKnees } else { Topology::HipsOnly };
            let mut s = healthy(now, topology);
            for i in 0..4 {
                s.joints[i].value = JointState {
                    angle_rad: angles[i],
                    velocity_rad_s: velocities[i],
                };
                s.joints[i].stamp = stamp(ages[i]);
            }
            s.contacts[0].stamp = stamp(ages[4]);
            s.contacts[1].stamp = stamp(ages[5]);
            s.hip = Sample {
                value: HipPosition { x_m: hip[0], z_m: hip[1] },
                stamp: stamp(ages[6]),
            };
            let passes = gate.first_problem(now, &s).is_none();
            proptest::prop_assert_eq!(gate.all_good(now, &s), passes);
        }
    }

    #[test]
    fn a_healthy_snapshot_passes() {
        let mut gate = SafetyGate::new(SafetyConfig::default());
        assert_eq!(
            gate.check(at(10), &healthy(at(10), Topology::HipsAndKnees)),
            Ok(())
        );
        assert_eq!(gate.fault(), None);
    }

    #[test]
    fn each_fault_is_detected_and_latched_until_reset() {
        type Breaker = fn(&mut Sensors);
        let cases: [(FaultCode, Source, Breaker); 9] = [
            (FaultCode::NonFinite, Source::Joint(Joint::KneeR), |s| {
                s.joints[3].value.angle_rad = f32::NAN
            }),
            (FaultCode::NonFinite, Source::Joint(Joint::HipL), |s| {
                s.joints[0].value.velocity_rad_s = f32::INFINITY
            }),
            (FaultCode::NonFinite, Source::Hip, |s| {
                s.hip.value.z_m = f32::NAN
            }),
            (FaultCode::OutOfRange, Source::Joint(Joint::HipR), |s| {
                s.joints[2].value.angle_rad = 4.0
            }),
            (FaultCode::OutOfRange, Source::Hip, |s| {
                s.hip.value.z_m = 7.0
            }),
            (FaultCode::Stale, Source::Contact(1), |s| {
                s.contacts[1].stamp = at(0)
            }),
            (FaultCode::Stale, Source::Hip, |s| s.hip.stamp = at(1_000)),
            (FaultCode::JointLimit, Source::Joint(Joint::KneeL), |s| {
                s.joints[1].value.angle_rad = -1.2
            }),
            (FaultCode::Fall, Source::Hip, |s| s.hip.value.z_m = 0.2),
        ];
        let now = at(100_000);
        for (code, source, breaker) in cases {
            let mut gate = SafetyGate::new(SafetyConfig::default());
            let mut s = healthy(now, Topology::HipsAndKnees);
            breaker(&mut s);
            let fault = gate.check(now, &s).unwrap_err();
            assert_eq!((fault.code, fault.source), (code, source), "case {code:?}");
            // Latched: a healthy snapshot does not clear it.
            let later = at(100_001);
            assert_eq!(
                gate.check(later, &healthy(later, Topology::HipsAndKnees)),
                Err(fault)
            );
            gate.reset();
            assert_eq!(
                gate.check(later, &healthy(later, Topology::HipsAndKnees)),
                Ok(())
            );
        }
    }

    #[test]
    fn staleness_is_measured_against_the_timeout() {
        let config = SafetyConfig::default();
        let timeout = u64::from(config.stale_timeout_us);
        let now = at(1_000_000);
        let mut s = healthy(now, Topology::HipsAndKnees);
        s.joints[0].stamp = at(1_000_000 - timeout);
        assert_eq!(SafetyGate::new(config).check(now, &s), Ok(()));
        s.joints[0].stamp = at(1_000_000 - timeout - 1);
        assert_eq!(
            SafetyGate::new(config).check(now, &s).unwrap_err().code,
            FaultCode::Stale
        );
    }

    #[test]
    fn absent_knees_of_the_three_link_robot_are_not_checked() {
        let now = at(50_000);
        let mut s = healthy(now, Topology::HipsOnly);
        s.joints[Joint::KneeL.index()] = Sample {
            value: JointState {
                angle_rad: f32::NAN,
                velocity_rad_s: 0.0,
            },
            stamp: at(0),
        };
        assert_eq!(
            SafetyGate::new(SafetyConfig::default()).check(now, &s),
            Ok(())
        );
    }

    #[test]
    fn the_first_fault_stays_reported() {
        let mut gate = SafetyGate::new(SafetyConfig::default());
        let first = gate.trip(FaultCode::EmergencyStop, Source::Robot, at(5));
        let second = gate.trip(FaultCode::Fall, Source::Hip, at(6));
        assert_eq!(first, second);
        assert_eq!(gate.fault().unwrap().code, FaultCode::EmergencyStop);
    }
}
