//! The Interaction-Aware module (paper section 4.3): the "Leanformer", a lightweight transformer
//! over the three streams.
//!
//! Each agent's token is its QSA, DBP and priority tokens concatenated and projected,
//! `z_j = [q_j, b_j, p_j] W_z`. Lean: only the target asks. One query (the target's token)
//! attends over all agents' tokens, so the cost grows linearly with the agents instead of
//! quadratically: `u = LayerNorm(z_0 + MHA(z_0, Z, Z))`, `c = LayerNorm(u + FFN(u))`.

use burn::config::Config;
use burn::module::Module;
use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Bool, Device, Tensor};

/// Sizes of a [`Leanformer`].
#[derive(Config, Debug)]
pub struct LeanformerConfig {
    /// Streams concatenated per agent (3 in the full model).
    pub streams: usize,
    /// Token size.
    pub d_model: usize,
    /// Attention heads.
    #[config(default = 4)]
    pub heads: usize,
}

/// The Leanformer.
#[derive(Module, Debug)]
pub struct Leanformer {
    /// `W_z`: `[streams * d, d]`.
    pub fuse: Linear,
    /// The target's attention over all agents.
    pub attention: MultiHeadAttention,
    /// LayerNorm after attention.
    pub norm_attention: LayerNorm,
    /// FFN hidden layer: `[d, 2d]`.
    pub ffn_in: Linear,
    /// FFN output: `[2d, d]`.
    pub ffn_out: Linear,
    /// LayerNorm after the FFN.
    pub norm_ffn: LayerNorm,
}

impl LeanformerConfig {
    /// Initialises the weights on `device`.
    pub fn init(&self, device: &Device) -> Leanformer {
        let d = self.d_model;
        Leanformer {
            fuse: LinearConfig::new(self.streams * d, d).init(device),
            attention: MultiHeadAttentionConfig::new(d, self.heads).with_dropout(0.0).init(device),
            norm_attention: LayerNormConfig::new(d).init(device),
            ffn_in: LinearConfig::new(d, 2 * d).init(device),
            ffn_out: LinearConfig::new(2 * d, d).init(device),
            norm_ffn: LayerNormConfig::new(d).init(device),
        }
    }
}

impl Leanformer {
    /// The per-agent tokens of the concatenated `streams` (each `[B, A, d]`): `[B, A, d]`.
    pub fn fuse(&self, streams: Vec<Tensor<3>>) -> Tensor<3> {
        self.fuse.forward(Tensor::cat(streams, 2))
    }

    /// Agent tokens `[B, A, d]` and `padding [B, A]` -> the target's context `[B, d]`.
    pub fn forward(&self, tokens: Tensor<3>, padding: Tensor<2, Bool>) -> Tensor<2> {
        let [b, _, d] = tokens.dims();
        let target = tokens.clone().narrow(1, 0, 1);
        let a = self.attention.forward(MhaInput::new(target.clone(), tokens.clone(), tokens).mask_pad(padding)).context;
        let u = self.norm_attention.forward(target + a);
        let c = self.norm_ffn.forward(u.clone() + self.ffn_out.forward(relu(self.ffn_in.forward(u))));
        c.reshape([b, d])
    }
}
