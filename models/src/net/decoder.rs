//! Multimodal decoder (paper section 4.4): nine maneuver-conditioned modes (3 lateral x 3
//! longitudinal, as BAT and STDAN), each an LSTM over the 25 future steps, GroupNorm and an MLP
//! giving a bivariate Gaussian per step; the mode probabilities come from a lateral and a
//! longitudinal classifier head.
//!
//! For mode `m = 3 * lateral + longitudinal` with one-hot maneuver `e_m`:
//! `h_1..h_25 = LSTM([c, e_m])` (the same input at every step, projected once),
//! `r_k = MLP(GroupNorm(h_k))`, and at time `t_k = 0.2 k` s:
//! - `mu_k = v t_k + r_k[0..2] * t_k` (metres from the current position): the deviation from
//!   constant velocity, scaled with the horizon;
//! - `sigma_k = exp(r_k[2..4]) * (0.2 s + t_k)` (metres); `rho_k = 0.95 tanh(r_k[4])`;
//! - `P(m) = softmax(c W_lat)[lateral] * softmax(c W_lon)[longitudinal]`.
//!
//! With one mode (ablation E, and the plain LSTM baseline) the maneuver input is zero and there
//! are no heads. All modes run as one batch of `B * M` sequences.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{GroupNorm, GroupNormConfig, Linear, LinearConfig};
use burn::tensor::activation::{log_softmax, relu};
use burn::tensor::{Device, Tensor, TensorData};
use cogtraj_proto::{FUTURE_STEPS, STEP_SECONDS};

use super::lstm::{Lstm, LstmConfig, Projected};

/// Lateral maneuvers: keep, left, right.
pub const LATERAL: usize = 3;
/// Longitudinal maneuvers: normal, brake, accelerate.
pub const LONGITUDINAL: usize = 3;
/// Modes of the multimodal decoder.
pub const MODES: usize = LATERAL * LONGITUDINAL;
/// Numbers per step: mu_s, mu_d, sigma_s, sigma_d, rho.
const STEP_OUTPUTS: usize = 5;

/// Sizes of a [`Decoder`].
#[derive(Config, Debug)]
pub struct DecoderConfig {
    /// Context size.
    pub d_model: usize,
    /// LSTM hidden size.
    pub d_hidden: usize,
    /// GroupNorm groups (must divide `d_hidden`).
    #[config(default = 4)]
    pub groups: usize,
    /// Nine maneuver modes with classifier heads, or one mode.
    #[config(default = true)]
    pub multimodal: bool,
}

/// The multimodal decoder.
#[derive(Module, Debug)]
pub struct Decoder {
    /// The lateral head `W_lat`: `[d, 3]` (absent with one mode).
    pub lateral: Option<Linear>,
    /// The longitudinal head `W_lon`: `[d, 3]` (absent with one mode).
    pub longitudinal: Option<Linear>,
    /// The LSTM over the future steps, input `[c, e_m]`.
    pub lstm: Lstm,
    /// GroupNorm over the hidden state.
    pub norm: GroupNorm,
    /// MLP hidden layer: `[h, h]`.
    pub mlp_in: Linear,
    /// MLP output: `[h, 5]`.
    pub mlp_out: Linear,
    /// Modes produced: 9 or 1.
    pub modes: usize,
}

/// What the network predicts for a batch.
#[derive(Debug, Clone)]
pub struct Output {
    /// Means, metres from the target's current position: `[B, M, 25, 2]` (s, d).
    pub mu: Tensor<4>,
    /// Standard deviations, metres: `[B, M, 25, 2]`.
    pub sigma: Tensor<4>,
    /// Correlations: `[B, M, 25]`.
    pub rho: Tensor<3>,
    /// Lateral and longitudinal log-probabilities, `[B, 3]` each (absent with one mode).
    pub maneuver_log_probabilities: Option<(Tensor<2>, Tensor<2>)>,
}

impl Output {
    /// Log-probability of each mode, `[B, M]` (0 with one mode).
    pub fn mode_log_probabilities(&self) -> Tensor<2> {
        let [b, m, _, _] = self.mu.dims();
        match &self.maneuver_log_probabilities {
            None => Tensor::zeros([b, m], &self.mu.device()),
            Some((lat, lon)) => (lat.clone().unsqueeze_dim::<3>(2) + lon.clone().unsqueeze_dim::<3>(1)).reshape([b, m]),
        }
    }
}

impl DecoderConfig {
    /// Initialises the weights on `device`.
    pub fn init(&self, device: &Device) -> Decoder {
        let head = |n| self.multimodal.then(|| LinearConfig::new(self.d_model, n).init(device));
        Decoder {
            lateral: head(LATERAL),
            longitudinal: head(LONGITUDINAL),
            lstm: LstmConfig::new(self.d_model + LATERAL + LONGITUDINAL, self.d_hidden).init(device),
            norm: GroupNormConfig::new(self.groups, self.d_hidden).init(device),
            mlp_in: LinearConfig::new(self.d_hidden, self.d_hidden).init(device),
            mlp_out: LinearConfig::new(self.d_hidden, STEP_OUTPUTS).init(device),
            modes: if self.multimodal { MODES } else { 1 },
        }
    }
}

/// The one-hot maneuvers of the modes, `[M, 6]` (zeros with one mode).
fn maneuvers(modes: usize, device: &Device) -> Tensor<2> {
    let mut e = vec![0f32; modes * (LATERAL + LONGITUDINAL)];
    if modes == MODES {
        for m in 0..MODES {
            e[m * 6 + m / LONGITUDINAL] = 1.0;
            e[m * 6 + LATERAL + m % LONGITUDINAL] = 1.0;
        }
    }
    Tensor::from_data(TensorData::new(e, [modes, LATERAL + LONGITUDINAL]), device)
}

impl Decoder {
    /// Context `[B, d]` and the target's current velocity `[B, 2]` (m/s) -> the modes.
    pub fn forward(&self, context: Tensor<2>, velocity: Tensor<2>) -> Output {
        let [b, d] = context.dims();
        let (m, t, h) = (self.modes, FUTURE_STEPS, self.lstm.d_hidden);
        let device = context.device();
        let input = Tensor::cat(
            vec![
                context.clone().unsqueeze_dim::<3>(1).expand([b, m, d]),
                maneuvers(m, &device).unsqueeze_dim::<3>(0).expand([b, m, LATERAL + LONGITUDINAL]),
            ],
            2,
        )
        .reshape([b * m, d + LATERAL + LONGITUDINAL]);
        let hidden = self.lstm.run(Projected::Constant(self.lstm.input.forward(input), t), true);
        let normed = self.norm.forward(hidden.reshape([b * m * t, h]));
        let r = self.mlp_out.forward(relu(self.mlp_in.forward(normed))).reshape([b, m, t, STEP_OUTPUTS]);
        let times: Vec<f32> = (1..=t).map(|k| k as f32 * STEP_SECONDS).collect();
        let times = Tensor::<1>::from_data(TensorData::new(times, [t]), &device).reshape([1, 1, t, 1]);
        let cv = velocity.reshape([b, 1, 1, 2]) * times.clone();
        let mu = cv + r.clone().narrow(3, 0, 2) * times.clone();
        let sigma = r.clone().narrow(3, 2, 2).clamp(-6.0, 4.0).exp() * (times + STEP_SECONDS);
        let rho = r.narrow(3, 4, 1).tanh().mul_scalar(0.95).reshape([b, m, t]);
        let heads = self.lateral.as_ref().zip(self.longitudinal.as_ref());
        let maneuver_log_probabilities = heads
            .map(|(lat, lon)| (log_softmax(lat.forward(context.clone()), 1), log_softmax(lon.forward(context), 1)));
        Output { mu, sigma, rho, maneuver_log_probabilities }
    }
}
