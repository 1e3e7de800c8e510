//! The cognitive trajectory network of the paper (section 4) in burn, one file per block:
//!
//! | paper | file | block |
//! | --- | --- | --- |
//! | 4.1 Quantitative Safety Assessment | [`safety`] | GCN, attention, GLU, MLP, LayerNorm |
//! | 4.1 Driver Behavior Profiling | [`behaviour`] | LSTM, attention, GLU, MLP, LayerNorm |
//! | 4.2 Priority-Aware | [`priority`] | LSTM over `S` and `P`, attention, GLU, MLP, LayerNorm |
//! | 4.3 Interaction-Aware (Leanformer) | [`leanformer`] | target-query transformer layer |
//! | 4.4 Multimodal decoder | [`decoder`] | 9 modes: LSTM, GroupNorm, MLP, maneuver heads |
//!
//! The encoders' shared tail is [`attention`], their recurrences [`lstm`]; what the network
//! reads is [`input`] (packed from any [`window::WindowInput`]), and the plain LSTM encoder-decoder baseline is [`lstm_baseline`].
//! [`CognitiveConfig`] holds every size and the ablation [`Switches`] (`MODEL.md`: A to F).
//!
//! The network predicts in the target's road frame: positions are offsets from the target's
//! current position, in metres, and the decoder learns the deviation from constant velocity.

pub mod attention;
pub mod behaviour;
pub mod budget;
pub mod decoder;
pub mod input;
pub mod leanformer;
pub mod lstm;
pub mod lstm_baseline;
pub mod priority;
pub mod safety;
pub mod window;

use burn::config::Config;
use burn::module::Module;
use burn::tensor::Device;
use cogtraj_proto::{FUTURE_STEPS, GaussianStep, TargetPrediction};

use behaviour::{BehaviourEncoder, BehaviourEncoderConfig};
use decoder::{Decoder, DecoderConfig, Output};
use input::Batch;
use leanformer::{Leanformer, LeanformerConfig};
use lstm_baseline::{LstmBaseline, LstmBaselineConfig};
use priority::{PriorityEncoder, PriorityEncoderConfig};
use safety::{SafetyEncoder, SafetyEncoderConfig};

/// Which modules the model keeps: the ablations of `MODEL.md` (paper Table 5).
#[derive(Config, Debug, PartialEq)]
pub struct Switches {
    /// The Perceived Safety-Aware module (QSA and DBP); off is ablation B.
    #[config(default = true)]
    pub safety_module: bool,
    /// Driver Behavior Profiling; off is ablation A.
    #[config(default = true)]
    pub behaviour_profiling: bool,
    /// Relative coordinates (`P`); off (absolute road states instead) is ablation C.
    #[config(default = true)]
    pub relative_coordinates: bool,
    /// The Interaction-Aware Leanformer; off (the target's own token goes to the decoder) is
    /// ablation D.
    #[config(default = true)]
    pub interaction: bool,
    /// Nine maneuver modes; off (one mode) is ablation E.
    #[config(default = true)]
    pub multimodal: bool,
}

impl Switches {
    /// The switches of ablation `letter` (`A` to `F`, F the full model).
    pub fn ablation(letter: char) -> Option<Switches> {
        let full = Switches::new();
        Some(match letter.to_ascii_uppercase() {
            'A' => full.with_behaviour_profiling(false),
            'B' => full.with_safety_module(false).with_behaviour_profiling(false),
            'C' => full.with_relative_coordinates(false),
            'D' => full.with_interaction(false),
            'E' => full.with_multimodal(false),
            'F' => full,
            _ => return None,
        })
    }
}

/// Sizes of the cognitive network.
#[derive(Config, Debug)]
pub struct CognitiveConfig {
    /// Token and context size of every block.
    #[config(default = 32)]
    pub d_model: usize,
    /// Attention heads of every attention.
    #[config(default = 4)]
    pub heads: usize,
    /// DBP LSTM hidden size.
    #[config(default = 16)]
    pub d_behaviour: usize,
    /// Priority LSTM hidden size.
    #[config(default = 32)]
    pub d_priority: usize,
    /// Decoder LSTM hidden size.
    #[config(default = 32)]
    pub d_decoder: usize,
    /// Decoder GroupNorm groups.
    #[config(default = 4)]
    pub decoder_groups: usize,
    /// Modules kept.
    #[config(default = "Switches::new()")]
    pub switches: Switches,
}

/// The cognitive network.
#[derive(Module, Debug)]
pub struct Cognitive {
    /// QSA encoder (absent in ablation B).
    pub safety: Option<SafetyEncoder>,
    /// DBP encoder (absent in ablations A and B).
    pub behaviour: Option<BehaviourEncoder>,
    /// Priority-Aware encoder.
    pub priority: PriorityEncoder,
    /// Interaction-Aware module; its token fusion is used even without the attention.
    pub interaction: Leanformer,
    /// Whether the Leanformer's attention runs (off in ablation D).
    pub interact: bool,
    /// Multimodal decoder.
    pub decoder: Decoder,
}

impl CognitiveConfig {
    /// Initialises the weights on `device`.
    pub fn init(&self, device: &Device) -> Cognitive {
        let sw = &self.switches;
        let d = self.d_model;
        let behaviour = sw.safety_module && sw.behaviour_profiling;
        Cognitive {
            safety: sw.safety_module.then(|| SafetyEncoderConfig::new(d).with_heads(self.heads).init(device)),
            behaviour: behaviour.then(|| {
                BehaviourEncoderConfig::new(d).with_d_hidden(self.d_behaviour).with_heads(self.heads).init(device)
            }),
            priority: PriorityEncoderConfig::new(d, self.d_priority).with_heads(self.heads).init(device),
            interaction: LeanformerConfig::new(1 + usize::from(sw.safety_module) + usize::from(behaviour), d)
                .with_heads(self.heads)
                .init(device),
            interact: sw.interaction,
            decoder: DecoderConfig::new(d, self.d_decoder)
                .with_groups(self.decoder_groups)
                .with_multimodal(sw.multimodal)
                .init(device),
        }
    }
}

impl Cognitive {
    /// Predicts the batch's targets.
    pub fn forward(&self, batch: &Batch) -> Output {
        let mut streams = Vec::with_capacity(3);
        if let Some(safety) = &self.safety {
            let q = safety.forward(batch.safety.clone(), batch.adjacency.clone(), batch.padding.clone());
            if let Some(behaviour) = &self.behaviour {
                streams.push(behaviour.forward(batch.behaviour.clone(), q.clone(), batch.padding.clone()));
            }
            streams.push(q);
        }
        streams.push(self.priority.forward(batch.priority.clone(), batch.padding.clone()));
        let tokens = self.interaction.fuse(streams);
        let context = if self.interact {
            self.interaction.forward(tokens, batch.padding.clone())
        } else {
            let [b, _, d] = tokens.dims();
            tokens.narrow(1, 0, 1).reshape([b, d])
        };
        self.decoder.forward(context, batch.velocity.clone())
    }
}

/// Any trainable predictor of this module: the cognitive network or the LSTM baseline.
#[derive(Config, Debug)]
pub enum NetworkConfig {
    /// The paper's model.
    Cognitive(CognitiveConfig),
    /// The plain LSTM encoder-decoder baseline.
    Lstm(LstmBaselineConfig),
}

/// A trainable predictor.
// One network lives per process, so the variants' size difference costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Network {
    /// The paper's model.
    Cognitive(Cognitive),
    /// The plain LSTM encoder-decoder baseline.
    Lstm(LstmBaseline),
}

impl NetworkConfig {
    /// Initialises the weights on `device`.
    pub fn init(&self, device: &Device) -> Network {
        match self {
            NetworkConfig::Cognitive(c) => Network::Cognitive(c.init(device)),
            NetworkConfig::Lstm(c) => Network::Lstm(c.init(device)),
        }
    }

    /// Whether the inputs carry absolute states instead of `P` (ablation C).
    pub fn absolute_inputs(&self) -> bool {
        matches!(self, NetworkConfig::Cognitive(c) if !c.switches.relative_coordinates)
    }
}

impl Network {
    /// Predicts the batch's targets.
    pub fn forward(&self, batch: &Batch) -> Output {
        match self {
            Network::Cognitive(m) => m.forward(batch),
            Network::Lstm(m) => m.forward(batch),
        }
    }
}

/// The predictions of an output as the wire form, one per sample, positions made absolute by
/// adding each target's current position `(s, d)` (metres).
pub fn to_predictions(output: &Output, positions: &[[f32; 2]], agent_ids: &[u32]) -> Vec<TargetPrediction> {
    let [b, m, t, _] = output.mu.dims();
    let vec = |x: burn::tensor::Tensor<4>| x.into_data().try_to_vec::<f32>().unwrap_or_default();
    let (mu, sigma) = (vec(output.mu.clone()), vec(output.sigma.clone()));
    let rho: Vec<f32> = output.rho.clone().into_data().try_to_vec().unwrap_or_default();
    let logp: Vec<f32> = output.mode_log_probabilities().into_data().try_to_vec().unwrap_or_default();
    (0..b)
        .map(|i| {
            let mut p = TargetPrediction::default();
            p.reset(agent_ids.get(i).copied().unwrap_or(0), m as u32);
            for mode in 0..m {
                p.probabilities[mode] = logp[i * m + mode].exp();
                for k in 0..t.min(FUTURE_STEPS) {
                    let at = (i * m + mode) * t + k;
                    p.modes[mode][k] = GaussianStep {
                        mu_s: positions[i][0] + mu[at * 2],
                        mu_d: positions[i][1] + mu[at * 2 + 1],
                        sigma_s: sigma[at * 2],
                        sigma_d: sigma[at * 2 + 1],
                        rho: rho[at],
                    };
                }
            }
            p
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use input::InputScale;

    /// Every ablation runs, gives nine modes (one for E) per target, finite numbers, and mode
    /// probabilities that sum to 1.
    #[test]
    fn every_ablation_predicts_modes_whose_probabilities_sum_to_one() {
        let device = Device::default();
        let sample = input::tests::two_agents();
        for letter in ['A', 'B', 'C', 'D', 'E', 'F'] {
            let config = CognitiveConfig::new().with_d_model(8).with_d_priority(8).with_d_decoder(8).with_heads(2);
            let switches = Switches::ablation(letter).unwrap();
            let network = NetworkConfig::Cognitive(config.with_switches(switches));
            let scale = InputScale::fit(std::slice::from_ref(&sample), network.absolute_inputs());
            let batch = Batch::new(&[&sample, &sample], &scale, &device);
            let out = network.init(&device).forward(&batch);
            let modes = if letter == 'E' { 1 } else { decoder::MODES };
            assert_eq!(out.mu.dims(), [2, modes, FUTURE_STEPS, 2], "{letter}");
            for p in to_predictions(&out, &[sample.position(); 2], &[7, 8]) {
                let total: f32 = p.probabilities[..modes].iter().sum();
                assert!((total - 1.0).abs() < 1e-5, "{letter}: {total}");
                assert!(p.modes[..modes].iter().flatten().all(|s| s.mu_s.is_finite() && s.sigma_s > 0.0));
            }
        }
        let lstm = NetworkConfig::Lstm(LstmBaselineConfig::new().with_d_encoder(8).with_d_model(8).with_d_decoder(8));
        let scale = InputScale::fit(std::slice::from_ref(&sample), false);
        let out = lstm.init(&device).forward(&Batch::new(&[&sample], &scale, &device));
        assert_eq!(out.mu.dims(), [1, 1, FUTURE_STEPS, 2]);
    }

    /// Ablation B drops both perceived-safety encoders, A only DBP, D keeps the token fusion.
    #[test]
    fn ablations_remove_their_modules() {
        let device = Device::default();
        let build = |l| {
            CognitiveConfig::new()
                .with_d_model(8)
                .with_heads(2)
                .with_switches(Switches::ablation(l).unwrap())
                .init(&device)
        };
        let (a, b, d) = (build('A'), build('B'), build('D'));
        assert!(a.safety.is_some() && a.behaviour.is_none());
        assert!(b.safety.is_none() && b.behaviour.is_none());
        assert!(!d.interact && d.safety.is_some());
        assert!(Switches::ablation('G').is_none());
    }
}
