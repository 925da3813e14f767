//! What a seed's progress bar says after each trial.

use super::*;

pub(super) fn progress_message(trials: &[TrialSummary]) -> String {
    let Some(last) = trials.last() else {
        return "starting".into();
    };
    let acquisition = acquisition_trial(trials, ACQUISITION_RUN)
        .map_or(String::new(), |a| format!(", acquired at {a}"));
    let walks = if last.policy.walks {
        ", policy walks without noise"
    } else {
        ""
    };
    format!(
        "last trial {} steps, reward {:+.1}{acquisition}{walks}",
        last.steps, last.reward
    )
}
