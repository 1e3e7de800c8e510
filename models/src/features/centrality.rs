//! Graph centralities that petgraph does not provide, on a weighted undirected graph.
//!
//! The graph of a step is a [`SceneGraph`]: a petgraph `UnGraph` whose edges carry a [`Link`]
//! (length in metres for shortest paths, tie strength in (0, 1] for the spectral measures).
//! [`Analysis::new`] lays it out once (compressed adjacency rows in a fixed neighbour order,
//! components, weighted degrees) and every measure reads that layout. Results are per node, in
//! node-index order, in f64.

use std::sync::atomic::{AtomicUsize, Ordering};

use petgraph::graph::{NodeIndex, UnGraph};
use petgraph::visit::EdgeRef;

/// One edge of the scene graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// Distance between the two agents, metres: the edge's length for shortest paths.
    pub length: f64,
    /// Tie strength, 1 for coincident agents falling to 0 at the interaction radius.
    pub weight: f64,
}

/// The dynamic geometric graph of one step.
pub type SceneGraph = UnGraph<(), Link>;

/// Why a centrality cannot be computed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CentralityError {
    /// Katz's series diverges: alpha must stay below 1 / lambda_max.
    #[error("Katz alpha {alpha} is not below 1 / lambda_max = {limit}")]
    KatzDiverges {
        /// The alpha asked for.
        alpha: f64,
        /// 1 / lambda_max of the graph.
        limit: f64,
    },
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
    /// Component `c`'s nodes, ascending, are `members[component_start[c]..component_start[c + 1]]`.
    members: Vec<usize>,
    component_start: Vec<usize>,
    component_size: Vec<usize>,
    degree: Vec<f64>,
    /// One node's edges while the layout sorts them; the nodes a component search has seen.
    row: Vec<(usize, Link)>,
    seen: Vec<bool>,
}

/// The buffers of the measures, kept from one graph to the next: once they have seen the
/// largest graph, computing the measures allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    /// Brandes' work of each thread, and which thread ran each source.
    parts: [Part; 2],
    owner: Vec<usize>,
    lanczos: Lanczos,
    /// The component the eigenvector is solving, in its own numbering.
    component: ComponentRows,
    /// Vectors of the Katz iteration, and row 2 of the adjacency's square for the power measure.
    vectors: [Vec<f64>; 3],
    touched: Vec<usize>,
}

/// Where [`Analysis::measures_into`] writes: one entry per node in each.
#[derive(Debug)]
pub struct Measures<'a> {
    /// Closeness, 1/m.
    pub closeness: &'a mut [f64],
    /// Betweenness, a share of the component's pairs.
    pub betweenness: &'a mut [f64],
    /// Eigenvector centrality.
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
    /// `[n, n]`: row `s`, every node's dependency on source `s`, for the sources it ran.
    dependency: Vec<f64>,
}

impl Analysis {
    /// Lays out `g` (see [`Analysis::lay_out`]).
    pub fn new(g: &SceneGraph) -> Self {
        let mut a = Analysis::default();
        a.lay_out(g);
        a
    }

    /// Lays out `g` in place of the last graph, reusing the buffers: adjacency rows sorted by
    /// neighbour (so every sum runs in the same order on every path), connected components,
    /// weighted degrees `sum_j w_ij`.
    pub fn lay_out(&mut self, g: &SceneGraph) {
        let n = g.node_count();
        self.start.clear();
        self.target.clear();
        self.length.clear();
        self.weight.clear();
        self.degree.clear();
        self.degree.resize(n, 0.0);
        for v in 0..n {
            self.start.push(self.target.len());
            self.row.clear();
            self.row.extend(g.edges(NodeIndex::new(v)).map(|e| (e.target().index(), *e.weight())));
            self.row.sort_unstable_by_key(|(u, _)| *u);
            for &(u, link) in &self.row {
                self.target.push(u);
                self.length.push(link.length);
                self.weight.push(link.weight);
                self.degree[v] += link.weight;
            }
        }
        self.start.push(self.target.len());
        self.normalised.clear();
        for v in 0..n {
            for e in self.edges(v) {
                self.normalised.push(self.weight[e] / (self.degree[v] * self.degree[self.target[e]]).sqrt());
            }
        }
        self.find_components();
        self.component_size.clear();
        self.component_size.resize(n, 1);
        for c in 0..self.component_start.len() - 1 {
            let members = self.component_start[c]..self.component_start[c + 1];
            for k in members.clone() {
                self.component_size[self.members[k]] = members.len();
            }
        }
    }

    fn nodes(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    fn edges(&self, v: usize) -> std::ops::Range<usize> {
        self.start[v]..self.start[v + 1]
    }

    /// Breadth-first search from each node not yet seen, in node order.
    fn find_components(&mut self) {
        let n = self.nodes();
        self.seen.clear();
        self.seen.resize(n, false);
        self.members.clear();
        self.component_start.clear();
        for first in 0..n {
            if self.seen[first] {
                continue;
            }
            self.seen[first] = true;
            let begin = self.members.len();
            self.component_start.push(begin);
            self.members.push(first);
            let mut k = begin;
            while k < self.members.len() {
                let v = self.members[k];
                k += 1;
                for e in self.start[v]..self.start[v + 1] {
                    let u = self.target[e];
                    if !self.seen[u] {
                        self.seen[u] = true;
                        self.members.push(u);
                    }
                }
            }
            self.members[begin..].sort_unstable();
        }
        self.component_start.push(self.members.len());
    }

    /// Connected components as lists of node indices, in order of their smallest node.
    pub fn components(&self) -> impl Iterator<Item = &[usize]> {
        self.component_start.windows(2).map(|w| &self.members[w[0]..w[1]])
    }

    /// Weighted degrees `sum_j w_ij`.
    pub fn weighted_degree(&self) -> &[f64] {
        &self.degree
    }

    /// Closeness and betweenness, new vectors (see [`Analysis::closeness_betweenness_into`]).
    pub fn closeness_betweenness(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.nodes();
        let (mut closeness, mut betweenness) = (vec![0.0; n], vec![0.0; n]);
        self.closeness_betweenness_into(&mut Scratch::default(), &mut closeness, &mut betweenness);
        (closeness, betweenness)
    }

    /// Closeness and betweenness from one pass of Brandes' algorithm with Dijkstra on edge
    /// lengths, into `closeness` and `betweenness` (one entry per node).
    ///
    /// - Closeness of `i` in a component of `c` nodes: `(c - 1) / sum_j dist(i, j)` over the
    ///   nodes it reaches (1/m), with the sum floored at 0.1 m per reached node so coincident
    ///   agents stay finite; 0 for an isolated node.
    /// - Betweenness: the share of shortest paths between other pairs of its component that pass
    ///   through `i` (Brandes 2001), normalised by the `(c - 1)(c - 2) / 2` pairs, so the centre
    ///   of a star is 1; 0 in components of fewer than 3 nodes.
    ///
    /// Graphs of [`PARALLEL_NODES`] nodes or more share the sources with the process's shared
    /// helper thread ([`crate::helper::shared`]) when it is free. Each source's dependencies
    /// are kept apart and summed in source order, so the numbers do not depend on which thread
    /// ran which source.
    pub fn closeness_betweenness_into(&self, scratch: &mut Scratch, closeness: &mut [f64], betweenness: &mut [f64]) {
        let next = AtomicUsize::new(0);
        let [first, second] = &mut scratch.parts;
        let parallel = self.nodes() >= PARALLEL_NODES;
        crate::helper::join_shared(parallel, || self.paths_while(&next, first), || self.paths_while(&next, second));
        self.combine_parts(&scratch.parts, &mut scratch.owner, closeness, betweenness);
    }

    /// Every measure but the degree, as [`Analysis::closeness_betweenness_into`],
    /// [`Analysis::eigenvector_into`], [`Analysis::power_into`] and
    /// [`Analysis::katz_below_one_into`] give them (the same numbers), on two threads for graphs
    /// of [`PARALLEL_NODES`] nodes or more when the shared helper is free: one computes the
    /// eigenvector, the other power and Katz, and then both take Brandes' sources one at a time
    /// until none is left, so the two finish together whatever the measures cost.
    pub fn measures_into(&self, katz_alpha: f64, scratch: &mut Scratch, out: Measures<'_>) {
        let next = AtomicUsize::new(0);
        let Scratch { parts: [first, second], lanczos, component, vectors: [ones_plus, y, row2], touched, .. } =
            scratch;
        let Measures { closeness, betweenness, eigenvector, power, katz } = out;
        let part_one = || {
            self.eigenvector_with(lanczos, component, eigenvector);
            self.paths_while(&next, first);
        };
        let part_two = || {
            self.power_with(row2, touched, power);
            self.katz_with(katz_alpha, ones_plus, y, katz);
            self.paths_while(&next, second);
        };
        crate::helper::join_shared(self.nodes() >= PARALLEL_NODES, part_one, part_two);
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
            let row = &part.dependency[s * n..(s + 1) * n];
            betweenness[..n].iter_mut().zip(row).for_each(|(b, d)| *b += d);
        }
        for (v, b) in betweenness[..n].iter_mut().enumerate() {
            let c = self.component_size[v] as f64;
            // Each unordered pair was counted from both ends.
            *b = if c >= 3.0 { *b / 2.0 / ((c - 1.0) * (c - 2.0) / 2.0) } else { 0.0 };
        }
    }

    /// Runs Brandes' algorithm from the sources `next` hands out (one at a time, until every
    /// node has been one) into `part`: each source's closeness and every node's dependency on it.
    fn paths_while(&self, next: &AtomicUsize, part: &mut Part) {
        let n = self.nodes();
        let Part { paths, sources, closeness, dependency } = part;
        sources.clear();
        // Room for every source: how many this part gets varies from step to step.
        sources.reserve(n);
        closeness.resize(n, 0.0);
        dependency.resize(n * n, 0.0);
        paths.reset(n, self.target.len());
        loop {
            // Relaxed: the counter only hands out distinct indices; the join orders the results.
            let s = next.fetch_add(1, Ordering::Relaxed);
            if s >= n {
                break;
            }
            sources.push(s);
            let row = &mut dependency[s * n..(s + 1) * n];
            row.fill(0.0);
            closeness[s] = 0.0;
            if self.component_size[s] < 2 {
                continue;
            }
            paths.run(self, s);
            let reached = paths.order.len() - 1;
            let total: f64 = paths.order.iter().map(|&v| paths.dist[v]).sum();
            closeness[s] = reached as f64 / total.max(0.1 * reached as f64);
            paths.accumulate(self, s, row);
        }
    }

    /// Eigenvector centrality, a new vector (see [`Analysis::eigenvector_into`]).
    pub fn eigenvector(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.nodes()];
        self.eigenvector_into(&mut Scratch::default(), &mut out);
        out
    }

    /// Eigenvector centrality per component into `out`: the principal eigenvector of the tie
    /// strengths `W`, scaled so the component's most central node is 1; 0 for an isolated node.
    ///
    /// Solved per component by Lanczos with full reorthogonalisation ([`principal_eigenvector`]),
    /// which converges to a residual tolerance and is exact once its Krylov space spans the
    /// component. A fixed number of power iterations is not enough: on a lane whose ties weaken
    /// slowly the two largest eigenvalues are `O(1 / n^2)` apart, and 300 iterations left errors
    /// of 0.1 at 40 vehicles.
    pub fn eigenvector_into(&self, scratch: &mut Scratch, out: &mut [f64]) {
        self.eigenvector_with(&mut scratch.lanczos, &mut scratch.component, out);
    }

    /// [`Analysis::eigenvector_into`] with its own buffers.
    fn eigenvector_with(&self, lanczos: &mut Lanczos, rows: &mut ComponentRows, out: &mut [f64]) {
        let n = self.nodes();
        out[..n].fill(0.0);
        let ComponentRows { local, start, arcs } = rows;
        local.clear();
        local.resize(n, usize::MAX);
        for c in self.components().filter(|c| c.len() > 1) {
            for (k, &v) in c.iter().enumerate() {
                local[v] = k;
            }
            start.clear();
            arcs.clear();
            arcs.reserve(self.target.len());
            for &v in c {
                start.push(arcs.len());
                arcs.extend(self.edges(v).map(|e| (local[self.target[e]], self.weight[e])));
            }
            start.push(arcs.len());
            let product = |x: &[f64], y: &mut [f64]| {
                for (k, y) in y.iter_mut().enumerate() {
                    *y = arcs[start[k]..start[k + 1]].iter().map(|&(u, w)| w * x[u]).sum();
                }
            };
            let x = principal_eigenvector(c.len(), product, lanczos);
            for (k, &v) in c.iter().enumerate() {
                out[v] = x[k];
            }
        }
    }

    /// `y = A x` for the normalised adjacency `A`.
    fn normalised_product(&self, x: &[f64], y: &mut [f64]) {
        for (v, y) in y.iter_mut().enumerate() {
            *y = self.edges(v).map(|e| self.normalised[e] * x[self.target[e]]).sum();
        }
    }

    /// The largest eigenvalue of the normalised adjacency (1 for any graph with an edge, 0
    /// without), by power iteration.
    pub fn normalised_lambda_max(&self) -> f64 {
        if self.target.is_empty() {
            return 0.0;
        }
        let mut x = vec![1.0; self.nodes()];
        let mut y = vec![0.0; self.nodes()];
        let mut lambda = 0.0;
        for _ in 0..MAX_ITERATIONS {
            self.normalised_product(&x, &mut y);
            let norm = y.iter().map(|v| v * v).sum::<f64>().sqrt();
            let xnorm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
            if norm == 0.0 {
                return 0.0;
            }
            let next = norm / xnorm;
            x.iter_mut().zip(&y).for_each(|(x, y)| *x = y / norm);
            if (next - lambda).abs() < TOLERANCE {
                return next;
            }
            lambda = next;
        }
        lambda
    }

    /// Katz centrality on the normalised adjacency `A`: `x = sum_{k >= 1} alpha^k A^k 1`, by the
    /// fixed point `x = alpha A (1 + x)`.
    ///
    /// # Errors
    /// [`CentralityError::KatzDiverges`] when `alpha >= 1 / lambda_max(A)`, where the series has
    /// no limit.
    pub fn katz(&self, alpha: f64) -> Result<Vec<f64>, CentralityError> {
        let lambda = self.normalised_lambda_max();
        if lambda > 0.0 && alpha * lambda >= 1.0 - 1e-12 {
            return Err(CentralityError::KatzDiverges { alpha, limit: 1.0 / lambda });
        }
        Ok(self.katz_below_one(alpha))
    }

    /// Katz centrality for an `alpha` in [0, 1), a new vector (see
    /// [`Analysis::katz_below_one_into`]).
    pub fn katz_below_one(&self, alpha: f64) -> Vec<f64> {
        let mut out = vec![0.0; self.nodes()];
        self.katz_below_one_into(alpha, &mut Scratch::default(), &mut out);
        out
    }

    /// Katz centrality for an `alpha` in [0, 1) into `out`: the normalised adjacency's
    /// lambda_max is at most 1, so such an alpha always converges and needs no eigenvalue
    /// estimate (which costs more than the centrality itself).
    ///
    /// # Panics
    /// In debug builds, when `alpha` is outside [0, 1).
    pub fn katz_below_one_into(&self, alpha: f64, scratch: &mut Scratch, out: &mut [f64]) {
        let [ones_plus, y, _] = &mut scratch.vectors;
        self.katz_with(alpha, ones_plus, y, out);
    }

    /// [`Analysis::katz_below_one_into`] with its own buffers.
    fn katz_with(&self, alpha: f64, ones_plus: &mut Vec<f64>, y: &mut Vec<f64>, out: &mut [f64]) {
        debug_assert!((0.0..1.0).contains(&alpha), "alpha {alpha} must be in [0, 1)");
        let n = self.nodes();
        let x = &mut out[..n];
        x.fill(0.0);
        ones_plus.resize(n, 0.0);
        y.resize(n, 0.0);
        let (ones_plus, y) = (&mut ones_plus[..n], &mut y[..n]);
        for _ in 0..MAX_ITERATIONS {
            ones_plus.iter_mut().zip(x.iter()).for_each(|(o, x)| *o = 1.0 + x);
            self.normalised_product(ones_plus, y);
            let mut change = 0.0f64;
            for (x, y) in x.iter_mut().zip(y.iter()) {
                let next = alpha * y;
                change = change.max((next - *x).abs());
                *x = next;
            }
            if change < TOLERANCE {
                break;
            }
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
            for e in self.edges(i) {
                let (k, aik) = (self.target[e], self.normalised[e]);
                for f in self.edges(k) {
                    let j = self.target[f];
                    if row2[j] == 0.0 {
                        touched.push(j);
                    }
                    row2[j] += aik * self.normalised[f];
                }
            }
            let a2 = row2[i];
            // (A^3)_ii = sum_j (A^2)_ij A_ji; (A^4)_ii = sum_j (A^2)_ij^2 (A symmetric).
            let a3: f64 = self.edges(i).map(|e| row2[self.target[e]] * self.normalised[e]).sum();
            let a4: f64 = touched.iter().map(|&j| row2[j] * row2[j]).sum();
            *out_i = a2 / 2.0 + a3 / 6.0 + a4 / 24.0;
            for &j in touched.iter() {
                row2[j] = 0.0;
            }
            touched.clear();
        }
    }
}

/// Graphs of at least this many nodes share Brandes' sources between two threads:
/// below it, waking the helper costs more than half the work.
const PARALLEL_NODES: usize = 48;

/// Two shortest paths whose lengths differ by at most this (metres) are taken as equally short.
const TIE_M: f64 = 1e-9;

/// The buffers of Brandes' algorithm from one source, sized once per graph and reused for every
/// source: Dijkstra's distances, path counts and predecessors, then the dependencies.
#[derive(Debug, Clone, Default)]
struct ShortestPaths {
    dist: Vec<f64>,
    /// Shortest paths from the source.
    sigma: Vec<f64>,
    delta: Vec<f64>,
    settled: Vec<bool>,
    /// Node `v`'s predecessors are `preds[start[v]..start[v] + pred_count[v]]`, with `start` the
    /// adjacency's row offsets: a predecessor is a neighbour, so a row has room for all of them.
    preds: Vec<usize>,
    pred_count: Vec<usize>,
    /// Nodes in the order Dijkstra settled them.
    order: Vec<usize>,
    heap: NodeHeap,
}

impl ShortestPaths {
    /// Sizes the buffers for a graph of `nodes` nodes and `arcs` directed edges.
    fn reset(&mut self, nodes: usize, arcs: usize) {
        self.dist.resize(nodes, f64::INFINITY);
        self.sigma.resize(nodes, 0.0);
        self.delta.resize(nodes, 0.0);
        self.settled.resize(nodes, false);
        self.preds.resize(arcs, 0);
        self.pred_count.resize(nodes, 0);
        self.order.clear();
        self.order.reserve(nodes);
        self.heap.reset(nodes);
    }

    /// Dijkstra from `s` on the edge lengths of `a`, counting shortest paths and keeping
    /// predecessors; nodes settle in the order of (distance, index).
    fn run(&mut self, a: &Analysis, s: usize) {
        let Self { dist, sigma, delta, settled, preds, pred_count, order, heap } = self;
        let (start, target, length) = (&a.start[..], &a.target[..], &a.length[..]);
        dist.fill(f64::INFINITY);
        sigma.fill(0.0);
        delta.fill(0.0);
        settled.fill(false);
        pred_count.fill(0);
        order.clear();
        dist[s] = 0.0;
        sigma[s] = 1.0;
        heap.push_or_decrease(s, 0.0);
        while let Some(v) = heap.pop() {
            settled[v] = true;
            order.push(v);
            let (d, paths) = (dist[v], sigma[v]);
            let row = start[v]..start[v + 1];
            for (&u, &len) in target[row.clone()].iter().zip(&length[row]) {
                let nd = d + len;
                let du = dist[u];
                // A settled node is at most `d` away, so it is never shortened, and the tie
                // branch skips it (only a zero-length edge could tie it).
                if nd < du - TIE_M {
                    dist[u] = nd;
                    sigma[u] = paths;
                    preds[start[u]] = v;
                    pred_count[u] = 1;
                    heap.push_or_decrease(u, nd);
                } else if (nd - du).abs() <= TIE_M && !settled[u] {
                    sigma[u] += paths;
                    preds[start[u] + pred_count[u]] = v;
                    pred_count[u] += 1;
                }
            }
        }
    }

    /// Adds every node's dependency on the source `s` (Brandes' back-propagation, from the
    /// farthest settled node in) to `betweenness`.
    fn accumulate(&mut self, a: &Analysis, s: usize, betweenness: &mut [f64]) {
        let Self { sigma, delta, preds, pred_count, order, .. } = self;
        for &w in order.iter().rev() {
            let first = a.start[w];
            let (paths, beyond) = (sigma[w], 1.0 + delta[w]);
            for &v in &preds[first..first + pred_count[w]] {
                delta[v] += sigma[v] / paths * beyond;
            }
            if w != s {
                betweenness[w] += delta[w];
            }
        }
    }
}

/// A binary min-heap of nodes keyed by `(distance, index)`, holding each node at most once: a
/// shorter distance moves a node up where it is (Dijkstra's decrease-key). Each entry carries
/// its distance, so sifting compares entries without looking the distances up.
#[derive(Debug, Clone, Default)]
struct NodeHeap {
    heap: Vec<(f64, usize)>,
    /// Where each node is in `heap`; `usize::MAX` when it is not there.
    position: Vec<usize>,
}

impl NodeHeap {
    /// Empties the heap for a graph of `nodes` nodes.
    fn reset(&mut self, nodes: usize) {
        self.heap.clear();
        self.heap.reserve(nodes);
        self.position.clear();
        self.position.resize(nodes, usize::MAX);
    }

    /// `(da, a) < (db, b)`, written out (distances are never NaN).
    fn less((da, a): (f64, usize), (db, b): (f64, usize)) -> bool {
        da < db || (da == db && a < b)
    }

    /// Inserts `v` at distance `d`, or moves it up after its distance fell to `d`.
    fn push_or_decrease(&mut self, v: usize, d: f64) {
        let at = match self.position[v] {
            usize::MAX => {
                self.heap.push((d, v));
                self.heap.len() - 1
            }
            at => at,
        };
        self.sift_up(at, (d, v));
    }

    /// Removes and returns the node of the least `(distance, index)`.
    fn pop(&mut self) -> Option<usize> {
        let (_, top) = *self.heap.first()?;
        let last = self.heap.pop()?;
        self.position[top] = usize::MAX;
        if !self.heap.is_empty() {
            self.sift_down(last);
        }
        Some(top)
    }

    /// Puts `entry` at `at` or above it, moving larger parents down.
    fn sift_up(&mut self, mut at: usize, entry: (f64, usize)) {
        while at > 0 {
            let parent = (at - 1) / 2;
            let p = self.heap[parent];
            if !Self::less(entry, p) {
                break;
            }
            self.heap[at] = p;
            self.position[p.1] = at;
            at = parent;
        }
        self.heap[at] = entry;
        self.position[entry.1] = at;
    }

    /// Puts `entry` at the root or below it, moving smaller children up.
    fn sift_down(&mut self, entry: (f64, usize)) {
        let len = self.heap.len();
        let mut at = 0;
        loop {
            let left = 2 * at + 1;
            if left >= len {
                break;
            }
            let right = left + 1;
            let child = if right < len && Self::less(self.heap[right], self.heap[left]) { right } else { left };
            let c = self.heap[child];
            if !Self::less(c, entry) {
                break;
            }
            self.heap[at] = c;
            self.position[c.1] = at;
            at = child;
        }
        self.heap[at] = entry;
        self.position[entry.1] = at;
    }
}

/// The principal eigenvector of a symmetric `n x n` matrix with non-negative entries whose
/// graph is connected (its Perron vector, unique and positive), given as the product
/// `product(x, y)`: `y = W x`. Scaled so its largest entry is 1; in `lz`'s buffers.
///
/// Lanczos from the uniform vector (which overlaps the Perron vector, as every positive vector
/// does), reorthogonalised twice against every earlier basis vector so the basis stays
/// orthonormal in floating point. After each step the tridiagonal `T` of the basis gives the
/// Ritz value `theta` (its largest eigenvalue, by multisection on Sturm counts) and its Ritz
/// vector `s` (by the three-term recurrence run from the last row up, the direction in which it
/// is stable for an extreme eigenvalue); the residual `||W x - theta x||` of `x = Q s` is
/// `beta |s_last|`. It stops when that residual is below [`EIGEN_TOLERANCE`] times `theta`, or
/// when the Krylov space is invariant (`beta` vanishes), at the latest after `n` steps, where
/// the space is the whole component and the answer exact. The residual is tested every
/// [`CHECK_EVERY`] steps.
fn principal_eigenvector(n: usize, product: impl Fn(&[f64], &mut [f64]), lz: &mut Lanczos) -> &[f64] {
    let Lanczos { basis, alpha, beta, w, ritz, x } = lz;
    basis.clear();
    // Room for every step the component can take, so the steps never reallocate.
    basis.reserve(n * n);
    alpha.clear();
    alpha.reserve(n);
    beta.clear();
    beta.reserve(n);
    ritz.reserve(n);
    w.clear();
    w.resize(n, 0.0);
    basis.extend(std::iter::repeat_n(1.0 / (n as f64).sqrt(), n));
    ritz.clear();
    ritz.push(1.0);
    for j in 0..n {
        product(&basis[j * n..(j + 1) * n], w);
        alpha.push(dot(w, &basis[j * n..(j + 1) * n]));
        for _ in 0..2 {
            for i in 0..=j {
                let q = &basis[i * n..(i + 1) * n];
                let c = dot(w, q);
                w.iter_mut().zip(q).for_each(|(w, q)| *w -= c * q);
            }
        }
        let b = dot(w, w).sqrt();
        let scale = alpha.iter().chain(beta.iter()).fold(0.0f64, |m, v| m.max(v.abs()));
        let invariant = b <= f64::EPSILON * scale;
        if j + 1 == n || invariant || j % CHECK_EVERY == CHECK_EVERY - 1 {
            let theta = largest_eigenvalue(alpha, beta);
            ritz_vector(alpha, beta, theta, ritz);
            let residual = b * ritz[j].abs();
            if j + 1 == n || invariant || residual <= EIGEN_TOLERANCE * scale.max(theta.abs()) {
                break;
            }
        }
        beta.push(b);
        basis.extend(w.iter().map(|w| w / b));
    }
    x.clear();
    x.resize(n, 0.0);
    for (i, s) in ritz.iter().enumerate() {
        x.iter_mut().zip(&basis[i * n..(i + 1) * n]).for_each(|(x, q)| *x += s * q);
    }
    // The Perron vector has one sign; rounding may leave entries near zero on the other side.
    let sign = if x.iter().sum::<f64>() < 0.0 { -1.0 } else { 1.0 };
    x.iter_mut().for_each(|v| *v = (*v * sign).max(0.0));
    let max = x.iter().copied().fold(0.0, f64::max);
    if max > 0.0 {
        x.iter_mut().for_each(|v| *v /= max);
    }
    x
}

/// One component's tie strengths as compressed rows in the component's own numbering (its
/// nodes ascending), so the eigenvector's products read one array.
#[derive(Debug, Clone, Default)]
struct ComponentRows {
    /// Each node's index inside its component.
    local: Vec<usize>,
    /// Row `k` is `arcs[start[k]..start[k + 1]]`: each neighbour's index in the component and
    /// the tie strength, in the adjacency's neighbour order.
    start: Vec<usize>,
    arcs: Vec<(usize, f64)>,
}

/// The buffers of [`principal_eigenvector`]: the Krylov basis (`[steps, n]`), the tridiagonal's
/// diagonal and off-diagonal, the next direction, the Ritz vector and the answer.
#[derive(Debug, Clone, Default)]
struct Lanczos {
    basis: Vec<f64>,
    alpha: Vec<f64>,
    beta: Vec<f64>,
    w: Vec<f64>,
    ritz: Vec<f64>,
    x: Vec<f64>,
}

/// Lanczos steps between two convergence tests: a test (the Ritz value by bisection) costs more
/// than a step, and a few steps past convergence only make the answer more exact.
const CHECK_EVERY: usize = 4;

/// Relative residual at which the principal eigenvector is taken as converged: the eigenvector's
/// error is about the residual over the spectral gap, far below the f32 the features keep.
const EIGEN_TOLERANCE: f64 = 1e-13;

/// `a . b`, in four interleaved partial sums so the compiler can use vector lanes.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 4];
    let (a4, b4) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = a4.remainder().iter().zip(b4.remainder()).map(|(a, b)| a * b).sum();
    for (a, b) in a4.zip(b4) {
        for k in 0..4 {
            lanes[k] += a[k] * b[k];
        }
    }
    (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]) + tail
}

/// Shifts tried at once by [`largest_eigenvalue`]: each pass over the tridiagonal cuts the
/// interval into nine, and the eight shifts' recurrences run side by side in vector lanes.
const SHIFTS: usize = 8;

/// For each shift `x[i]`, how many eigenvalues of the symmetric tridiagonal (diagonal `alpha`,
/// off-diagonal `beta`) are below it: the negative pivots of the LDL^T factorisation of
/// `T - x I` (Sturm).
fn eigenvalues_below(alpha: &[f64], beta: &[f64], x: &[f64; SHIFTS]) -> [usize; SHIFTS] {
    let mut count = [0; SHIFTS];
    let mut d = [1.0f64; SHIFTS];
    for (k, a) in alpha.iter().enumerate() {
        let b2 = if k == 0 { 0.0 } else { beta[k - 1] * beta[k - 1] };
        for ((d, c), x) in d.iter_mut().zip(&mut count).zip(x) {
            let pivot = a - x - b2 / *d;
            *d = if pivot == 0.0 { f64::MIN_POSITIVE } else { pivot };
            *c += usize::from(*d < 0.0);
        }
    }
    count
}

/// The largest eigenvalue of the symmetric tridiagonal, by multisection ([`SHIFTS`] Sturm
/// counts a pass) inside its Gershgorin interval, to the resolution of f64.
fn largest_eigenvalue(alpha: &[f64], beta: &[f64]) -> f64 {
    let off = |k: usize| beta.get(k).map_or(0.0, |b| b.abs()) + if k > 0 { beta[k - 1].abs() } else { 0.0 };
    let mut lo = (0..alpha.len()).map(|k| alpha[k] - off(k)).fold(f64::INFINITY, f64::min);
    let mut hi = (0..alpha.len()).map(|k| alpha[k] + off(k)).fold(f64::NEG_INFINITY, f64::max);
    let all = alpha.len();
    while hi - lo > 2.0 * f64::EPSILON * hi.abs().max(lo.abs()) + f64::MIN_POSITIVE {
        let step = (hi - lo) / (SHIFTS + 1) as f64;
        let x: [f64; SHIFTS] = std::array::from_fn(|i| lo + step * (i + 1) as f64);
        // The largest eigenvalue is below the first shift that has every eigenvalue below it.
        let (below, above) = match eigenvalues_below(alpha, beta, &x).iter().position(|&c| c == all) {
            Some(0) => (lo, x[0]),
            Some(i) => (x[i - 1], x[i]),
            None => (x[SHIFTS - 1], hi),
        };
        if below <= lo && above >= hi {
            break;
        }
        (lo, hi) = (below.max(lo), above.min(hi));
    }
    0.5 * (lo + hi)
}

/// The unit eigenvector of the symmetric tridiagonal for its eigenvalue `theta`, from the last
/// row up: `s_last = 1`, then each row `beta_{k-1} s_{k-1} + alpha_k s_k + beta_k s_{k+1} =
/// theta s_k` gives `s_{k-1}`. Rescaled as it grows so it cannot overflow. Into `s`.
fn ritz_vector(alpha: &[f64], beta: &[f64], theta: f64, s: &mut Vec<f64>) {
    let m = alpha.len();
    s.clear();
    s.resize(m, 0.0);
    s[m - 1] = 1.0;
    for k in (1..m).rev() {
        let next = if k + 1 < m { beta[k] * s[k + 1] } else { 0.0 };
        s[k - 1] = ((theta - alpha[k]) * s[k] - next) / beta[k - 1];
        if s[k - 1].abs() > 1e150 {
            s.iter_mut().for_each(|v| *v *= 1e-150);
        }
    }
    let norm = dot(s, s).sqrt();
    s.iter_mut().for_each(|v| *v /= norm);
}

/// Iterations of the power methods at most, and their tolerance on the max-norm change of the
/// normalised vector (results are stored as f32, whose resolution is about 1e-7).
const MAX_ITERATIONS: usize = 300;
const TOLERANCE: f64 = 1e-8;

#[cfg(test)]
mod tests {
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

    /// A star, centre 0 and leaves 1..=3 at 1 m: the centre lies on all 3 leaf-to-leaf paths
    /// (betweenness 3 / 3 = 1); its closeness is 3 / (1 + 1 + 1) = 1, a leaf's 3 / (1 + 2 + 2)
    /// = 0.6. The principal eigenvector of a star is (sqrt 3, 1, 1, 1): leaves 1 / sqrt 3.
    #[test]
    fn a_star_has_the_textbook_centralities() {
        let g = graph(4, &[(0, 1, 1.0), (0, 2, 1.0), (0, 3, 1.0)]);
        let (c, b) = Analysis::new(&g).closeness_betweenness();
        assert!(close(b[0], 1.0) && close(b[1], 0.0), "{b:?}");
        assert!(close(c[0], 1.0) && close(c[1], 0.6), "{c:?}");
        let e = Analysis::new(&g).eigenvector();
        assert!(close(e[0], 1.0) && (e[1] - 1.0 / 3f64.sqrt()).abs() < 1e-6, "{e:?}");
    }

    /// A path a - b - c with edges of 1 m and 2 m: b lies on the only a-c path (betweenness 1);
    /// closeness a = 2 / (1 + 3), b = 2 / (1 + 2), c = 2 / (2 + 3).
    #[test]
    fn a_path_has_the_textbook_centralities() {
        let g = graph(3, &[(0, 1, 1.0), (1, 2, 2.0)]);
        let (c, b) = Analysis::new(&g).closeness_betweenness();
        assert!(close(b[1], 1.0) && close(b[0], 0.0) && close(b[2], 0.0), "{b:?}");
        assert!(close(c[0], 0.5) && close(c[1], 2.0 / 3.0) && close(c[2], 0.4), "{c:?}");
    }

    /// Two equal shortest paths 0-1-3 and 0-2-3 share the pair (0, 3): nodes 1 and 2 each carry
    /// half of it, 0.5 / ((4 - 1)(4 - 2) / 2) = 1/6.
    #[test]
    fn equal_shortest_paths_share_betweenness() {
        let g = graph(4, &[(0, 1, 1.0), (0, 2, 1.0), (1, 3, 1.0), (2, 3, 1.0)]);
        let (_, b) = Analysis::new(&g).closeness_betweenness();
        assert!(close(b[1], 1.0 / 6.0) && close(b[2], 1.0 / 6.0), "{b:?}");
    }

    #[test]
    fn an_isolated_node_has_zero_everywhere() {
        let g = graph(1, &[]);
        let (c, b) = Analysis::new(&g).closeness_betweenness();
        assert_eq!((c[0], b[0]), (0.0, 0.0));
        assert_eq!(Analysis::new(&g).eigenvector()[0], 0.0);
        assert_eq!(Analysis::new(&g).power()[0], 0.0);
        assert_eq!(Analysis::new(&g).katz(0.5).unwrap()[0], 0.0);
    }

    /// Two nodes: A = [[0, 1], [1, 0]], so A^2 = A^4 = I and A^3 = A; power = 1/2 + 1/24 =
    /// 0.5417, within 0.01 of the exact cosh(1) - 1 = 0.5431.
    #[test]
    fn power_centrality_of_a_pair() {
        let p = Analysis::new(&graph(2, &[(0, 1, 5.0)])).power();
        assert!(close(p[0], 0.5 + 1.0 / 24.0), "{p:?}");
        assert!((p[0] - (1f64.cosh() - 1.0)).abs() < 0.01);
    }

    /// Katz on a pair with alpha 0.5: x = alpha A (1 + x) gives x = 0.5 (1 + x), so x = 1.
    /// lambda_max of the normalised adjacency is 1, so alpha = 1 and beyond are refused.
    #[test]
    fn katz_converges_below_one_over_lambda_max_and_refuses_beyond() {
        let g = graph(2, &[(0, 1, 5.0)]);
        let x = Analysis::new(&g).katz(0.5).unwrap();
        assert!(close(x[0], 1.0) && close(x[1], 1.0), "{x:?}");
        assert!(close(Analysis::new(&g).normalised_lambda_max(), 1.0));
        for alpha in [1.0, 1.5] {
            assert!(matches!(Analysis::new(&g).katz(alpha), Err(CentralityError::KatzDiverges { .. })));
        }
    }

    /// The tridiagonal of zeros and ones has the eigenvalues `2 cos(k pi / (m + 1))`; the
    /// multisection finds the largest to a few ulps, at every size from one to a hundred.
    #[test]
    fn the_largest_eigenvalue_of_a_tridiagonal_is_found_to_the_last_bits() {
        for m in 1..=100usize {
            let (alpha, beta) = (vec![0.0; m], vec![1.0; m.saturating_sub(1)]);
            let exact = 2.0 * (std::f64::consts::PI / (m + 1) as f64).cos();
            let found = largest_eigenvalue(&alpha, &beta);
            assert!(
                (found - exact).abs() <= 8.0 * f64::EPSILON * exact.abs().max(1.0),
                "m {m}: {found} against {exact}"
            );
        }
        // A shifted diagonal and off-diagonals of either sign.
        let (alpha, beta) = ([3.0, 3.0, 3.0], [-1.0, 1.0]);
        assert!((largest_eigenvalue(&alpha, &beta) - (3.0 + 2f64.sqrt())).abs() < 1e-14);
    }

    /// A uniform path of `n` nodes has the closed-form principal eigenvector
    /// `x_k = sin(pi k / (n + 1))`, k = 1..n, with the gap between its two largest eigenvalues
    /// shrinking as `1 / n^2`: at n = 60 a fixed 300 power iterations stop far from it.
    #[test]
    fn a_long_uniform_path_has_the_closed_form_eigenvector() {
        for n in [40usize, 60, 120] {
            let edges: Vec<(usize, usize, f64)> = (0..n - 1).map(|k| (k, k + 1, 20.0)).collect();
            let mut g = graph(n, &edges);
            g.edge_weights_mut().for_each(|l| l.weight = 1.0 / 3.0);
            let e = Analysis::new(&g).eigenvector();
            let peak = (1..=n).map(|k| (std::f64::consts::PI * k as f64 / (n + 1) as f64).sin()).fold(0.0, f64::max);
            for (k, x) in e.iter().enumerate() {
                let exact = (std::f64::consts::PI * (k + 1) as f64 / (n + 1) as f64).sin() / peak;
                assert!((x - exact).abs() < 1e-6, "n {n}, node {k}: {x} against {exact}");
            }
        }
    }

    /// The dominant eigenvector of a dense symmetric matrix by cyclic Jacobi rotations: an
    /// independent method (no Krylov space, no power iteration) to check against.
    fn jacobi_principal(mut a: Vec<Vec<f64>>) -> Vec<f64> {
        let n = a.len();
        let mut v: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| f64::from(u8::from(i == j))).collect()).collect();
        for _ in 0..100 {
            let off: f64 = (0..n)
                .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
                .map(|(i, j)| a[i][j] * a[i][j])
                .sum();
            if off < 1e-28 {
                break;
            }
            for p in 0..n {
                for q in p + 1..n {
                    if a[p][q].abs() < 1e-300 {
                        continue;
                    }
                    let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                    let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                    let t = if theta == 0.0 { 1.0 } else { t };
                    let (c, s) = (1.0 / (t * t + 1.0).sqrt(), t / (t * t + 1.0).sqrt());
                    for row in a.iter_mut() {
                        let (akp, akq) = (row[p], row[q]);
                        row[p] = c * akp - s * akq;
                        row[q] = s * akp + c * akq;
                    }
                    let (top, bottom) = a.split_at_mut(q);
                    for (apk, aqk) in top[p].iter_mut().zip(bottom[0].iter_mut()) {
                        let (x, y) = (*apk, *aqk);
                        *apk = c * x - s * y;
                        *aqk = s * x + c * y;
                    }
                    for row in v.iter_mut() {
                        let (vp, vq) = (row[p], row[q]);
                        row[p] = c * vp - s * vq;
                        row[q] = s * vp + c * vq;
                    }
                }
            }
        }
        let top = (0..n).max_by(|&i, &j| a[i][i].total_cmp(&a[j][j])).unwrap_or(0);
        let x: Vec<f64> = v.iter().map(|row| row[top].abs()).collect();
        let max = x.iter().copied().fold(0.0, f64::max);
        x.into_iter().map(|x| x / max).collect()
    }

    /// The case found by an independent implementation: one lane of `n` vehicles at
    /// `s_k = 20 k + 0.002 k^2` m, ties weakening along it. A fixed 300 power iterations were
    /// 0.10 off at n = 40 and 0.24 at n = 60.
    #[test]
    fn a_lane_with_weakening_ties_matches_an_independent_eigensolver() {
        for n in [40usize, 60] {
            let s: Vec<f64> = (0..n).map(|k| 20.0 * k as f64 + 0.002 * (k * k) as f64).collect();
            let mut g = SceneGraph::new_undirected();
            let mut dense = vec![vec![0.0; n]; n];
            for _ in 0..n {
                g.add_node(());
            }
            for a in 0..n {
                for b in a + 1..n {
                    let d = s[b] - s[a];
                    if d < 30.0 {
                        let w = 1.0 - d / 30.0;
                        g.add_edge(NodeIndex::new(a), NodeIndex::new(b), Link { length: d, weight: w });
                        dense[a][b] = w;
                        dense[b][a] = w;
                    }
                }
            }
            let got = Analysis::new(&g).eigenvector();
            let want = jacobi_principal(dense);
            let worst = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(worst < 1e-6, "n {n}: worst difference {worst}");
        }
    }

    /// All measures at once (on two threads for large graphs) are bit for bit the measures one
    /// by one, below and above [`PARALLEL_NODES`], and the paths on one thread give the same
    /// sums as on two.
    #[test]
    fn all_measures_at_once_are_the_measures_one_by_one() {
        for n in [5, 60] {
            let edges: Vec<(usize, usize, f64)> = (0..n)
                .flat_map(|a| (a + 1..n.min(a + 4)).map(move |b| (a, b, 7.0 + ((a * 7 + b * 3) % 11) as f64)))
                .collect();
            let a = Analysis::new(&graph(n, &edges));
            let (closeness, betweenness) = a.closeness_betweenness();
            // With the shared helper held here, every source runs on this thread: the same sums.
            let one_thread = {
                let _held = crate::helper::shared();
                a.closeness_betweenness()
            };
            assert_eq!(one_thread, (closeness.clone(), betweenness.clone()), "{n} nodes, one thread");
            let one_by_one = [closeness, betweenness, a.eigenvector(), a.power(), a.katz_below_one(0.5)];
            let mut at_once: [Vec<f64>; 5] = std::array::from_fn(|_| vec![0.0; n]);
            let [closeness, betweenness, eigenvector, power, katz] = &mut at_once;
            a.measures_into(
                0.5,
                &mut Scratch::default(),
                Measures { closeness, betweenness, eigenvector, power, katz },
            );
            assert_eq!(at_once, one_by_one, "{n} nodes");
        }
    }

    #[test]
    fn components_are_found() {
        let g = graph(5, &[(0, 1, 1.0), (3, 4, 1.0)]);
        assert_eq!(Analysis::new(&g).components().collect::<Vec<_>>(), [&[0, 1][..], &[2], &[3, 4]]);
    }
}
