//! The target's current perceived-safety and behaviour scores, as the wire carries them
//! ([`SafetyScores`], [`BehaviourScores`]), read off its window features at the current step.
//!
//! - Safety, over the target's grid neighbours: the largest inverse TTC, TET, TIT and SPR
//!   (the SPR is the risk tendency index's position term, in [0, 1]).
//! - Behaviour, of the target: BMI, BTI and BCI averaged over the closeness, eigenvector,
//!   betweenness, power and Katz centralities (the degree, accumulated over the window, has
//!   another scale and is left out).

use cogtraj_proto::{BehaviourScores, SafetyScores};

use super::behaviour::{BEHAVIOUR_FEATURES, CENTRALITIES};
use super::online::OnlineFeatures;
use super::safety::PAIR_FEATURES;
use super::{PairSlot, SLOTS, WindowFeatures};
use crate::data::windows::HISTORY;

/// The scores of a window's target at its current step.
pub fn target_scores(f: &WindowFeatures) -> (SafetyScores, BehaviourScores) {
    let now = HISTORY - 1;
    let pairs = (1..SLOTS).map(|slot| {
        let at = (slot * HISTORY + now) * PAIR_FEATURES;
        std::array::from_fn(|k| f.safety[at + k])
    });
    let at = now * BEHAVIOUR_FEATURES;
    scores(pairs, f.behaviour[at..at + BEHAVIOUR_FEATURES].try_into().expect("18 indices"))
}

/// The scores from the per-slot features of a window's agents with their vehicle ids (slot 0,
/// the target, first; [`super::online::OnlineFeatures::slot_features`]): the same numbers as
/// [`target_scores`] on the assembled window.
pub fn slot_scores(slots: &[PairSlot], features: &OnlineFeatures) -> (SafetyScores, BehaviourScores) {
    let now = HISTORY - 1;
    let behaviour =
        slots.first().map_or([0.0; BEHAVIOUR_FEATURES], |target| features.own_features(target).behaviour[now]);
    scores(slots.iter().skip(1).map(|s| s.pair.safety[now]), &behaviour)
}

/// The largest of each pair value over the neighbours at the current step, and the target's
/// indices at the current step averaged over the centralities.
fn scores(
    pairs_now: impl Iterator<Item = [f32; PAIR_FEATURES]>,
    behaviour_now: &[f32; BEHAVIOUR_FEATURES],
) -> (SafetyScores, BehaviourScores) {
    let mut safety = SafetyScores::default();
    for [inv, tet, tit, spr, _] in pairs_now {
        safety.inverse_ttc = safety.inverse_ttc.max(inv);
        safety.tet_s = safety.tet_s.max(tet);
        safety.tit_s2 = safety.tit_s2.max(tit);
        safety.rti = safety.rti.max(spr);
    }
    let mean = |index: usize| {
        (1..CENTRALITIES).map(|m| behaviour_now[index * CENTRALITIES + m]).sum::<f32>() / (CENTRALITIES - 1) as f32
    };
    (safety, BehaviourScores { bmi: mean(0), bti: mean(1), bci: mean(2) })
}
