//! Quantitative Safety Assessment encoder (paper section 4.1, eq. 3-13 give its inputs): a graph
//! convolution over each agent's perceived-safety values against the target, then the shared
//! attention tail.
//!
//! `X = relu(q W_q)` with `q` an agent's 16 steps x (1/TTC, TET, TIT, SPR, DRV), flattened;
//! `H = relu(Â X W_g)` with `Â = D^-1/2 (W + I) D^-1/2` over the window's agents at the current
//! step (tie strengths `W` as in the behaviour graph); then [`AgentAttention`].

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Bool, Device, Tensor};

use super::attention::{AgentAttention, AgentAttentionConfig};
use crate::data::windows::HISTORY;
use crate::features::safety::PAIR_FEATURES;

/// Sizes of a [`SafetyEncoder`].
#[derive(Config, Debug)]
pub struct SafetyEncoderConfig {
    /// Token size.
    pub d_model: usize,
    /// Attention heads.
    #[config(default = 4)]
    pub heads: usize,
}

/// The QSA encoder.
#[derive(Module, Debug)]
pub struct SafetyEncoder {
    /// `W_q`: `[16 * 5, d]`.
    pub node: Linear,
    /// `W_g`: `[d, d]`.
    pub graph: Linear,
    /// Attention, GLU, MLP, LayerNorm.
    pub tail: AgentAttention,
}

impl SafetyEncoderConfig {
    /// Initialises the weights on `device`.
    pub fn init(&self, device: &Device) -> SafetyEncoder {
        SafetyEncoder {
            node: LinearConfig::new(HISTORY * PAIR_FEATURES, self.d_model).init(device),
            graph: LinearConfig::new(self.d_model, self.d_model).init(device),
            tail: AgentAttentionConfig::new(self.d_model).with_heads(self.heads).init(device),
        }
    }
}

impl SafetyEncoder {
    /// `safety [B, A, 80]`, `adjacency [B, A, A]`, `padding [B, A]` -> `[B, A, d]`.
    pub fn forward(&self, safety: Tensor<3>, adjacency: Tensor<3>, padding: Tensor<2, Bool>) -> Tensor<3> {
        let x = relu(self.node.forward(safety));
        let h = relu(self.graph.forward(adjacency.matmul(x)));
        self.tail.forward(h, padding)
    }
}
