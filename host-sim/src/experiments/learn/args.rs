//! `footfall-sim learn`'s command line ([`LearnArgs`]) and the configuration it asks for.

use std::path::PathBuf;

use anyhow::Context as _;
use footfall_firmware::estimator::EstimatorConfig;

use super::*;
use crate::envelope::Envelope;
use crate::experiments::stability;
use crate::setup::Sensing;

/// `footfall-sim learn`: Section IV-A, several seeds in parallel.
#[derive(Debug, clap::Args)]
pub struct LearnArgs {
    /// Independent learning runs (seeds seed-base, seed-base + 1, …).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub seeds: u32,
    /// Trials per seed.
    #[arg(long, default_value_t = 150, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub trials: u32,
    /// Ground slope, degrees, positive downhill.
    #[arg(
        long,
        value_name = "DEG",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub slope: f64,
    /// The robot: "five-link" or a robot file (TOML) of a robot with knees.
    #[arg(long, value_name = "FILE", default_value = "five-link")]
    pub robot: String,
    /// Output directory; a run in a directory that holds checkpoints goes on from them.
    #[arg(long, value_name = "DIR", default_value = "out/learn")]
    pub out: PathBuf,
    /// The first seed.
    #[arg(long, default_value_t = 1)]
    pub seed_base: u64,
    /// Learn only part K of N of the sweep (K from 1): the seeds seed-base + i, for i from 0
    /// to --seeds − 1, with i mod N = K − 1. Run every K with the same options, each into its
    /// own --out, then join them with `footfall-sim merge` (docs/cluster/).
    #[arg(long, value_name = "K/N")]
    pub shard: Option<ShardArg>,
    /// Seeds run at once [default: every seed, each on its own thread, up to 64]. Seeds differ in length
    /// (a policy that walks makes long trials), so a queue of seeds on as many threads as cores
    /// leaves the last seed alone on one core; a thread per seed lets the OS share the cores to
    /// the end (5 seeds here: 26.5 s wall against 34.0 s with 2 threads).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
    /// Write summary.json and the policies but no figures.
    #[arg(long)]
    pub no_plots: bool,
    /// Log these trials of every seed, every tick, to `<out>/trial-<seed>-<trial>.mcap` (the
    /// flight recorder's channels, with the simulator's true state): `footfall-sim plot` and
    /// `render` read them, as do Foxglove and PlotJuggler. Comma-separated: `1,150`.
    #[arg(long, value_name = "TRIAL,…", value_delimiter = ',', value_parser = clap::value_parser!(u32).range(1..))]
    pub log_trials: Vec<u32>,
    /// Skip the short robustness grid printed at the end (the board policies walked under
    /// worse sensing, heavier and lighter links and a slope; `footfall-sim robustness` walks
    /// the full grid).
    #[arg(long)]
    pub no_robustness: bool,
    /// Check the policy (walk it once without exploration on the nominal robot) after every
    /// TRIALS-th trial and after the last; the board's policy is the newest checked one that
    /// walks. 1 checks after every trial, which more than doubles the work.
    #[arg(long, value_name = "TRIALS", default_value_t = CHECK_INTERVAL_TRIALS,
          value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub check_interval: u32,
    /// How the controller reads the robot: `bus`, as `footfall-controller` reads `can-node`
    /// (Footfall's drives: 14-bit encoders and the velocity from their counts; the codec's
    /// resolution, the drives' readings one period old and predicted to now, the boom at
    /// 500 Hz), `noisy` (worse drives: 12-bit, 0.1 rad/s velocity noise, a period more delay),
    /// or `ideal` (the simulator's exact state, no delay; docs/choices.md, "Sensing").
    #[arg(long, value_enum, default_value_t = Sensing::Bus)]
    pub sensing: Sensing,
    /// The robots to learn across: `default` (12–14-bit encoders, 0–0.2 rad/s of velocity
    /// noise, 0–1 extra period of delay, a velocity loop of 500–2000 rad/s, each link's mass
    /// ±20 %, the ground's stiffness, damping and friction ±50 %, slopes 0–3°, a robot drawn per
    /// trial), `none` (the one robot of --robot, --slope and --sensing), or a TOML file of
    /// ranges (the `envelope.toml` `learn` writes beside summary.json is one; docs/choices.md,
    /// "Learning across an envelope").
    #[arg(long, value_name = "default|none|FILE", default_value = "default")]
    pub envelope: String,
    /// How the controller turns its readings into the state it uses: `kalman` (a filter per
    /// joint that also estimates the readings' age) or `extrapolate` (the last reading carried
    /// forward by its stamp's age).
    #[arg(long, value_enum, default_value_t = EstimatorArg::Kalman)]
    pub estimator: EstimatorArg,
    /// Start from the paper's printed servo gains and exploration schedule instead of this
    /// project's (docs/choices.md, "Learning on this plant"); the options below still apply.
    #[arg(long)]
    pub as_printed: bool,
    /// Multiply every servo stiffness of the paper's eq. (8) by this and every damping by its
    /// square root [default: 5.25; 1 with --as-printed, which cannot swing this model's legs].
    #[arg(long, value_name = "SCALE", allow_negative_numbers = true)]
    pub servo_gain_scale: Option<f32>,
    /// How much the exploration noise σ falls over the first SIGMA_DECAY_TRIALS trials, rad:
    /// σ = SIGMA_DECAY · (SIGMA_DECAY_TRIALS − N)/SIGMA_DECAY_TRIALS + SIGMA_MIN for trial N
    /// (eqs. 13–14) [default: 0.2; the paper's 1 with --as-printed].
    #[arg(long, value_name = "RAD", allow_negative_numbers = true)]
    pub sigma_decay: Option<f32>,
    /// The trials over which σ falls [default: 50; the paper's 100 with --as-printed].
    #[arg(long, value_name = "TRIALS")]
    pub sigma_decay_trials: Option<u32>,
    /// The exploration noise σ after the decay, rad [default: 0.01; the paper's 0.1 with
    /// --as-printed].
    #[arg(long, value_name = "RAD", allow_negative_numbers = true)]
    pub sigma_min: Option<f32>,
    /// The discount factor γ per half cycle (eq. 11; the paper leaves it open) [default: 0.9].
    #[arg(long, allow_negative_numbers = true)]
    pub gamma: Option<f32>,
    /// The policy's learning rate α of eq. (15) [default: the paper's 0.2]; 0 freezes the
    /// policy at its initial A(x) = 0, the baseline that shows what learning adds.
    #[arg(long, allow_negative_numbers = true)]
    pub alpha: Option<f32>,
    /// The forward speed of the manual initial step that starts every trial, m/s [default: 0.3].
    #[arg(long, value_name = "M_S")]
    pub start_speed: Option<f64>,
    /// P₀ = p_init·I of the value function's and the policy's fields [default: 10; 1e4 with
    /// --as-printed].
    #[arg(long, allow_negative_numbers = true)]
    pub p_init: Option<f32>,
}

impl LearnArgs {
    /// The configuration these arguments ask for, or what is wrong with them.
    pub fn config(&self) -> anyhow::Result<LearnConfig> {
        let model = stability::load_robot(&self.robot)?;
        let base = if self.as_printed {
            LearnConfig::as_printed()
        } else {
            LearnConfig::section_iv_a()
        };
        let mut config = base
            .on(model, self.slope.to_radians())
            .context("--slope/--robot")?;
        config.sensing = self.sensing;
        config.check_interval_trials = self.check_interval;
        config.envelope = Envelope::from_arg(&self.envelope).context("--envelope")?;
        config.controller.estimator = match self.estimator {
            EstimatorArg::Kalman => EstimatorConfig::kalman(),
            EstimatorArg::Extrapolate => EstimatorConfig::extrapolate(),
        };
        let check = |name: &str, value: f32, ok: bool, range: &str| {
            if value.is_finite() && ok {
                Ok(value)
            } else {
                Err(anyhow::anyhow!("{name} {value}: must be a number {range}"))
            }
        };
        if let Some(scale) = self.servo_gain_scale {
            config = config.with_servo_gain_scale(scale)?;
        }
        let exploration = &mut config.learner.exploration;
        if let Some(v) = self.sigma_decay {
            exploration.decay_std_rad =
                check("--sigma-decay", v, (0.0..=10.0).contains(&v), "in [0, 10]")?;
        }
        if let Some(n) = self.sigma_decay_trials {
            exploration.decay_trials = n;
        }
        if let Some(v) = self.sigma_min {
            exploration.min_std_rad =
                check("--sigma-min", v, (0.0..=10.0).contains(&v), "in [0, 10]")?;
        }
        if let Some(v) = self.gamma {
            config.learner.gamma = check("--gamma", v, (0.0..1.0).contains(&v), "in [0, 1)")?;
        }
        if let Some(v) = self.alpha {
            config.learner.alpha = check("--alpha", v, (0.0..=10.0).contains(&v), "in [0, 10]")?;
        }
        if let Some(v) = self.start_speed {
            if !(v.is_finite() && (0.0..=2.0).contains(&v)) {
                anyhow::bail!("--start-speed {v}: must be a number of m/s in [0, 2]");
            }
            config.initial_step.forward_velocity_m_s = v;
        }
        if let Some(v) = self.p_init {
            config.learner.state_grid.p_init = check("--p-init", v, v > 0.0, "> 0")?;
        }
        config.validate()?;
        Ok(config)
    }
}

/// `learn --estimator`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EstimatorArg {
    /// [`EstimatorConfig::kalman`].
    Kalman,
    /// [`EstimatorConfig::extrapolate`].
    Extrapolate,
}

impl LearnArgs {
    /// The seeds this run learns, in increasing order, and the part of the sweep they are
    /// (`None` without `--shard`).
    pub fn seed_list(&self) -> anyhow::Result<(Vec<u64>, Option<Shard>)> {
        self.seed_base
            .checked_add(u64::from(self.seeds) - 1)
            .context("--seed-base + --seeds overflows a u64")?;
        let Some(arg) = self.shard else {
            let seeds = (0..u64::from(self.seeds)).map(|i| self.seed_base + i);
            return Ok((seeds.collect(), None));
        };
        if arg.count > self.seeds {
            anyhow::bail!(
                "--shard {}/{}: {} seeds make at most {} shards; ask for --shard K/{} or fewer",
                arg.index,
                arg.count,
                self.seeds,
                self.seeds,
                self.seeds
            );
        }
        let shard = Shard {
            index: arg.index,
            count: arg.count,
            sweep_seed_base: self.seed_base,
            sweep_seeds: self.seeds,
        };
        Ok((shard.seeds(), Some(shard)))
    }
}
