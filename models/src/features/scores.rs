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
use super::safety::PAIR_FEATURES;
use super::{SLOTS, WindowFeatures};
use crate::data::windows::HISTORY;

/// The scores of a window's target at its current step.
pub fn target_scores(f: &WindowFeatures) -> (SafetyScores, BehaviourScores) {
    let now = HISTORY - 1;
    let mut safety = SafetyScores::default();
    for slot in 1..SLOTS {
        let at = (slot * HISTORY + now) * PAIR_FEATURES;
        let [inv, tet, tit, spr, _] = [0, 1, 2, 3, 4].map(|k| f.safety[at + k]);
        safety.inverse_ttc = safety.inverse_ttc.max(inv);
        safety.tet_s = safety.tet_s.max(tet);
        safety.tit_s2 = safety.tit_s2.max(tit);
        safety.rti = safety.rti.max(spr);
    }
    let at = now * BEHAVIOUR_FEATURES;
    let mean = |index: usize| {
        (1..CENTRALITIES).map(|m| f.behaviour[at + index * CENTRALITIES + m]).sum::<f32>() / (CENTRALITIES - 1) as f32
    };
    (safety, BehaviourScores { bmi: mean(0), bti: mean(1), bci: mean(2) })
}
