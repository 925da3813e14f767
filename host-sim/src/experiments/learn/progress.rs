//! What a seed's progress bar says after each trial.

use super::*;

pub(super) fn progress_message(trials: &[TrialSummary]) -> String {
    let Some(last) = trials.last() else {
        return "starting".into();
    };
    let acquisition = acquisition_trial(trials, ACQUISITION_RUN)
        .map_or(String::new(), |a| format!(", acquired at {a}"));
    // The newest check: the policy is checked every few trials.
    let walks = match trials.iter().rev().find_map(|t| t.policy) {
        Some(check) if check.walks => ", policy walks without noise",
        _ => "",
    };
    format!(
        "last trial {} steps, reward {:+.1}{acquisition}{walks}",
        last.steps, last.reward
    )
}
