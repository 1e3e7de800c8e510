//! The LSTM cell every recurrent block of the network uses (encoders and decoder).
//!
//! `[i, f, g, o] = x_t W_x + b + h_{t-1} W_h`; `c_t = sigmoid(f) * c_{t-1} + sigmoid(i) *
//! tanh(g)`; `h_t = sigmoid(o) * tanh(c_t)`. The input projection `x_t W_x + b` is one matrix
//! product over all steps ([`Lstm::project`]), separate from the recurrence ([`Lstm::run`]):
//! a past step's projection never changes, so a server can cache it, and a decoder whose input
//! is the same at every step projects it once.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};

/// Sizes of an [`Lstm`].
#[derive(Config, Debug)]
pub struct LstmConfig {
    /// Input features per step.
    pub d_input: usize,
    /// Hidden (and cell) size.
    pub d_hidden: usize,
}

/// A single-layer LSTM.
#[derive(Module, Debug)]
pub struct Lstm {
    /// `W_x` and `b`: `[d_input, 4 * d_hidden]`, gates in the order i, f, g, o.
    pub input: Linear,
    /// `W_h`: `[d_hidden, 4 * d_hidden]`, no bias.
    pub recurrent: Linear,
    /// Hidden size.
    pub d_hidden: usize,
}

impl LstmConfig {
    /// Initialises the weights on `device`.
    pub fn init(&self, device: &Device) -> Lstm {
        Lstm {
            input: LinearConfig::new(self.d_input, 4 * self.d_hidden).init(device),
            recurrent: LinearConfig::new(self.d_hidden, 4 * self.d_hidden).with_bias(false).init(device),
            d_hidden: self.d_hidden,
        }
    }
}

/// The input of a recurrence: a projection per step, or one projection for every step.
pub enum Projected {
    /// `[N, T, 4h]`.
    PerStep(Tensor<3>),
    /// `[N, 4h]`, the same at each of the given number of steps.
    Constant(Tensor<2>, usize),
}

impl Lstm {
    /// `x W_x + b` of every step. `[N, T, d_input] -> [N, T, 4h]`.
    pub fn project(&self, x: Tensor<3>) -> Tensor<3> {
        self.input.forward(x)
    }

    /// Runs the recurrence from a zero state and returns the hidden state after every step,
    /// `[N, T, h]`, or after the last only (`[N, 1, h]`) when `all_steps` is false.
    pub fn run(&self, projected: Projected, all_steps: bool) -> Tensor<3> {
        let (n, steps, device) = match &projected {
            Projected::PerStep(x) => (x.dims()[0], x.dims()[1], x.device()),
            Projected::Constant(x, steps) => (x.dims()[0], *steps, x.device()),
        };
        let h_size = self.d_hidden;
        let mut h = Tensor::<2>::zeros([n, h_size], &device);
        let mut c = Tensor::<2>::zeros([n, h_size], &device);
        let mut out = Vec::with_capacity(if all_steps { steps } else { 1 });
        for t in 0..steps {
            let x = match &projected {
                Projected::PerStep(x) => x.clone().narrow(1, t, 1).reshape([n, 4 * h_size]),
                Projected::Constant(x, _) => x.clone(),
            };
            let gates = if t == 0 { x } else { x + self.recurrent.forward(h.clone()) };
            let [i, f, g, o]: [Tensor<2>; 4] = gates.chunk(4, 1).try_into().expect("four gates");
            c = sigmoid(f) * c + sigmoid(i) * g.tanh();
            h = sigmoid(o) * c.clone().tanh();
            if all_steps {
                out.push(h.clone().unsqueeze_dim::<3>(1));
            }
        }
        if all_steps { Tensor::cat(out, 1) } else { h.unsqueeze_dim::<3>(1) }
    }

    /// The last hidden state over a sequence: `[N, T, d_input] -> [N, h]`.
    pub fn last(&self, x: Tensor<3>) -> Tensor<2> {
        let n = x.dims()[0];
        self.run(Projected::PerStep(self.project(x)), false).reshape([n, self.d_hidden])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Param;
    use burn::tensor::TensorData;

    /// One input, hidden size 1, every weight 0.5 and no bias, x = 1 for two steps:
    /// step 1: gates 0.5 each, c1 = s(0.5) tanh(0.5) = 0.6225 * 0.4621 = 0.2877,
    /// h1 = 0.6225 * tanh(0.2877) = 0.6225 * 0.2800 = 0.1743;
    /// step 2: gates 0.5 + 0.5 * 0.1743 = 0.5872, s = 0.6427, tanh = 0.5279,
    /// c2 = 0.6427 * 0.2877 + 0.6427 * 0.5279 = 0.5242, h2 = 0.6427 * tanh(0.5242) = 0.3097.
    #[test]
    fn two_steps_by_hand() {
        let device = Device::default();
        let mut lstm = LstmConfig::new(1, 1).init(&device);
        lstm.input.weight = Param::from_tensor(Tensor::from_data(TensorData::new(vec![0.5f32; 4], [1, 4]), &device));
        lstm.input.bias = None;
        lstm.recurrent.weight =
            Param::from_tensor(Tensor::from_data(TensorData::new(vec![0.5f32; 4], [1, 4]), &device));
        let x = Tensor::<3>::ones([1, 2, 1], &device);
        let h: Vec<f32> = lstm.run(Projected::PerStep(lstm.project(x.clone())), true).into_data().try_to_vec().unwrap();
        assert!((h[0] - 0.1743).abs() < 1e-3, "{h:?}");
        assert!((h[1] - 0.3097).abs() < 1e-3, "{h:?}");
        let constant = lstm.run(Projected::Constant(lstm.input.forward(Tensor::<2>::ones([1, 1], &device)), 2), true);
        let c: Vec<f32> = constant.into_data().try_to_vec().unwrap();
        assert_eq!(c, h, "a constant input gives the same steps");
    }
}
