//! The LSTM of [`crate::net::lstm`] on host memory: the same gates (i, f, g, o), the input
//! projection kept apart from the recurrence, and every sequence of a frame stepped together,
//! so each step is one `[n, h] x [h, 4h]` product.

use super::kernels::{Isa, dispatch, math};
use super::linear::{Linear, QuantScratch, grow};
use super::tensors::{EngineError, Tensors};
use super::Precision;

/// A single-layer LSTM: the input projection and the recurrence.
#[derive(Debug, Clone)]
pub struct Lstm {
    /// `W_x`, `b`: `[d_input, 4h]`.
    pub input: Linear,
    /// `W_h` and the cell.
    pub recurrence: Recurrence,
}

/// The recurrent half of an LSTM: `W_h` (`[h, 4h]`, no bias) and the cell update.
#[derive(Debug, Clone)]
pub struct Recurrence {
    /// `W_h`.
    pub recurrent: Linear,
    /// Hidden size `h`.
    pub d_hidden: usize,
}

/// The recurrence's working memory.
#[derive(Debug, Default)]
pub struct LstmScratch {
    gates: Vec<f32>,
    cell: Vec<f32>,
    hidden: Vec<f32>,
}

/// The input of a recurrence, already projected (`x W_x + b`).
pub enum Projected<'a> {
    /// Time-major `[steps, n, 4h]`.
    PerStep(&'a [f32]),
    /// `[n, 4h]`, the same at every step.
    Constant(&'a [f32]),
}

/// The element-wise LSTM step, on the chosen instruction set.
fn cell(isa: Isa, gates: &[f32], c: &mut [f32], out: &mut [f32], h: usize) {
    dispatch!(isa, (gates: &[f32], c: &mut [f32], out: &mut [f32], h: usize) {
        math::lstm_cell::<FMA>(gates, c, out, h)
    })
}

impl Lstm {
    /// Reads `<name>.input` and `<name>.recurrent` for `d_input` inputs and `d_hidden` units.
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn load(t: &Tensors, name: &str, d_input: usize, d_hidden: usize, p: Precision) -> Result<Lstm, EngineError> {
        Ok(Lstm {
            input: t.linear(&format!("{name}.input"), d_input, 4 * d_hidden, true, p)?,
            recurrence: Recurrence::load(t, name, d_hidden, p)?,
        })
    }
}

impl Recurrence {
    /// Reads `<name>.recurrent` for `d_hidden` units.
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn load(t: &Tensors, name: &str, d_hidden: usize, p: Precision) -> Result<Recurrence, EngineError> {
        Ok(Recurrence { recurrent: t.linear(&format!("{name}.recurrent"), d_hidden, 4 * d_hidden, false, p)?, d_hidden })
    }

    /// Runs `steps` steps of `n` sequences from a zero state. Every hidden state goes to
    /// `all [steps, n, h]` (time-major) when given; the last one is returned, `[n, h]`.
    pub fn run<'s>(
        &self,
        isa: Isa,
        projected: Projected<'_>,
        n: usize,
        steps: usize,
        mut all: Option<&mut [f32]>,
        s: &'s mut LstmScratch,
        q: &mut QuantScratch,
    ) -> &'s [f32] {
        let h = self.d_hidden;
        grow(&mut s.gates, n * 4 * h);
        grow(&mut s.cell, n * h);
        grow(&mut s.hidden, n * h);
        let (gates, c, hidden) = (&mut s.gates[..n * 4 * h], &mut s.cell[..n * h], &mut s.hidden[..n * h]);
        c.fill(0.0);
        for t in 0..steps {
            let x = match projected {
                Projected::PerStep(x) => &x[t * n * 4 * h..(t + 1) * n * 4 * h],
                Projected::Constant(x) => &x[..n * 4 * h],
            };
            if t == 0 {
                gates.copy_from_slice(x);
            } else {
                self.recurrent.forward(isa, hidden, gates, q);
                for (g, x) in gates.iter_mut().zip(x) {
                    *g += x;
                }
            }
            cell(isa, gates, c, hidden, h);
            if let Some(all) = all.as_deref_mut() {
                all[t * n * h..(t + 1) * n * h].copy_from_slice(hidden);
            }
        }
        &s.hidden[..n * h]
    }
}
