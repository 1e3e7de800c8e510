//! k-fold cross-validation over recordings (maps): every recording's windows fall in exactly one
//! fold, so a model is always tested on maps it never trained on.
//!
//! Recordings are dealt to folds by their window count, largest first, in snake order (0, 1, ..,
//! k-1, k-1, .., 0, ...), which keeps the folds' sizes close without any randomness: the same
//! recordings give the same folds.

use super::windows::Dataset;

/// The fold of every recording of `dataset` (index = recording), `k` folds.
pub fn assign(dataset: &Dataset, k: usize) -> Vec<usize> {
    let k = k.max(1);
    let mut counts = vec![0usize; dataset.scenes.len()];
    for w in &dataset.windows {
        counts[w.recording as usize] += 1;
    }
    let mut order: Vec<usize> = (0..counts.len()).collect();
    order.sort_by(|&a, &b| counts[b].cmp(&counts[a]).then_with(|| dataset.scenes[a].name.cmp(&dataset.scenes[b].name)));
    let mut folds = vec![0usize; counts.len()];
    for (rank, recording) in order.into_iter().enumerate() {
        let (round, place) = (rank / k, rank % k);
        folds[recording] = if round % 2 == 0 { place } else { k - 1 - place };
    }
    folds
}

/// `dataset` with only the windows of recordings in (`inside = true`) or outside fold `fold`.
/// The scenes stay (window indices into them remain valid; features look neighbours up there).
pub fn select(dataset: &Dataset, folds: &[usize], fold: usize, inside: bool) -> Dataset {
    Dataset {
        spec: dataset.spec,
        scenes: dataset.scenes.clone(),
        windows: dataset.windows.iter().filter(|w| (folds[w.recording as usize] == fold) == inside).cloned().collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Recording, Source, State, Track, TrackPoint};

    fn recording(name: &str, vehicles: u32) -> Recording {
        Recording {
            name: name.into(),
            source: Source::CommonRoad,
            sample_rate_hz: 10.0,
            tracks: (0..vehicles)
                .map(|id| Track {
                    id,
                    kind: cogtraj_proto::AgentKind::Human,
                    profile: None,
                    length: 4.5,
                    width: 1.8,
                    points: (0..100)
                        .map(|i| TrackPoint {
                            t: i as f64 * 0.1,
                            state: State { s: 30.0 * id as f32 + i as f32, v_s: 10.0, ..State::default() },
                        })
                        .collect(),
                })
                .collect(),
        }
    }

    #[test]
    fn every_recording_is_in_one_fold_and_the_folds_split_the_windows() {
        let recordings: Vec<Recording> = (0..7).map(|r| recording(&format!("map-{r}"), 1 + r)).collect();
        let dataset = Dataset::build(&recordings, Default::default());
        let folds = assign(&dataset, 3);
        assert_eq!(folds.len(), 7);
        assert!(folds.iter().all(|&f| f < 3));
        assert_eq!(folds, assign(&dataset, 3), "deterministic");
        let mut total = 0;
        for fold in 0..3 {
            let test = select(&dataset, &folds, fold, true);
            let train = select(&dataset, &folds, fold, false);
            assert_eq!(test.windows.len() + train.windows.len(), dataset.windows.len());
            assert!(test.windows.iter().all(|w| folds[w.recording as usize] == fold));
            assert!(train.windows.iter().all(|w| folds[w.recording as usize] != fold));
            assert!(!test.windows.is_empty(), "fold {fold} is empty");
            total += test.windows.len();
        }
        assert_eq!(total, dataset.windows.len());
    }
}
