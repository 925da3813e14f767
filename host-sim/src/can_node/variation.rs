//! The robot `footfall-sim can-node` plays: a [`Variation`] of the model and of Footfall's
//! drives, from a sensing preset or a file, field by field from the command line.
//!
//! ```text
//! footfall-sim can-node [--sensing bus|noisy | --variation FILE]
//!                       [--encoder-bits N] [--velocity-noise RAD_S] [--extra-delay-periods N]
//!                       [--pll-bandwidth RAD_S] [--mass-scale S] [--mass-scale-trunk S] …
//!                       [--ground-stiffness-scale S] [--ground-damping-scale S]
//!                       [--friction-scale S] [--noise-seed N]
//! ```
//!
//! The preset (or the file) gives the variation; each option given replaces its field. The
//! result is checked against the ranges below, and the robot is built by
//! [`drive_sim_varied`], as `learn --envelope` builds one draw of its envelope: so that a
//! learning rehearsal over the bus reads the robot a policy was learned for.
//!
//! ```toml
//! # variation.toml: one robot; a missing field is the nominal robot's
//! encoder_bits = 12                 # counts per revolution 2^bits
//! velocity_noise_rad_s = 0.1        # standard deviation, per reading
//! extra_delay_periods = 1           # control periods beyond the bus's own
//! pll_bandwidth_rad_s = 500.0       # the drive's velocity loop
//! mass_scale = [1.0, 1.1, 1.1]      # trunk, thigh, shin
//! ground_stiffness_scale = 0.8
//! ground_damping_scale = 1.0
//! friction_scale = 0.7
//! slope_deg = 1.0                   # added to --slope, downhill
//! ```

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::envelope::Variation;
use crate::model::RobotModel;
use crate::robot::{SimRobot, VelocityEstimate};
use crate::setup::{
    InitialStep, NOISY_COUNTS_PER_REV, NOISY_DELAY_PERIODS, NOISY_VELOCITY_NOISE_RAD_S, Sensing,
    drive_sim_varied,
};
use crate::world::State;

/// Encoder resolutions the node plays, bits per revolution.
pub const ENCODER_BITS: [u32; 2] = [10, 16];
/// Velocity noise the node plays, rad/s (standard deviation).
pub const VELOCITY_NOISE_RAD_S: [f64; 2] = [0.0, 10.0];
/// Extra delays the node plays, control periods.
pub const EXTRA_DELAY_PERIODS: [u32; 2] = [0, 5];
/// Velocity-loop bandwidths the node plays, rad/s (the loop runs at 8 kHz: ω·h < 1).
pub const PLL_BANDWIDTH_RAD_S: [f64; 2] = [10.0, 7000.0];
/// Factors on a link's mass and inertia.
pub const MASS_SCALE: [f64; 2] = [0.5, 2.0];
/// Factors on the ground's stiffness and on friction.
pub const GROUND_SCALE: [f64; 2] = [0.1, 10.0];
/// Factors on the ground's dissipation.
pub const DAMPING_SCALE: [f64; 2] = [0.0, 10.0];
/// Ground slopes, degrees: --slope plus the variation's.
pub const SLOPE_DEG: [f64; 2] = [-20.0, 20.0];

/// The sensing and plant options of `footfall-sim can-node` (and of anything else that plays
/// one robot of the learning envelope).
#[derive(Debug, Clone, Default, Args)]
pub struct VariationArgs {
    /// The drives' sensing preset: `bus`, Footfall's drives (14-bit encoders, the velocity
    /// from a 1000 rad/s tracking loop on their counts: `learn --sensing bus`), or `noisy`,
    /// worse drives (12 bits, +0.1 rad/s of velocity noise, readings +1 control period:
    /// `learn --sensing noisy`). `ideal` reads the state without a bus and is refused here.
    #[arg(
        long,
        value_enum,
        default_value_t = Sensing::Bus,
        hide_possible_values = true,
        conflicts_with = "variation_file"
    )]
    pub sensing: Sensing,
    /// A TOML file holding one variation of the robot (the fields of `learn --envelope`'s
    /// ranges, each one value: encoder_bits, velocity_noise_rad_s, extra_delay_periods,
    /// pll_bandwidth_rad_s, mass_scale = [trunk, thigh, shin], ground_stiffness_scale,
    /// ground_damping_scale, friction_scale, slope_deg; a missing field is nominal), instead of
    /// --sensing.
    #[arg(long = "variation", value_name = "FILE")]
    pub variation_file: Option<PathBuf>,
    /// Encoder resolution, bits per revolution (2^N counts), whole bits in 10..=16 [default:
    /// the preset's or the file's; Footfall's drive: 14].
    #[arg(long, value_name = "N")]
    pub encoder_bits: Option<u32>,
    /// Gaussian noise on each velocity reading, rad/s (standard deviation, in [0, 10])
    /// [default: the preset's or the file's].
    #[arg(long, value_name = "RAD_S", allow_negative_numbers = true)]
    pub velocity_noise: Option<f64>,
    /// Readings this many control periods (1 ms) older than the bus's own, 0..=5; the controller
    /// is not told [default: the preset's or the file's].
    #[arg(long, value_name = "N")]
    pub extra_delay_periods: Option<u32>,
    /// The drive's velocity-estimate (tracking loop) bandwidth, rad/s, in [10, 7000] [default:
    /// the file's; Footfall's drive: 1000].
    #[arg(long, value_name = "RAD_S", allow_negative_numbers = true)]
    pub pll_bandwidth: Option<f64>,
    /// Factor on every link's mass and moment of inertia, in [0.5, 2] (the lengths stay).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub mass_scale: Option<f64>,
    /// Factor on the trunk's mass and inertia, in [0.5, 2]; over --mass-scale.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub mass_scale_trunk: Option<f64>,
    /// Factor on each thigh's mass and inertia, in [0.5, 2]; over --mass-scale.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub mass_scale_thigh: Option<f64>,
    /// Factor on each shin's mass and inertia, in [0.5, 2]; over --mass-scale (a three-link
    /// robot has none).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub mass_scale_shin: Option<f64>,
    /// Factor on the ground's normal stiffness, in [0.1, 10].
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub ground_stiffness_scale: Option<f64>,
    /// Factor on the ground's (Hunt–Crossley) dissipation, in [0, 10].
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub ground_damping_scale: Option<f64>,
    /// Factor on the foot–ground friction coefficient, in [0.1, 10].
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub friction_scale: Option<f64>,
    /// Seed of the sensors' noise: the same seed, the same noise.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub noise_seed: u64,
}

/// The variation a sensing preset stands for, on Footfall's drives: `bus` is nominal, `noisy`
/// is [`Sensing::Noisy`]'s encoder, noise and delay; `ideal` has no drives to vary.
pub fn preset(sensing: Sensing) -> Result<Variation> {
    match sensing {
        Sensing::Bus => Ok(Variation::NOMINAL),
        Sensing::Noisy => Ok(Variation {
            encoder_bits: Some(NOISY_COUNTS_PER_REV.trailing_zeros()),
            velocity_noise_rad_s: NOISY_VELOCITY_NOISE_RAD_S,
            extra_delay_periods: NOISY_DELAY_PERIODS,
            ..Variation::NOMINAL
        }),
        Sensing::Ideal => bail!(
            "--sensing ideal: over CAN every reading comes from the drives through the bus; \
             give --sensing bus (the default) or noisy, or learn with ideal sensing in process \
             (`footfall-sim learn --sensing ideal`)"
        ),
    }
}

/// Reads one [`Variation`] from a TOML file (fields as [`Variation`]'s, a missing one nominal)
/// and checks it.
pub fn load_variation(path: &Path) -> Result<Variation> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--variation {}: cannot read it", path.display()))?;
    let variation: Variation = toml::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "--variation {}: not a variation file (see `footfall-sim can-node --help`): {e}",
            path.display()
        )
    })?;
    check_variation(&variation, &format!("--variation {}:", path.display()))?;
    Ok(variation)
}

// `value` in [lo, hi], or an error naming `what` and the range to give.
fn check(what: &str, value: f64, [lo, hi]: [f64; 2], unit: &str) -> Result<()> {
    if value.is_finite() && lo <= value && value <= hi {
        Ok(())
    } else {
        bail!("{what} {value}: out of range; give {unit} in [{lo}, {hi}]")
    }
}

fn check_whole(what: &str, value: u32, [lo, hi]: [u32; 2], unit: &str) -> Result<()> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        bail!("{what} {value}: out of range; give {unit} in {lo}..={hi}")
    }
}

/// Checks every field of `v` against what the node plays; an error starts with `prefix` and
/// names the field.
pub fn check_variation(v: &Variation, prefix: &str) -> Result<()> {
    if let Some(bits) = v.encoder_bits {
        check_whole(
            &format!("{prefix} encoder_bits ="),
            bits,
            ENCODER_BITS,
            "whole bits",
        )?;
    }
    check(
        &format!("{prefix} velocity_noise_rad_s ="),
        v.velocity_noise_rad_s,
        VELOCITY_NOISE_RAD_S,
        "rad/s",
    )?;
    check_whole(
        &format!("{prefix} extra_delay_periods ="),
        v.extra_delay_periods,
        EXTRA_DELAY_PERIODS,
        "whole control periods",
    )?;
    if let Some(bw) = v.pll_bandwidth_rad_s {
        check(
            &format!("{prefix} pll_bandwidth_rad_s ="),
            bw,
            PLL_BANDWIDTH_RAD_S,
            "rad/s",
        )?;
    }
    for (link, s) in ["trunk", "thigh", "shin"].iter().zip(v.mass_scale) {
        check(
            &format!("{prefix} mass_scale ({link}) ="),
            s,
            MASS_SCALE,
            "a factor",
        )?;
    }
    check(
        &format!("{prefix} ground_stiffness_scale ="),
        v.ground_stiffness_scale,
        GROUND_SCALE,
        "a factor",
    )?;
    check(
        &format!("{prefix} ground_damping_scale ="),
        v.ground_damping_scale,
        DAMPING_SCALE,
        "a factor",
    )?;
    check(
        &format!("{prefix} friction_scale ="),
        v.friction_scale,
        GROUND_SCALE,
        "a factor",
    )?;
    check(
        &format!("{prefix} slope_deg ="),
        v.slope_deg,
        SLOPE_DEG,
        "degrees",
    )?;
    Ok(())
}

impl VariationArgs {
    /// The variation these options describe: the preset's or the file's, each option given in
    /// place of its field; every value checked, an error naming the option and its range.
    pub fn variation(&self) -> Result<Variation> {
        let mut v = match &self.variation_file {
            Some(path) => load_variation(path)?,
            None => preset(self.sensing)?,
        };
        if let Some(bits) = self.encoder_bits {
            check_whole("--encoder-bits", bits, ENCODER_BITS, "whole bits")?;
            v.encoder_bits = Some(bits);
        }
        if let Some(noise) = self.velocity_noise {
            check("--velocity-noise", noise, VELOCITY_NOISE_RAD_S, "rad/s")?;
            v.velocity_noise_rad_s = noise;
        }
        if let Some(periods) = self.extra_delay_periods {
            check_whole(
                "--extra-delay-periods",
                periods,
                EXTRA_DELAY_PERIODS,
                "whole control periods",
            )?;
            v.extra_delay_periods = periods;
        }
        if let Some(bw) = self.pll_bandwidth {
            check("--pll-bandwidth", bw, PLL_BANDWIDTH_RAD_S, "rad/s")?;
            v.pll_bandwidth_rad_s = Some(bw);
        }
        if let Some(s) = self.mass_scale {
            check("--mass-scale", s, MASS_SCALE, "a factor")?;
            v.mass_scale = [s; 3];
        }
        for (i, (option, value)) in [
            ("--mass-scale-trunk", self.mass_scale_trunk),
            ("--mass-scale-thigh", self.mass_scale_thigh),
            ("--mass-scale-shin", self.mass_scale_shin),
        ]
        .into_iter()
        .enumerate()
        {
            if let Some(s) = value {
                check(option, s, MASS_SCALE, "a factor")?;
                v.mass_scale[i] = s;
            }
        }
        for (option, value, range, field) in [
            (
                "--ground-stiffness-scale",
                self.ground_stiffness_scale,
                GROUND_SCALE,
                &mut v.ground_stiffness_scale,
            ),
            (
                "--ground-damping-scale",
                self.ground_damping_scale,
                DAMPING_SCALE,
                &mut v.ground_damping_scale,
            ),
            (
                "--friction-scale",
                self.friction_scale,
                GROUND_SCALE,
                &mut v.friction_scale,
            ),
        ] {
            if let Some(s) = value {
                check(option, s, range, "a factor")?;
                *field = s;
            }
        }
        Ok(v)
    }
}

/// Checks `--slope` (degrees) and its sum with the variation's slope.
pub fn check_slope(slope_deg: f64, variation: &Variation) -> Result<()> {
    check("--slope", slope_deg, SLOPE_DEG, "degrees")?;
    let total_deg = slope_deg + variation.slope_deg;
    if !(SLOPE_DEG[0]..=SLOPE_DEG[1]).contains(&total_deg) {
        bail!(
            "--slope {slope_deg} and the variation's slope_deg {}: {total_deg}° in all; give a \
             sum in [-20, 20]",
            variation.slope_deg
        );
    }
    Ok(())
}

/// The robot `variation` makes of `model` on a `slope_deg` ground (plus the variation's slope),
/// read by Footfall's drives varied so, noise seeded with `noise_seed`, standing on its initial
/// step; and that step, for the node's trial resets.
pub fn varied_drive_sim(
    model: RobotModel,
    slope_deg: f64,
    variation: &Variation,
    noise_seed: u64,
) -> Result<(SimRobot, State)> {
    check_slope(slope_deg, variation)?;
    let slope_rad = slope_deg.to_radians();
    let stands_on_rad = slope_rad + variation.slope_deg.to_radians();
    let initial = InitialStep::default().state(&variation.model(&model), stands_on_rad);
    let sim = drive_sim_varied(model, slope_rad, initial, variation, noise_seed)
        .context("building the simulated robot")?;
    Ok((sim, initial))
}

/// One line of what the node plays, with units: the label ([`Variation::label`]) and the
/// drives' sensors and the plant as built.
pub fn describe(variation: &Variation, sim: &SimRobot) -> String {
    let s = sim.sensors();
    let encoder = match s.encoder_counts_per_rev {
        Some(counts) => format!("{counts} counts/rev"),
        None => "exact angles".into(),
    };
    let velocity = match s.velocity_estimate {
        VelocityEstimate::Pll {
            bandwidth_rad_s, ..
        } => format!("velocity loop {bandwidth_rad_s} rad/s"),
        VelocityEstimate::True => "true velocity".into(),
    };
    let [trunk, thigh, shin] = variation.mass_scale;
    let world = sim.world().config();
    format!(
        "{}: encoders {encoder}, {velocity}, velocity noise {} rad/s (seed {}), readings \
         +{} periods; mass ×{trunk}/{thigh}/{shin} (trunk/thigh/shin), ground stiffness \
         ×{}, damping ×{}, friction ×{}, slope {:.2}°",
        variation.label(),
        s.velocity_noise_std_rad_s,
        s.seed,
        s.delay_periods,
        variation.ground_stiffness_scale,
        variation.ground_damping_scale,
        variation.friction_scale,
        world.slope_rad.to_degrees(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    use clap::Parser;
    use footfall_hal::robot::{Boom, FootContacts, JointEncoders, JointMotors};
    use footfall_hal::types::{HipPosition, Joint, JointState, JointTorques, Leg};

    use crate::setup::drive_sim;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        v: VariationArgs,
    }

    fn parse(args: &[&str]) -> Result<Variation> {
        let cli = Cli::try_parse_from(std::iter::once("can-node").chain(args.iter().copied()))?;
        cli.v.variation()
    }

    fn err(args: &[&str]) -> String {
        format!("{:#}", parse(args).unwrap_err())
    }

    fn build(args: &[&str]) -> SimRobot {
        let cli =
            Cli::try_parse_from(std::iter::once("can-node").chain(args.iter().copied())).unwrap();
        let v = cli.v.variation().unwrap();
        varied_drive_sim(RobotModel::five_link(), 0.0, &v, cli.v.noise_seed)
            .unwrap()
            .0
    }

    #[test]
    fn no_option_is_the_nominal_robot_as_drive_sim_builds_it() {
        assert_eq!(parse(&[]).unwrap(), Variation::NOMINAL);
        let mut varied = build(&[]);
        let model = RobotModel::five_link();
        let initial = InitialStep::default().state(&model, 0.0);
        let mut plain = drive_sim(model, 0.0, initial).unwrap();
        assert_eq!(varied.sensors(), plain.sensors());
        for _ in 0..50 {
            for robot in [&mut varied, &mut plain] {
                robot
                    .set_torques(&JointTorques([0.5, -0.3, 0.2, 0.1]))
                    .unwrap();
                robot.step().unwrap();
            }
        }
        assert_eq!(varied.world().state(), plain.world().state());
        assert_eq!(
            varied.read_joint(Joint::KneeR).unwrap(),
            plain.read_joint(Joint::KneeR).unwrap()
        );
    }

    #[test]
    fn options_map_onto_the_variation_and_the_sensors() {
        let v = parse(&[
            "--encoder-bits",
            "12",
            "--velocity-noise",
            "0.1",
            "--extra-delay-periods",
            "1",
            "--pll-bandwidth",
            "500",
            "--mass-scale",
            "1.2",
            "--mass-scale-shin",
            "0.9",
            "--ground-stiffness-scale",
            "0.5",
            "--ground-damping-scale",
            "2",
            "--friction-scale",
            "0.7",
        ])
        .unwrap();
        assert_eq!(
            v,
            Variation {
                encoder_bits: Some(12),
                velocity_noise_rad_s: 0.1,
                extra_delay_periods: 1,
                pll_bandwidth_rad_s: Some(500.0),
                mass_scale: [1.2, 1.2, 0.9],
                ground_stiffness_scale: 0.5,
                ground_damping_scale: 2.0,
                friction_scale: 0.7,
                slope_deg: 0.0,
            }
        );
        let sim = build(&[
            "--encoder-bits",
            "12",
            "--velocity-noise",
            "0.1",
            "--extra-delay-periods",
            "1",
            "--pll-bandwidth",
            "500",
            "--noise-seed",
            "7",
        ]);
        let s = sim.sensors();
        // 2^12.
        assert_eq!(s.encoder_counts_per_rev, Some(4096));
        assert!((s.velocity_noise_std_rad_s - 0.1).abs() < 1e-12);
        assert_eq!(s.delay_periods, 1);
        assert_eq!(s.seed, 7);
        assert_eq!(
            s.velocity_estimate,
            VelocityEstimate::Pll {
                bandwidth_rad_s: 500.0,
                samples_per_period: 8
            }
        );
        // Footfall's drive untouched: 14 bits, 1000 rad/s, no noise, no delay.
        let nominal = build(&[]);
        let n = nominal.sensors();
        assert_eq!(n.encoder_counts_per_rev, Some(16_384));
        assert_eq!(
            n.velocity_estimate,
            VelocityEstimate::Pll {
                bandwidth_rad_s: 1000.0,
                samples_per_period: 8
            }
        );
        assert_eq!((n.velocity_noise_std_rad_s, n.delay_periods), (0.0, 0));
        let line = describe(&v, &sim);
        assert!(line.starts_with("12-bit, +0.1 rad/s, +1 period"), "{line}");
        assert!(line.contains("4096 counts/rev"), "{line}");
    }

    #[test]
    fn the_noisy_preset_reads_as_learns_noisy_sensing_and_options_replace_its_fields() {
        let sim = build(&["--sensing", "noisy", "--noise-seed", "3"]);
        assert_eq!(*sim.sensors(), Sensing::Noisy.sensors(3));
        let v = parse(&["--sensing", "noisy", "--velocity-noise", "0.05"]).unwrap();
        assert_eq!(v.encoder_bits, Some(12));
        assert!((v.velocity_noise_rad_s - 0.05).abs() < 1e-12);
        assert_eq!(v.extra_delay_periods, 1);
        assert!(err(&["--sensing", "ideal"]).contains("--sensing bus"));
    }

    #[test]
    fn out_of_range_values_are_refused_naming_the_option_and_its_range() {
        for (args, expected) in [
            (&["--encoder-bits", "9"][..], "--encoder-bits 9"),
            (&["--encoder-bits", "17"], "10..=16"),
            (&["--velocity-noise", "-0.1"], "--velocity-noise -0.1"),
            (&["--velocity-noise", "NaN"], "--velocity-noise NaN"),
            (
                &["--extra-delay-periods", "6"],
                "give whole control periods in 0..=5",
            ),
            (&["--pll-bandwidth", "9000"], "[10, 7000]"),
            (&["--mass-scale", "0.4"], "--mass-scale 0.4"),
            (&["--mass-scale-thigh", "2.5"], "--mass-scale-thigh 2.5"),
            (
                &["--ground-stiffness-scale", "0"],
                "--ground-stiffness-scale 0",
            ),
            (
                &["--ground-damping-scale", "-1"],
                "--ground-damping-scale -1",
            ),
            (&["--friction-scale", "20"], "--friction-scale 20"),
        ] {
            let e = err(args);
            assert!(e.contains(expected), "{args:?}: {e}");
            assert!(e.contains("give"), "{args:?}: {e}");
        }
        // Either a preset or a file.
        assert!(parse(&["--sensing", "noisy", "--variation", "v.toml"]).is_err());
        let v = parse(&[]).unwrap();
        let e = varied_drive_sim(RobotModel::five_link(), 25.0, &v, 0).unwrap_err();
        assert!(format!("{e}").contains("--slope 25"), "{e}");
    }

    #[test]
    fn a_variation_file_is_read_checked_and_overridden_by_the_options() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("variation.toml");
        std::fs::write(
            &path,
            "encoder_bits = 11\nvelocity_noise_rad_s = 0.2\nmass_scale = [1.0, 1.5, 1.5]\n\
             slope_deg = 2\n",
        )
        .unwrap();
        let file = path.to_str().unwrap();
        let v = parse(&["--variation", file, "--encoder-bits", "13"]).unwrap();
        assert_eq!(
            v,
            Variation {
                encoder_bits: Some(13),
                velocity_noise_rad_s: 0.2,
                mass_scale: [1.0, 1.5, 1.5],
                slope_deg: 2.0,
                ..Variation::NOMINAL
            }
        );
        // The file's slope adds to --slope.
        let (sim, _) = varied_drive_sim(RobotModel::five_link(), 1.0, &v, 0).unwrap();
        assert!((sim.world().config().slope_rad - 3f64.to_radians()).abs() < 1e-12);
        std::fs::write(&path, "extra_delay_periods = 9\n").unwrap();
        let e = err(&["--variation", file]);
        assert!(
            e.contains("extra_delay_periods = 9") && e.contains("0..=5"),
            "{e}"
        );
        std::fs::write(&path, "encoder_bit = 12\n").unwrap();
        assert!(err(&["--variation", file]).contains("not a variation file"));
    }

    // Every reading of a robot, its time stamp aside (a held-back reading is stamped at its
    // arrival).
    fn readings(robot: &mut SimRobot) -> ([JointState; 4], [bool; 2], HipPosition) {
        let joints = Joint::ALL.map(|j| robot.read_joint(j).unwrap().value);
        let contacts = Leg::BOTH.map(|l| robot.read_contact(l).unwrap().value);
        (joints, contacts, robot.read_hip().unwrap().value)
    }

    #[test]
    fn two_extra_delay_periods_read_the_nominal_robots_readings_of_two_periods_before() {
        let mut nominal = build(&[]);
        let mut delayed = build(&["--extra-delay-periods", "2"]);
        assert_eq!(delayed.sensors().delay_periods, 2);
        let mut history = vec![readings(&mut nominal)];
        assert_eq!(readings(&mut delayed), history[0]);
        for n in 1..=300 {
            // The same open-loop torques on both: a delay in the sensors changes no physics.
            let t = (n as f32 * 0.02).sin();
            let torques = JointTorques([1.5 * t, -t, -1.5 * t, 0.5 * t]);
            for robot in [&mut nominal, &mut delayed] {
                robot.set_torques(&torques).unwrap();
                robot.step().unwrap();
            }
            assert_eq!(nominal.world().state(), delayed.world().state());
            history.push(readings(&mut nominal));
            let got = readings(&mut delayed);
            // Before two periods have passed, the initial step's reading.
            let expected = history[n.max(2) - 2];
            assert_eq!(got, expected, "tick {n}");
            assert_eq!(
                delayed.read_joint(Joint::HipL).unwrap().stamp,
                nominal.read_joint(Joint::HipL).unwrap().stamp
            );
        }
        // The readings did change over the run (the comparison is not of constants).
        assert_ne!(history[300].0, history[0].0);
    }

    #[test]
    fn the_mass_scale_scales_the_links_and_changes_the_response_to_torque() {
        let model = RobotModel::five_link();
        let heavy = build(&["--mass-scale", "1.5", "--mass-scale-trunk", "2"]);
        let m = heavy.world().model();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(m.trunk.mass_kg, 2.0 * model.trunk.mass_kg));
        assert!(close(
            m.trunk.inertia_kg_m2,
            2.0 * model.trunk.inertia_kg_m2
        ));
        assert!(close(m.legs.thigh.mass_kg, 1.5 * model.legs.thigh.mass_kg));
        let shin = model.legs.shin.unwrap();
        assert!(close(m.legs.shin.unwrap().mass_kg, 1.5 * shin.mass_kg));
        let expected =
            2.0 * model.trunk.mass_kg + 2.0 * 1.5 * (model.legs.thigh.mass_kg + shin.mass_kg);
        assert!(close(m.total_mass_kg(), expected));
        // The same hip torques for 50 ms from the same step: the heavier robot's legs open
        // less.
        let spread = |args: &[&str]| {
            let mut robot = build(args);
            let start = robot.world().state();
            for _ in 0..50 {
                robot
                    .set_torques(&JointTorques([2.0, 0.0, -2.0, 0.0]))
                    .unwrap();
                robot.step().unwrap();
            }
            let hip = |j: Joint| robot.world().model().coordinate_index(j).unwrap();
            let (l, r) = (hip(Joint::HipL), hip(Joint::HipR));
            let s = robot.world().state();
            (s.q[l] - s.q[r]) - (start.q[l] - start.q[r])
        };
        let nominal = spread(&[]);
        let heavier = spread(&["--mass-scale", "2"]);
        assert!(nominal.abs() > 1e-3, "nominal spread {nominal}");
        assert!(
            heavier.abs() < 0.8 * nominal.abs(),
            "heavier {heavier} vs nominal {nominal}"
        );
    }
}
