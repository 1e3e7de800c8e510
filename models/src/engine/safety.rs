//! Quantitative Safety Assessment encoder, as [`crate::net::safety`]: `X = relu(q W_q)`,
//! `H = relu(Â X W_g)` with each window's normalised adjacency `Â`, then the attention tail.

use super::Precision;
use super::attention::{AgentAttention, TailScratch, relu};
use super::input::Packed;
use super::kernels::Isa;
use super::linear::{Linear, Work, grow};
use super::tensors::{EngineError, Tensors};
use crate::data::windows::HISTORY;
use crate::features::safety::PAIR_FEATURES;

/// The QSA encoder.
#[derive(Debug, Clone)]
pub struct SafetyEncoder {
    /// `W_q`: `[16 * 5, d]`.
    pub node: Linear,
    /// `W_g`: `[d, d]`.
    pub graph: Linear,
    /// Attention, GLU, MLP, LayerNorm.
    pub tail: AgentAttention,
}

/// Working memory of the QSA encoder.
#[derive(Debug, Default)]
pub struct SafetyScratch {
    x: Vec<f32>,
    ax: Vec<f32>,
    h: Vec<f32>,
    tail: TailScratch,
}

impl SafetyEncoder {
    /// Reads `safety.{node,graph,tail}`.
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn load(t: &Tensors, d: usize, heads: usize, p: Precision) -> Result<SafetyEncoder, EngineError> {
        Ok(SafetyEncoder {
            node: t.linear("safety.node", HISTORY * PAIR_FEATURES, d, true, p)?,
            graph: t.linear("safety.graph", d, d, true, p)?,
            tail: AgentAttention::load(t, "safety.tail", d, heads, p)?,
        })
    }

    /// The QSA token of every packed row, `out [rows, d]`.
    pub fn forward(&self, isa: Isa, input: &Packed, out: &mut [f32], s: &mut SafetyScratch, q: &mut Work) {
        let (rows, d) = (input.rows, self.node.n);
        grow(&mut s.x, rows * d);
        grow(&mut s.ax, rows * d);
        grow(&mut s.h, rows * d);
        let x = &mut s.x[..rows * d];
        self.node.forward(isa, &input.safety[..rows * HISTORY * PAIR_FEATURES], x, q);
        relu(x);
        let ax = &mut s.ax[..rows * d];
        for i in 0..input.windows {
            let range = input.window(i);
            let a = range.len();
            let adjacency = &input.adjacency[input.adjacency_offsets[i]..input.adjacency_offsets[i] + a * a];
            q.macs += (a * a * d) as u64;
            for r in 0..a {
                let row = &mut ax[(range.start + r) * d..(range.start + r + 1) * d];
                row.fill(0.0);
                for c in 0..a {
                    let w = adjacency[r * a + c];
                    if w != 0.0 {
                        for (o, v) in row.iter_mut().zip(&x[(range.start + c) * d..(range.start + c + 1) * d]) {
                            *o += w * v;
                        }
                    }
                }
            }
        }
        let h = &mut s.h[..rows * d];
        self.graph.forward(isa, ax, h, q);
        relu(h);
        self.tail.forward(isa, h, |r| input.window_of_row(r), out, &mut s.tail, q);
    }
}
