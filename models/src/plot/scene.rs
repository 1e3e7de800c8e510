//! `cogtraj plot scene`: one recorded moment as a PNG, like the paper's Figure 3.
//!
//! Vehicles are boxes on the lanes (road-aligned: `s` to the right, `d` up, to scale). The
//! target has a thick black outline. Its grid neighbours are filled by their perceived risk to
//! the target (SPR at the current step, white for none to red for 1) and outlined by their
//! aggressiveness (the BTI of closeness, eigenvector, betweenness, power and Katz centrality,
//! each relative to the neighbours' largest, averaged: thin grey to thick purple). Other vehicles are light grey.

use std::path::Path;

use plotters::prelude::*;

use super::{PlotError, register_font};

use crate::data::windows::{Dataset, HISTORY, Window};
use crate::features::behaviour::{BEHAVIOUR_FEATURES, CENTRALITIES};
use crate::features::offline::OfflineFeatures;
use crate::features::safety::PAIR_FEATURES;

/// Draws the scene of `window` to the PNG `path`, 1600 x 520 pixels, 120 m of road.
///
/// # Errors
/// [`PlotError`] when the font is missing, the features fail or the PNG cannot be written.
pub fn scene(dataset: &Dataset, window: &Window, path: &Path) -> Result<(), PlotError> {
    register_font()?;
    let features = OfflineFeatures::new(dataset).window(window, None)?;
    let scenes = &dataset.scenes[window.recording as usize];
    let target = dataset.target(window);
    let me = *target.at(window.step).expect("a window's target is present at its step");
    let last = HISTORY - 1;
    // Risk and aggressiveness per grid slot at the current step.
    let risk = |slot: usize| features.safety[(slot * HISTORY + last) * PAIR_FEATURES + 3];
    let slots: Vec<(usize, u32)> = window.neighbours().collect();
    // BTI of centrality m (1..6: the degree's rate is just the neighbour count) of a slot.
    let bti =
        |slot: usize, m: usize| features.behaviour[(slot * HISTORY + last) * BEHAVIOUR_FEATURES + CENTRALITIES + m];
    let max_bti: Vec<f32> =
        (0..CENTRALITIES).map(|m| slots.iter().map(|&(c, _)| bti(c + 1, m)).fold(1e-9, f32::max)).collect();
    // Aggressiveness: the mean over five centralities of the BTI relative to the neighbours' largest.
    let aggressiveness =
        |slot: usize| (1..CENTRALITIES).map(|m| bti(slot, m) / max_bti[m]).sum::<f32>() / (CENTRALITIES - 1) as f32;

    let (s0, s1) = (me.s - 60.0, me.s + 60.0);
    let present: Vec<_> =
        scenes.agents.iter().enumerate().filter_map(|(i, a)| a.at(window.step).map(|s| (i, a, *s))).collect();
    let (d_lo, d_hi) = present
        .iter()
        .filter(|(_, _, s)| s.s > s0 && s.s < s1)
        .fold((me.d, me.d), |(lo, hi), (_, _, s)| (lo.min(s.d), hi.max(s.d)));
    let (d0, d1) = (d_lo - 4.0, d_hi + 4.0);

    let draw_err =
        |e: &dyn std::fmt::Display| PlotError::Draw { path: path.display().to_string(), problem: e.to_string() };
    let root = BitMapBackend::new(path, (1600, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(&e))?;
    let (chart_area, legend_area) = root.split_vertically(430);
    let title = format!(
        "{} - step {} ({:.1} s) - target vehicle {}",
        scenes.name,
        window.step,
        window.step as f64 * 0.2,
        target.vehicle
    );
    let mut chart = ChartBuilder::on(&chart_area)
        .caption(title, ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(s0..s1, d0..d1)
        .map_err(|e| draw_err(&e))?;
    chart
        .configure_mesh()
        .x_desc("s, along the road (m)")
        .y_desc("d, across (m)")
        .disable_mesh()
        .draw()
        .map_err(|e| draw_err(&e))?;

    // Lane boundaries halfway between the lanes' median lateral positions.
    let mut lanes: std::collections::BTreeMap<i32, Vec<f32>> = std::collections::BTreeMap::new();
    for (_, _, s) in &present {
        lanes.entry(s.lane).or_default().push(s.d);
    }
    let centres: Vec<f32> = lanes
        .values_mut()
        .map(|v| {
            v.sort_by(f32::total_cmp);
            v[v.len() / 2]
        })
        .collect();
    for pair in centres.windows(2) {
        let y = (pair[0] + pair[1]) / 2.0;
        chart
            .draw_series([PathElement::new(vec![(s0, y), (s1, y)], BLACK.mix(0.35).stroke_width(1))])
            .map_err(|e| draw_err(&e))?;
    }

    let slot_of = |i: usize| slots.iter().find(|(_, a)| *a as usize == i).map(|(cell, _)| cell + 1);
    for (i, agent, s) in &present {
        if s.s + agent.length < s0 || s.s - agent.length > s1 {
            continue;
        }
        let corners =
            [(s.s - agent.length / 2.0, s.d - agent.width / 2.0), (s.s + agent.length / 2.0, s.d + agent.width / 2.0)];
        let (fill, outline, width) = if *i == window.agent as usize {
            (RGBColor(120, 180, 255), BLACK, 4)
        } else if let Some(slot) = slot_of(*i) {
            let r = risk(slot).clamp(0.0, 1.0);
            let g = (255.0 * (1.0 - r)) as u8;
            let a = aggressiveness(slot).clamp(0.0, 1.0);
            (
                RGBColor(255, g, g),
                RGBColor((90.0 + 70.0 * a) as u8, (90.0 * (1.0 - a)) as u8, (90.0 + 100.0 * a) as u8),
                1 + (4.0 * a) as u32,
            )
        } else {
            (RGBColor(225, 225, 225), RGBColor(160, 160, 160), 1)
        };
        chart.draw_series([Rectangle::new(corners, fill.filled())]).map_err(|e| draw_err(&e))?;
        chart.draw_series([Rectangle::new(corners, outline.stroke_width(width))]).map_err(|e| draw_err(&e))?;
    }

    // Legend.
    let text = ("sans-serif", 18).into_font();
    let swatch = |x: i32, fill: RGBColor, outline: RGBColor, width: u32, label: &str| -> Result<(), PlotError> {
        legend_area.draw(&Rectangle::new([(x, 30), (x + 40, 50)], fill.filled())).map_err(|e| draw_err(&e))?;
        legend_area
            .draw(&Rectangle::new([(x, 30), (x + 40, 50)], outline.stroke_width(width)))
            .map_err(|e| draw_err(&e))?;
        legend_area.draw(&Text::new(label.to_owned(), (x + 48, 32), text.clone())).map_err(|e| draw_err(&e))
    };
    swatch(60, RGBColor(120, 180, 255), BLACK, 4, "target")?;
    swatch(220, RGBColor(255, 255, 255), RGBColor(90, 90, 90), 1, "neighbour, no risk")?;
    swatch(470, RGBColor(255, 0, 0), RGBColor(90, 90, 90), 1, "neighbour, risk SPR = 1")?;
    swatch(760, RGBColor(255, 200, 200), RGBColor(160, 0, 190), 5, "aggressive neighbour (high BTI)")?;
    swatch(1150, RGBColor(225, 225, 225), RGBColor(160, 160, 160), 1, "outside the grid")?;
    root.present().map_err(|e| draw_err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::windows::DatasetSpec;
    use crate::data::{Recording, Source, State, Track, TrackPoint};
    use crate::plot::FONT;

    #[test]
    fn a_scene_is_drawn_to_a_png() {
        if !Path::new(FONT).exists() {
            eprintln!("skipped: {FONT} is missing (scripts/setup installs it)");
            return;
        }
        let track = |id: u32, s0: f32, lane: i32| Track {
            id,
            kind: cogtraj_proto::AgentKind::Human,
            profile: None,
            length: 4.5,
            width: 1.8,
            points: (0..60)
                .map(|k| TrackPoint {
                    t: k as f64 * 0.1,
                    state: State {
                        s: s0 + 2.0 * k as f32,
                        d: lane as f32 * 3.66,
                        v_s: 20.0 + id as f32,
                        v_d: 0.0,
                        a_s: 0.0,
                        a_d: 0.0,
                        lane,
                    },
                })
                .collect(),
        };
        let rec = Recording {
            name: "r".into(),
            source: Source::Sumo,
            sample_rate_hz: 10.0,
            tracks: vec![track(1, 0.0, 0), track(2, 12.0, 1), track(3, -9.0, 0)],
        };
        let dataset = Dataset::build(&[rec], DatasetSpec::default());
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scene.png");
        scene(&dataset, &dataset.windows[0], &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(bytes.len() > 5_000);
    }
}
