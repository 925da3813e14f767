//! The runner's foot placement: the learner, or a policy run as it is, replaceable by a blob.

use super::*;

/// What places the feet: the learner (learning on the bus) or a learned policy run as it is.
pub enum Placement {
    /// Learns as it walks (Section III), the same code as the simulator's `learn`.
    Learner(Box<Learner<Box<Models>>>),
    /// A(x) without exploration or learning.
    Policy {
        /// The policy.
        policy: Box<Policy>,
        /// The action range its output is clamped to, rad.
        action_range_rad: (f32, f32),
    },
}

impl Placement {
    /// A fresh learner with `config`.
    pub fn learner(config: LearnerConfig) -> Result<Placement, ConfigError> {
        let models = Models::new_boxed(&config)?;
        Ok(Placement::Learner(Box::new(Learner::new(config, models)?)))
    }

    /// An untrained policy on `config`'s grid (A(x) = 0 until a blob is loaded).
    pub fn policy_only(config: &LearnerConfig) -> Result<Placement, ConfigError> {
        let mut policy: Box<Policy> = bytemuck::zeroed_box();
        policy.reset(config.state_grid)?;
        Ok(Placement::Policy {
            policy,
            action_range_rad: config.action_range_rad(),
        })
    }

    /// Loads a blob (checked first: on any error nothing changes). A learner takes every model
    /// in it, and the trial count too if it holds the map (a checkpoint); a policy takes the
    /// policy.
    pub fn load(&mut self, blob: &[u8], fingerprint: u32) -> Result<Loaded, ParamsError> {
        match self {
            Placement::Learner(learner) => {
                let loaded =
                    params::decode(blob, fingerprint, Target::Models(learner.models_mut()))?;
                if loaded.contents.has_map() {
                    learner.set_trials(loaded.trials);
                }
                Ok(loaded)
            }
            Placement::Policy { policy, .. } => {
                params::decode(blob, fingerprint, Target::Policy(policy))
            }
        }
    }

    /// The learner's models, if it is one.
    pub fn models(&self) -> Option<&Models> {
        match self {
            Placement::Learner(learner) => Some(learner.models()),
            Placement::Policy { .. } => None,
        }
    }

    /// The policy in use.
    pub fn policy(&self) -> &Policy {
        match self {
            Placement::Learner(learner) => &learner.models().policy,
            Placement::Policy { policy, .. } => policy,
        }
    }

    /// Trials the learner has run (0 for a policy).
    pub fn trials(&self) -> u32 {
        match self {
            Placement::Learner(learner) => learner.trials(),
            Placement::Policy { .. } => 0,
        }
    }
}

impl FootPlacement for Placement {
    fn start_trial(&mut self) {
        if let Placement::Learner(l) = self {
            // As `footfall-sim learn` starts each trial: trial N's exploration noise is drawn
            // from (seed, N − 1) alone, whatever the trials before it drew, so that a run resumed
            // from a checkpoint draws what a straight one does.
            l.set_trials(l.trials());
            l.start_trial();
        }
    }

    fn section(&mut self, x: State, reward: Option<f32>) -> Decision {
        match self {
            Placement::Learner(l) => l.section(x, reward),
            Placement::Policy {
                policy,
                action_range_rad,
            } => PolicyOnly::new(&**policy, *action_range_rad).section(x, reward),
        }
    }

    fn end_trial(&mut self, end: TrialEnd) {
        if let Placement::Learner(l) = self {
            l.end_trial(end);
        }
    }

    fn work(&mut self) {
        // The learner's deferred updates, a slice a tick (learner::FIELDS_PER_WORK).
        if let Placement::Learner(l) = self {
            l.work();
        }
    }

    fn policy_mean(&self, x: State) -> f32 {
        match self {
            Placement::Learner(l) => l.policy_mean(x),
            Placement::Policy {
                policy,
                action_range_rad,
            } => PolicyOnly::new(&**policy, *action_range_rad).policy_mean(x),
        }
    }
}
