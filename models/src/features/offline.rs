//! Window features from a dataset: every step's scene rebuilt from the recording.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};

use super::behaviour::{Centralities, step_centralities};
use super::{AgentSteps, FeatureError, SLOTS, STEPS_KEPT, WindowFeatures, assemble};
use crate::data::windows::{Dataset, Drop, HISTORY, Scenes, State, Window};

/// One step's scene: (vehicle, agent index, state, centralities), sorted by vehicle.
type StepScene = Arc<Vec<(u32, u32, State, Centralities)>>;

/// Which scene a memo entry holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct SceneKey {
    recording: usize,
    step: i64,
    /// For a dropped step of a drop-k window: the window's current step and `k`, on which the
    /// interpolation depends (every target of that current step shares the scene).
    dropped: Option<(i64, Drop)>,
}

/// A dataset with an index of which agents are present at each step of each recording, and a
/// memo of the steps' scenes (a step's graph is the same for every window that contains it, so
/// each is built once; so is each interpolated step of the drop-k windows of one current step).
pub struct OfflineFeatures<'a> {
    dataset: &'a Dataset,
    present: Vec<HashMap<i64, Vec<u32>>>,
    memo: Mutex<HashMap<SceneKey, StepScene>>,
}

impl<'a> OfflineFeatures<'a> {
    /// Indexes `dataset`.
    pub fn new(dataset: &'a Dataset) -> Self {
        let present = dataset
            .scenes
            .iter()
            .map(|scenes| {
                let mut by_step: HashMap<i64, Vec<u32>> = HashMap::new();
                for (i, a) in scenes.agents.iter().enumerate() {
                    for k in 0..a.states.len() as i64 {
                        by_step.entry(a.first_step + k).or_default().push(i as u32);
                    }
                }
                by_step
            })
            .collect();
        Self { dataset, present, memo: Mutex::new(HashMap::new()) }
    }

    /// The scene of `key`, from the memo or built now.
    fn scene(&self, key: SceneKey) -> Result<StepScene, FeatureError> {
        if let Some(scene) = self.memo.lock().unwrap_or_else(PoisonError::into_inner).get(&key) {
            return Ok(Arc::clone(scene));
        }
        let (r, step) = (key.recording, key.step);
        let scenes = &self.dataset.scenes[r];
        let mut here: Vec<(u32, u32, State)> = match key.dropped {
            Some((current, drop)) => interpolated_scene(&self.present[r], scenes, step, current, drop),
            None => self.present[r]
                .get(&step)
                .into_iter()
                .flatten()
                .filter_map(|&i| scenes.agents[i as usize].at(step).map(|s| (scenes.agents[i as usize].vehicle, i, *s)))
                .collect(),
        };
        here.sort_by_key(|(vehicle, _, _)| *vehicle);
        let scene = Arc::new(with_centralities(here)?);
        self.memo.lock().unwrap_or_else(PoisonError::into_inner).insert(key, Arc::clone(&scene));
        Ok(scene)
    }

    /// The features of `window`, with the `drop` steps of its history (if any) replaced for every
    /// agent by linear interpolation between the kept steps around them, as the missing-data
    /// test sets prescribe; an agent not present at both ends is absent at the dropped steps.
    ///
    /// # Errors
    /// [`FeatureError::NonFinite`] for a NaN or infinite state in the recording.
    pub fn window(&self, window: &Window, drop: Option<Drop>) -> Result<WindowFeatures, FeatureError> {
        let r = window.recording as usize;
        let scenes = &self.dataset.scenes[r];
        let first = window.step - (STEPS_KEPT as i64 - 1);
        let mut by_step: Vec<StepScene> = Vec::with_capacity(STEPS_KEPT);
        for k in 0..STEPS_KEPT {
            let step = first + k as i64;
            let dropped = drop.filter(|d| in_drop(step, window.step, *d)).map(|d| (window.step, d));
            by_step.push(self.scene(SceneKey { recording: r, step, dropped })?);
        }
        // By vehicle, not by segment: a vehicle whose track has a gap keeps its steps before
        // the gap, as the online cache (keyed by perception id) does; the gap steps are unknown.
        let steps_of = |i: u32| -> AgentSteps {
            let vehicle = scenes.agents[i as usize].vehicle;
            let at = |k: usize| by_step[k].binary_search_by_key(&vehicle, |e| e.0).ok().map(|j| &by_step[k][j]);
            AgentSteps {
                vehicle,
                states: std::array::from_fn(|k| at(k).map(|e| e.2)),
                centralities: std::array::from_fn(|k| at(k).map(|e| e.3)),
            }
        };
        let mut slots: [Option<AgentSteps>; SLOTS] = std::array::from_fn(|_| None);
        slots[0] = Some(steps_of(window.agent));
        for (cell, agent) in window.neighbours() {
            slots[1 + cell] = Some(steps_of(agent));
        }
        Ok(assemble(&slots))
    }
}

/// Whether `step` is one of the dropped steps of the window ending at `current`.
fn in_drop(step: i64, current: i64, drop: Drop) -> bool {
    let index = step - (current - (HISTORY as i64 - 1));
    index >= 0 && drop.range().contains(&(index as usize))
}

/// A step's agents with their centralities (one graph for the step).
fn with_centralities(here: Vec<(u32, u32, State)>) -> Result<Vec<(u32, u32, State, Centralities)>, FeatureError> {
    let agents: Vec<(u32, State)> = here.iter().map(|(v, _, s)| (*v, *s)).collect();
    let c = step_centralities(&agents)?;
    Ok(here.into_iter().zip(c).map(|((v, i, s), c)| (v, i, s, c)).collect())
}

/// The scene at a dropped step: every vehicle present at both kept steps around the drop (in
/// the same segment or not, as online), interpolated.
fn interpolated_scene(
    present: &HashMap<i64, Vec<u32>>,
    scenes: &Scenes,
    step: i64,
    current: i64,
    drop: Drop,
) -> Vec<(u32, u32, State)> {
    let window_start = current - (HISTORY as i64 - 1);
    let before = window_start + *drop.range().start() as i64 - 1;
    let after = window_start + *drop.range().end() as i64 + 1;
    let w = (step - before) as f32 / (after - before) as f32;
    present
        .get(&before)
        .into_iter()
        .flatten()
        .filter_map(|&i| {
            let a = &scenes.agents[i as usize];
            let later =
                present.get(&after)?.iter().map(|&j| &scenes.agents[j as usize]).find(|b| b.vehicle == a.vehicle)?;
            Some((a.vehicle, i, a.at(before)?.lerp(later.at(after)?, w)))
        })
        .collect()
}
