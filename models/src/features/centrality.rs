//! Graph centralities that petgraph does not provide, on a weighted undirected graph.
//!
//! The graph of a step is a [`SceneGraph`]: a petgraph `UnGraph` whose edges carry a [`Link`]
//! (length in metres for shortest paths, tie strength in (0, 1] for the spectral measures).
//! [`Analysis::new`] lays it out once (compressed adjacency rows in a fixed neighbour order,
//! components, weighted degrees) and every measure reads that layout. Results are per node, in
//! node-index order, in f64.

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

/// A scene graph laid out for the measures: built once per step, read by each of them.
pub struct Analysis {
    /// Row `v` of the adjacency is `start[v]..start[v + 1]` in `target`, `length`, `weight`.
    start: Vec<usize>,
    target: Vec<usize>,
    length: Vec<f64>,
    weight: Vec<f64>,
    components: Vec<Vec<usize>>,
    component_size: Vec<usize>,
    degree: Vec<f64>,
}

impl Analysis {
    /// Lays out `g`: adjacency rows sorted by neighbour (so every sum runs in the same order on
    /// every path), connected components, weighted degrees `sum_j w_ij`.
    pub fn new(g: &SceneGraph) -> Self {
        let n = g.node_count();
        let mut a = Analysis {
            start: Vec::with_capacity(n + 1),
            target: Vec::new(),
            length: Vec::new(),
            weight: Vec::new(),
            components: Vec::new(),
            component_size: vec![1; n],
            degree: vec![0.0; n],
        };
        for v in 0..n {
            a.start.push(a.target.len());
            let mut edges: Vec<(usize, Link)> =
                g.edges(NodeIndex::new(v)).map(|e| (e.target().index(), *e.weight())).collect();
            edges.sort_by_key(|(u, _)| *u);
            for (u, link) in edges {
                a.target.push(u);
                a.length.push(link.length);
                a.weight.push(link.weight);
                a.degree[v] += link.weight;
            }
        }
        a.start.push(a.target.len());
        a.components = a.find_components();
        for c in &a.components {
            for &v in c {
                a.component_size[v] = c.len();
            }
        }
        a
    }

    fn nodes(&self) -> usize {
        self.start.len() - 1
    }

    fn edges(&self, v: usize) -> std::ops::Range<usize> {
        self.start[v]..self.start[v + 1]
    }

    fn find_components(&self) -> Vec<Vec<usize>> {
        let n = self.nodes();
        let mut seen = vec![false; n];
        let mut out = Vec::new();
        for first in 0..n {
            if seen[first] {
                continue;
            }
            seen[first] = true;
            let mut members = vec![first];
            let mut k = 0;
            while k < members.len() {
                let v = members[k];
                k += 1;
                for e in self.edges(v) {
                    let u = self.target[e];
                    if !seen[u] {
                        seen[u] = true;
                        members.push(u);
                    }
                }
            }
            members.sort_unstable();
            out.push(members);
        }
        out
    }

    /// Connected components as lists of node indices, in order of their smallest node.
    pub fn components(&self) -> &[Vec<usize>] {
        &self.components
    }

    /// Weighted degrees `sum_j w_ij`.
    pub fn weighted_degree(&self) -> &[f64] {
        &self.degree
    }

    /// Closeness and betweenness from one pass of Brandes' algorithm with Dijkstra on edge
    /// lengths.
    ///
    /// - Closeness of `i` in a component of `c` nodes: `(c - 1) / sum_j dist(i, j)` over the
    ///   nodes it reaches (1/m), with the sum floored at 0.1 m per reached node so coincident
    ///   agents stay finite; 0 for an isolated node.
    /// - Betweenness: the share of shortest paths between other pairs of its component that pass
    ///   through `i` (Brandes 2001), normalised by the `(c - 1)(c - 2) / 2` pairs, so the centre
    ///   of a star is 1; 0 in components of fewer than 3 nodes.
    pub fn closeness_betweenness(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.nodes();
        let mut closeness = vec![0.0; n];
        let mut betweenness = vec![0.0; n];
        let mut dist = vec![f64::INFINITY; n];
        let mut sigma = vec![0.0f64; n];
        let mut delta = vec![0.0f64; n];
        let mut preds: Vec<Vec<usize>> = vec![Vec::new(); n];
        let mut order: Vec<usize> = Vec::with_capacity(n);
        let mut heap = std::collections::BinaryHeap::new();
        let mut settled = vec![false; n];
        const TIE: f64 = 1e-9;
        for s in 0..n {
            if self.component_size[s] < 2 {
                continue;
            }
            dist.fill(f64::INFINITY);
            sigma.fill(0.0);
            delta.fill(0.0);
            settled.fill(false);
            preds.iter_mut().for_each(Vec::clear);
            order.clear();
            dist[s] = 0.0;
            sigma[s] = 1.0;
            heap.push(std::cmp::Reverse((Ordered(0.0), s)));
            while let Some(std::cmp::Reverse((Ordered(d), v))) = heap.pop() {
                if settled[v] || d > dist[v] {
                    continue;
                }
                settled[v] = true;
                order.push(v);
                for e in self.edges(v) {
                    let u = self.target[e];
                    let nd = d + self.length[e];
                    if nd < dist[u] - TIE {
                        dist[u] = nd;
                        sigma[u] = sigma[v];
                        preds[u].clear();
                        preds[u].push(v);
                        heap.push(std::cmp::Reverse((Ordered(nd), u)));
                    } else if (nd - dist[u]).abs() <= TIE && !settled[u] && u != s {
                        sigma[u] += sigma[v];
                        preds[u].push(v);
                    }
                }
            }
            let reached = order.len() - 1;
            let total: f64 = order.iter().map(|&v| dist[v]).sum();
            closeness[s] = reached as f64 / total.max(0.1 * reached as f64);
            for &w in order.iter().rev() {
                for &v in &preds[w] {
                    delta[v] += sigma[v] / sigma[w] * (1.0 + delta[w]);
                }
                if w != s {
                    betweenness[w] += delta[w];
                }
            }
        }
        for (v, b) in betweenness.iter_mut().enumerate() {
            let c = self.component_size[v] as f64;
            // Each unordered pair was counted from both ends.
            *b = if c >= 3.0 { *b / 2.0 / ((c - 1.0) * (c - 2.0) / 2.0) } else { 0.0 };
        }
        (closeness, betweenness)
    }

    /// Eigenvector centrality per component: the principal eigenvector of the tie strengths `W`
    /// (power iteration on `W + I`, which has the same eigenvectors and converges on bipartite
    /// graphs too), scaled so the component's most central node is 1; 0 for an isolated node.
    pub fn eigenvector(&self) -> Vec<f64> {
        let n = self.nodes();
        let mut out = vec![0.0; n];
        let mut x: Vec<f64> = vec![1.0; n];
        let mut y = vec![0.0; n];
        for c in self.components.iter().filter(|c| c.len() > 1) {
            for _ in 0..MAX_ITERATIONS {
                for &v in c {
                    y[v] = x[v];
                    for e in self.edges(v) {
                        y[v] += self.weight[e] * x[self.target[e]];
                    }
                }
                let max = c.iter().map(|&v| y[v]).fold(0.0, f64::max);
                if max <= 0.0 {
                    break;
                }
                let mut change = 0.0f64;
                for &v in c {
                    y[v] /= max;
                    change = change.max((y[v] - x[v]).abs());
                    x[v] = y[v];
                }
                if change < TOLERANCE {
                    break;
                }
            }
            for &v in c {
                out[v] = x[v];
            }
        }
        out
    }

    /// The normalised adjacency `D^-1/2 W D^-1/2` (eigenvalues in [-1, 1]) at edge `e` of row `v`.
    fn normalised(&self, v: usize, e: usize) -> f64 {
        self.weight[e] / (self.degree[v] * self.degree[self.target[e]]).sqrt()
    }

    /// `A x` for the normalised adjacency `A`.
    fn normalised_product(&self, x: &[f64]) -> Vec<f64> {
        (0..self.nodes()).map(|v| self.edges(v).map(|e| self.normalised(v, e) * x[self.target[e]]).sum()).collect()
    }

    /// The largest eigenvalue of the normalised adjacency (1 for any graph with an edge, 0
    /// without), by power iteration.
    pub fn normalised_lambda_max(&self) -> f64 {
        if self.target.is_empty() {
            return 0.0;
        }
        let mut x = vec![1.0; self.nodes()];
        let mut lambda = 0.0;
        for _ in 0..MAX_ITERATIONS {
            let y = self.normalised_product(&x);
            let norm = y.iter().map(|v| v * v).sum::<f64>().sqrt();
            let xnorm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
            if norm == 0.0 {
                return 0.0;
            }
            let next = norm / xnorm;
            x = y.iter().map(|v| v / norm).collect();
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

    /// Katz centrality for an `alpha` in [0, 1): the normalised adjacency's lambda_max is at
    /// most 1, so such an alpha always converges and needs no eigenvalue estimate (which costs
    /// more than the centrality itself).
    ///
    /// # Panics
    /// In debug builds, when `alpha` is outside [0, 1).
    pub fn katz_below_one(&self, alpha: f64) -> Vec<f64> {
        debug_assert!((0.0..1.0).contains(&alpha), "alpha {alpha} must be in [0, 1)");
        let mut x = vec![0.0; self.nodes()];
        for _ in 0..MAX_ITERATIONS {
            let ones_plus: Vec<f64> = x.iter().map(|v| 1.0 + v).collect();
            let y: Vec<f64> = self.normalised_product(&ones_plus).into_iter().map(|v| alpha * v).collect();
            let change = y.iter().zip(&x).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            x = y;
            if change < TOLERANCE {
                break;
            }
        }
        x
    }

    /// Power centrality: `sum_{k=1}^{4} (A^k)_ii / k!` on the normalised adjacency `A`, the
    /// diagonal of `exp(A) - I` cut after the fourth power. Every `|(A^k)_ii| <= 1`, so the terms
    /// left out add less than `sum_{k >= 5} 1/k! < 0.01`; the cut keeps the cost at one pass over
    /// each node's two-step neighbourhood instead of matrix powers.
    pub fn power(&self) -> Vec<f64> {
        let n = self.nodes();
        let mut out = vec![0.0; n];
        let mut row2 = vec![0.0f64; n];
        let mut touched = Vec::new();
        for (i, out_i) in out.iter_mut().enumerate() {
            if self.degree[i] <= 0.0 {
                continue;
            }
            // Row i of A^2, sparse.
            for e in self.edges(i) {
                let (k, aik) = (self.target[e], self.normalised(i, e));
                for f in self.edges(k) {
                    let j = self.target[f];
                    if row2[j] == 0.0 {
                        touched.push(j);
                    }
                    row2[j] += aik * self.normalised(k, f);
                }
            }
            let a2 = row2[i];
            // (A^3)_ii = sum_j (A^2)_ij A_ji; (A^4)_ii = sum_j (A^2)_ij^2 (A symmetric).
            let a3: f64 = self.edges(i).map(|e| row2[self.target[e]] * self.normalised(i, e)).sum();
            let a4: f64 = touched.iter().map(|&j| row2[j] * row2[j]).sum();
            *out_i = a2 / 2.0 + a3 / 6.0 + a4 / 24.0;
            for &j in &touched {
                row2[j] = 0.0;
            }
            touched.clear();
        }
        out
    }
}

/// A total order on finite f64 for the heap.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ordered(f64);
impl Eq for Ordered {}
impl PartialOrd for Ordered {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Ordered {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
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

    #[test]
    fn components_are_found() {
        let g = graph(5, &[(0, 1, 1.0), (3, 4, 1.0)]);
        assert_eq!(Analysis::new(&g).components(), [vec![0, 1], vec![2], vec![3, 4]]);
    }
}
