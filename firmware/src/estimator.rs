//! State estimation: each joint's angle and velocity, and the hip's position, at the tick's
//! time, from stamped readings and the torques the controller commanded.
//!
//! A reading is older than the tick that uses it: a bus delivers it one period late, a drive
//! samples before it answers, a velocity loop lags. Its stamp says when it arrived, not when it
//! was measured. The estimator
//!
//! 1. filters each joint's readings with a steady-state Kalman filter on a constant-acceleration
//!    model (state θ, θ̇, θ̈; the angle and the velocity measured), so that quantisation and
//!    velocity noise are averaged against the motion they must follow, not passed to the servo
//!    and the Poincaré section;
//! 2. estimates how many control periods older than its stamp says a reading really is, by the
//!    correlation of each new reading's velocity innovation with the commanded torque's change
//!    so many periods before: a torque step shows in the first reading measured after it, so the
//!    lag whose torque changes explain the innovations best is the readings' age (pooled over
//!    the joints, with forgetting, and hysteresis against flicker);
//! 3. carries the filtered state forward over that age, with the estimated acceleration, to the
//!    tick's time.
//!
//! The hip's position from the boom gets the same treatment with a constant-velocity model
//! (position measured): the fall check compares the height of now, not of a frame ago.
//!
//! The gains are the steady state of the Riccati recursion, computed once at construction for
//! the control period: a tick costs a few multiply-adds per joint. [`Estimation::Extrapolate`]
//! keeps the plain predictor (last reading carried forward by its stamp's age with the
//! acceleration of its last two velocities), for comparison and for tests.

use footfall_hal::types::{HipPosition, Instant, Joint, JointState, Sensors, Topology};
use nalgebra::{Matrix2, Matrix3, Matrix3x2, Vector2};

/// How readings become the state a tick uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Estimation {
    /// The last reading carried forward by its stamp's age plus
    /// [`EstimatorConfig::reading_delay_s`], with the acceleration of its last two velocity
    /// readings; no filtering, no age estimation.
    Extrapolate,
    /// The Kalman filter and the age estimate of the module doc.
    Kalman,
}

/// The estimator's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorConfig {
    /// Which estimator.
    pub estimation: Estimation,
    /// How old a reading is known to be beyond its stamp, s (the drive's sampling before it
    /// answers); the age estimate adds whole periods to this.
    pub reading_delay_s: f32,
    /// The angle reading's error, standard deviation, rad: a 12-bit encoder's quantisation
    /// (2π/4096/√12 = 0.44 mrad) by default.
    pub angle_noise_rad: f32,
    /// The velocity reading's error, standard deviation, rad/s.
    pub velocity_noise_rad_s: f32,
    /// How fast a joint's acceleration changes, the process noise of the model: the standard
    /// deviation of its change over one second of white jerk, rad/s³·√s.
    pub jerk_rad_s3: f32,
    /// The hip's acceleration, the process noise of its constant-velocity model, m/s²·√s.
    pub hip_acceleration_m_s2: f32,
    /// The hip position reading's error, standard deviation, m.
    pub hip_noise_m: f32,
    /// The most whole periods a reading may be older than its stamp and `reading_delay_s`
    /// say; 0 assumes that age and estimates none. At most [`MAX_EXTRA_PERIODS`].
    pub max_extra_periods: u8,
    /// The time constant of the age estimate's correlations, s.
    pub age_time_constant_s: f32,
}

/// The most periods the age estimate considers.
pub const MAX_EXTRA_PERIODS: u8 = 5;

// Lags the age estimate correlates over.
const LAGS: usize = MAX_EXTRA_PERIODS as usize + 1;
// Changes of the commanded torque kept, newest first: the change of period k is the torque of k
// periods ago less that of k + 1, for k below this (the oldest lag beyond the longest stamp age
// the estimate looks at).
const CHANGES: usize = 9;
// Ticks between re-decisions of the age.
const AGE_DECISION_TICKS: u32 = 32;
// A lag replaces the current one when it explains this much more.
const AGE_HYSTERESIS: f32 = 1.25;
// Readings further apart than this many periods restart a joint's filter from the reading.
const MAX_GAP_PERIODS: u64 = 8;

impl EstimatorConfig {
    /// The default: the Kalman filter, tuned for the envelope `learn` learns across (a 12-bit
    /// encoder, 0.1 rad/s velocity noise), an age of up to 5 periods estimated.
    pub const fn kalman() -> Self {
        EstimatorConfig {
            estimation: Estimation::Kalman,
            reading_delay_s: 0.0,
            angle_noise_rad: 4.43e-4,
            velocity_noise_rad_s: 0.1,
            jerk_rad_s3: 3.0e3,
            hip_acceleration_m_s2: 20.0,
            hip_noise_m: 1.0e-3,
            max_extra_periods: MAX_EXTRA_PERIODS,
            age_time_constant_s: 1.0,
        }
    }

    /// The plain predictor ([`Estimation::Extrapolate`]).
    pub const fn extrapolate() -> Self {
        EstimatorConfig {
            estimation: Estimation::Extrapolate,
            max_extra_periods: 0,
            ..Self::kalman()
        }
    }
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self::kalman()
    }
}

/// The steady-state gains of a joint's filter and its transition, for one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointGains {
    /// K (3×2): state correction per (angle, velocity) innovation.
    pub k: [[f32; 2]; 3],
    /// The period, s.
    pub dt_s: f32,
}

/// The steady-state gains of the hip's filter (an α-β filter): position and velocity
/// correction per position innovation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HipGains {
    /// α, dimensionless.
    pub alpha: f32,
    /// β/T, 1/s.
    pub beta_per_s: f32,
}

/// The joint filter's steady-state gain for period `dt_s`: the Riccati recursion iterated to
/// its fixed point (constant-acceleration model with white jerk of spectral density
/// `jerk²`, angle and velocity measured with independent errors).
pub fn joint_gains(config: &EstimatorConfig, dt_s: f32) -> JointGains {
    let t = dt_s;
    let f = Matrix3::new(1.0, t, 0.5 * t * t, 0.0, 1.0, t, 0.0, 0.0, 1.0);
    // White jerk of density q: the discretised process noise (Bar-Shalom, "Estimation with
    // Applications to Tracking and Navigation", 6.2.3).
    let q = config.jerk_rad_s3 * config.jerk_rad_s3;
    let (t2, t3, t4, t5) = (t * t, t * t * t, t * t * t * t, t * t * t * t * t);
    let qm = Matrix3::new(
        t5 / 20.0,
        t4 / 8.0,
        t3 / 6.0,
        t4 / 8.0,
        t3 / 3.0,
        t2 / 2.0,
        t3 / 6.0,
        t2 / 2.0,
        t,
    ) * q;
    let h = Matrix3x2::new(1.0, 0.0, 0.0, 1.0, 0.0, 0.0).transpose();
    let r = Matrix2::new(
        config.angle_noise_rad * config.angle_noise_rad,
        0.0,
        0.0,
        config.velocity_noise_rad_s * config.velocity_noise_rad_s,
    );
    let mut p = Matrix3::<f32>::identity();
    let mut k = Matrix3x2::<f32>::zeros();
    for _ in 0..400 {
        let prior = f * p * f.transpose() + qm;
        let s = h * prior * h.transpose() + r;
        let Some(s_inv) = s.try_inverse() else { break };
        k = prior * h.transpose() * s_inv;
        p = (Matrix3::identity() - k * h) * prior;
    }
    JointGains {
        k: [
            [k[(0, 0)], k[(0, 1)]],
            [k[(1, 0)], k[(1, 1)]],
            [k[(2, 0)], k[(2, 1)]],
        ],
        dt_s,
    }
}

/// The hip filter's steady-state gains for period `dt_s` (constant velocity, white
/// acceleration, position measured).
pub fn hip_gains(config: &EstimatorConfig, dt_s: f32) -> HipGains {
    let t = dt_s;
    let f = Matrix2::new(1.0, t, 0.0, 1.0);
    let q = config.hip_acceleration_m_s2 * config.hip_acceleration_m_s2;
    let qm = Matrix2::new(t * t * t / 3.0, t * t / 2.0, t * t / 2.0, t) * q;
    let r = config.hip_noise_m * config.hip_noise_m;
    let mut p = Matrix2::<f32>::identity();
    let mut k = Vector2::<f32>::zeros();
    for _ in 0..400 {
        let prior = f * p * f.transpose() + qm;
        let s = prior[(0, 0)] + r;
        if s <= 0.0 {
            break;
        }
        k = Vector2::new(prior[(0, 0)], prior[(1, 0)]) / s;
        let kh = Matrix2::new(k[0], 0.0, k[1], 0.0);
        p = (Matrix2::identity() - kh) * prior;
    }
    HipGains {
        alpha: k[0],
        beta_per_s: k[1],
    }
}

// One joint's filter: its state at the last reading's measurement time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct JointFilter {
    // θ, θ̇, θ̈ (rad, rad/s, rad/s²) as of the last reading.
    x: [f32; 3],
    // The last reading's stamp (arrival), µs; `None` before the first.
    stamp_us: Option<u64>,
    // The last velocity reading, for the extrapolating predictor's acceleration.
    last_velocity_rad_s: f32,
}

// The hip's filter, per axis (x, z): position and rate as of the last reading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct HipFilter {
    x: [[f32; 2]; 2],
    stamp_us: Option<u64>,
}

/// What the estimator gives a tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate {
    /// The joints at the tick's time, [`Joint::ALL`] order.
    pub joints: [JointState; 4],
    /// The hip's position at the tick's time.
    pub hip: HipPosition,
}

/// The estimator (module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator {
    config: EstimatorConfig,
    // Times in whole µs as u32: a 64-bit division or conversion is a library call on a
    // Cortex-M4F, a 32-bit one an instruction.
    period_us: u32,
    reading_delay_us: u32,
    gains: JointGains,
    hip_gains: HipGains,
    joints: [JointFilter; 4],
    hip: HipFilter,
    // The last tick's commanded torques.
    last_torques_nm: [f32; 4],
    // Per joint, the changes of its commanded torque, a ring written twice (at `k` and
    // `k + CHANGES`) so that the newest `CHANGES` from `head` on are one slice:
    // `changes[i][head]` the last tick's change, the one before it at `head + 1`, …
    changes: [[f32; 2 * CHANGES]; 4],
    head: usize,
    // Per joint and lag: the forgetting sums of innovation × torque change and of torque
    // change².
    // `sums[i][lag]` is (Σ e·u, Σ u²), side by side: one load and one store of the pair.
    sums: [[[f32; 2]; LAGS]; 4],
    forget: f32,
    extra_periods: u8,
    ticks: u32,
}

impl Estimator {
    /// An estimator for a loop of `period_s`.
    pub fn new(config: EstimatorConfig, period_s: f32) -> Self {
        let period_us = ((period_s * 1.0e6) as u32).max(1);
        let decisions_per_s = 1.0 / period_s.max(1.0e-6);
        Estimator {
            config,
            period_us,
            reading_delay_us: (config.reading_delay_s.max(0.0) * 1.0e6) as u32,
            gains: joint_gains(&config, period_s),
            hip_gains: hip_gains(&config, period_s),
            joints: [JointFilter::default(); 4],
            hip: HipFilter::default(),
            last_torques_nm: [0.0; 4],
            changes: [[0.0; 2 * CHANGES]; 4],
            head: 0,
            sums: [[[0.0; 2]; LAGS]; 4],
            forget: 1.0 - 1.0 / (config.age_time_constant_s.max(1.0e-3) * decisions_per_s),
            extra_periods: 0,
            ticks: 0,
        }
    }

    /// The settings.
    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// The joint filter's gains.
    pub fn gains(&self) -> &JointGains {
        &self.gains
    }

    /// The hip filter's gains.
    pub fn hip_gains(&self) -> &HipGains {
        &self.hip_gains
    }

    /// Periods the readings are estimated to be older than their stamps and
    /// [`EstimatorConfig::reading_delay_s`] say.
    pub fn extra_periods(&self) -> u8 {
        self.extra_periods
    }

    /// A trial starts: the filters and the age estimate restart from the next readings, so a
    /// trial depends on nothing before it (a learning run resumed from its checkpoint runs the
    /// trials a straight one does). The age is found again within the first second.
    pub fn restart(&mut self) {
        self.joints = [JointFilter::default(); 4];
        self.hip = HipFilter::default();
        self.last_torques_nm = [0.0; 4];
        self.changes = [[0.0; 2 * CHANGES]; 4];
        self.head = 0;
        self.sums = [[[0.0; 2]; LAGS]; 4];
        self.extra_periods = 0;
        self.ticks = 0;
    }

    /// The torques this tick commanded (zero when it commanded none), [`Joint::ALL`] order.
    pub fn commanded(&mut self, torques_nm: [f32; 4]) {
        self.head = if self.head == 0 {
            CHANGES - 1
        } else {
            self.head - 1
        };
        let h = self.head;
        for ((ring, &now), last) in self
            .changes
            .iter_mut()
            .zip(&torques_nm)
            .zip(&mut self.last_torques_nm)
        {
            let change = now - *last;
            ring[h] = change;
            ring[h + CHANGES] = change;
            *last = now;
        }
    }

    /// The state at `now` from `sensors` (module doc).
    pub fn estimate(&mut self, now: Instant, sensors: &Sensors) -> Estimate {
        let now_us = now.as_ticks();
        let topology = sensors.topology;
        let mut out = Estimate {
            joints: sensors.joints.map(|s| s.value),
            hip: sensors.hip.value,
        };
        match self.config.estimation {
            Estimation::Extrapolate => {
                for joint in Joint::ALL {
                    if topology.has(joint) {
                        out.joints[joint.index()] = self.extrapolated(joint, now_us, sensors);
                    }
                }
            }
            Estimation::Kalman => {
                for joint in Joint::ALL {
                    if topology.has(joint) {
                        out.joints[joint.index()] = self.filtered(joint, now_us, sensors);
                    }
                }
                out.hip = self.hip_filtered(now_us, sensors);
                self.ticks = self.ticks.wrapping_add(1);
                if self.config.max_extra_periods > 0
                    && self.ticks.is_multiple_of(AGE_DECISION_TICKS)
                {
                    self.decide_age(topology);
                }
            }
        }
        out
    }

    // The plain predictor for `joint`.
    fn extrapolated(&mut self, joint: Joint, now_us: u64, sensors: &Sensors) -> JointState {
        let i = joint.index();
        let reading = sensors.joints[i];
        let stamp_us = reading.stamp.as_ticks();
        let filter = &mut self.joints[i];
        match filter.stamp_us {
            Some(prev_us) if stamp_us > prev_us => {
                let dt_s = micros(stamp_us - prev_us) as f32 * 1.0e-6;
                filter.x[2] = (reading.value.velocity_rad_s - filter.last_velocity_rad_s) / dt_s;
                filter.last_velocity_rad_s = reading.value.velocity_rad_s;
                filter.stamp_us = Some(stamp_us);
            }
            Some(_) => {}
            None => {
                filter.x[2] = 0.0;
                filter.last_velocity_rad_s = reading.value.velocity_rad_s;
                filter.stamp_us = Some(stamp_us);
            }
        }
        let age_us = self
            .reading_delay_us
            .saturating_add(micros(now_us.saturating_sub(stamp_us)));
        if age_us == 0 {
            return reading.value;
        }
        let age_s = age_us as f32 * 1.0e-6;
        let v = reading.value.velocity_rad_s;
        let a = filter.x[2];
        JointState {
            angle_rad: reading.value.angle_rad + age_s * v + 0.5 * age_s * age_s * a,
            velocity_rad_s: v + age_s * a,
        }
    }

    // The Kalman filter and the age estimate for `joint`.
    fn filtered(&mut self, joint: Joint, now_us: u64, sensors: &Sensors) -> JointState {
        let i = joint.index();
        let reading = sensors.joints[i];
        let stamp_us = reading.stamp.as_ticks();
        let base_age_us = self
            .reading_delay_us
            .saturating_add(micros(now_us.saturating_sub(stamp_us)));
        let gains = self.gains;
        let dt = gains.dt_s;
        let filter = &mut self.joints[i];
        let steps = match filter.stamp_us {
            None => None,
            // The reading of every tick, a period after the last: no division.
            Some(prev_us) if stamp_us.wrapping_sub(prev_us) == u64::from(self.period_us) => Some(1),
            Some(prev_us) if stamp_us > prev_us => {
                Some(micros(stamp_us - prev_us).saturating_add(self.period_us / 2) / self.period_us)
            }
            Some(_) => Some(0),
        };
        match steps {
            Some(0) => {}
            Some(n) if n <= MAX_GAP_PERIODS as u32 => {
                let [mut th, mut w, a] = filter.x;
                let half_dt = 0.5 * dt;
                if n == 1 {
                    // As one turn of the loop below, without its unrolling.
                    th += dt * (w + half_dt * a);
                    w += dt * a;
                } else {
                    for _ in 0..n {
                        th += dt * (w + half_dt * a);
                        w += dt * a;
                    }
                }
                let e_th = reading.value.angle_rad - th;
                let e_w = reading.value.velocity_rad_s - w;
                let k = gains.k;
                filter.x = [
                    th + k[0][0] * e_th + k[0][1] * e_w,
                    w + k[1][0] * e_th + k[1][1] * e_w,
                    a + k[2][0] * e_th + k[2][1] * e_w,
                ];
                filter.stamp_us = Some(stamp_us);
                // A reading that follows its predecessor by one period: its velocity
                // innovation against the torque changes of each lag.
                if n == 1 && self.config.max_extra_periods > 0 {
                    let base =
                        (base_age_us.saturating_add(self.period_us / 2) / self.period_us) as usize;
                    let start = self.head + base;
                    let forget = self.forget;
                    let step = |sum: &mut [f32; 2], u: f32| {
                        *sum = [forget * sum[0] + e_w * u, forget * sum[1] + u * u];
                    };
                    if base <= CHANGES - LAGS {
                        // Every lag: a loop of fixed length, unrolled without a test a lag.
                        let changes: &[f32; LAGS] = self.changes[i][start..start + LAGS]
                            .try_into()
                            .unwrap_or(&[0.0; LAGS]);
                        for (sum, &u) in self.sums[i].iter_mut().zip(changes) {
                            step(sum, u);
                        }
                    } else if base < CHANGES {
                        // The lags whose torque change is still kept.
                        let changes = &self.changes[i][start..start + (CHANGES - base)];
                        for (sum, &u) in self.sums[i].iter_mut().zip(changes) {
                            step(sum, u);
                        }
                    }
                }
            }
            _ => {
                filter.x = [reading.value.angle_rad, reading.value.velocity_rad_s, 0.0];
                filter.stamp_us = Some(stamp_us);
            }
        }
        let age_us = base_age_us.saturating_add(u32::from(self.extra_periods) * self.period_us);
        let age_s = age_us as f32 * 1.0e-6;
        let [th, w, a] = filter.x;
        JointState {
            angle_rad: th + age_s * (w + 0.5 * age_s * a),
            velocity_rad_s: w + age_s * a,
        }
    }

    // The hip's α-β filter, per axis, carried to now.
    fn hip_filtered(&mut self, now_us: u64, sensors: &Sensors) -> HipPosition {
        let reading = sensors.hip;
        let stamp_us = reading.stamp.as_ticks();
        let measured = [reading.value.x_m, reading.value.z_m];
        let HipGains { alpha, beta_per_s } = self.hip_gains;
        match self.hip.stamp_us {
            Some(prev_us)
                if stamp_us > prev_us && stamp_us - prev_us <= 8 * u64::from(self.period_us) =>
            {
                // The gains are for one period; a longer gap is predicted over its length and
                // corrected with the one-period gains (a slight over-trust, bounded by the gap).
                let dt_s = micros(stamp_us - prev_us) as f32 * 1.0e-6;
                for (axis, z) in self.hip.x.iter_mut().zip(measured) {
                    let p = axis[0] + dt_s * axis[1];
                    let e = z - p;
                    *axis = [p + alpha * e, axis[1] + beta_per_s * e];
                }
                self.hip.stamp_us = Some(stamp_us);
            }
            Some(prev_us) if stamp_us <= prev_us => {}
            _ => {
                self.hip.x = [[measured[0], 0.0], [measured[1], 0.0]];
                self.hip.stamp_us = Some(stamp_us);
            }
        }
        let age_s = self
            .reading_delay_us
            .saturating_add(micros(now_us.saturating_sub(stamp_us))) as f32
            * 1.0e-6
            + f32::from(self.extra_periods) * self.gains.dt_s;
        HipPosition {
            x_m: self.hip.x[0][0] + age_s * self.hip.x[0][1],
            z_m: self.hip.x[1][0] + age_s * self.hip.x[1][1],
        }
    }

    // Re-decides the readings' age: the lag whose torque changes explain most of the
    // innovations' variance (Σ over joints of cov²/var), if it explains clearly more than the
    // current one and its covariance has the physical sign (more torque, more velocity).
    fn decide_age(&mut self, topology: Topology) {
        let max = usize::from(self.config.max_extra_periods.min(MAX_EXTRA_PERIODS));
        let mut explained = [0.0f32; LAGS];
        for joint in Joint::ALL {
            if !topology.has(joint) {
                continue;
            }
            let i = joint.index();
            for (lag, e) in explained.iter_mut().enumerate().take(max + 1) {
                let [eu, uu] = self.sums[i][lag];
                if eu > 0.0 && uu > 0.0 {
                    *e += eu * eu / uu;
                }
            }
        }
        let current = usize::from(self.extra_periods);
        let mut best = current;
        for (lag, &e) in explained.iter().enumerate().take(max + 1) {
            if e > explained[best] {
                best = lag;
            }
        }
        if best != current && explained[best] > AGE_HYSTERESIS * explained[current] {
            self.extra_periods = best as u8;
        }
    }
}

// `us` as u32, saturated: ages and gaps beyond 71 minutes are all "too old".
fn micros(us: u64) -> u32 {
    u32::try_from(us).unwrap_or(u32::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;
    use footfall_hal::types::Sample;

    fn sensors_at(stamp_us: u64, angle: f32, velocity: f32) -> Sensors {
        let stamp = Instant::from_ticks(stamp_us);
        let mut s = Sensors {
            now: stamp,
            topology: Topology::HipsAndKnees,
            joints: [Sample {
                value: JointState::default(),
                stamp,
            }; 4],
            contacts: [Sample { value: true, stamp }; 2],
            hip: Sample {
                value: HipPosition { x_m: 0.0, z_m: 0.5 },
                stamp,
            },
        };
        for j in &mut s.joints {
            j.value = JointState {
                angle_rad: angle,
                velocity_rad_s: velocity,
            };
        }
        s
    }

    #[test]
    fn hip_gains_are_the_riccati_fixed_point_in_closed_scalar_form() {
        // A second method: the same recursion written out element by element in f64, run to
        // convergence; the matrix form in f32 must land on its α and β/T.
        let config = EstimatorConfig::kalman();
        let t = 1.0e-3f64;
        let q = f64::from(config.hip_acceleration_m_s2).powi(2);
        let r = f64::from(config.hip_noise_m).powi(2);
        let (mut p11, mut p12, mut p22) = (1.0f64, 0.0f64, 1.0f64);
        let (mut a, mut b) = (0.0, 0.0);
        for _ in 0..200_000 {
            let m11 = p11 + 2.0 * t * p12 + t * t * p22 + q * t * t * t / 3.0;
            let m12 = p12 + t * p22 + q * t * t / 2.0;
            let m22 = p22 + q * t;
            a = m11 / (m11 + r);
            b = m12 / (m11 + r);
            p11 = (1.0 - a) * m11;
            p12 = (1.0 - a) * m12;
            p22 = m22 - b * m12;
        }
        let g = hip_gains(&config, t as f32);
        assert!(
            (f64::from(g.alpha) - a).abs() < 1e-3 * a.max(1e-3),
            "{g:?} vs α {a}"
        );
        assert!(
            (f64::from(g.beta_per_s) - b).abs() < 2e-3 * b,
            "{g:?} vs β/T {b}"
        );
        // A stable steady-state α-β filter: 0 < β < α < 1 (β as β/T times T).
        let beta = f64::from(g.beta_per_s) * t;
        let alpha = f64::from(g.alpha);
        assert!(
            beta > 0.0 && beta < alpha && alpha < 1.0,
            "α {alpha} β {beta}"
        );
    }

    #[test]
    fn a_constant_acceleration_is_tracked_without_lag_and_noise_is_averaged() {
        // A joint on a parabola θ = ½ a t², read exactly: after the transient the estimate of
        // now equals the truth (the model is exact); with a uniform ±q/2 quantisation added, the
        // velocity error is well below the raw difference quotient's q/T.
        let config = EstimatorConfig::kalman();
        let mut est = Estimator::new(config, 1.0e-3);
        let a = 40.0f32;
        let q = core::f32::consts::TAU / 4096.0;
        let mut worst = 0.0f32;
        let mut sq = 0.0f32;
        let mut n = 0;
        for k in 0..3000u64 {
            let t = k as f32 * 1.0e-3;
            let truth = 0.5 * a * t * t;
            let quantised = (truth / q).round() * q;
            let s = sensors_at(k * 1000, quantised, a * t);
            let e = est.estimate(Instant::from_ticks(k * 1000), &s);
            est.commanded([0.0; 4]);
            if k > 1000 {
                worst = worst.max((e.joints[0].angle_rad - truth).abs());
                sq += (e.joints[0].velocity_rad_s - a * t).powi(2);
                n += 1;
            }
        }
        let rms_v = (sq / n as f32).sqrt();
        assert!(
            worst < q,
            "angle error {worst} rad against a quantum of {q}"
        );
        assert!(rms_v < 0.2 * q / 1.0e-3, "velocity rms {rms_v} rad/s");
    }

    // A double integrator per joint (θ̈ = τ/J) driven by a PD servo on the estimate and a
    // pseudo-random torque, read `hidden` periods late but stamped as of arrival, one period
    // before the tick: the age estimate must find `hidden`.
    fn found_age(hidden: usize, estimation: EstimatorConfig) -> (u8, f32) {
        let mut est = Estimator::new(estimation, 1.0e-3);
        let dt = 1.0e-3f32;
        let inertia = 0.01f32;
        let mut state = [[0.0f32; 2]; 4];
        let mut history: heapless::Deque<[[f32; 2]; 4], 8> = heapless::Deque::new();
        let mut rng = 0x1234_5678u32;
        let mut torque = [0.0f32; 4];
        let mut sq = 0.0f32;
        for k in 0..20_000u64 {
            // The plant over the last period, with the torque of the last tick.
            for (s, tau) in state.iter_mut().zip(torque) {
                s[1] += dt * tau / inertia;
                s[0] += dt * s[1];
            }
            let _ = history.push_back(state);
            // Stamped a period before the tick: the state of then, `hidden` periods older.
            while history.len() > hidden + 2 {
                let _ = history.pop_front();
            }
            if history.len() < hidden + 2 {
                est.commanded(torque);
                continue;
            }
            let seen = *history.front().expect("one period at least");
            let now = (k + 1) * 1000;
            let mut s = sensors_at(now - 1000, 0.0, 0.0);
            for (j, v) in s.joints.iter_mut().zip(seen) {
                j.value = JointState {
                    angle_rad: v[0],
                    velocity_rad_s: v[1],
                };
            }
            let e = est.estimate(Instant::from_ticks(now), &s);
            for (i, tau) in torque.iter_mut().enumerate() {
                rng ^= rng << 13;
                rng ^= rng >> 17;
                rng ^= rng << 5;
                let kick = (rng as f32 / u32::MAX as f32 - 0.5) * 0.2;
                // A gait-like target (a swing every 0.4 s) and a kick of noise.
                let target = 0.3 * libm::sinf(k as f32 * 1.0e-3 * 15.7 + i as f32);
                *tau = 2.0 * (target - e.joints[i].angle_rad) - 0.05 * e.joints[i].velocity_rad_s
                    + kick;
                if k > 10_000 {
                    sq += (e.joints[i].velocity_rad_s - state[i][1]).powi(2);
                }
            }
            est.commanded(torque);
        }
        (est.extra_periods(), (sq / 40_000.0).sqrt())
    }

    #[test]
    fn the_readings_age_is_found_from_the_commanded_torques() {
        for hidden in 0..=5 {
            let (found, _) = found_age(hidden, EstimatorConfig::kalman());
            assert_eq!(usize::from(found), hidden, "{hidden} hidden periods");
        }
    }

    #[test]
    fn the_found_age_makes_the_estimate_of_now_better_than_the_assumed_one() {
        let (_, with) = found_age(2, EstimatorConfig::kalman());
        let (_, without) = found_age(
            2,
            EstimatorConfig {
                max_extra_periods: 0,
                ..EstimatorConfig::kalman()
            },
        );
        assert!(
            with < 0.7 * without,
            "velocity rms {with} against {without}"
        );
    }
}
