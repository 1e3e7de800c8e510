//! Priority-Aware encoder (paper section 4.2): an LSTM over each agent's `S` (own step deltas)
//! and `P` (agent minus target), then the shared attention tail.
//!
//! `e = LSTM([S_t, P_t], t = 1..16)`, `x = relu(e W_e)`, then [`AgentAttention`]. `P` makes the
//! recurrence pair-specific; its input projection splits into an `S` part a server can share per
//! agent and a `P` part per pair.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Bool, Device, Tensor};

use super::attention::{AgentAttention, AgentAttentionConfig};
use super::input::PRIORITY_INPUTS;
use super::lstm::{Lstm, LstmConfig};

/// Sizes of a [`PriorityEncoder`].
#[derive(Config, Debug)]
pub struct PriorityEncoderConfig {
    /// Token size.
    pub d_model: usize,
    /// LSTM hidden size.
    pub d_hidden: usize,
    /// Attention heads.
    #[config(default = 4)]
    pub heads: usize,
}

/// The Priority-Aware encoder.
#[derive(Module, Debug)]
pub struct PriorityEncoder {
    /// The LSTM over `[S, P]`.
    pub lstm: Lstm,
    /// `W_e`: `[d_hidden, d]`.
    pub embed: Linear,
    /// Attention, GLU, MLP, LayerNorm.
    pub tail: AgentAttention,
}

impl PriorityEncoderConfig {
    /// Initialises the weights on `device`.
    pub fn init(&self, device: &Device) -> PriorityEncoder {
        PriorityEncoder {
            lstm: LstmConfig::new(PRIORITY_INPUTS, self.d_hidden).init(device),
            embed: LinearConfig::new(self.d_hidden, self.d_model).init(device),
            tail: AgentAttentionConfig::new(self.d_model).with_heads(self.heads).init(device),
        }
    }
}

impl PriorityEncoder {
    /// `priority [B * A, 16, 12]`, `padding [B, A]` -> `[B, A, d]`.
    pub fn forward(&self, priority: Tensor<3>, padding: Tensor<2, Bool>) -> Tensor<3> {
        let [b, a] = padding.dims();
        let e = self.lstm.last(priority).reshape([b, a, self.lstm.d_hidden]);
        self.tail.forward(relu(self.embed.forward(e)), padding)
    }
}
