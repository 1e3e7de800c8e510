//! The LSTM of [`crate::net::lstm`] on host memory: the same gates (i, f, g, o), the input
//! projection kept apart from the recurrence, and every sequence of a frame stepped together,
//! so each step is one `[n, h] x [h, 4h]` product.

use super::Precision;
use super::cache::{Rings, StepCache};
use super::kernels::math::StepInput;
use super::kernels::{Isa, dispatch, math};
use super::linear::{Linear, Work, grow};
use super::tensors::{EngineError, Tensors};
use crate::data::windows::HISTORY;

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
    /// A block's projected inputs (`Projected::Unprojected`), `[BLOCK_ROWS, 4h]`.
    block_input: Vec<f32>,
}

/// The input of a recurrence: projected (`x W_x + b`) already, or projected as it steps. (The
/// burn LSTM's `PerStep`, every step projected first, is `Unprojected` here.)
pub enum Projected<'a> {
    /// `[n, 4h]`, the same at every step.
    Constant(&'a [f32]),
    /// Each sequence's steps in its ring of a [`super::cache::ProjectionCache`].
    Rings(Rings<'a>),
    /// The unprojected inputs `x`, time-major `[steps, n, k]`, projected by `layer` a block of
    /// rows at a time just before the block's cell reads them (the first step, which has no
    /// recurrent product, all rows at once into the gates): the same numbers as projecting
    /// every step first, without writing and reading back `[steps, n, 4h]` (4.5 MB for the
    /// priority LSTM at 64 targets, far more than a core's L2).
    Unprojected {
        /// `[steps, n, k]`.
        x: &'a [f32],
        /// `W_x`, `b`.
        layer: &'a Linear,
    },
}

/// The element-wise LSTM step, on the chosen instruction set, adding each row's `input` as it
/// reads it; in an int8 engine (`p`) the x86 cells run relaxed (see `math::x86`), their error
/// far below that of the int8 activations.
fn cell(isa: Isa, p: Precision, recurrent: &[f32], input: &impl StepInput, c: &mut [f32], out: &mut [f32], h: usize) {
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
    let input: &dyn StepInput = input;
    dispatch!(isa, (recurrent: &[f32], input: &dyn StepInput, c: &mut [f32], out: &mut [f32], h: usize) {
        math::lstm_cell::<FMA>(recurrent, input, c, out, h)
    })
}

/// Rows whose recurrent product and cell a step runs together (see [`Recurrence::steps`]): their
/// gates, 32 KB at the shipped hidden size of 32, stay in the core's L1 between the two; the
/// x86 quantisation takes rows in batches of as many.
const BLOCK_ROWS: usize = 64;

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
    /// projected a block of rows at a time as the recurrence reaches them
    /// ([`Projected::Unprojected`]), or, with a `cache`, taken from it where earlier frames
    /// projected them (`key(i)` names sequence `i`, see [`StepCache`]); with a cache, a
    /// sequence whose first `steps - 1` steps [`Lstm::prepare`] ran ahead resumes from there.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn encode<'s>(
        &self,
        isa: Isa,
        x: &[f32],
        n: usize,
        steps: usize,
        key: impl Fn(usize) -> u64,
        cache: Option<&'s mut StepCache>,
        s: &'s mut LstmScratch,
        q: &mut Work,
    ) -> &'s [f32] {
        let x = &x[..steps * n * self.input.k];
        let Some(cache) = cache else {
            let input = Projected::Unprojected { x, layer: &self.input };
            return self.recurrence.run(isa, input, n, steps, None, s, q);
        };
        assert_eq!(steps, HISTORY, "a cache holds windows of HISTORY steps");
        cache.project(isa, &self.input, x, n, key, q);
        let missing = cache.rows_without_state();
        let m = missing.len();
        if m > 0 {
            let (hidden, cell) = self.recurrence.steps(isa, Projected::Rings(missing), m, 0..steps - 1, None, s, q);
            cache.store_states_without(hidden, cell);
        }
        let (hidden, cell) = s.state_before(n, self.recurrence.d_hidden, steps - 1);
        cache.load_states(hidden, cell);
        let rings = Projected::Rings(cache.rings());
        self.recurrence.steps(isa, rings, n, steps - 1..steps, None, s, q).0
    }

    /// Runs ahead, for every sequence of `cache`'s last frame, the first `HISTORY - 1` steps of
    /// the stream's next window (the frame's steps `1..HISTORY`), and stores the state they
    /// reach (see [`super::cache`]); returns whether there was any (none when the frame was
    /// prepared already, or the cache was filled by another LSTM).
    pub(crate) fn prepare(&self, isa: Isa, cache: &mut StepCache, s: &mut LstmScratch, q: &mut Work) -> bool {
        let Some(rings) = cache.prepare(&self.input) else { return false };
        let n = rings.len();
        let (hidden, cell) = self.recurrence.steps(isa, Projected::Rings(rings), n, 0..HISTORY - 1, None, s, q);
        cache.store_prepared(hidden, cell);
        true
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
        self.steps(isa, projected, n, 0..steps, all, s, q).0
    }

    /// Runs the steps `steps` of `n` sequences: from a zero state when they start at 0, else
    /// from the state [`LstmScratch::state_before`] holds. Every hidden state goes to
    /// `all [steps, n, h]` (time-major, from a zero state only) when given; returns the last
    /// hidden state and the cell state, each `[n, h]`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn steps<'s>(
        &self,
        isa: Isa,
        projected: Projected<'_>,
        n: usize,
        steps: std::ops::Range<usize>,
        all: Option<&'s mut [f32]>,
        s: &'s mut LstmScratch,
        q: &mut Work,
    ) -> (&'s [f32], &'s [f32]) {
        let h = self.d_hidden;
        let size = n * h;
        grow(&mut s.gates, n * 4 * h);
        grow(&mut s.cell, size);
        let keep_all = all.is_some();
        let hidden: &'s mut [f32] = match all {
            Some(all) => {
                assert_eq!(steps.start, 0, "every hidden state is kept from a zero state only");
                &mut all[..steps.end * size]
            }
            None => {
                grow(&mut s.hidden, 2 * size);
                &mut s.hidden[..2 * size]
            }
        };
        let precision = self.recurrent.precision();
        if matches!(projected, Projected::Unprojected { .. }) {
            grow(&mut s.block_input, BLOCK_ROWS * 4 * h);
        }
        let (gates, c, block_input) = (&mut s.gates[..n * 4 * h], &mut s.cell[..size], &mut s.block_input[..]);
        if steps.start == 0 {
            c.fill(0.0);
        }
        // The hidden state of step t goes to slot t (all steps kept) or t % 2 (two slots).
        let slot_of = |t: usize| if keep_all { t } else { t % 2 };
        let mut last = if steps.start == 0 { 0 } else { slot_of(steps.start - 1) };
        for t in steps {
            let slot = slot_of(t);
            if t == 0 {
                let x: &[f32] = match &projected {
                    Projected::Constant(x) => &x[..n * 4 * h],
                    Projected::Rings(rings) => {
                        for (row, g) in gates.chunks_exact_mut(4 * h).enumerate() {
                            g.copy_from_slice(rings.at(row, 0));
                        }
                        gates
                    }
                    Projected::Unprojected { x, layer } => {
                        layer.forward(isa, &x[..n * layer.k], gates, q);
                        gates
                    }
                };
                cell(isa, precision, x, &None, c, &mut hidden[slot * size..(slot + 1) * size], h);
            } else {
                let (before, after) = hidden.split_at_mut(slot.max(last) * size);
                let (previous, current) = if slot > last {
                    (&before[last * size..(last + 1) * size], &mut after[..size])
                } else {
                    (&after[..size], &mut before[slot * size..(slot + 1) * size])
                };
                // A block of rows at a time, its product then its cell, so that the block's gates
                // stay in the core's L1 (every row's at once are 295 KB at the decoder's 576 rows).
                for first in (0..n).step_by(BLOCK_ROWS) {
                    let rows = first..(first + BLOCK_ROWS).min(n);
                    let gates = &mut gates[..rows.len() * 4 * h];
                    self.recurrent.forward(isa, &previous[rows.start * h..rows.end * h], gates, q);
                    let (c, current) =
                        (&mut c[rows.start * h..rows.end * h], &mut current[rows.start * h..rows.end * h]);
                    match &projected {
                        // Each row's input read from its ring by the cell.
                        Projected::Rings(rings) => cell(isa, precision, gates, &rings.step(t, first), c, current, h),
                        Projected::Unprojected { x, layer } => {
                            let k = layer.k;
                            let block_input = &mut block_input[..rows.len() * 4 * h];
                            layer.forward(isa, &x[(t * n + rows.start) * k..(t * n + rows.end) * k], block_input, q);
                            cell(isa, precision, gates, &Some(&*block_input), c, current, h);
                        }
                        Projected::Constant(x) => {
                            let x = &x[rows.start * 4 * h..rows.end * 4 * h];
                            cell(isa, precision, gates, &Some(x), c, current, h);
                        }
                    }
                }
            }
            last = slot;
        }
        (&hidden[last * size..(last + 1) * size], &s.cell[..size])
    }
}

impl LstmScratch {
    /// The hidden and cell state (`[n, h]` each) that [`Recurrence::steps`] resumes from when
    /// its steps start at `start`, to be filled by the caller.
    pub(crate) fn state_before(&mut self, n: usize, h: usize, start: usize) -> (&mut [f32], &mut [f32]) {
        let size = n * h;
        grow(&mut self.hidden, 2 * size);
        grow(&mut self.cell, size);
        let slot = (start - 1) % 2;
        (&mut self.hidden[slot * size..(slot + 1) * size], &mut self.cell[..size])
    }
}
