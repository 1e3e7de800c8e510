//! The loaders on the real NGSIM US-101 CommonRoad files in `../shared/data`, when they are
//! there (a user's fresh clone has no `../shared`: the tests then say so and pass).

mod support;

use std::collections::{BTreeMap, BTreeSet};

use cogtraj_models::data::stats::Stats;
use cogtraj_models::data::windows::{Dataset, DatasetSpec};
use cogtraj_models::data::{commonroad, read_path};

#[test]
fn every_commonroad_file_projects_onto_a_straight_multi_lane_road() {
    let Some(dir) = support::shared_commonroad() else { return };
    let recordings = read_path(&dir).expect("all files load");
    assert_eq!(recordings.len(), 19);
    for rec in &recordings {
        // Map 1 holds 2 vehicles; the others 20 to 57.
        assert!((2..=60).contains(&rec.tracks.len()), "{}: {} vehicles", rec.name, rec.tracks.len());
        let lanes: BTreeSet<i32> = rec.tracks.iter().flat_map(|t| t.points.iter().map(|p| p.state.lane)).collect();
        assert!(rec.tracks.len() < 20 || (4..=8).contains(&lanes.len()), "{}: lanes {lanes:?}", rec.name);
        for t in &rec.tracks {
            for p in t.points.iter().map(|p| &p.state) {
                // Everyone drives forward along the road, within it, at highway-plausible speeds.
                assert!(p.v_s > -1.0 && p.v_s < 40.0, "{} vehicle {}: v_s {}", rec.name, t.id, p.v_s);
                assert!(p.v_d.abs() < 5.0, "{} vehicle {}: v_d {}", rec.name, t.id, p.v_d);
                assert!(p.d.abs() < 40.0, "{} vehicle {}: d {}", rec.name, t.id, p.d);
            }
        }
    }
}

#[test]
fn commonroad_windows_keep_each_vehicle_in_one_split() {
    let Some(dir) = support::shared_commonroad() else { return };
    let dataset = Dataset::build(&read_path(&dir).unwrap(), DatasetSpec::default());
    let mut splits: BTreeMap<(u32, u32), BTreeSet<_>> = BTreeMap::new();
    for w in &dataset.windows {
        splits.entry((w.recording, dataset.target(w).vehicle)).or_default().insert(w.split);
    }
    assert!(splits.values().all(|s| s.len() == 1));
    let stats = Stats::of(&dataset);
    assert_eq!(stats.vehicles_in_two_splits, 0);
    assert!(stats.windows.iter().all(|&n| n > 0), "{stats}");
}

#[test]
fn one_commonroad_file_reads_the_same_twice() {
    let Some(dir) = support::shared_commonroad() else { return };
    let path = dir.join("USA_US101-1_1_T-1.xml");
    assert_eq!(commonroad::load(&path).unwrap(), commonroad::load(&path).unwrap());
}
