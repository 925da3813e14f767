//! The board's foot placement: the policy run as it is, replaceable by a blob from the bus.

use footfall_board::Replaceable;
use footfall_firmware::learner::{Decision, FootPlacement, Policy, PolicyOnly, State, TrialEnd};

/// The policy run as is, over storage a blob from the bus can overwrite between trials.
pub(crate) struct ReplaceablePolicy {
    pub(crate) policy: &'static mut Policy,
    pub(crate) action_range_rad: (f32, f32),
}

impl ReplaceablePolicy {
    pub(crate) fn run(&self) -> PolicyOnly<&Policy> {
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

/// A blob from the bus replaces the policy (footfall-board checks it first).
impl Replaceable for ReplaceablePolicy {
    fn policy_mut(&mut self) -> &mut Policy {
        self.policy
    }
}
