//! The robots a policy is learned for and walked on: a point of sensing and plant
//! ([`Variation`]) and the ranges they are sampled from ([`Envelope`], `learn --envelope FILE`).
//!
//! A real robot's readings and body are never the simulator's: an encoder of fewer bits, a noisier
//! velocity, a latency nobody measured to the period, links heavier than drawn, a floor that is
//! softer, slipperier or not level. `learn` samples one [`Variation`] per trial (or per seed) from
//! the [`Envelope`], so that what it learns is learned for the family, and
//! `footfall-sim robustness` walks policies on a grid of them.
//!
//! ```toml
//! # envelope.toml: every range is [low, high], sampled uniformly (the bandwidth log-uniformly)
//! resample = "trial"                      # or "seed"
//! [sensing]
//! encoder_bits = [10, 14]                 # counts per revolution 2^bits, whole bits
//! velocity_noise_rad_s = [0.0, 0.2]       # standard deviation, per reading
//! extra_delay_periods = [0, 2]            # control periods beyond the bus's own
//! pll_bandwidth_rad_s = [300.0, 3000.0]   # the drive's velocity loop
//! [plant]
//! mass_scale = [0.8, 1.2]                 # each link's mass and inertia, independently
//! ground_stiffness_scale = [0.5, 1.5]
//! ground_damping_scale = [0.5, 1.5]
//! friction_scale = [0.5, 1.5]
//! slope_deg = [0.0, 3.0]                  # downhill
//! ```

use std::path::Path;

use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::model::RobotModel;
use crate::robot::{SensorConfig, SimConfig, VelocityEstimate};

/// One robot of the family: how its readings differ from Footfall's drives, and how its body
/// and ground differ from the model. [`Variation::NOMINAL`] changes nothing; a field missing
/// from its TOML is nominal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Variation {
    /// Encoder resolution, bits per revolution; `None`: the base sensors' own.
    pub encoder_bits: Option<u32>,
    /// Gaussian noise added to each velocity reading, rad/s (standard deviation).
    pub velocity_noise_rad_s: f64,
    /// Control periods the readings lag beyond the base sensors' own; the controller is not told.
    pub extra_delay_periods: u32,
    /// The drive's velocity-loop bandwidth, rad/s; `None`: the base sensors' own.
    pub pll_bandwidth_rad_s: Option<f64>,
    /// Per link (trunk, thigh, shin), the factor on its mass and moment of inertia.
    pub mass_scale: [f64; 3],
    /// Factor on the ground's normal stiffness.
    pub ground_stiffness_scale: f64,
    /// Factor on the ground's Hunt–Crossley dissipation.
    pub ground_damping_scale: f64,
    /// Factor on the friction coefficient.
    pub friction_scale: f64,
    /// Slope added to the run's own, degrees (positive downhill).
    pub slope_deg: f64,
}

impl Default for Variation {
    fn default() -> Self {
        Self::NOMINAL
    }
}

impl Variation {
    /// The robot as modelled, read as the base sensors read it.
    pub const NOMINAL: Variation = Variation {
        encoder_bits: None,
        velocity_noise_rad_s: 0.0,
        extra_delay_periods: 0,
        pll_bandwidth_rad_s: None,
        mass_scale: [1.0; 3],
        ground_stiffness_scale: 1.0,
        ground_damping_scale: 1.0,
        friction_scale: 1.0,
        slope_deg: 0.0,
    };

    /// Whether this changes nothing.
    pub fn is_nominal(&self) -> bool {
        *self == Self::NOMINAL
    }

    /// `base` read this way: the encoder, the velocity loop's bandwidth, noise added to the
    /// base's, the delay added to the base's.
    pub fn sensors(&self, base: SensorConfig) -> SensorConfig {
        let mut s = base;
        if let Some(bits) = self.encoder_bits {
            s.encoder_counts_per_rev = Some(1u32 << bits.min(31));
        }
        if let (
            Some(bw),
            VelocityEstimate::Pll {
                samples_per_period, ..
            },
        ) = (self.pll_bandwidth_rad_s, s.velocity_estimate)
        {
            s.velocity_estimate = VelocityEstimate::Pll {
                bandwidth_rad_s: bw,
                samples_per_period,
            };
        }
        s.velocity_noise_std_rad_s += self.velocity_noise_rad_s;
        s.delay_periods += self.extra_delay_periods;
        s
    }

    /// `model` with this body: each link's mass and inertia scaled (the centre of mass stays at
    /// mid-length, the lengths stay: the controller's geometry is the robot's).
    pub fn model(&self, model: &RobotModel) -> RobotModel {
        let mut m = model.clone();
        let [trunk, thigh, shin] = self.mass_scale;
        m.trunk.mass_kg *= trunk;
        m.trunk.inertia_kg_m2 *= trunk;
        m.legs.thigh.mass_kg *= thigh;
        m.legs.thigh.inertia_kg_m2 *= thigh;
        if let Some(s) = m.legs.shin.as_mut() {
            s.mass_kg *= shin;
            s.inertia_kg_m2 *= shin;
        }
        m
    }

    /// `config` (a robot, its world and sensors) made this robot: body, ground, slope and
    /// sensors. The initial state is the caller's (it depends on the slope).
    pub fn sim_config(&self, config: SimConfig) -> SimConfig {
        let mut c = config;
        c.model = self.model(&c.model);
        c.world.contact.stiffness_n_per_m *= self.ground_stiffness_scale;
        c.world.contact.dissipation_s_per_m *= self.ground_damping_scale;
        c.world.contact.friction_coefficient *= self.friction_scale;
        c.world.slope_rad += self.slope_deg.to_radians();
        c.sensors = self.sensors(c.sensors);
        c
    }

    /// A short name for tables: what differs from nominal.
    #[expect(clippy::float_cmp, reason = "nominal is exactly 0 and 1, as given")]
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        if let Some(b) = self.encoder_bits {
            parts.push(format!("{b}-bit"));
        }
        if self.velocity_noise_rad_s != 0.0 {
            parts.push(format!("+{} rad/s", self.velocity_noise_rad_s));
        }
        if self.extra_delay_periods != 0 {
            parts.push(format!("+{} period", self.extra_delay_periods));
        }
        if let Some(bw) = self.pll_bandwidth_rad_s {
            parts.push(format!("PLL {bw} rad/s"));
        }
        if self.mass_scale != [1.0; 3] {
            let [a, b, c] = self.mass_scale;
            if a == b && b == c {
                parts.push(format!("mass ×{a}"));
            } else {
                parts.push(format!("mass ×{a}/{b}/{c}"));
            }
        }
        if self.ground_stiffness_scale != 1.0 {
            parts.push(format!("stiffness ×{}", self.ground_stiffness_scale));
        }
        if self.ground_damping_scale != 1.0 {
            parts.push(format!("damping ×{}", self.ground_damping_scale));
        }
        if self.friction_scale != 1.0 {
            parts.push(format!("friction ×{}", self.friction_scale));
        }
        if self.slope_deg != 0.0 {
            parts.push(format!("slope {}°", self.slope_deg));
        }
        if parts.is_empty() {
            "nominal".into()
        } else {
            parts.join(", ")
        }
    }
}

/// When `learn` draws a new robot from the envelope.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Resample {
    /// Every trial learns on another robot.
    #[default]
    Trial,
    /// One robot per seed, for all its trials.
    Seed,
}

/// Ranges of sensing, each `[low, high]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensingRanges {
    /// Encoder resolution, bits per revolution, whole bits; `None`: the base's encoder.
    pub encoder_bits: Option<[u32; 2]>,
    /// Velocity noise, rad/s.
    pub velocity_noise_rad_s: [f64; 2],
    /// Extra delay, control periods, whole periods.
    pub extra_delay_periods: [u32; 2],
    /// The velocity loop's bandwidth, rad/s, log-uniform; `None`: the base's.
    pub pll_bandwidth_rad_s: Option<[f64; 2]>,
}

impl Default for SensingRanges {
    fn default() -> Self {
        SensingRanges {
            encoder_bits: None,
            velocity_noise_rad_s: [0.0, 0.0],
            extra_delay_periods: [0, 0],
            pll_bandwidth_rad_s: None,
        }
    }
}

/// Ranges of the plant, each `[low, high]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantRanges {
    /// Factor on each link's mass and inertia, drawn per link.
    pub mass_scale: [f64; 2],
    /// Factor on the ground's stiffness.
    pub ground_stiffness_scale: [f64; 2],
    /// Factor on the ground's dissipation.
    pub ground_damping_scale: [f64; 2],
    /// Factor on friction.
    pub friction_scale: [f64; 2],
    /// Slope added to the run's, degrees.
    pub slope_deg: [f64; 2],
}

impl Default for PlantRanges {
    fn default() -> Self {
        PlantRanges {
            mass_scale: [1.0, 1.0],
            ground_stiffness_scale: [1.0, 1.0],
            ground_damping_scale: [1.0, 1.0],
            friction_scale: [1.0, 1.0],
            slope_deg: [0.0, 0.0],
        }
    }
}

/// The family of robots `learn` samples from (`learn --envelope FILE`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Envelope {
    /// When a new robot is drawn.
    pub resample: Resample,
    /// The sensing ranges.
    pub sensing: SensingRanges,
    /// The plant ranges.
    pub plant: PlantRanges,
}

impl Default for Envelope {
    /// [`Envelope::none`]: an empty envelope is the one robot.
    fn default() -> Self {
        Self::none()
    }
}

/// Why an envelope file will not do.
#[derive(Debug, thiserror::Error)]
pub enum EnvelopeError {
    /// The file could not be read.
    #[error("reading envelope {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not an envelope.
    #[error(
        "{path} is not an envelope file (see `footfall-sim learn --help`, --envelope): {message}"
    )]
    Parse {
        /// The file.
        path: String,
        /// The parser's words.
        message: String,
    },
    /// A range is outside what the simulator can do.
    #[error("envelope: {field} = {value}: {allowed}")]
    Range {
        /// The field, as a TOML path.
        field: &'static str,
        /// The value given.
        value: String,
        /// What is allowed.
        allowed: &'static str,
    },
}

impl Envelope {
    /// The single robot: every trial on the model as it is, read by the base sensors.
    pub const fn none() -> Envelope {
        Envelope {
            resample: Resample::Trial,
            sensing: SensingRanges {
                encoder_bits: None,
                velocity_noise_rad_s: [0.0, 0.0],
                extra_delay_periods: [0, 0],
                pll_bandwidth_rad_s: None,
            },
            plant: PlantRanges {
                mass_scale: [1.0, 1.0],
                ground_stiffness_scale: [1.0, 1.0],
                ground_damping_scale: [1.0, 1.0],
                friction_scale: [1.0, 1.0],
                slope_deg: [0.0, 0.0],
            },
        }
    }

    /// The documented default (`docs/choices.md`, "The envelope"): the ranges the robustness
    /// targets ask a policy to survive, sampled per trial.
    pub const fn default_envelope() -> Envelope {
        Envelope {
            resample: Resample::Trial,
            sensing: SensingRanges {
                encoder_bits: Some([12, 14]),
                velocity_noise_rad_s: [0.0, 0.2],
                extra_delay_periods: [0, 1],
                pll_bandwidth_rad_s: Some([500.0, 2000.0]),
            },
            plant: PlantRanges {
                mass_scale: [0.8, 1.2],
                ground_stiffness_scale: [0.5, 1.5],
                ground_damping_scale: [0.5, 1.5],
                friction_scale: [0.5, 1.5],
                slope_deg: [0.0, 3.0],
            },
        }
    }

    /// Whether every draw is [`Variation::NOMINAL`].
    #[expect(clippy::float_cmp, reason = "nominal is exactly 0 and 1, as given")]
    pub fn is_none(&self) -> bool {
        let s = &self.sensing;
        let p = &self.plant;
        s.encoder_bits.is_none()
            && s.velocity_noise_rad_s == [0.0, 0.0]
            && s.extra_delay_periods == [0, 0]
            && s.pll_bandwidth_rad_s.is_none()
            && p.mass_scale == [1.0, 1.0]
            && p.ground_stiffness_scale == [1.0, 1.0]
            && p.ground_damping_scale == [1.0, 1.0]
            && p.friction_scale == [1.0, 1.0]
            && p.slope_deg == [0.0, 0.0]
    }

    /// `--envelope`'s argument: `none`, `default`, or a TOML file.
    pub fn from_arg(arg: &str) -> Result<Envelope, EnvelopeError> {
        match arg {
            "none" => Ok(Envelope::none()),
            "default" => Ok(Envelope::default_envelope()),
            path => Self::load(Path::new(path)),
        }
    }

    /// Reads and checks an envelope file.
    pub fn load(path: &Path) -> Result<Envelope, EnvelopeError> {
        let text = std::fs::read_to_string(path).map_err(|source| EnvelopeError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text).map_err(|e| match e {
            EnvelopeError::Parse { message, .. } => EnvelopeError::Parse {
                path: path.display().to_string(),
                message,
            },
            other => other,
        })
    }

    /// Parses and checks an envelope's TOML text.
    pub fn parse(text: &str) -> Result<Envelope, EnvelopeError> {
        let envelope: Envelope = toml::from_str(text).map_err(|e| EnvelopeError::Parse {
            path: "envelope".into(),
            message: e.to_string(),
        })?;
        envelope.validate()?;
        Ok(envelope)
    }

    /// Checks every range: low ≤ high, and inside what the simulator and the sensors can do.
    pub fn validate(&self) -> Result<(), EnvelopeError> {
        fn range(
            field: &'static str,
            [lo, hi]: [f64; 2],
            min: f64,
            max: f64,
            allowed: &'static str,
        ) -> Result<(), EnvelopeError> {
            if lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max {
                Ok(())
            } else {
                Err(EnvelopeError::Range {
                    field,
                    value: format!("[{lo}, {hi}]"),
                    allowed,
                })
            }
        }
        let s = &self.sensing;
        if let Some([lo, hi]) = s.encoder_bits {
            range(
                "sensing.encoder_bits",
                [f64::from(lo), f64::from(hi)],
                6.0,
                24.0,
                "whole bits, low ≤ high, in [6, 24]",
            )?;
        }
        range(
            "sensing.velocity_noise_rad_s",
            s.velocity_noise_rad_s,
            0.0,
            10.0,
            "rad/s, low ≤ high, in [0, 10]",
        )?;
        let [lo, hi] = s.extra_delay_periods;
        range(
            "sensing.extra_delay_periods",
            [f64::from(lo), f64::from(hi)],
            0.0,
            20.0,
            "whole control periods, low ≤ high, in [0, 20]",
        )?;
        if let Some(bw) = s.pll_bandwidth_rad_s {
            // ω·h < 1 at 8 samples per 1 ms period.
            range(
                "sensing.pll_bandwidth_rad_s",
                bw,
                10.0,
                7000.0,
                "rad/s, low ≤ high, in [10, 7000] (the loop runs at 8 kHz: ω·h < 1)",
            )?;
        }
        let p = &self.plant;
        let scale = "a factor, low ≤ high, in [0.1, 10]";
        range("plant.mass_scale", p.mass_scale, 0.1, 10.0, scale)?;
        range(
            "plant.ground_stiffness_scale",
            p.ground_stiffness_scale,
            0.1,
            10.0,
            scale,
        )?;
        range(
            "plant.ground_damping_scale",
            p.ground_damping_scale,
            0.0,
            10.0,
            "a factor, low ≤ high, in [0, 10]",
        )?;
        range("plant.friction_scale", p.friction_scale, 0.1, 10.0, scale)?;
        range(
            "plant.slope_deg",
            p.slope_deg,
            -10.0,
            10.0,
            "degrees, low ≤ high, in [-10, 10]",
        )?;
        Ok(())
    }

    /// The robot of draw `index` (the trial, or 0 per seed) of the run with `seed`:
    /// deterministic in both.
    pub fn sample(&self, seed: u64, index: u64) -> Variation {
        if self.is_none() {
            return Variation::NOMINAL;
        }
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(
            splitmix64(seed ^ 0x656e_7665_6c6f_7065).wrapping_add(splitmix64(index)),
        );
        let mut unit = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let mut uniform = |[lo, hi]: [f64; 2]| lo + (hi - lo) * unit();
        let s = &self.sensing;
        let encoder_bits = s.encoder_bits.map(|[lo, hi]| {
            (f64::from(lo) + (f64::from(hi - lo) + 1.0) * uniform([0.0, 1.0]))
                .floor()
                .min(f64::from(hi)) as u32
        });
        let velocity_noise_rad_s = uniform(s.velocity_noise_rad_s);
        let [dlo, dhi] = s.extra_delay_periods;
        let extra_delay_periods = (f64::from(dlo)
            + (f64::from(dhi - dlo) + 1.0) * uniform([0.0, 1.0]))
        .floor()
        .min(f64::from(dhi)) as u32;
        let pll_bandwidth_rad_s = s
            .pll_bandwidth_rad_s
            .map(|[lo, hi]| (lo.ln() + (hi.ln() - lo.ln()) * uniform([0.0, 1.0])).exp());
        let p = &self.plant;
        let mass_scale = [
            uniform(p.mass_scale),
            uniform(p.mass_scale),
            uniform(p.mass_scale),
        ];
        Variation {
            encoder_bits,
            velocity_noise_rad_s,
            extra_delay_periods,
            pll_bandwidth_rad_s,
            mass_scale,
            ground_stiffness_scale: uniform(p.ground_stiffness_scale),
            ground_damping_scale: uniform(p.ground_damping_scale),
            friction_scale: uniform(p.friction_scale),
            slope_deg: uniform(p.slope_deg),
        }
    }

    /// The TOML text of this envelope (what `--envelope FILE` reads back).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("an envelope is plain data")
    }
}

/// SplitMix64's finaliser: mixes a seed so that neighbouring seeds draw unrelated robots.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_file_round_trips_and_none_draws_the_nominal_robot() {
        let e = Envelope::default_envelope();
        assert_eq!(Envelope::parse(&e.to_toml()).unwrap(), e);
        assert!(Envelope::none().is_none());
        assert!(!e.is_none());
        assert_eq!(Envelope::none().sample(3, 7), Variation::NOMINAL);
        assert_eq!(Envelope::parse("").unwrap(), Envelope::none());
    }

    #[test]
    fn draws_stay_in_their_ranges_cover_them_and_repeat_for_a_seed() {
        let e = Envelope::default_envelope();
        let draws: Vec<Variation> = (0..2000).map(|i| e.sample(11, i)).collect();
        assert_eq!(draws[17], e.sample(11, 17));
        assert_ne!(draws[17], e.sample(12, 17));
        let bits: Vec<u32> = draws.iter().map(|d| d.encoder_bits.unwrap()).collect();
        for b in 12..=14 {
            // Each whole bit about a third of the time.
            let n = bits.iter().filter(|&&x| x == b).count();
            assert!((550..=780).contains(&n), "{b} bits drawn {n} of 2000");
        }
        let delays: Vec<u32> = draws.iter().map(|d| d.extra_delay_periods).collect();
        assert!(delays.iter().all(|&d| d <= 1) && delays.contains(&0) && delays.contains(&1));
        for d in &draws {
            assert!((0.0..=0.2).contains(&d.velocity_noise_rad_s));
            assert!(d.mass_scale.iter().all(|m| (0.8..=1.2).contains(m)));
            assert!((0.0..=3.0).contains(&d.slope_deg));
            let bw = d.pll_bandwidth_rad_s.unwrap();
            assert!((500.0..=2000.0).contains(&bw));
        }
        // Uniform: the mean of U(0, 3) is 1.5 within a few standard errors (0.87/√2000 = 0.02).
        let mean = draws.iter().map(|d| d.slope_deg).sum::<f64>() / 2000.0;
        assert!((mean - 1.5).abs() < 0.08, "mean slope {mean}");
    }

    #[test]
    fn a_bad_range_is_refused_with_its_field() {
        let bad = "[plant]\nmass_scale = [1.2, 0.8]\n";
        let err = Envelope::parse(bad).unwrap_err().to_string();
        assert!(err.contains("plant.mass_scale"), "{err}");
        let unknown = "[plant]\nmas_scale = [0.8, 1.2]\n";
        assert!(matches!(
            Envelope::parse(unknown),
            Err(EnvelopeError::Parse { .. })
        ));
        let pll = "[sensing]\npll_bandwidth_rad_s = [100.0, 9000.0]\n";
        assert!(
            Envelope::parse(pll)
                .unwrap_err()
                .to_string()
                .contains("8 kHz")
        );
    }

    #[test]
    fn a_variation_scales_the_body_and_ground_and_adds_to_the_sensors() {
        let v = Variation {
            encoder_bits: Some(12),
            velocity_noise_rad_s: 0.1,
            extra_delay_periods: 2,
            mass_scale: [1.0, 1.2, 0.8],
            ground_stiffness_scale: 0.5,
            slope_deg: 3.0,
            ..Variation::NOMINAL
        };
        let base = SensorConfig::footfall_drive();
        let s = v.sensors(base);
        assert_eq!(s.encoder_counts_per_rev, Some(4096));
        assert!((s.velocity_noise_std_rad_s - base.velocity_noise_std_rad_s - 0.1).abs() < 1e-12);
        assert_eq!(s.delay_periods, base.delay_periods + 2);
        let m = RobotModel::five_link();
        let scaled = v.model(&m);
        let expected = m.total_mass_kg() + 2.0 * (0.2 * 0.64 - 0.2 * 0.15);
        assert!((scaled.total_mass_kg() - expected).abs() < 1e-12);
        assert_eq!(Variation::NOMINAL.model(&m), m);
    }
}
