//! Driver Behavior Profiling encoder (paper section 4.1, eq. 14-22 give its inputs): an LSTM over
//! each agent's 18 behaviour indices (BMI, BTI, BCI of six centralities), joined with the agent's
//! QSA token, then the shared attention tail.
//!
//! `e = LSTM(b_1..b_16)`, `x = relu([e, q] W_j)` with `q` the QSA token, then
//! [`AgentAttention`]. The LSTM reads one agent's indices only, and the behaviour graph is the
//! whole scene's, so a server runs it once per agent per frame for every target that sees the
//! agent; the QSA token (pair-specific) joins after it.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Bool, Device, Tensor};

use super::attention::{AgentAttention, AgentAttentionConfig};
use super::lstm::{Lstm, LstmConfig};
use crate::features::behaviour::BEHAVIOUR_FEATURES;

/// Sizes of a [`BehaviourEncoder`].
#[derive(Config, Debug)]
pub struct BehaviourEncoderConfig {
    /// Token size (also the QSA token's).
    pub d_model: usize,
    /// LSTM hidden size (BAT: 16).
    #[config(default = 16)]
    pub d_hidden: usize,
    /// Attention heads.
    #[config(default = 4)]
    pub heads: usize,
}

/// The DBP encoder.
#[derive(Module, Debug)]
pub struct BehaviourEncoder {
    /// The per-agent LSTM over the 18 indices.
    pub lstm: Lstm,
    /// `W_j`: `[d_hidden + d, d]`.
    pub join: Linear,
    /// Attention, GLU, MLP, LayerNorm.
    pub tail: AgentAttention,
}

impl BehaviourEncoderConfig {
    /// Initialises the weights on `device`.
    pub fn init(&self, device: &Device) -> BehaviourEncoder {
        BehaviourEncoder {
            lstm: LstmConfig::new(BEHAVIOUR_FEATURES, self.d_hidden).init(device),
            join: LinearConfig::new(self.d_hidden + self.d_model, self.d_model).init(device),
            tail: AgentAttentionConfig::new(self.d_model).with_heads(self.heads).init(device),
        }
    }
}

impl BehaviourEncoder {
    /// `behaviour [B * A, 16, 18]`, `safety` tokens `[B, A, d]`, `padding [B, A]` -> `[B, A, d]`.
    pub fn forward(&self, behaviour: Tensor<3>, safety: Tensor<3>, padding: Tensor<2, Bool>) -> Tensor<3> {
        let [b, a, _] = safety.dims();
        let e = self.lstm.last(behaviour).reshape([b, a, self.lstm.d_hidden]);
        let x = relu(self.join.forward(Tensor::cat(vec![e, safety], 2)));
        self.tail.forward(x, padding)
    }
}
