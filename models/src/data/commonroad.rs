//! CommonRoad 2020a scenario XML: lanelets and dynamic obstacles, projected onto the road.
//!
//! The NGSIM US-101 scenarios are a straight road section drawn at an angle. The road direction
//! is the length-weighted mean direction of all lanelet centre-line segments; `s` is the
//! position along it and `d` across it (positive to the left). Lanelets are grouped into lanes by
//! the lateral position of their centre lines (within half a lane width), numbered from the
//! rightmost (0) to the left. A vehicle's lane at a step is the lane of the lanelet that contains
//! it, or the nearest lane centre when it is between lanelets. Velocity and acceleration are
//! given along the vehicle's orientation and are split into road components. Vehicles from
//! NGSIM are human-driven.

use std::path::Path;

use cogtraj_proto::AgentKind;

use super::assemble::{TrackAssembler, TrackMeta};
use super::{DataError, Recording, Source, State, TrackPoint};

/// A lanelet as read: left and right bound polylines, metres.
#[derive(Debug, Clone)]
struct Lanelet {
    left: Vec<[f64; 2]>,
    right: Vec<[f64; 2]>,
}

/// The road frame: origin, unit direction and lane centres (lateral, metres).
#[derive(Debug, Clone)]
struct RoadFrame {
    origin: [f64; 2],
    along: [f64; 2],
    /// Lateral position of each lane centre, ascending (index = lane number).
    lane_centres: Vec<f64>,
    /// Polygons of the lanelets in road coordinates (s, d), with their lane number.
    lanelets: Vec<(Vec<[f64; 2]>, i32)>,
}

impl RoadFrame {
    fn project(&self, p: [f64; 2]) -> [f64; 2] {
        let (dx, dy) = (p[0] - self.origin[0], p[1] - self.origin[1]);
        let [ux, uy] = self.along;
        [dx * ux + dy * uy, -dx * uy + dy * ux]
    }

    fn lane_of(&self, sd: [f64; 2]) -> i32 {
        if let Some((_, lane)) = self.lanelets.iter().find(|(poly, _)| contains(poly, sd)) {
            return *lane;
        }
        let nearest =
            self.lane_centres.iter().enumerate().min_by(|a, b| (a.1 - sd[1]).abs().total_cmp(&(b.1 - sd[1]).abs()));
        nearest.map_or(0, |(i, _)| i as i32)
    }

    fn from_lanelets(lanelets: &[Lanelet]) -> Option<Self> {
        let mut sum = [0.0, 0.0];
        let mut origin = None;
        for l in lanelets {
            let centre: Vec<[f64; 2]> =
                l.left.iter().zip(&l.right).map(|(a, b)| [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0]).collect();
            origin.get_or_insert(*centre.first()?);
            for w in centre.windows(2) {
                sum[0] += w[1][0] - w[0][0];
                sum[1] += w[1][1] - w[0][1];
            }
        }
        let norm = (sum[0] * sum[0] + sum[1] * sum[1]).sqrt();
        if norm == 0.0 {
            return None;
        }
        let mut frame = RoadFrame {
            origin: origin?,
            along: [sum[0] / norm, sum[1] / norm],
            lane_centres: Vec::new(),
            lanelets: Vec::new(),
        };
        // Each lanelet's mean lateral centre and width.
        let mut stats: Vec<(f64, f64)> = lanelets
            .iter()
            .map(|l| {
                let n = l.left.len().min(l.right.len()).max(1) as f64;
                let (mut c, mut w) = (0.0, 0.0);
                for (a, b) in l.left.iter().zip(&l.right) {
                    let (la, lb) = (frame.project(*a)[1], frame.project(*b)[1]);
                    c += (la + lb) / 2.0;
                    w += (la - lb).abs();
                }
                (c / n, w / n)
            })
            .collect();
        let mut sorted = stats.clone();
        sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (c, w) in sorted {
            match frame.lane_centres.last() {
                Some(last) if (c - last).abs() < w / 2.0 => {}
                _ => frame.lane_centres.push(c),
            }
        }
        for (l, (c, _)) in lanelets.iter().zip(stats.drain(..)) {
            let lane = frame
                .lane_centres
                .iter()
                .enumerate()
                .min_by(|a, b| (a.1 - c).abs().total_cmp(&(b.1 - c).abs()))
                .map_or(0, |(i, _)| i as i32);
            let mut poly: Vec<[f64; 2]> = l.left.iter().map(|p| frame.project(*p)).collect();
            poly.extend(l.right.iter().rev().map(|p| frame.project(*p)));
            frame.lanelets.push((poly, lane));
        }
        Some(frame)
    }
}

/// Even-odd rule point-in-polygon test.
fn contains(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    let mut j = poly.len().wrapping_sub(1);
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Byte offsets of the line starts of a document, to name lines in errors in O(log n).
struct Lines(Vec<usize>);

impl Lines {
    fn new(text: &str) -> Self {
        Self(std::iter::once(0).chain(text.match_indices('\n').map(|(i, _)| i + 1)).collect())
    }

    fn of(&self, node: roxmltree::Node<'_, '_>) -> u64 {
        self.0.partition_point(|&start| start <= node.range().start) as u64
    }
}

fn child<'a, 'i>(node: roxmltree::Node<'a, 'i>, name: &str) -> Option<roxmltree::Node<'a, 'i>> {
    node.children().find(|c| c.has_tag_name(name))
}

fn number(path: &Path, text: &Lines, node: roxmltree::Node<'_, '_>, tags: &[&str]) -> Result<f64, DataError> {
    let mut cur = node;
    for tag in tags {
        cur = child(cur, tag).ok_or_else(|| {
            DataError::malformed(
                path,
                text.of(node),
                format!("<{}> has no <{}>", node.tag_name().name(), tags.join("><")),
            )
        })?;
    }
    let raw = cur.text().unwrap_or("").trim();
    raw.parse().map_err(|_| {
        DataError::malformed(path, text.of(cur), format!("<{}>: `{raw}` is not a number", tags.join("><")))
    })
}

fn points(path: &Path, text: &Lines, bound: roxmltree::Node<'_, '_>) -> Result<Vec<[f64; 2]>, DataError> {
    bound
        .children()
        .filter(|c| c.has_tag_name("point"))
        .map(|p| Ok([number(path, text, p, &["x"])?, number(path, text, p, &["y"])?]))
        .collect()
}

/// Reads one CommonRoad scenario into one recording named after its file.
///
/// # Errors
/// [`DataError`] naming the file, line and problem: not XML, no lanelets, a state without
/// position or time, a non-number, a repeated time step.
pub fn load(path: &Path) -> Result<Recording, DataError> {
    let text = std::fs::read_to_string(path).map_err(DataError::io(path))?;
    let lines = Lines::new(&text);
    let doc =
        roxmltree::Document::parse(&text).map_err(|e| DataError::malformed(path, e.pos().row as u64, e.to_string()))?;
    let root = doc.root_element();
    if !root.has_tag_name("commonRoad") {
        return Err(DataError::malformed(
            path,
            1,
            format!("root element is <{}>, not <commonRoad>", root.tag_name().name()),
        ));
    }
    let dt: f64 = root
        .attribute("timeStepSize")
        .ok_or_else(|| DataError::malformed(path, 1, "<commonRoad> has no timeStepSize"))?
        .parse()
        .map_err(|_| DataError::malformed(path, 1, "timeStepSize is not a number"))?;
    let mut lanelets = Vec::new();
    for l in root.children().filter(|c| c.has_tag_name("lanelet")) {
        let bound = |name| {
            child(l, name).ok_or_else(|| DataError::malformed(path, lines.of(l), format!("lanelet without <{name}>")))
        };
        lanelets.push(Lanelet {
            left: points(path, &lines, bound("leftBound")?)?,
            right: points(path, &lines, bound("rightBound")?)?,
        });
    }
    let frame = RoadFrame::from_lanelets(&lanelets)
        .ok_or_else(|| DataError::malformed(path, 0, "no usable lanelets to define the road"))?;
    let heading = frame.along[1].atan2(frame.along[0]);

    let mut tracks = TrackAssembler::new(path);
    for obstacle in root.children().filter(|c| c.has_tag_name("dynamicObstacle")) {
        let line = lines.of(obstacle);
        let id: u32 = obstacle
            .attribute("id")
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| DataError::malformed(path, line, "dynamicObstacle without a numeric id"))?;
        let rect = child(obstacle, "shape").and_then(|s| child(s, "rectangle"));
        let rect =
            rect.ok_or_else(|| DataError::malformed(path, line, format!("obstacle {id} has no rectangle shape")))?;
        let meta = TrackMeta {
            kind: AgentKind::Human,
            profile: None,
            length: number(path, &lines, rect, &["length"])? as f32,
            width: number(path, &lines, rect, &["width"])? as f32,
        };
        let initial = child(obstacle, "initialState")
            .ok_or_else(|| DataError::malformed(path, line, format!("obstacle {id} has no initialState")))?;
        let trajectory =
            child(obstacle, "trajectory").into_iter().flat_map(|t| t.children().filter(|c| c.has_tag_name("state")));
        for state in std::iter::once(initial).chain(trajectory) {
            let xy = [
                number(path, &lines, state, &["position", "point", "x"])?,
                number(path, &lines, state, &["position", "point", "y"])?,
            ];
            let step = number(path, &lines, state, &["time", "exact"])?;
            let theta = number(path, &lines, state, &["orientation", "exact"])? - heading;
            let speed = number(path, &lines, state, &["velocity", "exact"])?;
            let accel = number(path, &lines, state, &["acceleration", "exact"]).unwrap_or(0.0);
            let sd = frame.project(xy);
            let point = TrackPoint {
                t: step * dt,
                state: State {
                    s: sd[0] as f32,
                    d: sd[1] as f32,
                    v_s: (speed * theta.cos()) as f32,
                    v_d: (speed * theta.sin()) as f32,
                    a_s: (accel * theta.cos()) as f32,
                    a_d: (accel * theta.sin()) as f32,
                    lane: frame.lane_of(sd),
                },
            };
            tracks.push(lines.of(state), id, meta, point)?;
        }
    }
    Ok(Recording {
        name: super::ngsim::file_stem(path),
        source: Source::CommonRoad,
        sample_rate_hz: 1.0 / dt,
        tracks: tracks.finish()?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two parallel lanelets 3.6 m wide along the direction (cos 30, sin 30); the obstacle starts
    /// 10 m along the right lane's centre line, heading along the road at 20 m/s.
    fn scenario(extra: &str) -> String {
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        let at = |along: f64, across: f64| (along * c - across * s, along * s + across * c);
        let bound = |across: f64| {
            let (a, b) = (at(0.0, across), at(100.0, across));
            format!("<point><x>{}</x><y>{}</y></point><point><x>{}</x><y>{}</y></point>", a.0, a.1, b.0, b.1)
        };
        let lanelet = |id: u32, right: f64| {
            format!(
                "<lanelet id=\"{id}\"><leftBound>{}</leftBound><rightBound>{}</rightBound></lanelet>",
                bound(right + 3.6),
                bound(right)
            )
        };
        let (x, y) = at(10.0, 1.8);
        let state = |t: u32, x: f64, y: f64| {
            format!(
                "<position><point><x>{x}</x><y>{y}</y></point></position><orientation><exact>{}</exact></orientation><time><exact>{t}</exact></time><velocity><exact>20</exact></velocity><acceleration><exact>1</exact></acceleration>",
                30f64.to_radians()
            )
        };
        let (x2, y2) = at(12.0, 5.4);
        format!(
            "<?xml version=\"1.0\"?><commonRoad timeStepSize=\"0.1\">{}{}<dynamicObstacle id=\"5\"><type>car</type><shape><rectangle><length>4.5</length><width>1.8</width></rectangle></shape><initialState>{}</initialState><trajectory><state>{}</state>{extra}</trajectory></dynamicObstacle></commonRoad>",
            lanelet(1, 0.0),
            lanelet(2, 3.6),
            state(0, x, y),
            state(1, x2, y2)
        )
    }

    #[test]
    fn an_angled_road_is_projected_to_road_coordinates_with_lanes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("USA_test-1_1_T-1.xml");
        std::fs::write(&path, scenario("")).unwrap();
        let rec = load(&path).unwrap();
        assert_eq!(rec.name, "USA_test-1_1_T-1");
        let t = &rec.tracks[0];
        assert_eq!(t.id, 5);
        let (p0, p1) = (t.points[0].state, t.points[1].state);
        // The origin is the first lanelet's first centre point: (0, 1.8) in road coordinates.
        assert!((p0.s - 10.0).abs() < 1e-4 && p0.d.abs() < 1e-4, "{p0:?}");
        assert!((p1.s - 12.0).abs() < 1e-4 && (p1.d - 3.6).abs() < 1e-4, "{p1:?}");
        assert_eq!((p0.lane, p1.lane), (0, 1));
        assert!((p0.v_s - 20.0).abs() < 1e-4 && p0.v_d.abs() < 1e-4);
        assert!((t.points[1].t - 0.1).abs() < 1e-12);
    }

    #[test]
    fn a_repeated_time_step_is_refused_with_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.xml");
        let repeat = "<state><position><point><x>1</x><y>1</y></point></position><orientation><exact>0</exact></orientation><time><exact>1</exact></time><velocity><exact>1</exact></velocity></state>";
        std::fs::write(&path, scenario(repeat)).unwrap();
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("bad.xml:1") && err.contains("duplicated frame"), "{err}");
    }

    #[test]
    fn not_xml_and_missing_values_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("broken.xml");
        std::fs::write(&path, "<commonRoad timeStepSize=\"0.1\"><lanelet>").unwrap();
        assert!(load(&path).unwrap_err().to_string().contains("broken.xml"));
        std::fs::write(
            &path,
            scenario("").replace("<velocity><exact>20</exact></velocity>", "<velocity><exact>fast</exact></velocity>"),
        )
        .unwrap();
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("`fast` is not a number"), "{err}");
        std::fs::write(&path, "<other/>").unwrap();
        assert!(load(&path).unwrap_err().to_string().contains("not <commonRoad>"));
    }
}
