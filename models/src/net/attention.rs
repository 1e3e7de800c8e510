//! The tail every encoder of the paper shares (section 4.1 and 4.2): multi-head self-attention
//! across the agents of a window, a gated linear unit, an MLP, and LayerNorm.
//!
//! `a = MHA(x, x, x)`, `h = x + GLU(a)` with `GLU(a) = (a W_1) * sigmoid(a W_2)`, and
//! `y = LayerNorm(h + MLP(h))`.

use burn::config::Config;
use burn::module::Module;
use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Bool, Device, Tensor};

/// Sizes of an [`AgentAttention`].
#[derive(Config, Debug)]
pub struct AgentAttentionConfig {
    /// Token size.
    pub d_model: usize,
    /// Attention heads.
    #[config(default = 4)]
    pub heads: usize,
}

/// Attention across agents, GLU, MLP and LayerNorm.
#[derive(Module, Debug)]
pub struct AgentAttention {
    /// Self-attention across the agents of a window.
    pub attention: MultiHeadAttention,
    /// Both halves of the GLU: `[d, 2d]`.
    pub gate: Linear,
    /// MLP hidden layer: `[d, 2d]`.
    pub mlp_in: Linear,
    /// MLP output layer: `[2d, d]`.
    pub mlp_out: Linear,
    /// The closing LayerNorm.
    pub norm: LayerNorm,
}

impl AgentAttentionConfig {
    /// Initialises the weights on `device`.
    pub fn init(&self, device: &Device) -> AgentAttention {
        let d = self.d_model;
        AgentAttention {
            attention: MultiHeadAttentionConfig::new(d, self.heads).with_dropout(0.0).init(device),
            gate: LinearConfig::new(d, 2 * d).init(device),
            mlp_in: LinearConfig::new(d, 2 * d).init(device),
            mlp_out: LinearConfig::new(2 * d, d).init(device),
            norm: LayerNormConfig::new(d).init(device),
        }
    }
}

/// `a * sigmoid(b)` of the two halves of the last dimension.
pub fn glu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let [a, b]: [Tensor<D>; 2] = x.chunk(2, D - 1).try_into().expect("two halves");
    a * sigmoid(b)
}

impl AgentAttention {
    /// `[B, A, d]` tokens, `[B, A]` padding (true: no agent) -> `[B, A, d]`.
    pub fn forward(&self, x: Tensor<3>, padding: Tensor<2, Bool>) -> Tensor<3> {
        let a = self.attention.forward(MhaInput::self_attn(x.clone()).mask_pad(padding)).context;
        let h = x + glu(self.gate.forward(a));
        let m = self.mlp_out.forward(relu(self.mlp_in.forward(h.clone())));
        self.norm.forward(h + m)
    }
}
