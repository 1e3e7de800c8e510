//! The training losses (`MODEL.md`, "Network"), each over the known future steps of the
//! ground-truth maneuver's mode (as CS-LSTM and BAT train; at test time the model's own
//! probabilities choose):
//! - MSE of the mean (m^2), and RMSE its square root (m);
//! - NLL of the bivariate Gaussian per step (nats):
//!   `ln(2 pi sx sy sqrt(1 - rho^2)) + (zx^2 - 2 rho zx zy + zy^2) / (2 (1 - rho^2))`;
//! - cross-entropy of the lateral and longitudinal heads;
//! - optionally (`TrainConfig::train_ranked_mode`), the MSE of the mode the model itself ranks
//!   first, added to the true mode's: the evaluation reports that mode, so this trains it to
//!   hedge over every window it is chosen for (the ranking is not differentiated through);
//! - fused with learned task uncertainties (Kendall et al. 2018): `sum_k exp(-s_k) L_k + s_k`,
//!   `s_k` clamped to [-3, 3] because an NLL can be negative, where the unclamped optimum of
//!   `s_k` would not exist.

use burn::config::Config;
use burn::module::{Module, Param};
use burn::tensor::{Device, Int, Tensor};

use crate::net::decoder::Output;
use crate::net::input::Batch;

/// The learned log-variances of the three tasks.
#[derive(Module, Debug)]
pub struct TaskWeights {
    /// `s` of RMSE, NLL and cross-entropy: `[3]`.
    pub log_variance: Param<Tensor<1>>,
}

/// How losses are fused.
#[derive(Config, Debug, Copy, PartialEq)]
pub enum Objective {
    /// MSE of the mean only (warm-up).
    Mse,
    /// Kendall-weighted RMSE, NLL and cross-entropy.
    Kendall,
}

impl TaskWeights {
    /// `s = 0` for every task.
    pub fn new(device: &Device) -> Self {
        Self { log_variance: Param::from_tensor(Tensor::zeros([3], device)) }
    }
}

/// The loss terms of one batch, each a scalar tensor `[1]`.
pub struct Terms {
    /// Mean squared error of the true mode's mean, m^2.
    pub mse: Tensor<1>,
    /// Mean NLL of the true mode per step, nats.
    pub nll: Tensor<1>,
    /// Cross-entropy of the maneuver heads (0 with one mode), nats.
    pub cross_entropy: Tensor<1>,
    /// Mean Euclidean error of the true mode's mean (ADE), metres; reported, not optimised.
    pub ade: Tensor<1>,
    /// Mean squared error of the mode the model ranks first, m^2 (with `ranked`, else absent).
    pub ranked_mse: Option<Tensor<1>>,
}

/// Selects mode `index [B]` of `x [B, M, T, C]` -> `[B, T, C]`.
fn mode_of<const D: usize>(x: Tensor<D>, index: &Tensor<1, Int>) -> Tensor<D> {
    let dims = x.dims();
    if dims[1] == 1 {
        return x;
    }
    let mut shape = dims;
    shape[1] = 1;
    let mut index_shape = [1; D];
    index_shape[0] = dims[0];
    let index = index.clone().reshape(index_shape).expand(shape);
    x.gather(1, index)
}

impl Terms {
    /// The terms of `output` against the batch's truth; `ranked` adds [`Terms::ranked_mse`].
    pub fn new(output: &Output, batch: &Batch, ranked: bool) -> Terms {
        let [b, _, t, _] = output.mu.dims();
        let known = batch.known.clone();
        let count = known.clone().sum().clamp_min(1.0);
        let maneuver = batch.maneuver();
        let mu = mode_of(output.mu.clone(), &maneuver).reshape([b, t, 2]);
        let sigma = mode_of(output.sigma.clone(), &maneuver).reshape([b, t, 2]);
        let rho = mode_of(output.rho.clone().unsqueeze_dim::<4>(3), &maneuver).reshape([b, t]);
        let error = batch.future.clone() - mu;
        let squared = error.clone().powi_scalar(2).sum_dim(2).reshape([b, t]);
        let mse = (squared.clone() * known.clone()).sum() / count.clone();
        let ranked_mse = (ranked && output.maneuver_log_probabilities.is_some()).then(|| {
            let first = output.mode_log_probabilities().detach().argmax(1).reshape([b]);
            let mu = mode_of(output.mu.clone(), &first).reshape([b, t, 2]);
            let squared = (batch.future.clone() - mu).powi_scalar(2).sum_dim(2).reshape([b, t]);
            (squared * known.clone()).sum() / count.clone()
        });
        let ade = (squared.sqrt() * known.clone()).sum().detach() / count.clone().detach();
        let z = error / sigma.clone();
        let zx = z.clone().narrow(2, 0, 1).reshape([b, t]);
        let zy = z.narrow(2, 1, 1).reshape([b, t]);
        let one_minus = rho.clone().powi_scalar(2).neg().add_scalar(1.0);
        let quadratic = (zx.clone().powi_scalar(2) - zx * zy.clone() * rho.mul_scalar(2.0) + zy.powi_scalar(2))
            / one_minus.clone().mul_scalar(2.0);
        let log_det = sigma.log().sum_dim(2).reshape([b, t]) + one_minus.log().mul_scalar(0.5);
        let nll_step = log_det + quadratic + (2.0 * std::f32::consts::PI).ln();
        let nll = (nll_step * known).sum() / count;
        let cross_entropy = match &output.maneuver_log_probabilities {
            Some((lat, lon)) => {
                let pick = |logp: &Tensor<2>, class: &Tensor<1, Int>| {
                    logp.clone().gather(1, class.clone().reshape([b, 1])).mean().neg()
                };
                pick(lat, &batch.lateral) + pick(lon, &batch.longitudinal)
            }
            None => Tensor::zeros([1], &batch.known.device()),
        };
        Terms { mse, nll, cross_entropy, ade, ranked_mse }
    }

    /// The loss to minimise under `objective`.
    pub fn loss(&self, objective: Objective, weights: &TaskWeights) -> Tensor<1> {
        let mse = match &self.ranked_mse {
            Some(ranked) => self.mse.clone() + ranked.clone(),
            None => self.mse.clone(),
        };
        match objective {
            Objective::Mse => mse,
            Objective::Kendall => {
                let s = weights.log_variance.val().clamp(-3.0, 3.0);
                let terms =
                    Tensor::cat(vec![mse.add_scalar(1e-6).sqrt(), self.nll.clone(), self.cross_entropy.clone()], 0);
                (s.clone().neg().exp() * terms + s).sum()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::input::{InputScale, tests::two_agents};
    use burn::tensor::Tensor;

    /// The batch of [`two_agents`] and an output whose true mode (4) predicts the origin with
    /// unit spreads, every other mode (100, 100), and maneuver heads with log-probabilities
    /// `heads` (lateral and longitudinal alike).
    fn batch_and_output(heads: [f32; 3], device: &Device) -> (Batch, Output) {
        let sample = two_agents();
        let batch = Batch::new(&[&sample], &InputScale::fit(std::slice::from_ref(&sample), false), device);
        let mut mu = vec![100f32; 9 * 25 * 2];
        mu[4 * 50..5 * 50].fill(0.0);
        let heads = || Tensor::<1>::from_floats(heads, device).reshape([1, 3]);
        let output = Output {
            mu: Tensor::<1>::from_floats(mu.as_slice(), device).reshape([1, 9, 25, 2]),
            sigma: Tensor::ones([1, 9, 25, 2], device),
            rho: Tensor::zeros([1, 9, 25], device),
            maneuver_log_probabilities: Some((heads(), heads())),
        };
        (batch, output)
    }

    /// Every future step is 3 m along and 4 m across. The true mode (4) predicts the origin with
    /// unit spreads: MSE = 25 m^2, NLL = ln(2 pi) + 25 / 2 = 14.338 nats; uniform maneuver
    /// heads give a cross-entropy of 2 ln 3 = 2.197 nats. The other modes are far off and must
    /// not count.
    #[test]
    fn the_terms_of_the_true_mode_by_hand() {
        let device = Device::default();
        let (batch, output) = batch_and_output([-(3f32.ln()); 3], &device);
        let t = Terms::new(&output, &batch, false);
        let scalar = |x: Tensor<1>| x.into_scalar::<f32>();
        assert!((scalar(t.mse.clone()) - 25.0).abs() < 1e-4);
        assert!((scalar(t.ade.clone()) - 5.0).abs() < 1e-4);
        assert!((scalar(t.nll.clone()) - 14.3379).abs() < 1e-3);
        assert!((scalar(t.cross_entropy.clone()) - 2.1972).abs() < 1e-3);
        // Kendall with s = 0: RMSE + NLL + CE = 5 + 14.338 + 2.197.
        let fused = scalar(t.loss(Objective::Kendall, &TaskWeights::new(&device)));
        assert!((fused - 21.535).abs() < 1e-2, "{fused}");
        assert!((scalar(t.loss(Objective::Mse, &TaskWeights::new(&device))) - 25.0).abs() < 1e-4);
        assert!(t.ranked_mse.is_none());
    }

    /// The heads rank mode 0 (keep, normal) first; it predicts (100, 100) for a truth of (3, 4):
    /// its MSE is 97^2 + 96^2 = 18625 m^2, and the MSE objective adds it to the true mode's 25.
    #[test]
    fn the_ranked_mode_term_follows_the_models_own_ranking() {
        let device = Device::default();
        let (batch, output) = batch_and_output([-0.1, -3.0, -3.0], &device);
        let t = Terms::new(&output, &batch, true);
        let ranked = t.ranked_mse.clone().expect("a ranked term").into_scalar::<f32>();
        assert!((ranked - 18625.0).abs() < 1e-1, "{ranked}");
        let total = t.loss(Objective::Mse, &TaskWeights::new(&device)).into_scalar::<f32>();
        assert!((total - 18650.0).abs() < 1e-1, "{total}");
    }
}
