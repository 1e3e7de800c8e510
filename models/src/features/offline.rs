//! Window features from a dataset: every step's scene rebuilt from the recording.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};

use super::behaviour::{Centralities, step_centralities};
use super::{AgentSteps, FeatureError, SLOTS, STEPS_KEPT, WindowFeatures, assemble};
use crate::data::windows::{Dataset, Drop, HISTORY, Scenes, State, Window};

/// One step's scene: (vehicle, agent index, state, centralities), sorted by vehicle.
type StepScene = Arc<Vec<(u32, u32, State, Centralities)>>;

/// A dataset with an index of which agents are present at each step of each recording, and a
/// memo of the steps' scenes (a step's graph is the same for every window that contains it, so
/// each is built once; steps of a drop-k window are rebuilt from their interpolated states).
pub struct OfflineFeatures<'a> {
    dataset: &'a Dataset,
    present: Vec<HashMap<i64, Vec<u32>>>,
    memo: Mutex<HashMap<(usize, i64), StepScene>>,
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

    /// The scene of a step without drop, from the memo or built now.
    fn scene(&self, r: usize, step: i64) -> Result<StepScene, FeatureError> {
        if let Some(scene) = self.memo.lock().unwrap_or_else(PoisonError::into_inner).get(&(r, step)) {
            return Ok(Arc::clone(scene));
        }
        let scenes = &self.dataset.scenes[r];
        let mut here: Vec<(u32, u32, State)> = self.present[r]
            .get(&step)
            .into_iter()
            .flatten()
            .filter_map(|&i| scenes.agents[i as usize].at(step).map(|s| (scenes.agents[i as usize].vehicle, i, *s)))
            .collect();
        here.sort_by_key(|(vehicle, _, _)| *vehicle);
        let scene = Arc::new(with_centralities(here)?);
        self.memo.lock().unwrap_or_else(PoisonError::into_inner).insert((r, step), Arc::clone(&scene));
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
            by_step.push(match drop.filter(|d| in_drop(step, window.step, *d)) {
                Some(drop) => {
                    let mut here = interpolated_scene(&self.present[r], scenes, step, window.step, drop);
                    here.sort_by_key(|(vehicle, _, _)| *vehicle);
                    Arc::new(with_centralities(here)?)
                }
                None => self.scene(r, step)?,
            });
        }
        let steps_of = |i: u32| -> AgentSteps {
            AgentSteps {
                vehicle: scenes.agents[i as usize].vehicle,
                states: std::array::from_fn(|k| by_step[k].iter().find(|e| e.1 == i).map(|e| e.2)),
                centralities: std::array::from_fn(|k| by_step[k].iter().find(|e| e.1 == i).map(|e| e.3)),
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

/// The scene at a dropped step: every agent present at both kept steps around the drop,
/// interpolated.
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
            Some((a.vehicle, i, a.at(before)?.lerp(a.at(after)?, w)))
        })
        .collect()
}
