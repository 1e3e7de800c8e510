//! The encoders' shared tail of [`crate::net::attention`]: multi-head self-attention across
//! the agents of each window, GLU, MLP and LayerNorm, over packed rows (each window attends
//! within its own rows only, which is what burn's padding mask computes).
//!
//! `a = MHA(x, x, x)`, `h = x + GLU(a)`, `y = LayerNorm(h + MLP(h))`; burn's MHA: per head
//! `softmax(q k^T / sqrt(d_k)) v`, heads concatenated, then the output projection.

use super::Precision;
use super::kernels::{Isa, math};
use super::linear::{Linear, Work, grow};
use super::norm::LayerNorm;
use super::tensors::{EngineError, Tensors};

/// burn's `MultiHeadAttention` (no dropout at inference).
#[derive(Debug, Clone)]
pub struct Mha {
    /// `[d, d]` each.
    pub query: Linear,
    /// Key projection.
    pub key: Linear,
    /// Value projection.
    pub value: Linear,
    /// Output projection.
    pub output: Linear,
    /// Heads; `d_k = d / heads`.
    pub heads: usize,
}

/// Working memory of attention.
#[derive(Debug, Default)]
pub struct MhaScratch {
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    context: Vec<f32>,
    scores: Vec<f32>,
}

impl Mha {
    /// Reads `<name>.{query,key,value,output}`.
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn load(t: &Tensors, name: &str, d: usize, heads: usize, p: Precision) -> Result<Mha, EngineError> {
        let l = |part: &str| t.linear(&format!("{name}.{part}"), d, d, true, p);
        Ok(Mha { query: l("query")?, key: l("key")?, value: l("value")?, output: l("output")?, heads })
    }

    /// Attention of `queries [nq, d]` over the rows of `keys_from [rows, d]`: query `i` attends
    /// over the rows `groups(i)`. The result, after the output projection, goes to `out [nq, d]`.
    /// With `self_attention` the queries are `keys_from` itself.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        isa: Isa,
        queries: &[f32],
        keys_from: &[f32],
        groups: impl Fn(usize) -> std::ops::Range<usize>,
        out: &mut [f32],
        s: &mut MhaScratch,
        qs: &mut Work,
    ) {
        let d = self.query.n;
        let (nq, rows) = (queries.len() / d, keys_from.len() / d);
        grow(&mut s.q, nq * d);
        grow(&mut s.k, rows * d);
        grow(&mut s.v, rows * d);
        grow(&mut s.context, nq * d);
        self.key.forward(isa, keys_from, &mut s.k[..rows * d], qs);
        self.value.forward_again(isa, keys_from, &mut s.v[..rows * d], qs);
        // Self-attention: the queries are the same rows.
        self.query.forward_again(isa, queries, &mut s.q[..nq * d], qs);
        let dk = d / self.heads;
        let scale = 1.0 / (dk as f32).sqrt();
        for i in 0..nq {
            let group = groups(i);
            let len = group.len();
            // Scores and the weighted sum of values: 2 d per key.
            qs.macs += (2 * len * d) as u64;
            grow(&mut s.scores, len);
            for h in 0..self.heads {
                let q = &s.q[i * d + h * dk..i * d + (h + 1) * dk];
                let scores = &mut s.scores[..len];
                let mut max = f32::NEG_INFINITY;
                for (score, j) in scores.iter_mut().zip(group.clone()) {
                    let k = &s.k[j * d + h * dk..j * d + (h + 1) * dk];
                    *score = q.iter().zip(k).map(|(a, b)| a * b).sum::<f32>() * scale;
                    max = max.max(*score);
                }
                let mut total = 0.0;
                for score in scores.iter_mut() {
                    *score = math::exp::<false>(*score - max);
                    total += *score;
                }
                let context = &mut s.context[i * d + h * dk..i * d + (h + 1) * dk];
                context.fill(0.0);
                for (p, j) in scores.iter().zip(group.clone()) {
                    let v = &s.v[j * d + h * dk..j * d + (h + 1) * dk];
                    for (c, v) in context.iter_mut().zip(v) {
                        *c += p / total * v;
                    }
                }
            }
        }
        self.output.forward(isa, &s.context[..nq * d], out, qs);
    }
}

/// [`crate::net::attention::AgentAttention`]: attention, GLU, MLP, LayerNorm.
#[derive(Debug, Clone)]
pub struct AgentAttention {
    /// Self-attention across each window's agents.
    pub attention: Mha,
    /// GLU halves: `[d, 2d]`, value then gate.
    pub gate: Linear,
    /// MLP hidden layer `[d, 2d]`.
    pub mlp_in: Linear,
    /// MLP output `[2d, d]`.
    pub mlp_out: Linear,
    /// The closing LayerNorm.
    pub norm: LayerNorm,
}

/// Working memory of the tail.
#[derive(Debug, Default)]
pub struct TailScratch {
    attention: MhaScratch,
    a: Vec<f32>,
    wide: Vec<f32>,
    h: Vec<f32>,
}

impl AgentAttention {
    /// Reads `<name>.{attention,gate,mlp_in,mlp_out,norm}`.
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn load(t: &Tensors, name: &str, d: usize, heads: usize, p: Precision) -> Result<AgentAttention, EngineError> {
        Ok(AgentAttention {
            attention: Mha::load(t, &format!("{name}.attention"), d, heads, p)?,
            gate: t.linear(&format!("{name}.gate"), d, 2 * d, true, p)?,
            mlp_in: t.linear(&format!("{name}.mlp_in"), d, 2 * d, true, p)?,
            mlp_out: t.linear(&format!("{name}.mlp_out"), 2 * d, d, true, p)?,
            norm: LayerNorm(t.affine(&format!("{name}.norm"), d)?),
        })
    }

    /// `x [rows, d]` -> `out [rows, d]`; row `r` attends over the rows `group_of(r)`.
    pub fn forward(
        &self,
        isa: Isa,
        x: &[f32],
        group_of: impl Fn(usize) -> std::ops::Range<usize>,
        out: &mut [f32],
        s: &mut TailScratch,
        q: &mut Work,
    ) {
        let d = self.gate.k;
        let rows = x.len() / d;
        grow(&mut s.a, rows * d);
        grow(&mut s.wide, rows * 2 * d);
        grow(&mut s.h, rows * d);
        let a = &mut s.a[..rows * d];
        self.attention.forward(isa, x, x, group_of, a, &mut s.attention, q);
        // h = x + GLU(a)
        let wide = &mut s.wide[..rows * 2 * d];
        self.gate.forward(isa, a, wide, q);
        let h = &mut s.h[..rows * d];
        for r in 0..rows {
            let (value, gate) = wide[r * 2 * d..(r + 1) * 2 * d].split_at(d);
            for j in 0..d {
                h[r * d + j] = x[r * d + j] + value[j] * math::sigmoid::<false>(gate[j]);
            }
        }
        // y = LayerNorm(h + MLP(h))
        self.mlp_in.forward(isa, h, wide, q);
        relu(wide);
        self.mlp_out.forward(isa, wide, out, q);
        for (o, h) in out.iter_mut().zip(h.iter()) {
            *o += h;
        }
        self.norm.forward(isa, out);
    }
}

/// `max(x, 0)` in place.
pub fn relu(x: &mut [f32]) {
    for v in x {
        *v = v.max(0.0);
    }
}
