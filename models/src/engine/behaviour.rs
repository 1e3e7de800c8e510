//! Driver Behavior Profiling encoder, as [`crate::net::behaviour`]: the LSTM over each
//! agent's 18 behaviour indices, run once per distinct agent of the frame and shared by every
//! window that holds the agent, then `relu([e, q] W_j)` per row and the attention tail.

use super::Precision;
use super::attention::{AgentAttention, TailScratch, relu};
use super::cache::StepCache;
use super::input::Packed;
use super::kernels::Isa;
use super::linear::{Linear, Work, grow};
use super::lstm::{Lstm, LstmScratch};
use super::tensors::{EngineError, Tensors};
use crate::data::windows::HISTORY;
use crate::features::behaviour::BEHAVIOUR_FEATURES;

/// The DBP encoder.
#[derive(Debug, Clone)]
pub struct BehaviourEncoder {
    /// The per-agent LSTM.
    pub lstm: Lstm,
    /// `W_j`: `[h + d, d]`.
    pub join: Linear,
    /// Attention, GLU, MLP, LayerNorm.
    pub tail: AgentAttention,
}

/// Working memory of the DBP encoder.
#[derive(Debug, Default)]
pub struct BehaviourScratch {
    lstm: LstmScratch,
    joined: Vec<f32>,
    x: Vec<f32>,
    tail: TailScratch,
}

impl BehaviourEncoder {
    /// Reads `behaviour.{lstm,join,tail}`.
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn load(t: &Tensors, d: usize, h: usize, heads: usize, p: Precision) -> Result<BehaviourEncoder, EngineError> {
        Ok(BehaviourEncoder {
            lstm: Lstm::load(t, "behaviour.lstm", BEHAVIOUR_FEATURES, h, p)?,
            join: t.linear("behaviour.join", h + d, d, true, p)?,
            tail: AgentAttention::load(t, "behaviour.tail", d, heads, p)?,
        })
    }

    /// The DBP token of every packed row from the rows' QSA tokens `safety [rows, d]`:
    /// `out [rows, d]`; with a `cache`, the input projections of past steps come from it
    /// (keyed by vehicle).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn forward(
        &self,
        isa: Isa,
        input: &Packed,
        safety: &[f32],
        out: &mut [f32],
        cache: Option<&mut StepCache>,
        s: &mut BehaviourScratch,
        q: &mut Work,
    ) {
        let (u, rows, h, d) = (input.unique, input.rows, self.lstm.recurrence.d_hidden, self.join.n);
        let key = |j: usize| u64::from(input.vehicle_of_unique[j]);
        let e = self.lstm.encode(isa, &input.behaviour, u, HISTORY, key, cache, &mut s.lstm, q);
        grow(&mut s.joined, rows * (h + d));
        let joined = &mut s.joined[..rows * (h + d)];
        for r in 0..rows {
            let agent = input.unique_of_row[r] as usize;
            joined[r * (h + d)..r * (h + d) + h].copy_from_slice(&e[agent * h..(agent + 1) * h]);
            joined[r * (h + d) + h..(r + 1) * (h + d)].copy_from_slice(&safety[r * d..(r + 1) * d]);
        }
        grow(&mut s.x, rows * d);
        let x = &mut s.x[..rows * d];
        self.join.forward(isa, joined, x, q);
        relu(x);
        self.tail.forward(isa, x, |r| input.window_of_row(r), out, &mut s.tail, q);
    }

    /// Runs the LSTM's next window ahead for the vehicles of `cache`'s last frame (see
    /// [`Lstm::prepare`]); whether there was any work.
    pub(crate) fn prepare(&self, isa: Isa, cache: &mut StepCache, s: &mut BehaviourScratch, q: &mut Work) -> bool {
        self.lstm.prepare(isa, cache, &mut s.lstm, q)
    }
}
