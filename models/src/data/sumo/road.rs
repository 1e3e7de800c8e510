//! The roads the generator drives on: three layouts of a US-101-like freeway, 5 mainline lanes of
//! 3.66 m at 29 m/s, each recorded on the same 640 m study area (x = 0 to 640 m) after 400 m of
//! warm-up road.
//!
//! In SUMO's coordinates nodes lie on y = 0 and lanes spread to the right of the edge line, so an
//! edge of n lanes has its leftmost lane at y = -0.5 w: mainline lane k of the 5-lane road is at
//! y = -(4.5 - k) w whatever edge it is on, an auxiliary lane to its right is lane -1, and a lane
//! that ends is the rightmost one. The loader ([`super::fcd`]) turns y into the lane.
//!
//! With a bottleneck of `n` lanes, every layout ends in the same bottleneck, 160 m past the study
//! area: at x = 800 m the road narrows to `n` lanes. Below its capacity traffic flows freely; above, the queue reaches
//! back into the study area and drives it in stop-and-go waves, as on US-101 in the NGSIM hours.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::{LANE_WIDTH, LANES};

/// One road layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Road {
    /// An on-ramp joins as an auxiliary lane at x = 160 m that leaves as an off-ramp at
    /// x = 460 m: 300 m of weaving (the original generator's road).
    Weave,
    /// The rightmost lane ends at x = 400 m.
    LaneDrop,
    /// An on-ramp joins at x = 200 m with a 200 m acceleration lane that ends at x = 400 m; no
    /// off-ramp, so every ramp vehicle must merge.
    OnRamp,
}

impl Road {
    /// Every layout, in a fixed order.
    pub const ALL: [Road; 3] = [Road::Weave, Road::LaneDrop, Road::OnRamp];

    /// Lower-case name, as in file names and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Road::Weave => "weave",
            Road::LaneDrop => "lane-drop",
            Road::OnRamp => "on-ramp",
        }
    }

    /// Whether the road has an on-ramp (ramp demand applies).
    pub fn has_on_ramp(self) -> bool {
        matches!(self, Road::Weave | Road::OnRamp)
    }

    /// Whether the road has an off-ramp (the exit share applies).
    pub fn has_off_ramp(self) -> bool {
        matches!(self, Road::Weave)
    }

    /// The routes through the network: (id, edges) of the through route, and of the exit and
    /// merge routes where the road has them.
    pub fn routes(self, bottleneck: Option<u32>) -> Vec<(&'static str, String)> {
        let bottleneck = bottleneck.is_some();
        let tail = if bottleneck && self != Road::LaneDrop {
            " beyond neck"
        } else if bottleneck {
            " neck"
        } else {
            ""
        };
        let routes: Vec<(&'static str, &'static str)> = match self {
            Road::Weave => vec![
                ("through", "upstream approach weave downstream"),
                ("exit", "upstream approach weave off_ramp"),
                ("merge", "on_ramp weave downstream"),
            ],
            Road::LaneDrop => vec![("through", "upstream approach narrow")],
            Road::OnRamp => {
                vec![("through", "upstream approach accel downstream"), ("merge", "on_ramp accel downstream")]
            }
        };
        routes
            .into_iter()
            .map(|(id, edges)| (id, if id == "exit" { edges.to_owned() } else { format!("{edges}{tail}") }))
            .collect()
    }

    /// SUMO plain-XML sources of the network, with or without the downstream bottleneck: nodes,
    /// edges and lane connections.
    pub fn plain_xml(self, bottleneck: Option<u32>) -> [String; 3] {
        let w = LANE_WIDTH;
        let node = |id: &str, x: f64, y: f64| format!("  <node id=\"{id}\" x=\"{x}\" y=\"{y}\"/>\n");
        let edge = |id: &str, from: &str, to: &str, lanes: u32, speed: f64| {
            format!(
                "  <edge id=\"{id}\" from=\"{from}\" to=\"{to}\" numLanes=\"{lanes}\" speed=\"{speed}\" width=\"{w}\"/>\n"
            )
        };
        let connect = |from: &str, to: &str, from_lane: u32, to_lane: u32| {
            format!("  <connection from=\"{from}\" to=\"{to}\" fromLane=\"{from_lane}\" toLane=\"{to_lane}\"/>\n")
        };
        // `from` has `n_from` lanes, `to` has `n_to`, both aligned on their leftmost lane: lane i of
        // `from` continues on the lane at the same height, or on `to`'s rightmost when it ends.
        let aligned = |from: &str, to: &str, n_from: u32, n_to: u32| -> String {
            (0..n_from).map(|i| connect(from, to, i, (i + n_to).saturating_sub(n_from))).collect()
        };
        let mut nodes = node("start", -400.0, 0.0) + &node("study", 0.0, 0.0);
        let mut edges = edge("upstream", "start", "study", LANES, 29.0);
        let mut connections = aligned("upstream", "approach", LANES, LANES);
        match self {
            Road::Weave => {
                nodes += &(node("merge", 160.0, 0.0)
                    + &node("diverge", 460.0, 0.0)
                    + &node("end", 640.0, 0.0)
                    + &node("ramp_in", -150.0, -60.0)
                    + &node("ramp_out", 700.0, -60.0));
                edges += &(edge("approach", "study", "merge", LANES, 29.0)
                    + &edge("weave", "merge", "diverge", LANES + 1, 29.0)
                    + &edge("downstream", "diverge", "end", LANES, 29.0)
                    + &edge("on_ramp", "ramp_in", "merge", 1, 25.0)
                    + &edge("off_ramp", "diverge", "ramp_out", 1, 25.0));
                connections += &(aligned("approach", "weave", LANES, LANES + 1)
                    + &(1..=LANES).map(|i| connect("weave", "downstream", i, i - 1)).collect::<String>()
                    + &connect("on_ramp", "weave", 0, 0)
                    + &connect("weave", "off_ramp", 0, 0));
            }
            Road::LaneDrop => {
                // The narrow section reaches x = 800 m: the bottleneck itself when there is one.
                let end = if bottleneck.is_some() { "bottleneck" } else { "end" };
                nodes += &(node("drop", 400.0, 0.0) + &node(end, 800.0, 0.0));
                edges +=
                    &(edge("approach", "study", "drop", LANES, 29.0) + &edge("narrow", "drop", end, LANES - 1, 29.0));
                connections += &aligned("approach", "narrow", LANES, LANES - 1);
            }
            Road::OnRamp => {
                nodes += &(node("merge", 200.0, 0.0)
                    + &node("lane_end", 400.0, 0.0)
                    + &node("end", 640.0, 0.0)
                    + &node("ramp_in", -100.0, -60.0));
                edges += &(edge("approach", "study", "merge", LANES, 29.0)
                    + &edge("accel", "merge", "lane_end", LANES + 1, 29.0)
                    + &edge("downstream", "lane_end", "end", LANES, 29.0)
                    + &edge("on_ramp", "ramp_in", "merge", 1, 25.0));
                connections += &(aligned("approach", "accel", LANES, LANES + 1)
                    + &aligned("accel", "downstream", LANES + 1, LANES)
                    + &connect("on_ramp", "accel", 0, 0));
            }
        }
        // The common bottleneck: `beyond` (or the lane drop's `narrow`) reaches x = 800 m, where
        // `neck` has `neck_lanes`.
        if let Some(neck_lanes) = bottleneck {
            let (last, lanes) = if self == Road::LaneDrop { ("narrow", LANES - 1) } else { ("beyond", LANES) };
            let neck_lanes = neck_lanes.clamp(1, lanes);
            nodes += &node("exit", 1400.0, 0.0);
            if self != Road::LaneDrop {
                nodes += &node("bottleneck", 800.0, 0.0);
                edges += &edge("beyond", "end", "bottleneck", LANES, 29.0);
                connections += &aligned("downstream", "beyond", LANES, LANES);
            }
            edges += &edge("neck", "bottleneck", "exit", neck_lanes, 29.0);
            connections += &aligned(last, "neck", lanes, neck_lanes);
        }
        [
            format!("<nodes>\n{nodes}</nodes>\n"),
            format!("<edges>\n{edges}</edges>\n"),
            format!("<connections>\n{connections}</connections>\n"),
        ]
    }
}

impl fmt::Display for Road {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Road {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Road::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| format!("unknown road '{s}': use weave, lane-drop or on-ramp"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_route_runs_on_edges_the_network_declares() {
        for (road, bottleneck) in Road::ALL.into_iter().flat_map(|r| [(r, None), (r, Some(3))]) {
            let [nodes, edges, connections] = road.plain_xml(bottleneck);
            for (_, route) in road.routes(bottleneck) {
                let route: Vec<&str> = route.split(' ').collect();
                for e in &route {
                    assert!(edges.contains(&format!("edge id=\"{e}\"")), "{road}: {e}");
                }
                for pair in route.windows(2) {
                    let link = format!("from=\"{}\" to=\"{}\"", pair[0], pair[1]);
                    assert!(connections.contains(&link), "{road}: no connection {link}");
                }
            }
            for edge in edges.lines().filter(|l| l.contains("<edge ")) {
                for end in ["from", "to"] {
                    let node = edge.split(&format!("{end}=\"")).nth(1).and_then(|r| r.split('"').next()).unwrap();
                    assert!(nodes.contains(&format!("node id=\"{node}\"")), "{road}: node {node} is missing");
                }
            }
            assert_eq!(road.name().parse::<Road>(), Ok(road));
        }
        assert!("roundabout".parse::<Road>().is_err());
    }

    /// The weave road keeps the lane connections the original generator had: mainline lane k of
    /// the approach is lane k + 1 of the weaving section.
    #[test]
    fn lanes_stay_aligned_on_their_left_edge() {
        let [_, _, c] = Road::Weave.plain_xml(None);
        assert!(c.contains("from=\"approach\" to=\"weave\" fromLane=\"0\" toLane=\"1\""));
        assert!(c.contains("from=\"approach\" to=\"weave\" fromLane=\"4\" toLane=\"5\""));
        let [_, _, c] = Road::LaneDrop.plain_xml(Some(3));
        assert!(c.contains("from=\"approach\" to=\"narrow\" fromLane=\"0\" toLane=\"0\""), "the ending lane merges");
        assert!(c.contains("from=\"approach\" to=\"narrow\" fromLane=\"1\" toLane=\"0\""));
        assert!(c.contains("from=\"approach\" to=\"narrow\" fromLane=\"4\" toLane=\"3\""));
        for road in Road::ALL {
            let [_, edges, _] = road.plain_xml(Some(3));
            assert!(edges.contains("id=\"neck\" from=\"bottleneck\" to=\"exit\" numLanes=\"3\""), "{road}");
        }
    }
}
