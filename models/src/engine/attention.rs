//! The encoders' shared tail of [`crate::net::attention`]: multi-head self-attention across
//! the agents of each window, GLU, MLP and LayerNorm, over packed rows (each window attends
//! within its own rows only, which is what burn's padding mask computes).
//!
//! `a = MHA(x, x, x)`, `h = x + GLU(a)`, `y = LayerNorm(h + MLP(h))`; burn's MHA: per head
//! `softmax(q k^T / sqrt(d_k)) v`, heads concatenated, then the output projection.

use super::Precision;
use super::kernels::{Isa, dispatch, math};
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
        for i in 0..nq {
            let group = groups(i);
            // Scores and the weighted sum of values: 2 d per key.
            qs.macs += (2 * group.len() * d) as u64;
            grow(&mut s.scores, self.heads * group.len());
            let (q, context) = (&s.q[i * d..(i + 1) * d], &mut s.context[i * d..(i + 1) * d]);
            attend(isa, q, &s.k[..rows * d], &s.v[..rows * d], group, self.heads, &mut s.scores, context);
        }
        self.output.forward(isa, &s.context[..nq * d], out, qs);
    }
}

/// One query's attention, on the chosen instruction set: per head, the scores `q k / sqrt(d_k)`
/// over the rows `group` of `k [rows, d]`, their softmax, and the so weighted sum of the rows
/// of `v [rows, d]` into `context [d]`.
#[allow(clippy::too_many_arguments)]
fn attend(
    isa: Isa,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    group: std::ops::Range<usize>,
    heads: usize,
    scores: &mut [f32],
    context: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if isa != Isa::Portable && heads == 4 && q.len() == 32 {
        // SAFETY: `Isa::detect` chose AVX2 or AVX-512 only where the CPU has AVX2 and FMA.
        return unsafe { x86::attend_four_heads_of_eight(q, k, v, group, scores, context) };
    }
    dispatch!(isa, (q: &[f32], k: &[f32], v: &[f32], group: std::ops::Range<usize>, heads: usize, scores: &mut [f32], context: &mut [f32]) {
        let d = q.len();
        let dk = d / heads;
        let scale = 1.0 / (dk as f32).sqrt();
        let scores = &mut scores[..group.len()];
        for h in 0..heads {
            let q = &q[h * dk..(h + 1) * dk];
            let mut max = f32::NEG_INFINITY;
            for (score, j) in scores.iter_mut().zip(group.clone()) {
                let k = &k[j * d + h * dk..j * d + (h + 1) * dk];
                *score = math::sum_lanes(q, k, |a, b| a * b) * scale;
                max = max.max(*score);
            }
            for score in scores.iter_mut() {
                *score = math::exp::<FMA>(*score - max);
            }
            let total = scores.iter().sum::<f32>();
            let context = &mut context[h * dk..(h + 1) * dk];
            context.fill(0.0);
            for (p, j) in scores.iter().zip(group.clone()) {
                let weight = p / total;
                for (c, v) in context.iter_mut().zip(&v[j * d + h * dk..j * d + (h + 1) * dk]) {
                    *c += weight * v;
                }
            }
        }
    })
}

/// [`attend`] for four heads of `d_k = 8` on AVX2: each head one vector, so a key's four scores
/// come from one tree of horizontal adds and the softmax runs on the four heads side by side.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use crate::engine::kernels::math::{
        self,
        x86::{broadcast_lanes, load8 as load, store8, sums},
    };

    /// `q [32]`, `k` and `v [rows, 32]`; `scores` holds at least `4 group.len()`.
    ///
    /// # Safety
    /// Call only where the CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn attend_four_heads_of_eight(
        q: &[f32],
        k: &[f32],
        v: &[f32],
        group: std::ops::Range<usize>,
        scores: &mut [f32],
        context: &mut [f32],
    ) {
        let q: [__m256; 4] = std::array::from_fn(|h| load(q, 8 * h));
        let scale = _mm_set1_ps(1.0 / 8f32.sqrt());
        let scores = &mut scores[..4 * group.len()];
        let mut max = _mm_set1_ps(f32::NEG_INFINITY);
        for (score, j) in scores.chunks_exact_mut(4).zip(group.clone()) {
            let s = _mm_mul_ps(sums(std::array::from_fn(|h| _mm256_mul_ps(q[h], load(k, 32 * j + 8 * h)))), scale);
            max = _mm_max_ps(max, s);
            let score: &mut [f32; 4] = score.try_into().expect("4 heads");
            // SAFETY: 4 writable f32.
            unsafe { _mm_storeu_ps(score.as_mut_ptr(), s) };
        }
        let mut highest = [0f32; 4];
        // SAFETY: 4 writable f32.
        unsafe { _mm_storeu_ps(highest.as_mut_ptr(), max) };
        // Two keys' four heads at a time, in a loop of known width that the compiler vectorises
        // (over the maxima cycled it stayed scalar: one `exp` at a time, 34 per query at 8.6
        // agents), then the last key's four.
        let highest8: [f32; 8] = std::array::from_fn(|i| highest[i % 4]);
        let mut pairs = scores.chunks_exact_mut(8);
        for s in &mut pairs {
            let s: &mut [f32; 8] = s.try_into().expect("8 scores");
            for (s, m) in s.iter_mut().zip(highest8) {
                *s = math::exp::<true>(*s - m);
            }
        }
        for (s, m) in pairs.into_remainder().iter_mut().zip(highest) {
            *s = math::exp::<true>(*s - m);
        }
        let load4 = |s: &[f32]| -> __m128 {
            let s: &[f32; 4] = s.try_into().expect("4 heads");
            // SAFETY: 4 readable f32.
            unsafe { _mm_loadu_ps(s.as_ptr()) }
        };
        let total = scores.chunks_exact(4).fold(_mm_setzero_ps(), |t, s| _mm_add_ps(t, load4(s)));
        let mut sum = [_mm256_setzero_ps(); 4];
        for (p, j) in scores.chunks_exact(4).zip(group) {
            let w = _mm_div_ps(load4(p), total);
            let w = broadcast_lanes(w);
            for h in 0..4 {
                sum[h] = _mm256_add_ps(sum[h], _mm256_mul_ps(w[h], load(v, 32 * j + 8 * h)));
            }
        }
        for (h, sum) in sum.into_iter().enumerate() {
            store8(context, 8 * h, sum);
        }
    }
}

/// `h = x + value * sigmoid(gate)` (the GLU and its residual) for `x [rows, d]` and
/// `wide [rows, 2d]` (value then gate), on the chosen instruction set.
fn glu_residual(isa: Isa, x: &[f32], wide: &[f32], h: &mut [f32], d: usize) {
    dispatch!(isa, (x: &[f32], wide: &[f32], h: &mut [f32], d: usize) {
        for ((h, x), wide) in h.chunks_exact_mut(d).zip(x.chunks_exact(d)).zip(wide.chunks_exact(2 * d)) {
            let (value, gate) = wide.split_at(d);
            for j in 0..d {
                h[j] = x[j] + value[j] * math::sigmoid::<FMA>(gate[j]);
            }
        }
    })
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
        glu_residual(isa, x, wide, h, d);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every instruction set attends as the portable path does, to rounding: four heads of 8
    /// (the x86 kernel) and two heads of 16, over groups of one to nine keys.
    #[test]
    fn every_instruction_set_attends_alike() {
        let values =
            |n: usize, k: usize| -> Vec<f32> { (0..n).map(|i| ((i * k % 199) as f32 - 99.0) / 41.0).collect() };
        for heads in [4, 2] {
            let (d, rows) = (32, 12);
            let (q, k, v) = (values(d, 31), values(rows * d, 17), values(rows * d, 7919));
            for group in [0..1, 2..7, 3..12] {
                let mut scores = vec![0f32; heads * rows];
                let mut reference = vec![0f32; d];
                attend(Isa::Portable, &q, &k, &v, group.clone(), heads, &mut scores, &mut reference);
                for isa in Isa::available() {
                    let mut context = vec![0f32; d];
                    attend(isa, &q, &k, &v, group.clone(), heads, &mut scores, &mut context);
                    for (a, b) in context.iter().zip(&reference) {
                        assert!(
                            (a - b).abs() <= 2e-6 * b.abs().max(1.0),
                            "{isa:?}, {heads} heads, {group:?}: {a} against {b}"
                        );
                    }
                }
            }
        }
    }
}
