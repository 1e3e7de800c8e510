//! Priority-Aware encoder, as [`crate::net::priority`]: the LSTM over each row's `S` and `P`
//! (pair-specific, so one sequence per packed row), `relu(e W_e)`, then the attention tail.

use super::Precision;
use super::attention::{AgentAttention, TailScratch, relu};
use super::cache::StepCache;
use super::input::Packed;
use super::kernels::Isa;
use super::linear::{Linear, Work, grow};
use super::lstm::{Lstm, LstmScratch};
use super::tensors::{EngineError, Tensors};
use crate::data::windows::HISTORY;
use crate::net::input::PRIORITY_INPUTS;

/// The Priority-Aware encoder.
#[derive(Debug, Clone)]
pub struct PriorityEncoder {
    /// The LSTM over `[S, P]`.
    pub lstm: Lstm,
    /// `W_e`: `[h, d]`.
    pub embed: Linear,
    /// Attention, GLU, MLP, LayerNorm.
    pub tail: AgentAttention,
}

/// Working memory of the priority encoder.
#[derive(Debug, Default)]
pub struct PriorityScratch {
    lstm: LstmScratch,
    x: Vec<f32>,
    tail: TailScratch,
}

impl PriorityEncoder {
    /// Reads `priority.{lstm,embed,tail}`.
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn load(t: &Tensors, d: usize, h: usize, heads: usize, p: Precision) -> Result<PriorityEncoder, EngineError> {
        Ok(PriorityEncoder {
            lstm: Lstm::load(t, "priority.lstm", PRIORITY_INPUTS, h, p)?,
            embed: t.linear("priority.embed", h, d, true, p)?,
            tail: AgentAttention::load(t, "priority.tail", d, heads, p)?,
        })
    }

    /// The priority token of every packed row, `out [rows, d]`; with a `cache`, the input
    /// projections of past steps come from it (keyed by target and agent).
    pub(crate) fn forward(
        &self,
        isa: Isa,
        input: &Packed,
        out: &mut [f32],
        cache: Option<&mut StepCache>,
        s: &mut PriorityScratch,
        q: &mut Work,
    ) {
        let (rows, d) = (input.rows, self.embed.n);
        let key = |r: usize| input.pair_key(r);
        let e = self.lstm.encode(isa, &input.priority, rows, HISTORY, key, cache, &mut s.lstm, q);
        grow(&mut s.x, rows * d);
        let x = &mut s.x[..rows * d];
        self.embed.forward(isa, e, x, q);
        relu(x);
        self.tail.forward(isa, x, |r| input.window_of_row(r), out, &mut s.tail, q);
    }

    /// Runs the LSTM's next window ahead for the sequences of `cache`'s last frame (see
    /// [`Lstm::prepare`]); whether there was any work.
    pub(crate) fn prepare(&self, isa: Isa, cache: &mut StepCache, s: &mut PriorityScratch, q: &mut Work) -> bool {
        self.lstm.prepare(isa, cache, &mut s.lstm, q)
    }
}
