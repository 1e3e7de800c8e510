//! The server's incremental feature path gives the same numbers as the offline path, window by
//! window, on synthetic traffic (always) and on the real CommonRoad files (when present); also
//! when perception misses frames, against the drop-k test sets.

mod support;

use cogtraj_models::data::windows::{Dataset, DatasetSpec, Drop};
use cogtraj_models::data::{State, read_path};
use cogtraj_models::features::online::OnlineFeatures;
use cogtraj_models::features::scores::{slot_scores, target_scores};
use cogtraj_models::net::input::Sample;
use support::synthetic;

const TOLERANCE: f32 = 1e-5;

/// The synthetic recording's first 400 steps that hold any agent: each step and its agents.
fn synthetic_steps() -> Vec<(i64, Vec<(u32, State)>)> {
    let dataset = Dataset::build(&[synthetic()], DatasetSpec::default());
    let agents = &dataset.scenes[0].agents;
    (0..400)
        .map(|step| (step, agents.iter().filter_map(|a| a.at(step).map(|s| (a.vehicle, *s))).collect::<Vec<_>>()))
        .filter(|(_, frame)| !frame.is_empty())
        .collect()
}

#[test]
fn online_equals_offline_on_synthetic_traffic() {
    let dataset = Dataset::build(&[synthetic()], DatasetSpec { window_stride: 1, ..DatasetSpec::default() });
    let c = support::replay(&dataset, None);
    assert_eq!(c.windows, dataset.windows.len(), "every window compared");
    assert!(c.max_abs_diff <= TOLERANCE, "max difference {}", c.max_abs_diff);
}

/// The server builds each target's network input and scores from the window's occupied slots
/// alone (`OnlineFeatures::slot_features`, `Sample::from_slots`, `slot_scores`): the same
/// numbers, to the bit, as from the assembled 40-slot window.
#[test]
fn samples_and_scores_from_slots_equal_those_from_the_window() {
    let mut online = OnlineFeatures::new();
    let (mut compared, mut slots) = (0, Vec::new());
    for (step, frame) in synthetic_steps() {
        online.observe(step, &frame).unwrap();
        for (id, _) in frame.iter().step_by(5) {
            let window = online.window(*id).unwrap();
            let history = online.history(*id);
            online.slot_features(*id, &mut slots).unwrap();
            let future = [None; cogtraj_models::data::windows::FUTURE];
            let sample = Sample::from_slots(&slots, &online, &history, &future, 0);
            assert_eq!(sample, Sample::new(&window, &history, &future, 0));
            assert_eq!(slot_scores(&slots, &online), target_scores(&window));
            compared += 1;
        }
    }
    assert!(compared > 500, "{compared} windows");
}

/// Rehearsing the last step (what a server does just before a frame it expects to complete a
/// step) changes no feature: a cache that rehearses twice between its steps gives every window,
/// and every slot's own features, bit for bit as one that never does.
#[test]
fn rehearsing_a_step_changes_no_feature() {
    let (mut plain, mut rehearsed) = (OnlineFeatures::new(), OnlineFeatures::new());
    rehearsed.rehearse();
    let (mut compared, mut slots) = (0, Vec::new());
    for (step, frame) in synthetic_steps() {
        plain.observe(step, &frame).unwrap();
        rehearsed.observe(step, &frame).unwrap();
        for _ in 0..2 {
            rehearsed.rehearse();
        }
        for (id, _) in frame.iter().step_by(3) {
            assert_eq!(plain.window(*id).unwrap(), rehearsed.window(*id).unwrap(), "step {step}, agent {id}");
            rehearsed.slot_features(*id, &mut slots).unwrap();
            for slot in &slots {
                assert_eq!(plain.own_features(slot), rehearsed.own_features(slot), "step {step}, agent {id}");
            }
            compared += 1;
        }
    }
    assert!(compared > 500, "{compared} windows");
}

#[test]
fn filled_gaps_equal_the_drop_test_sets_on_synthetic_traffic() {
    let dataset = Dataset::build(&[synthetic()], DatasetSpec { window_stride: 1, ..DatasetSpec::default() });
    for steps in [3, 5, 8] {
        let c = support::replay(&dataset, Some((Drop::new(steps).unwrap(), 30)));
        assert!(c.windows > 50, "drop-{steps}: {} windows", c.windows);
        assert!(c.max_abs_diff <= TOLERANCE, "drop-{steps}: max difference {}", c.max_abs_diff);
    }
}

/// Perception loses single detections: one vehicle missing from one frame while the others
/// are seen. Resampling splits such a track into two segments; the offline windows must still
/// see the vehicle's steps before the gap (looked up by vehicle, as the online cache keys it),
/// with the gap step unknown in both paths.
#[test]
fn tracks_with_gaps_give_the_same_features_online_and_offline() {
    let mut recording = synthetic();
    let mut gaps = 0;
    for (n, track) in recording.tracks.iter_mut().enumerate() {
        // One lost detection at a grid time, at a different time for each third vehicle.
        if n % 3 == 0 {
            let k = 100 + 2 * (n % 40);
            track.points.remove(k);
            gaps += 1;
        }
    }
    let dataset = Dataset::build(&[recording], DatasetSpec { window_stride: 1, ..DatasetSpec::default() });
    let segments = dataset.scenes[0].agents.len();
    assert_eq!(segments, 36 + gaps, "each gap splits a track");
    let c = support::replay(&dataset, None);
    assert_eq!(c.windows, dataset.windows.len());
    assert!(c.max_abs_diff <= TOLERANCE, "max difference {}", c.max_abs_diff);
}

#[test]
fn online_equals_offline_on_the_commonroad_files() {
    let Some(dir) = support::shared_commonroad() else { return };
    let mut recordings = read_path(&dir).unwrap();
    let dataset = Dataset::build(&recordings, DatasetSpec::default());
    let c = support::replay(&dataset, None);
    assert_eq!(c.windows, dataset.windows.len());
    assert!(c.max_abs_diff <= TOLERANCE, "max difference {}", c.max_abs_diff);
    // One `<state>` of one vehicle deleted in every file: a gapped track.
    for r in &mut recordings {
        let track = r.tracks.iter_mut().max_by_key(|t| t.points.len()).unwrap();
        let middle = track.points.len() / 2;
        track.points.remove(middle);
    }
    let gapped = Dataset::build(&recordings, DatasetSpec::default());
    let c = support::replay(&gapped, None);
    assert_eq!(c.windows, gapped.windows.len());
    assert!(c.max_abs_diff <= TOLERANCE, "gapped tracks: max difference {}", c.max_abs_diff);
    let c = support::replay(&dataset, Some((Drop::new(5).unwrap(), 10)));
    assert!(c.windows > 100 && c.max_abs_diff <= TOLERANCE, "drop-5: {c:?}");
}

/// Raw 10 Hz frames (not the 5 Hz grid) through `StreamFeatures`, the way the server sees
/// perception, against the offline windows of the same recording. One frame in ten, between two
/// grid times, is lost: the grid is still filled from the frames at its times, so nothing
/// changes. (Losing a frame at a grid time leaves that step to the gap filling, which the
/// drop-k equality tests cover.)
#[test]
fn raw_frames_through_the_stream_cache_equal_offline_windows() {
    use cogtraj_models::features::offline::OfflineFeatures;
    use cogtraj_models::features::stream::StreamFeatures;
    let recording = synthetic();
    let dataset =
        Dataset::build(std::slice::from_ref(&recording), DatasetSpec { window_stride: 1, ..DatasetSpec::default() });
    let offline = OfflineFeatures::new(&dataset);
    let mut stream = StreamFeatures::new(100_000_000);
    let frames = recording.tracks[0].points.len();
    let (mut compared, mut max_diff) = (0, 0.0f32);
    for k in 0..frames {
        if k % 10 == 3 {
            continue;
        }
        let t = (recording.tracks[0].points[k].t * 1e9).round() as u64;
        let agents: Vec<(u32, State)> = recording.tracks.iter().map(|tr| (tr.id, tr.points[k].state)).collect();
        if stream.observe(t, &agents).unwrap() == 0 {
            continue;
        }
        let step = stream.features().last_step().unwrap();
        for w in dataset.windows.iter().filter(|w| w.step == step) {
            let on = stream.features().window(dataset.target(w).vehicle).unwrap();
            max_diff = max_diff.max(on.max_abs_diff(&offline.window(w, None).unwrap()));
            compared += 1;
        }
    }
    assert_eq!(compared, dataset.windows.len());
    assert!(max_diff <= TOLERANCE, "max difference {max_diff}");
}

#[test]
fn frames_going_back_in_time_are_refused_by_the_stream_cache() {
    use cogtraj_models::features::stream::StreamFeatures;
    let mut stream = StreamFeatures::new(100_000_000);
    stream.observe(1_000_000_000, &[(1, State::default())]).unwrap();
    assert!(stream.observe(900_000_000, &[(1, State::default())]).is_err());
    assert!(stream.observe(1_100_000_000, &[(1, State { s: f32::NAN, ..State::default() })]).is_err());
    assert_eq!(stream.features().last_step(), Some(5), "nothing changed");
}

#[test]
fn a_window_of_a_busy_scene_has_neighbours_and_risk() {
    let dataset = Dataset::build(&[synthetic()], DatasetSpec::default());
    let offline = cogtraj_models::features::offline::OfflineFeatures::new(&dataset);
    let w = dataset.windows.iter().max_by_key(|w| w.neighbours().count()).unwrap();
    let f = offline.window(w, None).unwrap();
    assert!(f.vehicles.iter().skip(1).filter(|v| v.is_some()).count() >= 3);
    assert!(f.behaviour.iter().any(|&x| x > 0.0) && f.safety.iter().all(|x| x.is_finite()));
    let (safety, behaviour) = cogtraj_models::features::scores::target_scores(&f);
    assert!(safety.rti >= 0.0 && safety.rti <= 1.0 && safety.inverse_ttc >= 0.0);
    assert!(behaviour.bmi > 0.0, "a target with neighbours has a behaviour magnitude");
}

/// The windows' grids look only at the agents near their target (`OnlineFeatures::slot_features`
/// searches the scene by lane and position) and find the agents a scan of the whole scene finds
/// (`OnlineFeatures::slots`): on a jam of agents two to a cell, some at exactly the same
/// position (a tie that the smaller key wins either way), at the edges of the grid's reach and
/// in lanes two away.
#[test]
fn the_grid_of_the_agents_near_a_target_is_the_grid_of_the_whole_scene() {
    let mut online = OnlineFeatures::new();
    let (mut slots, mut compared) = (Vec::new(), 0);
    for step in 0..3i64 {
        let frame: Vec<(u32, State)> = (0..120u32)
            .map(|id| {
                // Ids 0..40 and 40..80 share positions (exact ties); 80.. are spread.
                let place = if id < 80 { id % 40 } else { id };
                let s = place as f32 * 2.3 + step as f32 + if id % 7 == 0 { 29.718 } else { 0.0 };
                let state = State { s, d: 0.0, v_s: 10.0, v_d: 0.0, a_s: 0.0, a_d: 0.0, lane: (place % 5) as i32 };
                (id * 3 + 1, state)
            })
            .collect();
        online.observe(step, &frame).unwrap();
        for (id, _) in &frame {
            online.slot_features(*id, &mut slots).unwrap();
            let near: Vec<u32> = slots.iter().map(|slot| slot.vehicle).collect();
            let scanned: Vec<u32> = online.slots(*id).unwrap().iter().flatten().map(|a| a.vehicle).collect();
            assert_eq!(near, scanned, "target {id} at step {step}");
            compared += 1;
        }
    }
    assert_eq!(compared, 360);
}
