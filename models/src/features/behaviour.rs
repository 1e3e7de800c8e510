//! Driver Behavior Profiling (paper section 4.1, "Driver Behavior Profiling", equations 14 to 22)
//! on the dynamic geometric graph of a step.
//!
//! The graph of a step holds every agent of the scene at that step (the recording's agents
//! offline, the frame's agents online: the same set for the same scene), nodes in ascending id
//! order. Agents closer than [`RADIUS_M`] are linked. Shortest paths use the distance as the
//! edge length; the spectral measures use the tie strength `w = 1 - d / r`, so a closer agent is
//! a stronger tie, the strength is bounded (unlike `1 / d`) and falls continuously to 0 at the
//! radius, so an agent crossing it does not make the centralities jump. (The paper weights edges
//! by the distance itself, which makes far agents the strongest ties.)
//!
//! Six centralities per agent and step, [`CENTRALITIES`] in this order:
//! degree `|N_i|` (accumulated over the window by the assembly: `J_t = |N_t| + J_{t-1}`),
//! closeness, eigenvector, betweenness, power and Katz (alpha 0.5 on the normalised adjacency,
//! walks of up to 8 links), all from [`super::centrality::Analysis`] at [`REACH`]: each agent's
//! measures see its own surroundings (shortest paths up to two radii, walks of three links),
//! the paper's graph of a vehicle and those around it, rather than the whole scene. The
//! graph itself stays one per step, so the measures are computed once per agent and shared by
//! every window that holds it.
//!
//! From the window's sequence `C_t` of the six: BMI = `|C_t|`, BTI = `|C_t - C_{t-1}| / 0.2 s`,
//! BCI = `|C_t - 2 C_{t-1} + C_{t-2}| / (0.2 s)^2` (first and second differences; a step whose
//! predecessor is unknown differences against 0 change), 18 numbers per agent and step.

use super::FeatureError;
use super::centrality::{Analysis, Edge, Link, Measures, Reach, Scratch};
use super::safety::check_finite;
use crate::data::windows::{STEP_S, State};

/// Interaction radius of the dynamic geometric graph, metres.
pub const RADIUS_M: f32 = 30.0;
/// How far the centralities look from each agent: shortest paths up to two interaction radii
/// (a pair closer than one radius is linked directly, so paths through an agent join pairs
/// between one and two radii apart), walks of 3 links for the eigenvector measure, and Katz at
/// attenuation 0.5 on the normalised adjacency over walks of up to 8 links.
pub const REACH: Reach = Reach { path_cutoff_m: 2.0 * RADIUS_M as f64, walk_steps: 3, katz_alpha: 0.5, katz_steps: 8 };
/// Centralities per agent and step.
pub const CENTRALITIES: usize = 6;
/// Behaviour numbers per agent and step: BMI, BTI and BCI of each centrality.
pub const BEHAVIOUR_FEATURES: usize = 3 * CENTRALITIES;

/// The strength of the tie between two agents `distance_m` metres apart: `1 - d / r` inside the
/// radius [`RADIUS_M`], 0 outside. The network's QSA graph uses the same ties.
pub fn tie_strength(distance_m: f32) -> f32 {
    (1.0 - distance_m / RADIUS_M).max(0.0)
}

/// The six raw centralities of one agent at one step: degree count, closeness (1/m),
/// eigenvector, betweenness, power, Katz.
pub type Centralities = [f32; CENTRALITIES];

/// Builds the graph of one step and returns every agent's centralities, in the order of
/// `agents`, which must be sorted by id ([`StepGraph::centralities_into`] with new buffers).
///
/// # Errors
/// [`FeatureError::NonFinite`] for a NaN or infinite state.
pub fn step_centralities(agents: &[(u32, State)]) -> Result<Vec<Centralities>, FeatureError> {
    let mut out = Vec::new();
    StepGraph::default().centralities_into(agents, &mut out)?;
    Ok(out)
}

/// The graph of a step and the buffers of its centralities, kept from step to step: a feature
/// cache that keeps one computes its steps without allocating once it has seen its largest scene.
#[derive(Debug, Clone, Default)]
pub struct StepGraph {
    edges: Vec<Edge>,
    degree: Vec<u32>,
    analysis: Analysis,
    scratch: Scratch,
    /// Closeness, betweenness, eigenvector, power and Katz of each node.
    measures: [Vec<f64>; 5],
}

impl StepGraph {
    /// Builds the graph of the step whose agents are `agents` (sorted by id) and writes every
    /// agent's centralities, in that order, into `out` (cleared first).
    ///
    /// # Errors
    /// [`FeatureError::NonFinite`] for a NaN or infinite state; `out` is empty then.
    pub fn centralities_into(
        &mut self,
        agents: &[(u32, State)],
        out: &mut Vec<Centralities>,
    ) -> Result<(), FeatureError> {
        out.clear();
        scene_edges_into(agents, &mut self.edges, &mut self.degree)?;
        let n = agents.len();
        self.analysis.lay_out_edges(n, &self.edges);
        let [closeness, betweenness, eigen, power, katz] = &mut self.measures;
        for m in [&mut *closeness, &mut *betweenness, &mut *eigen, &mut *power, &mut *katz] {
            m.resize(n, 0.0);
        }
        // alpha 0.5 on the normalised adjacency (lambda_max <= 1) always converges.
        let measures = Measures { closeness, betweenness, eigenvector: eigen, power, katz };
        self.analysis.measures_into(&REACH, &mut self.scratch, measures);
        out.extend((0..n).map(|k| {
            [
                self.degree[k] as f32,
                closeness[k] as f32,
                eigen[k] as f32,
                betweenness[k] as f32,
                power[k] as f32,
                katz[k] as f32,
            ]
        }));
        Ok(())
    }
}

/// The edges of the dynamic geometric graph of one step, into `edges` (replacing what it
/// held, keeping its capacity): nodes are the agents in the order of `agents` (sorted by id),
/// an edge `(a, b)`, `a < b`, between agents closer than [`RADIUS_M`], sorted by `(a, b)`;
/// each agent's neighbour count into `degree`.
///
/// # Errors
/// [`FeatureError::NonFinite`] for a NaN or infinite state.
pub fn scene_edges_into(
    agents: &[(u32, State)],
    edges: &mut Vec<Edge>,
    degree: &mut Vec<u32>,
) -> Result<(), FeatureError> {
    debug_assert!(agents.windows(2).all(|w| w[0].0 < w[1].0), "agents sorted by id");
    for (id, s) in agents {
        check_finite(*id, s)?;
    }
    edges.clear();
    degree.clear();
    degree.resize(agents.len(), 0);
    for (a, (_, si)) in agents.iter().enumerate() {
        for (b, (_, sj)) in agents.iter().enumerate().skip(a + 1) {
            let (ds, dd) = (si.s - sj.s, si.d - sj.d);
            if ds.abs() >= RADIUS_M {
                continue;
            }
            let d = (ds * ds + dd * dd).sqrt();
            if d < RADIUS_M {
                edges.push((a, b, Link { length: f64::from(d), weight: f64::from(tie_strength(d)) }));
                degree[a] += 1;
                degree[b] += 1;
            }
        }
    }
    Ok(())
}

/// BMI, BTI and BCI over a window, `[step][18]`, from the centralities of the window's steps
/// preceded by the two steps before it (`c[0]`, `c[1]`; `c[2..]` are the window). The degree
/// (index 0) is accumulated from the window's first step on.
pub fn behaviour_window(c: &[Option<Centralities>]) -> Vec<[f32; BEHAVIOUR_FEATURES]> {
    let mut out = vec![[0.0; BEHAVIOUR_FEATURES]; c.len().saturating_sub(2)];
    behaviour_window_into(c, &mut out);
    out
}

/// [`behaviour_window`] into `out`, one entry per step of `c` after its first two.
pub fn behaviour_window_into(c: &[Option<Centralities>], out: &mut [[f32; BEHAVIOUR_FEATURES]]) {
    let mut cumulative = 0.0f32;
    // The last two steps as the model sees them (the degree accumulated within the window, 0
    // before it), and whether they are known.
    let unknown = [0.0; CENTRALITIES];
    let (mut prev2, mut prev) = ((unknown, false), (unknown, false));
    for (k, x) in c.iter().enumerate() {
        let seen = match *x {
            Some(mut x) => {
                if k >= 2 {
                    cumulative += x[0];
                    x[0] = cumulative;
                } else {
                    x[0] = 0.0;
                }
                (x, true)
            }
            None => (unknown, false),
        };
        if let Some(slot) = k.checked_sub(2).and_then(|at| out.get_mut(at)) {
            *slot = if seen.1 { indices(&seen.0, prev, prev2) } else { [0.0; BEHAVIOUR_FEATURES] };
        }
        (prev2, prev) = (prev, seen);
    }
}

/// BMI, BTI and BCI at a step from the centralities there and at the two steps before (each
/// with whether it is known).
fn indices(
    now: &Centralities,
    (prev, prev_known): (Centralities, bool),
    (prev2, prev2_known): (Centralities, bool),
) -> [f32; BEHAVIOUR_FEATURES] {
    let dt = STEP_S as f32;
    // An unknown step differences against no change: it takes the value after it.
    let before = if prev_known { prev } else { *now };
    let before2 = if prev_known && prev2_known { prev2 } else { before };
    let mut out = [0.0; BEHAVIOUR_FEATURES];
    let (level, rest) = out.split_at_mut(CENTRALITIES);
    let (rate, change) = rest.split_at_mut(CENTRALITIES);
    for m in 0..CENTRALITIES {
        level[m] = now[m].abs();
        rate[m] = (now[m] - before[m]).abs() / dt;
        change[m] = (now[m] - 2.0 * before[m] + before2[m]).abs() / (dt * dt);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(s: f32, d: f32) -> State {
        State { s, d, ..State::default() }
    }

    /// Cars at 0, 20 and 40 m: 0-20 and 20-40 are linked, 0-40 is beyond 30 m, so a path
    /// graph; the middle car has degree 2 and betweenness 1. A car at 140 m is isolated.
    /// Moving the last car to 25 m links all three (a triangle, degree 2 each).
    #[test]
    fn a_platoon_is_a_path_graph() {
        let agents = [(1, at(0.0, 0.0)), (2, at(20.0, 0.0)), (3, at(40.0, 0.0)), (4, at(140.0, 0.0))];
        let c = step_centralities(&agents).unwrap();
        assert_eq!([c[0][0], c[1][0], c[2][0], c[3][0]], [1.0, 2.0, 1.0, 0.0]);
        assert!((c[1][3] - 1.0).abs() < 1e-6 && c[0][3] == 0.0);
        assert_eq!(c[3], [0.0; 6], "an isolated agent has no centrality");
        let triangle = step_centralities(&[(1, at(0.0, 0.0)), (2, at(20.0, 0.0)), (3, at(25.0, 0.0))]).unwrap();
        assert!(triangle.iter().all(|c| c[0] == 2.0));
    }

    /// A step graph kept across scenes of 60, 5, 0, 1 and 60 agents (in two groups, through
    /// the two-thread paths and the walks) gives bit for bit what fresh buffers give:
    /// nothing of a larger scene leaks into a smaller one.
    #[test]
    fn kept_buffers_give_the_numbers_of_fresh_ones() {
        let scene = |n: u32, shift: f32| -> Vec<(u32, State)> {
            (0..n)
                .map(|k| (k, at(11.0 * k as f32 + shift + if k >= n / 2 { 40.0 } else { 0.0 }, (k % 3) as f32 * 3.5)))
                .collect()
        };
        let mut kept = StepGraph::default();
        let mut out = Vec::new();
        for (n, shift) in [(60, 0.0), (5, 1.5), (0, 0.0), (1, 0.0), (60, 2.5)] {
            let agents = scene(n, shift);
            kept.centralities_into(&agents, &mut out).unwrap();
            assert_eq!(out, step_centralities(&agents).unwrap(), "{n} agents");
        }
    }

    #[test]
    fn a_single_agent_has_zero_centralities() {
        assert_eq!(step_centralities(&[(9, at(0.0, 0.0))]).unwrap(), vec![[0.0; 6]]);
    }

    #[test]
    fn nan_input_is_an_error_not_nan_output() {
        let err = step_centralities(&[(1, at(0.0, 0.0)), (2, at(f32::NAN, 0.0))]).unwrap_err();
        assert!(matches!(err, FeatureError::NonFinite { agent: 2 }));
    }

    /// Closeness 1, 2, 4 over three window steps (after two absent steps): BTI at the last step
    /// is |4 - 2| / 0.2 = 10, BCI |4 - 4 + 1| / 0.04 = 25. The degree 1, 1, 1 accumulates to
    /// 1, 2, 3.
    #[test]
    fn behaviour_indices_are_differences_of_the_centralities() {
        let step = |c: f32| Some([1.0, c, 0.0, 0.0, 0.0, 0.0]);
        let w = behaviour_window(&[None, None, step(1.0), step(2.0), step(4.0)]);
        assert_eq!(w.len(), 3);
        assert_eq!((w[2][1], w[2][7]), (4.0, 10.0));
        assert!((w[2][13] - 25.0).abs() < 1e-4, "{}", w[2][13]);
        assert_eq!((w[0][0], w[1][0], w[2][0]), (1.0, 2.0, 3.0));
        assert_eq!(w[0][7], 0.0, "no predecessor: no change");
        // One known step before, none before it: that one stands in for it, |2 - 2 + 1| / 0.04.
        assert!((w[1][13] - 25.0).abs() < 1e-4, "{}", w[1][13]);
        // A known step, an unknown one, then a known one: no rate and no curvature at the last.
        let w = behaviour_window(&[None, None, step(1.0), None, step(4.0)]);
        assert_eq!((w[2][7], w[2][13]), (0.0, 0.0));
    }
}
