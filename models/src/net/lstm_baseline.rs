//! The plain LSTM encoder-decoder baseline (`MODEL.md`, "Evaluation protocol"): an LSTM over the
//! target's own history (its `S` deltas; its `P` is zero) and the single-mode decoder. No
//! neighbours, no cognitive features, the same output form as the full model.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::Device;
use burn::tensor::activation::relu;

use super::decoder::{Decoder, DecoderConfig, Output};
use super::input::{Batch, PRIORITY_INPUTS};
use super::lstm::{Lstm, LstmConfig};

/// Sizes of an [`LstmBaseline`].
#[derive(Config, Debug)]
pub struct LstmBaselineConfig {
    /// Encoder LSTM hidden size (CS-LSTM: 64).
    #[config(default = 64)]
    pub d_encoder: usize,
    /// Context size.
    #[config(default = 32)]
    pub d_model: usize,
    /// Decoder LSTM hidden size.
    #[config(default = 32)]
    pub d_decoder: usize,
}

/// The plain LSTM encoder-decoder.
#[derive(Module, Debug)]
pub struct LstmBaseline {
    /// The encoder over the target's history.
    pub encoder: Lstm,
    /// `[d_encoder, d]`.
    pub embed: Linear,
    /// The single-mode decoder.
    pub decoder: Decoder,
}

impl LstmBaselineConfig {
    /// Initialises the weights on `device`.
    pub fn init(&self, device: &Device) -> LstmBaseline {
        LstmBaseline {
            encoder: LstmConfig::new(PRIORITY_INPUTS, self.d_encoder).init(device),
            embed: LinearConfig::new(self.d_encoder, self.d_model).init(device),
            decoder: DecoderConfig::new(self.d_model, self.d_decoder).with_multimodal(false).init(device),
        }
    }
}

impl LstmBaseline {
    /// Predicts the batch's targets.
    pub fn forward(&self, batch: &Batch) -> Output {
        let context = relu(self.embed.forward(self.encoder.last(batch.target_priority())));
        self.decoder.forward(context, batch.velocity.clone())
    }
}
