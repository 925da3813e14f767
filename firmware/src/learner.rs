//! Model-based reinforcement learning of foot placement (Section III).
//!
//! At every Poincaré section (φ = π/2 or 3π/2) the controller hands the learner the state
//! x = (d, ḋ) and the reward collected since the previous section; the learner answers with the
//! swing knee target θ_act of the step that follows. Three RFWR approximators ([`crate::rfwr`])
//! make up what is learned, all on the paper's fixed grids:
//!
//! - the Poincaré map f̂(x, u) → x' over (d, ḋ, θ_act), 20 × 20 × 20 fields, eq. (7);
//! - the value function V̂(x), 20 × 20 fields, eqs. (9)–(12);
//! - the policy mean A(x), 20 × 20 fields, eqs. (13)–(15).
//!
//! One transition (x, u, r, x') — an *option* of the SMDP, lasting half a walking cycle — is
//! learned as follows:
//! 1. the map learns f̂(x, u) ≈ x' (eqs. 19–20);
//! 2. the TD error δ = r + γ V̂(x') − V̂(x) (eq. 11; δ = r − V̂(x) when the robot fell, as the
//!    trial ends there);
//! 3. the value moves to V̂(x) + βδ (eq. 12);
//! 4. the policy moves to A(x) + α ∂V̂/∂x(x') · ∂f̂/∂u(x, A(x)) (eq. 15), clamped to the action
//!    range;
//!
//! and the next action is u' = A(x') + σn, n ~ N(0, 1), clamped (eqs. 13–14), with σ falling with
//! the trial number.
//!
//! The learner is generic over where its 800 KB of models live ([`Models`]): a `Box` on a host,
//! a `&'static mut` to a zeroed static on a board. [`PolicyOnly`] runs a learned policy without
//! the map or the value function, for boards too small for them.

use core::borrow::{Borrow, BorrowMut};
use core::marker::PhantomData;

use bytemuck::Zeroable;
use nalgebra::{SVector, Vector1, Vector2, Vector3};
use rand_core::{Rng as _, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::{SplitMix64, Xoshiro128PlusPlus};

use crate::rfwr::{
    ConfigError, DenseFields, FieldSlice, FieldStorage, GridAxis, PoolUsage, Rfwr, RfwrConfig,
    RfwrWith, SparseFields, UpdateStats,
};

/// Fields of the value function and of the policy (20 × 20).
pub const STATE_FIELDS: usize = 400;
/// Fields of the Poincaré map (20 × 20 × 20).
pub const MAP_FIELDS: usize = 8000;

/// The learned Poincaré map f̂(d, ḋ, θ_act) → (d', ḋ'), eq. (7), every field stored.
pub type PoincareMap = Rfwr<3, 4, 2, MAP_FIELDS>;
/// Where [`PoincareMap`] keeps its fields: all 8,000 (800,000 bytes).
pub type DenseMapFields = DenseFields<4, 2, MAP_FIELDS>;
/// Where [`SparsePoincareMap`] keeps its fields: at most `P` of the 8,000, from a pool, each
/// field its `w` and the upper triangle of its RLS matrix, 10 values (`16,000 + 74·P` bytes;
/// [`crate::rfwr::SparseFields`]).
pub type SparseMapFields<const P: usize> = SparseFields<4, 2, MAP_FIELDS, P, 10>;
/// The Poincaré map with at most `P` fields stored: the same predictions and updates as
/// [`PoincareMap`] bit for bit while its pool lasts.
pub type SparsePoincareMap<const P: usize> = RfwrWith<3, 4, 2, SparseMapFields<P>>;
/// The learned value function V̂(d, ḋ), eq. (10).
pub type ValueFunction = Rfwr<2, 3, 1, STATE_FIELDS>;
/// The learned policy mean A(d, ḋ), eq. (13).
pub type Policy = Rfwr<2, 3, 1, STATE_FIELDS>;

/// The mid-step state x = (d, ḋ).
///
/// d is the horizontal distance from the hip to the stance foot, positive when the foot is ahead
/// of the hip (m); ḋ its rate (m/s), negative while the robot walks forward over the foot.
pub type State = Vector2<f32>;

/// The exploration schedule of eqs. (13)–(14): σ = σ_decay·(N_decay − N)/N_decay + σ_min for
/// N ≤ N_decay, σ_min after. The paper: σ_decay = 1 rad, N_decay = 100, σ_min = 0.1 rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exploration {
    /// Trials over which σ falls by `decay_std_rad` (the paper: 100).
    pub decay_trials: u32,
    /// How much σ falls over the decay, rad (the paper: 1).
    pub decay_std_rad: f32,
    /// σ after the decay, rad (the paper: 0.1).
    pub min_std_rad: f32,
}

impl Exploration {
    /// σ for trial number `trial` (1 for the first trial), rad.
    pub fn std_rad(&self, trial: u32) -> f32 {
        if trial <= self.decay_trials && self.decay_trials > 0 {
            self.decay_std_rad * (self.decay_trials - trial) as f32 / self.decay_trials as f32
                + self.min_std_rad
        } else {
            self.min_std_rad
        }
    }
}

/// Configuration of the learner. `Default` is the paper's Section III and IV-A.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnerConfig {
    /// The grid of the value function and the policy over (d, ḋ).
    pub state_grid: RfwrConfig<2>,
    /// The grid of the Poincaré map over (d, ḋ, θ_act). Its third axis is the action range.
    pub map_grid: RfwrConfig<3>,
    /// Discount factor γ per half cycle (eq. 9); see docs/choices.md.
    pub gamma: f32,
    /// Value learning rate β (eq. 12).
    pub beta: f32,
    /// Policy learning rate α (eq. 15).
    pub alpha: f32,
    /// The exploration schedule (eqs. 13–14).
    pub exploration: Exploration,
    /// Seed of the exploration noise: after [`Learner::set_trials`]`(N − 1)` trial N draws from
    /// `seed ^ (N − 1)`. A run's seed goes through [`LearnerConfig::with_run_seed`] to get here.
    pub seed: u64,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        LearnerConfig {
            state_grid: RfwrConfig::paper_state_space(),
            map_grid: RfwrConfig::paper_poincare_map(),
            // Rewards of 0.1 per half cycle make V ≈ 0.1/(1 − γ) = 1 on a walk that goes on, the
            // same size as the punishment of −1; a fall 10 half cycles ahead still weighs 0.35.
            gamma: 0.9,
            beta: 0.2,
            alpha: 0.2,
            exploration: Exploration {
                decay_trials: 100,
                decay_std_rad: 1.0,
                min_std_rad: 0.1,
            },
            seed: 1,
        }
    }
}

impl LearnerConfig {
    /// The action range [θ_min, θ_max], rad: the map grid's third axis.
    pub fn action_range_rad(&self) -> (f32, f32) {
        let axis: GridAxis = self.map_grid.axes[2];
        (axis.min, axis.max)
    }

    /// This configuration with the exploration seed of the run called `run_seed` (`learn`'s
    /// seed N, `footfall-controller --seed N`): [`mix_seed`] of it, so that the same run seed
    /// draws the same noise wherever the learner runs.
    pub fn with_run_seed(self, run_seed: u64) -> Self {
        LearnerConfig {
            seed: mix_seed(run_seed),
            ..self
        }
    }

    fn clamp_action(&self, u: f32) -> f32 {
        let (lo, hi) = self.action_range_rad();
        u.clamp(lo, hi)
    }
}

/// The three learned models, the map's fields kept in `S` ([`DenseMapFields`] by default,
/// [`SparseMapFields`] for [`SparseModels`]). All zeros is a valid, never-configured value, so a
/// host builds it with `bytemuck::zeroed_box()` and a board in a zeroed static, then calls
/// [`Models::reset`].
#[derive(Clone, Zeroable)]
pub struct Models<S = DenseMapFields> {
    /// The Poincaré map.
    pub map: RfwrWith<3, 4, 2, S>,
    /// The value function.
    pub value: ValueFunction,
    /// The policy mean.
    pub policy: Policy,
}

/// The models with a sparse map of at most `P` fields ([`SparsePoincareMap`]).
pub type SparseModels<const P: usize> = Models<SparseMapFields<P>>;

impl<S: FieldStorage<4, 2>> Models<S> {
    /// The bytes of these models (with the map's storage).
    pub const BYTES: usize = core::mem::size_of::<Self>();

    /// Configures the grids and forgets everything learned.
    pub fn reset(&mut self, config: &LearnerConfig) -> Result<(), ConfigError> {
        self.map.reset(config.map_grid)?;
        self.value.reset(config.state_grid)?;
        self.policy.reset(config.state_grid)
    }

    /// Freshly configured models with the map's fields in `S`, on the heap, never on the stack
    /// (`SparseModels::<P>::boxed`).
    #[cfg(any(feature = "alloc", test))]
    pub fn boxed(config: &LearnerConfig) -> Result<alloc::boxed::Box<Self>, ConfigError>
    where
        S: Zeroable,
    {
        let mut models: alloc::boxed::Box<Self> = bytemuck::zeroed_box();
        models.reset(config)?;
        Ok(models)
    }
}

impl Models {
    /// Freshly configured models with the dense map, on the heap, never on the stack.
    #[cfg(any(feature = "alloc", test))]
    pub fn new_boxed(config: &LearnerConfig) -> Result<alloc::boxed::Box<Models>, ConfigError> {
        Self::boxed(config)
    }
}

/// What the learner decided at a section.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The action to apply: the swing knee target θ_act, rad.
    pub theta_act_rad: f32,
    /// The policy mean A(x) before exploration, rad.
    pub nominal_rad: f32,
    /// σ used, rad.
    pub exploration_std_rad: f32,
    /// V̂(x) at the new state.
    pub value: f32,
    /// The TD error of the transition just learned, if one was.
    pub td_error: Option<f32>,
}

impl Decision {
    /// A decision that applies `theta_act_rad` as it is: no exploration, no value, no learning
    /// (a fixed policy, or a robot with nothing to place).
    pub const fn fixed(theta_act_rad: f32) -> Decision {
        Decision {
            theta_act_rad,
            nominal_rad: theta_act_rad,
            exploration_std_rad: 0.0,
            value: 0.0,
            td_error: None,
        }
    }
}

/// How a trial ended, as the learner sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrialEnd {
    /// The robot fell: the last option ends in this (negative) reward, and the trial with it.
    Fell {
        /// The terminal reward (the paper: −1).
        reward: f32,
    },
    /// The trial stopped without a fall (the step limit was reached, or it was aborted): the
    /// last option is cut short and not learned from.
    Stopped,
}

/// What decides foot placement at each Poincaré section: a learner, or a fixed policy.
pub trait FootPlacement {
    /// A trial starts; the first section of it has no transition to learn from.
    fn start_trial(&mut self);

    /// At a section with state `x`. `reward` is what the option that ends here earned, `None`
    /// at the first section of a trial. Returns the action for the step that follows.
    fn section(&mut self, x: State, reward: Option<f32>) -> Decision;

    /// The trial ended.
    fn end_trial(&mut self, end: TrialEnd);

    /// The policy mean A(x), rad, without exploration or learning.
    fn policy_mean(&self, x: State) -> f32;

    /// A control tick without a section: time for a bounded slice of deferred work (a
    /// learner's updates). Required, so that a wrapper cannot silently drop its inner
    /// learner's work.
    fn work(&mut self);
}

impl<T: FootPlacement + ?Sized> FootPlacement for &mut T {
    fn start_trial(&mut self) {
        T::start_trial(self)
    }
    fn section(&mut self, x: State, reward: Option<f32>) -> Decision {
        T::section(self, x, reward)
    }
    fn end_trial(&mut self, end: TrialEnd) {
        T::end_trial(self, end)
    }
    fn policy_mean(&self, x: State) -> f32 {
        T::policy_mean(self, x)
    }
    fn work(&mut self) {
        T::work(self)
    }
}

// An option under way: started at `x` with action `u`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    x: State,
    u: f32,
}

/// Receptive fields one [`FootPlacement::work`] call updates at most. Measured with
/// `firmware/qemu/count.sh`: a transition's updates take 10 ticks of the ≈ 390 between
/// sections, 11.7 k Cortex-M4F instructions a tick on average; the heaviest, the policy step
/// with the map's and the value's Jacobians, 28 k, 27 % of the 1 ms period at 168 MHz.
pub const FIELDS_PER_WORK: usize = 16;

// A transition being learned (Section III, eqs. 7, 11–12, 15), one stage after another, a
// bounded slice of fields per `work` call.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Job {
    // The option's start and action.
    from: Pending,
    // Where it ended; `None`: the robot fell.
    to: Option<State>,
    // V̂(x) + βδ for the value update (eq. 12), fixed when the transition was observed.
    value_target: f32,
    stage: Stage,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    // Eq. (7): the map learns (x, u) → x'.
    Map(FieldSlice),
    // Eq. (12): the value learns its TD target at x.
    Value(FieldSlice),
    // Eq. (15): ∂V̂/∂x at x' and ∂f̂/∂u at (x, A(x)), both from the models just updated.
    PolicyStep,
    // The policy learns A(x) + α ∂V/∂x · ∂f/∂u.
    Policy(FieldSlice, f32),
}

const FIRST_SLICE: FieldSlice = FieldSlice {
    skip: 0,
    take: FIELDS_PER_WORK,
};

// The slice after `slice`, or `None` when `stats` says the sample has no more fields.
fn next_slice(slice: FieldSlice, stats: UpdateStats) -> Option<FieldSlice> {
    slice.has_more(stats.fields_active).then_some(FieldSlice {
        skip: slice.skip + slice.take,
        take: slice.take,
    })
}

/// The exploration seed of the run called `run_seed`: one SplitMix64 output, a bijection of u64
/// that spreads neighbouring seeds apart. The learner seeds trial N with `seed ^ (N − 1)`, under
/// which small raw seeds collide (1 ^ 2 = 3 ^ 0: seed 1's trial 3 would draw seed 3's trial 1);
/// mixed seeds do not.
pub fn mix_seed(run_seed: u64) -> u64 {
    SplitMix64::seed_from_u64(run_seed).next_u64()
}

/// The learner of Section III, over models stored in `S` (`Box<Models>`, `&mut Models`), the
/// map's fields kept in `F` ([`DenseMapFields`] by default, [`SparseMapFields`]).
pub struct Learner<S, F = DenseMapFields> {
    config: LearnerConfig,
    models: S,
    fields: PhantomData<fn() -> F>,
    rng: Xoshiro128PlusPlus,
    // Trials started so far; the current trial's number N_trial.
    trial: u32,
    pending: Option<Pending>,
    // The last transition, while its updates are under way.
    job: Option<Job>,
}

impl<S: BorrowMut<Models<F>>, F: FieldStorage<4, 2>> Learner<S, F> {
    /// A learner over `models`, which are reset to the configured grids (all learning lost).
    pub fn new(config: LearnerConfig, mut models: S) -> Result<Self, ConfigError> {
        models.borrow_mut().reset(&config)?;
        Ok(Self::resume(config, models, 0))
    }

    /// A learner over already learned `models` that has run `trials_done` trials.
    pub fn resume(config: LearnerConfig, models: S, trials_done: u32) -> Self {
        Learner {
            config,
            models,
            rng: Xoshiro128PlusPlus::seed_from_u64(config.seed ^ u64::from(trials_done)),
            trial: trials_done,
            pending: None,
            job: None,
            fields: PhantomData,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &LearnerConfig {
        &self.config
    }

    /// The models.
    pub fn models(&self) -> &Models<F> {
        self.models.borrow()
    }

    /// How full the map's storage is: fields stored of its capacity, and the field updates
    /// skipped since the last reset because a sparse map's pool was full (for the heartbeat and
    /// the log; always 0 for the dense map).
    pub fn map_usage(&self) -> PoolUsage {
        self.models.borrow().map.usage()
    }

    /// The models, mutably (loading parameters): the updates under way are finished first.
    pub fn models_mut(&mut self) -> &mut Models<F> {
        self.finish_work();
        self.models.borrow_mut()
    }

    /// Whether a transition's updates are still under way ([`FootPlacement::work`]).
    pub fn is_working(&self) -> bool {
        self.job.is_some()
    }

    /// Finishes the updates under way at once.
    pub fn finish_work(&mut self) {
        while self.job.is_some() {
            self.step_job();
        }
    }

    /// Trials started so far (the current trial's N_trial).
    pub fn trials(&self) -> u32 {
        self.trial
    }

    /// Sets the trial count (after loading parameters); reseeds the exploration noise so a
    /// resumed run is reproducible.
    pub fn set_trials(&mut self, trials_done: u32) {
        self.trial = trials_done;
        self.rng = Xoshiro128PlusPlus::seed_from_u64(self.config.seed ^ u64::from(trials_done));
        self.pending = None;
        self.job = None;
    }

    // Observes one transition from `from` with reward `reward` to `to` (`None`: the robot
    // fell): the TD error (eq. 11) now, from the value as it is; the updates as a job for
    // `work`. Returns δ.
    fn observe(&mut self, from: Pending, reward: f32, to: Option<State>) -> f32 {
        // One transition at a time: finish the last one's updates first.
        self.finish_work();
        let config = self.config;
        let value = &self.models.borrow().value;
        let v = value.predict(&from.x)[0];
        let v_next = to.map_or(0.0, |x| value.predict(&x)[0]);
        let td_error = reward + config.gamma * v_next - v;
        self.job = Some(Job {
            from,
            to,
            value_target: v + config.beta * td_error,
            stage: if to.is_some() {
                Stage::Map(FIRST_SLICE)
            } else {
                // A fall has no successor: no sample of the map, no policy step.
                Stage::Value(FIRST_SLICE)
            },
        });
        td_error
    }

    // One bounded step of the job: a slice of one model's fields, or the policy step.
    fn step_job(&mut self) {
        let Some(mut job) = self.job else {
            return;
        };
        let config = self.config;
        let models = self.models.borrow_mut();
        let x = job.from.x;
        let next = match job.stage {
            Stage::Map(slice) => {
                let (x_next, u) = (job.to.unwrap_or(x), job.from.u);
                let stats = models
                    .map
                    .update_slice(&Vector3::new(x[0], x[1], u), &x_next, slice);
                Some(next_slice(slice, stats).map_or(Stage::Value(FIRST_SLICE), Stage::Map))
            }
            Stage::Value(slice) => {
                let target = Vector1::new(job.value_target);
                let stats = models.value.update_slice(&x, &target, slice);
                match (next_slice(slice, stats), job.to) {
                    (Some(slice), _) => Some(Stage::Value(slice)),
                    (None, Some(_)) => Some(Stage::PolicyStep),
                    (None, None) => None,
                }
            }
            Stage::PolicyStep => job.to.map(|x_next| {
                let (_, dv_dx) = models.value.predict_with_jacobian(&x_next);
                let a = models.policy.predict(&x)[0];
                let (_, df) = models
                    .map
                    .predict_with_jacobian(&Vector3::new(x[0], x[1], a));
                let df_du = Vector2::new(df[(0, 2)], df[(1, 2)]);
                let step_rad = config.alpha * (dv_dx.row(0) * df_du)[0];
                Stage::Policy(FIRST_SLICE, config.clamp_action(a + step_rad))
            }),
            Stage::Policy(slice, target) => {
                let stats = models.policy.update_slice(&x, &Vector1::new(target), slice);
                next_slice(slice, stats).map(|slice| Stage::Policy(slice, target))
            }
        };
        self.job = next.map(|stage| {
            job.stage = stage;
            job
        });
    }

    fn decide(&mut self, x: State, td_error: Option<f32>) -> Decision {
        let models = self.models.borrow();
        let nominal = self.config.clamp_action(models.policy.predict(&x)[0]);
        let value = models.value.predict(&x)[0];
        let std = self.config.exploration.std_rad(self.trial.max(1));
        let n: f32 = StandardNormal.sample(&mut self.rng);
        Decision {
            theta_act_rad: self.config.clamp_action(nominal + std * n),
            nominal_rad: nominal,
            exploration_std_rad: std,
            value,
            td_error,
        }
    }
}

impl<S: BorrowMut<Models<F>>, F: FieldStorage<4, 2>> FootPlacement for Learner<S, F> {
    fn start_trial(&mut self) {
        self.trial = self.trial.saturating_add(1);
        self.pending = None;
    }

    fn section(&mut self, x: State, reward: Option<f32>) -> Decision {
        // The transition that ends here is queued, and the action chosen with the models as
        // the last one left them; the queued updates run over the next ticks (`work`;
        // docs/choices.md, "Order of the updates").
        self.finish_work();
        let td_error = match (self.pending.take(), reward) {
            (Some(prev), Some(r)) => Some(self.observe(prev, r, Some(x))),
            _ => None,
        };
        let decision = self.decide(x, td_error);
        self.pending = Some(Pending {
            x,
            u: decision.theta_act_rad,
        });
        decision
    }

    fn end_trial(&mut self, end: TrialEnd) {
        if let (Some(prev), TrialEnd::Fell { reward }) = (self.pending.take(), end) {
            self.observe(prev, reward, None);
        }
        // Between trials there is time: the models are complete when a trial has ended.
        self.finish_work();
    }

    fn work(&mut self) {
        self.step_job();
    }

    fn policy_mean(&self, x: State) -> f32 {
        self.config
            .clamp_action(self.models.borrow().policy.predict(&x)[0])
    }
}

/// A learned policy run as is: θ_act = A(x), no exploration, no learning. 19 KB, for boards.
#[derive(Clone)]
pub struct PolicyOnly<P> {
    policy: P,
    action_range_rad: (f32, f32),
}

impl<P: Borrow<Policy>> PolicyOnly<P> {
    /// Runs `policy`, clamping its output to `action_range_rad`.
    pub fn new(policy: P, action_range_rad: (f32, f32)) -> Self {
        PolicyOnly {
            policy,
            action_range_rad,
        }
    }

    /// The policy.
    pub fn policy(&self) -> &Policy {
        self.policy.borrow()
    }
}

impl<P: Borrow<Policy>> FootPlacement for PolicyOnly<P> {
    fn start_trial(&mut self) {}

    fn section(&mut self, x: State, _reward: Option<f32>) -> Decision {
        Decision::fixed(self.policy_mean(x))
    }

    fn end_trial(&mut self, _end: TrialEnd) {}

    fn policy_mean(&self, x: State) -> f32 {
        let (lo, hi) = self.action_range_rad;
        self.policy.borrow().predict(&x)[0].clamp(lo, hi)
    }

    // Nothing is learned.
    fn work(&mut self) {}
}

/// Evaluates a generic 2-vector, for callers holding arrays.
pub fn state(d_m: f32, d_dot_m_s: f32) -> State {
    SVector::<f32, 2>::new(d_m, d_dot_m_s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::boxed::Box;

    fn learner(config: LearnerConfig) -> Learner<Box<Models>> {
        let models: Box<Models> = bytemuck::zeroed_box();
        Learner::new(config, models).unwrap()
    }

    #[test]
    fn after_set_trials_trial_n_draws_its_noise_from_the_seed_and_n_alone() {
        // However many sections earlier trials had, trial N started after set_trials(N − 1)
        // (as learn and the runner start every trial) chooses first the untrained policy's 0
        // plus σ(N) times the first normal draw of a generator seeded seed ^ (N − 1).
        let config = LearnerConfig::default().with_run_seed(7);
        let (lo, hi) = config.action_range_rad();
        let x = state(0.01, -0.4);
        let mut l = learner(config);
        for trial in 1..=4u32 {
            l.set_trials(l.trials());
            l.start_trial();
            let first = l.section(x, None).theta_act_rad;
            let mut rng = Xoshiro128PlusPlus::seed_from_u64(config.seed ^ u64::from(trial - 1));
            let n: f32 = StandardNormal.sample(&mut rng);
            let want = (config.exploration.std_rad(trial) * n).clamp(lo, hi);
            assert_eq!(first.to_bits(), want.to_bits(), "trial {trial}");
            // Sections without a reward learn nothing; they only draw noise.
            for _ in 0..3 * trial {
                l.section(x, None);
            }
            l.end_trial(TrialEnd::Stopped);
        }
    }

    #[test]
    fn exploration_follows_eq_13_14() {
        let e = LearnerConfig::default().exploration;
        // σ = (100 − N)/100 + 0.1 for N ≤ 100, 0.1 after.
        for (n, sigma) in [
            (0, 1.1),
            (1, 1.09),
            (50, 0.6),
            (100, 0.1),
            (101, 0.1),
            (500, 0.1),
        ] {
            assert!((e.std_rad(n) - sigma).abs() < 1e-6, "N = {n}");
        }
    }

    #[test]
    fn actions_stay_in_range_and_noise_shrinks_with_trials() {
        let mut l = learner(LearnerConfig::default());
        let (lo, hi) = l.config().action_range_rad();
        let mut spread = [0.0f32; 2];
        for (slot, trial) in [(0usize, 1u32), (1, 150)] {
            l.set_trials(trial - 1);
            l.start_trial();
            let mut sum_sq = 0.0;
            for i in 0..2000 {
                let x = state(0.01 * (i % 7) as f32 - 0.03, -0.4);
                let d = l.section(x, None);
                assert!(d.theta_act_rad >= lo && d.theta_act_rad <= hi);
                sum_sq += (d.theta_act_rad - d.nominal_rad).powi(2);
            }
            spread[slot] = libm::sqrtf(sum_sq / 2000.0);
        }
        // Trial 150: σ = 0.1, unclamped around A = 0, so the sample std is ≈ 0.1.
        assert!((spread[1] - 0.1).abs() < 0.01, "late spread {}", spread[1]);
        // Trial 1: σ = 1.09 but clamped to ±0.7.
        assert!(spread[0] > 0.4, "early spread {}", spread[0]);
    }

    // With a cutoff above the neighbours' activation exp(−½) only the field centred at x
    // learns. For one field fed the same x̃ = (0, 0, 1) again and again, exponentially-weighted
    // RLS from P₀ = p·I has the closed form h_n = T_n q_n / (1 + S_n q_n), with
    // T_n = Σ λ^(n−k) t_k, S_n = Σ λ^(n−k) and q_n = p/λ^n (Sherman–Morrison on
    // P_n⁻¹ = λⁿP₀⁻¹ + S_n x̃x̃ᵀ). This is the reference for the value updates of eq. (12).
    fn one_field_config() -> (LearnerConfig, State) {
        let mut config = LearnerConfig::default();
        config.state_grid.min_activation = 0.7;
        let grid = config.state_grid;
        let x = state(
            grid.axes[0].min + 7.0 * grid.axes[0].spacing(),
            grid.axes[1].min + 4.0 * grid.axes[1].spacing(),
        );
        (config, x)
    }

    fn reference_values(config: &LearnerConfig, n: usize, target: impl Fn(f64) -> f64) -> f64 {
        let lambda = f64::from(config.state_grid.forgetting);
        let p = f64::from(config.state_grid.p_init);
        let (mut t_sum, mut s_sum, mut v, mut lambda_n) = (0.0, 0.0, 0.0, 1.0);
        for _ in 0..n {
            let t = target(v);
            t_sum = lambda * t_sum + t;
            s_sum = lambda * s_sum + 1.0;
            lambda_n *= lambda;
            let q = p / lambda_n;
            v = t_sum * q / (1.0 + s_sum * q);
        }
        v
    }

    #[test]
    fn a_fall_moves_the_value_as_eq_12_with_rls_predicts() {
        let (config, x) = one_field_config();
        let mut l = learner(config);
        let (beta, n) = (f64::from(config.beta), 30);
        for _ in 0..n {
            l.start_trial();
            l.section(x, None);
            l.end_trial(TrialEnd::Fell { reward: -1.0 });
        }
        let v = f64::from(l.models().value.predict(&x)[0]);
        // Terminal: δ = −1 − V, target V + βδ.
        let want = reference_values(&config, n, |v| v + beta * (-1.0 - v));
        assert!((v - want).abs() < 1e-4, "V = {v}, reference {want}");
        assert!(v < -0.3, "a fall must make the state bad: V = {v}");
    }

    #[test]
    fn td_error_of_a_self_transition_matches_eq_11() {
        let (config, x) = one_field_config();
        let mut l = learner(config);
        l.start_trial();
        l.section(x, None);
        // First transition x → x: V = 0 everywhere, so δ = r.
        let d = l.section(x, Some(0.1));
        assert!((d.td_error.unwrap() - 0.1).abs() < 1e-6);
        let n = 300;
        for _ in 1..n {
            l.section(x, Some(0.1));
        }
        let v = f64::from(l.models().value.predict(&x)[0]);
        let (beta, gamma) = (f64::from(config.beta), f64::from(config.gamma));
        // Self-transition: δ = r + γV − V.
        let want = reference_values(&config, n, |v| v + beta * (0.1 + gamma * v - v));
        assert!(
            (v - want).abs() < 1e-4 * want.abs().max(1.0),
            "V = {v}, reference {want}"
        );
        assert!(
            v > 0.1 && v < 0.1 / (1.0 - gamma),
            "V = {v} between r and r/(1−γ)"
        );
    }

    #[test]
    fn the_policy_climbs_the_value_through_the_model() {
        // A plant whose next d is 0.2·u and whose value rises with d: eq. (15) must raise A.
        let config = LearnerConfig {
            exploration: Exploration {
                decay_trials: 0,
                decay_std_rad: 1.0,
                min_std_rad: 0.05,
            },
            ..LearnerConfig::default()
        };
        let mut l = learner(config);
        // x0 lies far (10 grid steps in ḋ) from the successors, so the value updates at x0 do
        // not disturb the taught slope where ∂V/∂x is read.
        let x0 = state(0.0, 0.5);
        // Teach V(d, ḋ) = 2 d around the successor states.
        for i in 0..200 {
            let d = -0.1 + 0.2 * (i % 21) as f32 / 20.0;
            for dd in [-0.7f32, -0.5, -0.3] {
                l.models_mut()
                    .value
                    .update(&state(d, dd), &Vector1::new(2.0 * d));
            }
        }
        let before = l.policy_mean(x0);
        for _ in 0..50 {
            l.start_trial();
            let d = l.section(x0, None);
            l.section(state(0.2 * d.theta_act_rad, -0.5), Some(0.0));
            l.end_trial(TrialEnd::Stopped);
        }
        let after = l.policy_mean(x0);
        assert!(after > before + 0.05, "A(x0) {before} → {after}");
    }

    #[test]
    fn policy_only_reproduces_the_learned_mean() {
        let mut l = learner(LearnerConfig::default());
        let x = state(0.03, -0.4);
        for _ in 0..50 {
            l.models_mut().policy.update(&x, &Vector1::new(0.3));
        }
        let policy: Policy = l.models().policy.clone();
        let mut p = PolicyOnly::new(policy, (-0.7, 0.7));
        let d = p.section(x, Some(0.1));
        assert!((d.theta_act_rad - l.policy_mean(x)).abs() < 1e-6);
        assert!((d.theta_act_rad - 0.3).abs() < 0.01);
    }
}
