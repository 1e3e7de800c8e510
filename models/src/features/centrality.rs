//! Graph centralities that petgraph does not provide, on a weighted undirected graph.
//!
//! The graph of a step is a list of [`Edge`]s, each carrying a [`Link`] (length in metres for
//! shortest paths, tie strength in (0, 1] for the spectral measures), or any petgraph
//! [`SceneGraph`]. [`Analysis::lay_out_edges`] (or [`Analysis::new`] for a petgraph graph) lays
//! it out once (compressed adjacency rows in a fixed neighbour order, weighted degrees) and
//! every measure reads that layout. Results are per node, in node-index order, in f64.
//!
//! Every measure is local: a node's value depends only on the nodes within a bounded distance
//! of it ([`Reach`]), never on the far end of the scene. Closeness and betweenness count the
//! shortest paths up to [`Reach::path_cutoff_m`]; the eigenvector measure counts walks of
//! [`Reach::walk_steps`] steps; power and Katz are series of walks on the normalised
//! adjacency, power's cut after 4 steps and Katz's after [`Reach::katz_steps`]. That is the
//! paper's graph (a target and the vehicles around it) seen from each agent, and it keeps a
//! step's cost proportional to the agents rather than to their square.

use std::sync::atomic::{AtomicUsize, Ordering};

use petgraph::graph::UnGraph;
use petgraph::visit::EdgeRef;

/// One edge of the scene graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// Distance between the two agents, metres: the edge's length for shortest paths.
    pub length: f64,
    /// Tie strength, 1 for coincident agents falling to 0 at the interaction radius.
    pub weight: f64,
}

/// The dynamic geometric graph of one step, as a petgraph graph.
pub type SceneGraph = UnGraph<(), Link>;

/// One edge of a graph given as a list: nodes `a < b` and their link.
pub type Edge = (usize, usize, Link);

/// How far each measure looks from a node: the bounds that make the measures local.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reach {
    /// Closeness and betweenness count only the shortest paths at most this long, metres.
    pub path_cutoff_m: f64,
    /// The eigenvector measure counts walks of this many steps.
    pub walk_steps: usize,
    /// Katz's attenuation on the normalised adjacency, in [0, 1).
    pub katz_alpha: f64,
    /// Katz's series counts walks of up to this many steps.
    pub katz_steps: usize,
}

/// A scene graph laid out for the measures: laid out once per step, read by each of them. One
/// kept from step to step ([`Analysis::lay_out`]) reuses its buffers.
#[derive(Debug, Clone, Default)]
pub struct Analysis {
    /// Row `v` of the adjacency is `start[v]..start[v + 1]` in `target`, `length`, `weight`.
    start: Vec<usize>,
    target: Vec<usize>,
    length: Vec<f64>,
    weight: Vec<f64>,
    /// The normalised adjacency `D^-1/2 W D^-1/2` at each edge (eigenvalues in [-1, 1]).
    normalised: Vec<f64>,
    /// Each row again, `(length, neighbour)` by increasing length, for Dijkstra: a node's
    /// relaxations stop at the first neighbour beyond the path cutoff.
    nearest: Vec<(f64, usize)>,
    degree: Vec<f64>,
    /// The edges of a petgraph graph being laid out, and each row's next free entry.
    edges: Vec<Edge>,
    cursor: Vec<usize>,
}

/// The buffers of the measures, kept from one graph to the next: once they have seen the
/// largest graph, computing the measures allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    /// Brandes' work of each thread, and which thread ran each source.
    parts: [Part; 2],
    owner: Vec<usize>,
    /// The two vectors of the eigenvector measure's walks.
    walks: [Vec<f64>; 2],
    /// Vectors of the Katz iteration, and row 2 of the adjacency's square for the power measure.
    vectors: [Vec<f64>; 3],
    touched: Vec<usize>,
}

/// Where [`Analysis::measures_into`] writes: one entry per node in each.
#[derive(Debug)]
pub struct Measures<'a> {
    /// Closeness, 1/m.
    pub closeness: &'a mut [f64],
    /// Betweenness, a share of the pairs within the path cutoff.
    pub betweenness: &'a mut [f64],
    /// Local eigenvector centrality.
    pub eigenvector: &'a mut [f64],
    /// Power centrality.
    pub power: &'a mut [f64],
    /// Katz centrality.
    pub katz: &'a mut [f64],
}

/// One thread's share of Brandes' sources.
#[derive(Debug, Clone, Default)]
struct Part {
    paths: ShortestPaths,
    /// The sources it ran.
    sources: Vec<usize>,
    /// The closeness of each source it ran, by source.
    closeness: Vec<f64>,
    /// How many nodes each source it ran reaches within the cutoff, by source.
    reach: Vec<usize>,
    /// The dependencies on source `s` (node, dependency) are `dependency[range[s].0..range[s].1]`,
    /// for the sources it ran: only the nodes the source reaches have one.
    dependency: Vec<(usize, f64)>,
    range: Vec<(usize, usize)>,
}

impl Analysis {
    /// Lays out `g` (see [`Analysis::lay_out`]).
    pub fn new(g: &SceneGraph) -> Self {
        let mut a = Analysis::default();
        a.lay_out(g);
        a
    }

    /// Lays out the petgraph graph `g` in place of the last graph, as
    /// [`Analysis::lay_out_edges`] lays out its edges.
    pub fn lay_out(&mut self, g: &SceneGraph) {
        let mut edges = std::mem::take(&mut self.edges);
        edges.clear();
        edges.extend(g.edge_references().map(|e| {
            let (a, b) = (e.source().index(), e.target().index());
            (a.min(b), a.max(b), *e.weight())
        }));
        edges.sort_unstable_by_key(|&(a, b, _)| (a, b));
        self.lay_out_edges(g.node_count(), &edges);
        self.edges = edges;
    }

    /// Lays out the graph of `nodes` nodes and the undirected `edges` (each `a < b`, sorted by
    /// `(a, b)`, no pair twice) in place of the last graph, reusing the buffers: adjacency rows
    /// sorted by neighbour (so every sum runs in the same order on every path), weighted
    /// degrees `sum_j w_ij`.
    pub fn lay_out_edges(&mut self, nodes: usize, edges: &[Edge]) {
        debug_assert!(edges.iter().all(|&(a, b, _)| a < b && b < nodes), "edges a < b within the nodes");
        debug_assert!(edges.windows(2).all(|w| (w[0].0, w[0].1) < (w[1].0, w[1].1)), "edges sorted");
        // Row sizes, then their offsets.
        self.start.clear();
        self.start.resize(nodes + 1, 0);
        for &(a, b, _) in edges {
            self.start[a + 1] += 1;
            self.start[b + 1] += 1;
        }
        for v in 0..nodes {
            self.start[v + 1] += self.start[v];
        }
        // Edges sorted by (a, b) fill each row in order of neighbour: row `v` gets its `a < v`
        // entries as the scan passes each `a`, then its `b > v` entries when it reaches `v`.
        self.cursor.clear();
        self.cursor.extend_from_slice(&self.start[..nodes]);
        let arcs = 2 * edges.len();
        self.target.resize(arcs, 0);
        self.length.resize(arcs, 0.0);
        self.weight.resize(arcs, 0.0);
        for &(a, b, link) in edges {
            for (from, to) in [(a, b), (b, a)] {
                let at = self.cursor[from];
                (self.target[at], self.length[at], self.weight[at]) = (to, link.length, link.weight);
                self.cursor[from] += 1;
            }
        }
        self.degree.clear();
        self.degree.resize(nodes, 0.0);
        for v in 0..nodes {
            for e in self.edges(v) {
                self.degree[v] += self.weight[e];
            }
        }
        self.normalised.clear();
        for v in 0..nodes {
            for e in self.edges(v) {
                self.normalised.push(self.weight[e] / (self.degree[v] * self.degree[self.target[e]]).sqrt());
            }
        }
        self.nearest.clear();
        self.nearest.extend(self.length.iter().zip(&self.target).map(|(&length, &u)| (length, u)));
        // Lengths are distances between finite states: finite and not below +0, where the bits
        // of an f64 read as an integer are in the order of its value. So one integer comparison
        // (then the neighbour's) gives `total_cmp`'s order, at a fraction of its cost.
        debug_assert!(self.length.iter().all(|l| l.is_finite() && l.is_sign_positive()), "lengths +0 or more");
        for v in 0..nodes {
            self.nearest[self.start[v]..self.start[v + 1]].sort_unstable_by_key(|&(length, u)| (length.to_bits(), u));
        }
    }

    fn nodes(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    fn edges(&self, v: usize) -> std::ops::Range<usize> {
        self.start[v]..self.start[v + 1]
    }

    /// Weighted degrees `sum_j w_ij`.
    pub fn weighted_degree(&self) -> &[f64] {
        &self.degree
    }

    /// Closeness and betweenness with paths cut at `cutoff_m` metres, new vectors (see
    /// [`Analysis::closeness_betweenness_into`]).
    pub fn closeness_betweenness(&self, cutoff_m: f64) -> (Vec<f64>, Vec<f64>) {
        let n = self.nodes();
        let (mut closeness, mut betweenness) = (vec![0.0; n], vec![0.0; n]);
        self.closeness_betweenness_into(cutoff_m, &mut Scratch::default(), &mut closeness, &mut betweenness);
        (closeness, betweenness)
    }

    /// Closeness and betweenness from one pass of Brandes' algorithm with Dijkstra on edge
    /// lengths, counting only the shortest paths at most `cutoff_m` metres long (Brandes 2008's
    /// bounded-distance variant), into `closeness` and `betweenness` (one entry per node). Call
    /// `r_i` the number of other nodes within `cutoff_m` of `i`.
    ///
    /// - Closeness of `i`: `r_i / sum_j dist(i, j)` over those nodes (1/m), with the sum floored
    ///   at 0.1 m per node so coincident agents stay finite; 0 for a node that reaches none.
    /// - Betweenness: the share of the shortest paths between pairs of those nodes (both within
    ///   `cutoff_m` of each other) that pass through `i`, normalised by the `r_i (r_i - 1) / 2`
    ///   pairs, so the centre of a small star is 1; 0 when `r_i < 2`. A pair closer than the
    ///   interaction radius is linked directly, so only pairs between one and two radii apart
    ///   can pass through anyone: an agent's brokerage between neighbours that cannot see each
    ///   other.
    ///
    /// Dijkstra from each source stops at the cutoff, so a source costs its neighbourhood, not
    /// the graph. Graphs of 48 nodes or more (`PARALLEL_NODES`) share the sources with the
    /// process's shared helper thread ([`crate::helper::shared`]) when it is free. Each source's
    /// dependencies are kept apart and summed in source order, so the numbers do not depend on
    /// which thread ran which source.
    pub fn closeness_betweenness_into(
        &self,
        cutoff_m: f64,
        scratch: &mut Scratch,
        closeness: &mut [f64],
        betweenness: &mut [f64],
    ) {
        let next = AtomicUsize::new(0);
        let [first, second] = &mut scratch.parts;
        let parallel = self.nodes() >= PARALLEL_NODES;
        // Relaxed: the counter only hands out distinct indices; the join orders the results.
        let take = || Some(next.fetch_add(1, Ordering::Relaxed));
        crate::helper::join_shared(
            parallel,
            || self.paths_from(cutoff_m, &mut { take }, first),
            || self.paths_from(cutoff_m, &mut { take }, second),
        );
        self.combine_parts(&scratch.parts, &mut scratch.owner, closeness, betweenness);
    }

    /// Every measure but the degree, as [`Analysis::closeness_betweenness_into`],
    /// [`Analysis::eigenvector_into`], [`Analysis::power_into`] and
    /// [`Analysis::katz_into`] give them at `reach` (the same numbers), on two threads
    /// for graphs of 48 nodes or more (`PARALLEL_NODES`) when the shared helper is free. Both
    /// threads take the next task until none is left: power and Katz first (the largest), then
    /// the eigenvector, then Brandes' sources one at a time. So a helper that wakes late
    /// (up to 100 us after an idle 100 ms, `docs/performance.md`) finds the first tasks taken
    /// and is waited for only for the task it took, and the two finish together whatever the
    /// measures cost.
    pub fn measures_into(&self, reach: &Reach, scratch: &mut Scratch, out: Measures<'_>) {
        let next = AtomicUsize::new(0);
        let Scratch { parts: [first, second], walks, vectors: [ones_plus, y, row2], touched, .. } = scratch;
        let Measures { closeness, betweenness, eigenvector, power, katz } = out;
        // Each of the two tasks is taken by one thread only: their locks are never contended.
        let power_katz = std::sync::Mutex::new((ones_plus, y, row2, touched, power, katz));
        let walks = std::sync::Mutex::new((walks, eigenvector));
        // Task 0 is power and Katz, task 1 the eigenvector; then source `task - 2`.
        let run = |part: &mut Part| {
            let mut take = || {
                // Relaxed: the counter only hands out distinct tasks; the join orders the results.
                let task = next.fetch_add(1, Ordering::Relaxed);
                if task == 0 {
                    let (ones_plus, y, row2, touched, power, katz) = &mut *lock(&power_katz);
                    self.power_with(row2, touched, power);
                    self.katz_with(reach.katz_alpha, reach.katz_steps, ones_plus, y, katz);
                } else if task == 1 {
                    let (walks, eigenvector) = &mut *lock(&walks);
                    self.eigenvector_with(reach.walk_steps, walks, eigenvector);
                }
                task.checked_sub(2)
            };
            self.paths_from(reach.path_cutoff_m, &mut take, part);
        };
        crate::helper::join_shared(self.nodes() >= PARALLEL_NODES, || run(first), || run(second));
        self.combine_parts(&scratch.parts, &mut scratch.owner, closeness, betweenness);
    }

    /// Closeness and normalised betweenness from the sources the two parts ran: each source's
    /// closeness, and each node's dependencies summed over the sources in increasing order.
    fn combine_parts(&self, parts: &[Part; 2], owner: &mut Vec<usize>, closeness: &mut [f64], betweenness: &mut [f64]) {
        let n = self.nodes();
        owner.clear();
        owner.resize(n, 0);
        for (k, part) in parts.iter().enumerate() {
            for &s in &part.sources {
                owner[s] = k;
            }
        }
        betweenness[..n].fill(0.0);
        for (s, &k) in owner.iter().enumerate() {
            let part = &parts[k];
            closeness[s] = part.closeness[s];
            let (from, to) = part.range[s];
            for &(w, d) in &part.dependency[from..to] {
                betweenness[w] += d;
            }
        }
        for (v, b) in betweenness[..n].iter_mut().enumerate() {
            let r = parts[owner[v]].reach[v] as f64;
            // Each unordered pair was counted from both ends.
            *b = if r >= 2.0 { *b / 2.0 / (r * (r - 1.0) / 2.0) } else { 0.0 };
        }
    }

    /// Runs Brandes' algorithm with paths cut at `cutoff_m` from the sources `take` hands out
    /// (`None`: a task that is not a source; at or past the node count: none left) into `part`:
    /// each source's closeness and reach, and the dependency on it of every node it reaches.
    fn paths_from(&self, cutoff_m: f64, take: &mut impl FnMut() -> Option<usize>, part: &mut Part) {
        let n = self.nodes();
        let Part { paths, sources, closeness, reach, dependency, range } = part;
        sources.clear();
        // Room for every source: how many this part gets varies from step to step.
        sources.reserve(n);
        closeness.resize(n, 0.0);
        reach.resize(n, 0);
        range.resize(n, (0, 0));
        dependency.clear();
        // Room for a dependency of every node on every source, so a part never grows mid-step.
        dependency.reserve(n * n);
        paths.reset(n, self.target.len());
        loop {
            let Some(s) = take() else { continue };
            if s >= n {
                break;
            }
            sources.push(s);
            (closeness[s], reach[s]) = (0.0, 0);
            let from = dependency.len();
            if !self.edges(s).is_empty() {
                paths.run(self, s, cutoff_m);
                let reached = paths.order.len() - 1;
                let total: f64 = paths.settled_distances().sum();
                (closeness[s], reach[s]) = (reached as f64 / total.max(0.1 * reached as f64), reached);
                paths.accumulate(self, s, dependency);
            }
            range[s] = (from, dependency.len());
        }
    }

    /// Local eigenvector centrality, a new vector (see [`Analysis::eigenvector_into`]).
    pub fn eigenvector(&self, walk_steps: usize) -> Vec<f64> {
        let mut out = vec![0.0; self.nodes()];
        self.eigenvector_into(walk_steps, &mut Scratch::default(), &mut out);
        out
    }

    /// Local eigenvector centrality into `out`: `x = W^k 1` for `k = walk_steps`, the tie
    /// strengths of every walk of `k` steps from the node (the power iteration towards the
    /// principal eigenvector of `W`, stopped after `k` steps), divided by the largest `x` among
    /// the node and its neighbours, so a node at least as central as everyone it is linked to
    /// is 1; 0 for an isolated node.
    ///
    /// Why stopped: the converged eigenvector is a property of the whole connected scene. On a
    /// lane of ties the two largest eigenvalues are `O(1 / n^2)` apart, so it takes the whole
    /// lane (and a Krylov solver) to find, and a vehicle's value then depends on traffic a
    /// kilometre away. After `k` steps a node's value depends on the nodes within `k + 1` links
    /// of it, and costs `k + 1` passes over the edges.
    pub fn eigenvector_into(&self, walk_steps: usize, scratch: &mut Scratch, out: &mut [f64]) {
        self.eigenvector_with(walk_steps, &mut scratch.walks, out);
    }

    /// [`Analysis::eigenvector_into`] with its own buffers.
    fn eigenvector_with(&self, walk_steps: usize, walks: &mut [Vec<f64>; 2], out: &mut [f64]) {
        let n = self.nodes();
        let [x, y] = walks;
        x.clear();
        x.resize(n, 1.0);
        y.clear();
        y.resize(n, 0.0);
        for _ in 0..walk_steps {
            self.product(&self.weight, x, y);
            std::mem::swap(x, y);
        }
        for (v, out) in out[..n].iter_mut().enumerate() {
            let most = self.edges(v).map(|e| x[self.target[e]]).fold(x[v], f64::max);
            *out = if self.edges(v).is_empty() || most <= 0.0 { 0.0 } else { x[v] / most };
        }
    }

    /// `y = M x` for the matrix with the adjacency's pattern and `entries` at its edges (the
    /// tie strengths `W`, or the normalised adjacency `A`).
    fn product(&self, entries: &[f64], x: &[f64], y: &mut [f64]) {
        for (v, y) in y.iter_mut().enumerate() {
            *y = self.row(v, entries).map(|(u, a)| a * x[u]).sum();
        }
    }

    /// Row `v` of the matrix with the adjacency's pattern and `entries` at its edges:
    /// `(neighbour, entry)` in neighbour order, read as two slices (no index checks per entry).
    fn row<'a>(&'a self, v: usize, entries: &'a [f64]) -> impl Iterator<Item = (usize, f64)> + 'a {
        let edges = self.edges(v);
        self.target[edges.clone()].iter().copied().zip(entries[edges].iter().copied())
    }

    /// Katz centrality cut after `steps` steps, a new vector (see [`Analysis::katz_into`]).
    pub fn katz(&self, alpha: f64, steps: usize) -> Vec<f64> {
        let mut out = vec![0.0; self.nodes()];
        self.katz_into(alpha, steps, &mut Scratch::default(), &mut out);
        out
    }

    /// Katz centrality on the normalised adjacency `A`, cut after `steps` steps, into `out`:
    /// `x = sum_{k=1}^{steps} alpha^k A^k 1`, by `steps` rounds of `x <- alpha A (1 + x)` from
    /// `x = 0`. `A`'s eigenvalues are in [-1, 1], so for `alpha` in [0, 1) the terms left out
    /// weigh at most `alpha^(steps + 1) / (1 - alpha)` (at 0.5 and 8 steps, 0.004 against a
    /// first term of up to 0.5); the cut makes a node's value depend on its `steps`-link
    /// neighbourhood only.
    ///
    /// # Panics
    /// In debug builds, when `alpha` is outside [0, 1).
    pub fn katz_into(&self, alpha: f64, steps: usize, scratch: &mut Scratch, out: &mut [f64]) {
        let [ones_plus, y, _] = &mut scratch.vectors;
        self.katz_with(alpha, steps, ones_plus, y, out);
    }

    /// [`Analysis::katz_into`] with its own buffers.
    fn katz_with(&self, alpha: f64, steps: usize, ones_plus: &mut Vec<f64>, y: &mut Vec<f64>, out: &mut [f64]) {
        debug_assert!((0.0..1.0).contains(&alpha), "alpha {alpha} must be in [0, 1)");
        let n = self.nodes();
        let x = &mut out[..n];
        x.fill(0.0);
        ones_plus.resize(n, 0.0);
        y.resize(n, 0.0);
        let (ones_plus, y) = (&mut ones_plus[..n], &mut y[..n]);
        for _ in 0..steps {
            ones_plus.iter_mut().zip(x.iter()).for_each(|(o, x)| *o = 1.0 + x);
            self.product(&self.normalised, ones_plus, y);
            x.iter_mut().zip(y.iter()).for_each(|(x, y)| *x = alpha * y);
        }
    }

    /// Power centrality, a new vector (see [`Analysis::power_into`]).
    pub fn power(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.nodes()];
        self.power_into(&mut Scratch::default(), &mut out);
        out
    }

    /// Power centrality into `out`: `sum_{k=1}^{4} (A^k)_ii / k!` on the normalised adjacency
    /// `A`, the diagonal of `exp(A) - I` cut after the fourth power. Every `|(A^k)_ii| <= 1`, so
    /// the terms left out add less than `sum_{k >= 5} 1/k! < 0.01`; the cut keeps the cost at one
    /// pass over each node's two-step neighbourhood instead of matrix powers.
    pub fn power_into(&self, scratch: &mut Scratch, out: &mut [f64]) {
        let [_, _, row2] = &mut scratch.vectors;
        self.power_with(row2, &mut scratch.touched, out);
    }

    /// [`Analysis::power_into`] with its own buffers.
    fn power_with(&self, row2: &mut Vec<f64>, touched: &mut Vec<usize>, out: &mut [f64]) {
        let n = self.nodes();
        row2.clear();
        row2.resize(n, 0.0);
        touched.clear();
        for (i, out_i) in out[..n].iter_mut().enumerate() {
            *out_i = 0.0;
            if self.degree[i] <= 0.0 {
                continue;
            }
            // Row i of A^2, sparse.
            for (k, aik) in self.row(i, &self.normalised) {
                for (j, akj) in self.row(k, &self.normalised) {
                    if row2[j] == 0.0 {
                        touched.push(j);
                    }
                    row2[j] += aik * akj;
                }
            }
            let a2 = row2[i];
            // (A^3)_ii = sum_j (A^2)_ij A_ji; (A^4)_ii = sum_j (A^2)_ij^2 (A symmetric).
            let a3: f64 = self.row(i, &self.normalised).map(|(j, aij)| row2[j] * aij).sum();
            let a4: f64 = touched.iter().map(|&j| row2[j] * row2[j]).sum();
            *out_i = a2 / 2.0 + a3 / 6.0 + a4 / 24.0;
            for &j in touched.iter() {
                row2[j] = 0.0;
            }
            touched.clear();
        }
    }
}

/// Locks `m`; a panic of the other thread leaves its buffers usable (the join resumes it).
fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Graphs of at least this many nodes share Brandes' sources between two threads:
/// below it, waking the helper costs more than half the work.
const PARALLEL_NODES: usize = 48;

/// Two shortest paths whose lengths differ by at most this (metres) are taken as equally short.
const TIE_M: f64 = 1e-9;

/// The buffers of Brandes' algorithm from one source, sized once per graph and reused for every
/// source: each node's Dijkstra and back-propagation state, its predecessors, the frontier. Only
/// the nodes a source reaches are touched, and only they are reset for the next source.
#[derive(Debug, Clone, Default)]
struct ShortestPaths {
    /// Each node's state, in one record so that a relaxation reads and writes one cache line.
    nodes: Vec<PathNode>,
    /// Node `v`'s predecessors are `preds[start[v]..start[v] + nodes[v].preds]`, with `start` the
    /// adjacency's row offsets: a predecessor is a neighbour, so a row has room for all of them.
    preds: Vec<usize>,
    /// Nodes in the order Dijkstra settled them.
    order: Vec<usize>,
    /// The nodes reached and not yet settled, `(distance, node)`: what Dijkstra settles next is
    /// found by a scan, not a heap. The measures are local, so a source's frontier holds about
    /// ten nodes (a few tens in a jam), and scanning them costs less than a heap's upkeep.
    frontier: Vec<(f64, usize)>,
}

/// A node's state in one source's shortest paths (32 bytes).
#[derive(Debug, Clone, Copy)]
struct PathNode {
    /// Distance from the source, m; infinite until reached.
    dist: f64,
    /// Shortest paths from the source.
    sigma: f64,
    /// Its dependency on the source.
    delta: f64,
    /// How many predecessors it has.
    preds: u32,
    /// Where it is in the frontier, or [`PathNode::UNREACHED`] or [`PathNode::SETTLED`].
    slot: u32,
}

impl PathNode {
    /// Not in the frontier and never reached.
    const UNREACHED: u32 = u32::MAX;
    /// Settled: its distance is final.
    const SETTLED: u32 = u32::MAX - 1;
    /// A node no path has reached yet.
    const FRESH: PathNode = PathNode { dist: f64::INFINITY, sigma: 0.0, delta: 0.0, preds: 0, slot: Self::UNREACHED };
}

impl ShortestPaths {
    /// Sizes and clears the buffers for a graph of `nodes` nodes and `arcs` directed edges.
    fn reset(&mut self, nodes: usize, arcs: usize) {
        self.nodes.clear();
        self.nodes.resize(nodes, PathNode::FRESH);
        self.preds.resize(arcs, 0);
        self.order.clear();
        self.order.reserve(nodes);
        self.frontier.clear();
        self.frontier.reserve(nodes);
    }

    /// The distance of every node settled from the last source, in the order they settled, m.
    fn settled_distances(&self) -> impl Iterator<Item = f64> + '_ {
        self.order.iter().map(|&v| self.nodes[v].dist)
    }

    /// Dijkstra from `s` on the edge lengths of `a`, up to `cutoff_m` metres, counting shortest
    /// paths and keeping predecessors; nodes settle in the order of (distance, index). A node
    /// farther than the cutoff is never given a distance, so every node touched is settled.
    fn run(&mut self, a: &Analysis, s: usize, cutoff_m: f64) {
        let Self { nodes, preds, order, frontier } = self;
        let (start, nearest) = (&a.start[..], &a.nearest[..]);
        for &v in order.iter() {
            nodes[v] = PathNode::FRESH;
        }
        order.clear();
        nodes[s] = PathNode { dist: 0.0, sigma: 1.0, slot: 0, ..PathNode::FRESH };
        frontier.push((0.0, s));
        while let Some(v) = settle_nearest(frontier, nodes) {
            order.push(v);
            let PathNode { dist: d, sigma: paths, .. } = nodes[v];
            // Nearest neighbour first: past the cutoff a path is infinitely long, so it neither
            // shortens nor ties any distance, and neither does any longer edge after it. Each
            // neighbour is relaxed once from `v`, so the order within the row changes nothing:
            // the nodes settle by (distance, index) whatever order the frontier is in.
            for &(len, u) in &nearest[start[v]..start[v + 1]] {
                let nd = d + len;
                if nd > cutoff_m {
                    break;
                }
                let node = &mut nodes[u];
                let du = node.dist;
                // A settled node is at most `d` away, so it is never shortened, and the tie
                // branch skips it (only a zero-length edge could tie it).
                if nd < du - TIE_M {
                    match node.slot {
                        PathNode::UNREACHED => {
                            node.slot = frontier.len() as u32;
                            frontier.push((nd, u));
                        }
                        at => frontier[at as usize].0 = nd,
                    }
                    (node.dist, node.sigma, node.preds) = (nd, paths, 1);
                    preds[start[u]] = v;
                } else if (nd - du).abs() <= TIE_M && node.slot != PathNode::SETTLED {
                    node.sigma += paths;
                    preds[start[u] + node.preds as usize] = v;
                    node.preds += 1;
                }
            }
        }
    }

    /// Appends every reached node's dependency on the source `s` (Brandes' back-propagation,
    /// from the farthest settled node in) to `dependency`, as (node, dependency).
    fn accumulate(&mut self, a: &Analysis, s: usize, dependency: &mut Vec<(usize, f64)>) {
        let Self { nodes, preds, order, .. } = self;
        for &w in order.iter().rev() {
            let first = a.start[w];
            let PathNode { sigma: paths, delta, preds: count, .. } = nodes[w];
            let beyond = 1.0 + delta;
            for &v in &preds[first..first + count as usize] {
                let node = &mut nodes[v];
                node.delta += node.sigma / paths * beyond;
            }
            if w != s {
                dependency.push((w, delta));
            }
        }
    }
}

/// Removes from `frontier` and settles the node of least `(distance, index)`. Distances are never
/// NaN, so the order is total: nodes settle in the same order whatever order the frontier is in.
fn settle_nearest(frontier: &mut Vec<(f64, usize)>, nodes: &mut [PathNode]) -> Option<usize> {
    let (mut at, mut best) = (0, *frontier.first()?);
    for (k, &entry) in frontier.iter().enumerate().skip(1) {
        if entry.0 < best.0 || (entry.0 == best.0 && entry.1 < best.1) {
            (at, best) = (k, entry);
        }
    }
    frontier.swap_remove(at);
    if let Some(&(_, moved)) = frontier.get(at) {
        nodes[moved].slot = at as u32;
    }
    nodes[best.1].slot = PathNode::SETTLED;
    Some(best.1)
}

#[cfg(test)]
mod tests {
    use petgraph::graph::NodeIndex;

    use super::*;

    fn graph(n: usize, edges: &[(usize, usize, f64)]) -> SceneGraph {
        let mut g = SceneGraph::new_undirected();
        for _ in 0..n {
            g.add_node(());
        }
        for &(a, b, length) in edges {
            g.add_edge(NodeIndex::new(a), NodeIndex::new(b), Link { length, weight: 1.0 });
        }
        g
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-6
    }

    /// No cutoff: the measures of the whole graph.
    const UNBOUNDED: f64 = f64::INFINITY;

    /// A star, centre 0 and leaves 1..=3 at 1 m: the centre lies on all 3 leaf-to-leaf paths
    /// (betweenness 3 / 3 = 1); its closeness is 3 / (1 + 1 + 1) = 1, a leaf's 3 / (1 + 2 + 2)
    /// = 0.6. Walks of 3 steps: `W^3 1` is 9 at the centre and 3 at a leaf, so a leaf is 1/3
    /// of its most central neighbour.
    #[test]
    fn a_star_has_the_textbook_centralities() {
        let g = graph(4, &[(0, 1, 1.0), (0, 2, 1.0), (0, 3, 1.0)]);
        let (c, b) = Analysis::new(&g).closeness_betweenness(UNBOUNDED);
        assert!(close(b[0], 1.0) && close(b[1], 0.0), "{b:?}");
        assert!(close(c[0], 1.0) && close(c[1], 0.6), "{c:?}");
        let e = Analysis::new(&g).eigenvector(3);
        assert!(close(e[0], 1.0) && close(e[1], 1.0 / 3.0), "{e:?}");
    }

    /// A path a - b - c with edges of 1 m and 2 m: b lies on the only a-c path (betweenness 1);
    /// closeness a = 2 / (1 + 3), b = 2 / (1 + 2), c = 2 / (2 + 3).
    #[test]
    fn a_path_has_the_textbook_centralities() {
        let g = graph(3, &[(0, 1, 1.0), (1, 2, 2.0)]);
        let (c, b) = Analysis::new(&g).closeness_betweenness(UNBOUNDED);
        assert!(close(b[1], 1.0) && close(b[0], 0.0) && close(b[2], 0.0), "{b:?}");
        assert!(close(c[0], 0.5) && close(c[1], 2.0 / 3.0) && close(c[2], 0.4), "{c:?}");
    }

    /// A lane of 5 nodes 20 m apart, paths cut at 60 m. The middle node reaches the other 4
    /// (6 pairs) and lies on the paths of (0, 3), (1, 3) and (1, 4); (0, 4) is 80 m apart and not
    /// counted: 3 / 6 = 0.5, where the whole graph gives 4 / 6. The first node reaches 3 nodes
    /// at 20, 40 and 60 m: closeness 3 / 120.
    #[test]
    fn paths_beyond_the_cutoff_are_not_counted() {
        let g = graph(5, &[(0, 1, 20.0), (1, 2, 20.0), (2, 3, 20.0), (3, 4, 20.0)]);
        let (c, b) = Analysis::new(&g).closeness_betweenness(60.0);
        assert!(close(b[2], 0.5) && close(c[0], 3.0 / 120.0), "{b:?} {c:?}");
        let (c, b) = Analysis::new(&g).closeness_betweenness(UNBOUNDED);
        assert!(close(b[2], 4.0 / 6.0) && close(c[0], 4.0 / 200.0), "{b:?} {c:?}");
    }

    /// The measures are local: the first vehicles of a lane (20 m apart, linked to the next
    /// only) keep their closeness, betweenness and eigenvector measure, bit for bit, however far
    /// the lane goes on behind the cutoff and the walks.
    #[test]
    fn far_traffic_does_not_change_an_agents_centralities() {
        let lane = |n: usize| {
            let edges: Vec<(usize, usize, f64)> = (0..n - 1).map(|k| (k, k + 1, 20.0)).collect();
            let a = Analysis::new(&graph(n, &edges));
            let (c, b) = a.closeness_betweenness(60.0);
            (c, b, a.eigenvector(3))
        };
        let (short, long) = (lane(10), lane(60));
        for k in 0..2 {
            assert_eq!((short.0[k], short.1[k], short.2[k]), (long.0[k], long.1[k], long.2[k]), "node {k}");
        }
    }

    /// Two equal shortest paths 0-1-3 and 0-2-3 share the pair (0, 3): nodes 1 and 2 each carry
    /// half of it, 0.5 / ((4 - 1)(4 - 2) / 2) = 1/6.
    #[test]
    fn equal_shortest_paths_share_betweenness() {
        let g = graph(4, &[(0, 1, 1.0), (0, 2, 1.0), (1, 3, 1.0), (2, 3, 1.0)]);
        let (_, b) = Analysis::new(&g).closeness_betweenness(UNBOUNDED);
        assert!(close(b[1], 1.0 / 6.0) && close(b[2], 1.0 / 6.0), "{b:?}");
    }

    #[test]
    fn an_isolated_node_has_zero_everywhere() {
        let g = graph(1, &[]);
        let (c, b) = Analysis::new(&g).closeness_betweenness(60.0);
        assert_eq!((c[0], b[0]), (0.0, 0.0));
        assert_eq!(Analysis::new(&g).eigenvector(3)[0], 0.0);
        assert_eq!(Analysis::new(&g).power()[0], 0.0);
        assert_eq!(Analysis::new(&g).katz(0.5, 8)[0], 0.0);
    }

    /// Two nodes: A = [[0, 1], [1, 0]], so A^2 = A^4 = I and A^3 = A; power = 1/2 + 1/24 =
    /// 0.5417, within 0.01 of the exact cosh(1) - 1 = 0.5431.
    #[test]
    fn power_centrality_of_a_pair() {
        let p = Analysis::new(&graph(2, &[(0, 1, 5.0)])).power();
        assert!(close(p[0], 0.5 + 1.0 / 24.0), "{p:?}");
        assert!((p[0] - (1f64.cosh() - 1.0)).abs() < 0.01);
    }

    /// Katz on a pair with alpha 0.5: A = [[0, 1], [1, 0]] sends 1 to 1, so the series is
    /// `sum_{k=1}^{steps} 0.5^k`: 0.5, 0.75, then 1 - 0.5^8 after 8 steps.
    #[test]
    fn katz_of_a_pair_is_its_geometric_series() {
        let g = Analysis::new(&graph(2, &[(0, 1, 5.0)]));
        for (steps, want) in [(1, 0.5), (2, 0.75), (8, 1.0 - 0.5f64.powi(8))] {
            let x = g.katz(0.5, steps);
            assert!(close(x[0], want) && close(x[1], want), "{steps} steps: {x:?}");
        }
    }

    /// All measures at once (on two threads for large graphs) are bit for bit the measures one
    /// by one, below and above [`PARALLEL_NODES`], and the paths on one thread give the same
    /// sums as on two.
    #[test]
    fn all_measures_at_once_are_the_measures_one_by_one() {
        let reach = Reach { path_cutoff_m: 25.0, walk_steps: 3, katz_alpha: 0.5, katz_steps: 8 };
        for n in [5, 60] {
            let edges: Vec<(usize, usize, f64)> = (0..n)
                .flat_map(|a| (a + 1..n.min(a + 4)).map(move |b| (a, b, 7.0 + ((a * 7 + b * 3) % 11) as f64)))
                .collect();
            let a = Analysis::new(&graph(n, &edges));
            let (closeness, betweenness) = a.closeness_betweenness(reach.path_cutoff_m);
            // With the shared helper held here, every source runs on this thread: the same sums.
            let one_thread = {
                let _held = crate::helper::shared();
                a.closeness_betweenness(reach.path_cutoff_m)
            };
            assert_eq!(one_thread, (closeness.clone(), betweenness.clone()), "{n} nodes, one thread");
            let one_by_one = [closeness, betweenness, a.eigenvector(3), a.power(), a.katz(0.5, 8)];
            let mut at_once: [Vec<f64>; 5] = std::array::from_fn(|_| vec![0.0; n]);
            let [closeness, betweenness, eigenvector, power, katz] = &mut at_once;
            a.measures_into(
                &reach,
                &mut Scratch::default(),
                Measures { closeness, betweenness, eigenvector, power, katz },
            );
            assert_eq!(at_once, one_by_one, "{n} nodes");
        }
    }

    /// On random scenes (agents on a 5-lane road, linked within 30 m, some at equal spacing so
    /// that shortest paths tie), closeness and betweenness equal a reference built without
    /// Dijkstra: all-pairs distances by Floyd-Warshall, then, for each pair within the cutoff,
    /// its shortest paths counted through each node (`sigma(s, v) sigma(v, t)` where `v` lies
    /// on one). A node settled out of order would give it a wrong distance or path count.
    #[test]
    fn brandes_equals_counting_paths_from_all_pairs_distances() {
        let (radius, cutoff) = (30.0, 60.0);
        let mut random = crate::random::SplitMix64::new(7);
        for scene in 0..20 {
            let n = 10 + random.index(40);
            let position: Vec<(f64, f64)> = (0..n)
                .map(|k| match scene % 2 {
                    // Half the scenes: a lane of cars 10 m apart, where paths through them tie.
                    0 if k < n / 2 => (10.0 * k as f64, 0.0),
                    _ => (random.between(0.0, 200.0), 3.5 * random.index(5) as f64),
                })
                .collect();
            let distance = |a: usize, b: usize| {
                let ((xa, ya), (xb, yb)) = (position[a], position[b]);
                (xa - xb).hypot(ya - yb)
            };
            let edges: Vec<(usize, usize, f64)> = (0..n)
                .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
                .filter(|&(a, b)| distance(a, b) < radius)
                .map(|(a, b)| (a, b, distance(a, b)))
                .collect();
            let (closeness, betweenness) = Analysis::new(&graph(n, &edges)).closeness_betweenness(cutoff);

            let mut d: Vec<Vec<f64>> =
                (0..n).map(|v| (0..n).map(|t| if t == v { 0.0 } else { f64::INFINITY }).collect()).collect();
            for &(a, b, len) in &edges {
                (d[a][b], d[b][a]) = (len, len);
            }
            for k in 0..n {
                for i in 0..n {
                    for j in 0..n {
                        d[i][j] = d[i][j].min(d[i][k] + d[k][j]);
                    }
                }
            }
            let tie = |x: f64, y: f64| (x - y).abs() <= TIE_M;
            // Shortest paths from s to t: over the last edge (u, t) of any shortest path.
            let mut sigma = vec![vec![0.0f64; n]; n];
            for s in 0..n {
                let mut by_distance: Vec<usize> = (0..n).filter(|&t| d[s][t] <= cutoff).collect();
                by_distance.sort_by(|&a, &b| d[s][a].total_cmp(&d[s][b]));
                sigma[s][s] = 1.0;
                for &t in by_distance.iter().filter(|&&t| t != s) {
                    sigma[s][t] = edges
                        .iter()
                        .filter_map(|&(a, b, len)| match (a == t, b == t) {
                            (true, _) => Some((b, len)),
                            (_, true) => Some((a, len)),
                            _ => None,
                        })
                        .filter(|&(u, len)| u != t && tie(d[s][u] + len, d[s][t]))
                        .map(|(u, _)| sigma[s][u])
                        .sum();
                }
            }
            for v in 0..n {
                let reached: Vec<usize> = (0..n).filter(|&t| t != v && d[v][t] <= cutoff).collect();
                let r = reached.len() as f64;
                let total: f64 = reached.iter().map(|&t| d[v][t]).sum();
                let want_closeness = if r > 0.0 { r / total.max(0.1 * r) } else { 0.0 };
                let mut through = 0.0;
                for (i, &s) in reached.iter().enumerate() {
                    for &t in &reached[i + 1..] {
                        if d[s][t] <= cutoff && tie(d[s][v] + d[v][t], d[s][t]) {
                            through += sigma[s][v] * sigma[v][t] / sigma[s][t];
                        }
                    }
                }
                let want_betweenness = if r >= 2.0 { through / (r * (r - 1.0) / 2.0) } else { 0.0 };
                assert!(close(closeness[v], want_closeness), "scene {scene}, node {v}: closeness {closeness:?}");
                assert!(
                    close(betweenness[v], want_betweenness),
                    "scene {scene}, node {v}: betweenness {} against {want_betweenness}",
                    betweenness[v]
                );
            }
        }
    }

    /// A petgraph graph whose edges were added in any order and any direction is laid out as
    /// its sorted edge list: the same measures, bit for bit.
    #[test]
    fn a_petgraph_graph_lays_out_as_its_edge_list() {
        let n = 30;
        let mut edges: Vec<Edge> = (0..n)
            .flat_map(|a| (a + 1..n.min(a + 5)).map(move |b| (a, b)))
            .map(|(a, b)| {
                (a, b, Link { length: 3.0 + ((a * 5 + b) % 7) as f64, weight: 0.1 + ((a + b * 3) % 9) as f64 / 10.0 })
            })
            .collect();
        let mut g = SceneGraph::new_undirected();
        (0..n).for_each(|_| _ = g.add_node(()));
        // Added from the last edge to the first, each from its larger end.
        for &(a, b, link) in edges.iter().rev() {
            g.add_edge(NodeIndex::new(b), NodeIndex::new(a), link);
        }
        edges.sort_unstable_by_key(|&(a, b, _)| (a, b));
        let mut listed = Analysis::default();
        listed.lay_out_edges(n, &edges);
        let measures = |a: &Analysis| (a.closeness_betweenness(60.0), a.eigenvector(3), a.power(), a.katz(0.5, 8));
        assert_eq!(measures(&Analysis::new(&g)), measures(&listed));
        assert_eq!(Analysis::new(&g).weighted_degree(), listed.weighted_degree());
    }

    /// Every measure keeps its bits on 200 random scenes (the demo's geometry in
    /// f32 as `behaviour::scene_edges_into` builds it, half of them with a lane of evenly spaced
    /// cars whose shortest paths tie or are split by rounding), at the shipped reach: the hash
    /// below is the one of the code before Dijkstra stopped at the first neighbour beyond the
    /// cutoff. A change here changes the
    /// features the shipped network was trained on, which needs retraining, not a new hash.
    #[test]
    fn the_measures_keep_their_bits() {
        let mut random = crate::random::SplitMix64::new(11);
        let mut hash = 0xcbf2_9ce4_8422_2325u64;
        let mut analysis = Analysis::default();
        for scene in 0..200 {
            let n = 10 + random.index(90);
            let position: Vec<(f32, f32)> = (0..n)
                .map(|k| match scene % 2 {
                    0 if k < n / 2 => (7.5 * k as f32, 0.0),
                    _ => (random.between(0.0, 400.0) as f32, 3.5 * random.index(4) as f32),
                })
                .collect();
            let mut edges = Vec::new();
            for a in 0..n {
                for b in a + 1..n {
                    let (ds, dd) = (position[a].0 - position[b].0, position[a].1 - position[b].1);
                    let d = (ds * ds + dd * dd).sqrt();
                    if d < 30.0 {
                        edges.push((a, b, Link { length: f64::from(d), weight: f64::from(1.0 - d / 30.0) }));
                    }
                }
            }
            analysis.lay_out_edges(n, &edges);
            let reach = crate::features::behaviour::REACH;
            let (closeness, betweenness) = analysis.closeness_betweenness(reach.path_cutoff_m);
            let eigenvector = analysis.eigenvector(reach.walk_steps);
            let (power, katz) = (analysis.power(), analysis.katz(reach.katz_alpha, reach.katz_steps));
            for x in closeness.iter().chain(&betweenness).chain(&eigenvector).chain(&power).chain(&katz) {
                hash = (hash ^ x.to_bits()).wrapping_mul(0x100_0000_01b3);
            }
        }
        assert_eq!(format!("{hash:016x}"), "aea7318ec04b8d94");
    }
}
