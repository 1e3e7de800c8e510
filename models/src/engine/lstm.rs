//! The LSTM of [`crate::net::lstm`] on host memory: the same gates (i, f, g, o), the input
//! projection kept apart from the recurrence, and every sequence of a frame stepped together,
//! so each step is one `[n, h] x [h, 4h]` product.

use super::Precision;
use super::cache::{Rings, StepCache};
use super::kernels::{Isa, dispatch, math};
use super::linear::{Linear, Work, grow};
use super::tensors::{EngineError, Tensors};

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
    /// Each sequence's steps in its ring of a [`super::cache::ProjectionCache`].
    Rings(Rings<'a>),
}

/// The element-wise LSTM step, on the chosen instruction set; in an int8 engine (`p`) the x86
/// cells run relaxed (see `math::x86`), their error far below that of the int8 activations.
fn cell(isa: Isa, p: Precision, recurrent: &[f32], input: Option<&[f32]>, c: &mut [f32], out: &mut [f32], h: usize) {
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx512Vnni && h.is_multiple_of(16) {
        // SAFETY: `Isa::detect` chose this only where the CPU has AVX-512.
        return unsafe {
            match p {
                Precision::Int8 => math::x86::lstm_cell::<true>(recurrent, input, c, out, h),
                Precision::F32 => math::x86::lstm_cell::<false>(recurrent, input, c, out, h),
            }
        };
    }
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx2 && h.is_multiple_of(8) {
        // SAFETY: `Isa::detect` chose this only where the CPU has AVX2 and FMA.
        return unsafe {
            match p {
                Precision::Int8 => math::x86::lstm_cell_avx2::<true>(recurrent, input, c, out, h),
                Precision::F32 => math::x86::lstm_cell_avx2::<false>(recurrent, input, c, out, h),
            }
        };
    }
    dispatch!(isa, (recurrent: &[f32], input: Option<&[f32]>, c: &mut [f32], out: &mut [f32], h: usize) {
        math::lstm_cell::<FMA>(recurrent, input, c, out, h)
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

    /// Runs the LSTM from a zero state over the `steps` steps of `n` sequences `x` (time-major
    /// `[steps, n, d_input]`) and returns the last hidden states, `[n, h]`. The inputs are
    /// projected into `projected`, or, with a `cache`, taken from it where earlier frames
    /// projected them (`key(i)` names sequence `i`, see [`StepCache`]).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn encode<'s>(
        &self,
        isa: Isa,
        x: &[f32],
        n: usize,
        steps: usize,
        key: impl Fn(usize) -> u64,
        cache: Option<&'s mut StepCache>,
        projected: &'s mut Vec<f32>,
        s: &'s mut LstmScratch,
        q: &mut Work,
    ) -> &'s [f32] {
        let width = 4 * self.recurrence.d_hidden;
        let x = &x[..steps * n * self.input.k];
        let projected = match cache {
            Some(cache) => Projected::Rings(cache.project(isa, &self.input, x, n, key, q)),
            None => {
                grow(projected, steps * n * width);
                let projected = &mut projected[..steps * n * width];
                self.input.forward(isa, x, projected, q);
                Projected::PerStep(projected)
            }
        };
        self.recurrence.run(isa, projected, n, steps, None, s, q)
    }
}

impl Recurrence {
    /// Reads `<name>.recurrent` for `d_hidden` units.
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn load(t: &Tensors, name: &str, d_hidden: usize, p: Precision) -> Result<Recurrence, EngineError> {
        Ok(Recurrence {
            recurrent: t.linear(&format!("{name}.recurrent"), d_hidden, 4 * d_hidden, false, p)?,
            d_hidden,
        })
    }

    /// Runs `steps` steps of `n` sequences from a zero state. Every hidden state goes to
    /// `all [steps, n, h]` (time-major) when given; the last one is returned, `[n, h]`.
    #[allow(clippy::too_many_arguments)]
    pub fn run<'s>(
        &self,
        isa: Isa,
        projected: Projected<'_>,
        n: usize,
        steps: usize,
        all: Option<&'s mut [f32]>,
        s: &'s mut LstmScratch,
        q: &mut Work,
    ) -> &'s [f32] {
        let h = self.d_hidden;
        let size = n * h;
        grow(&mut s.gates, n * 4 * h);
        grow(&mut s.cell, size);
        let hidden: &'s mut [f32] = match all {
            Some(all) => &mut all[..steps * size],
            None => {
                grow(&mut s.hidden, 2 * size);
                &mut s.hidden[..2 * size]
            }
        };
        let keep_all = hidden.len() == steps * size;
        let precision = self.recurrent.precision();
        let (gates, c) = (&mut s.gates[..n * 4 * h], &mut s.cell[..size]);
        c.fill(0.0);
        let mut last = 0;
        for t in 0..steps {
            // The hidden state of step t goes to slot t (all steps kept) or t % 2 (two slots).
            let slot = if keep_all { t } else { t % 2 };
            if t == 0 {
                let x: &[f32] = match &projected {
                    Projected::PerStep(x) | Projected::Constant(x) => &x[..n * 4 * h],
                    Projected::Rings(rings) => {
                        for (row, g) in gates.chunks_exact_mut(4 * h).enumerate() {
                            g.copy_from_slice(rings.at(row, 0));
                        }
                        gates
                    }
                };
                cell(isa, precision, x, None, c, &mut hidden[slot * size..(slot + 1) * size], h);
            } else {
                let (before, after) = hidden.split_at_mut(slot.max(last) * size);
                let (previous, current) = if slot > last {
                    (&before[last * size..(last + 1) * size], &mut after[..size])
                } else {
                    (&after[..size], &mut before[slot * size..(slot + 1) * size])
                };
                self.recurrent.forward(isa, previous, gates, q);
                let x = match &projected {
                    Projected::PerStep(x) => Some(&x[t * n * 4 * h..(t + 1) * n * 4 * h]),
                    Projected::Constant(x) => Some(&x[..n * 4 * h]),
                    Projected::Rings(rings) => {
                        // The sum the cell forms from a contiguous input, formed here instead.
                        for (row, g) in gates.chunks_exact_mut(4 * h).enumerate() {
                            g.iter_mut().zip(rings.at(row, t)).for_each(|(g, x)| *g += x);
                        }
                        None
                    }
                };
                cell(isa, precision, gates, x, c, current, h);
            }
            last = slot;
        }
        &hidden[last * size..(last + 1) * size]
    }
}
