//! A linear layer `y = x W + b` in the engine's precision: f32, or int8 weights with int8
//! activations quantised per row (see [`super::kernels::int8`]).

use super::kernels::{Isa, f32 as kf32, int8};

/// Numbers the engine computes with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// f32 everywhere: the reference that must match burn's forward.
    F32,
    /// int8 weights (symmetric, per output channel) and activations (per row, at run time; on
    /// AVX2 in 7 of the 8 bits, see `kernels::int8`) in every matrix product; element-wise work,
    /// attention scores and norms stay f32 (the x86 LSTM cells at a relaxed accuracy, relative
    /// errors near 1e-4: see `kernels::math::x86`).
    Int8,
}

impl Precision {
    /// `f32` or `int8`.
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Int8 => "int8",
        }
    }
}

/// What every layer call of a forward pass shares: the int8 path's scratch (quantised rows,
/// their scales, one row of i32 sums) and the count of multiply-accumulates performed.
#[derive(Debug, Default)]
pub struct Work {
    rows: Vec<i8>,
    scales: Vec<f32>,
    acc: Vec<i32>,
    /// f32 outputs of a narrow layer padded to [`NARROW`] columns.
    wide: Vec<f32>,
    /// Multiply-accumulates performed since the count was last reset.
    pub macs: u64,
    /// The input whose quantised rows `rows` holds: address, length and `k`.
    quantized: (usize, usize, usize),
}

impl Work {
    /// Makes room for `rows` rows of `k` inputs and `n` outputs. The engine calls it for its
    /// largest layer at its configured capacity when it is built, so serving never allocates.
    pub fn reserve(&mut self, rows: usize, k: usize, n: usize) {
        grow(&mut self.rows, rows * k.div_ceil(4) * 4);
        grow(&mut self.scales, rows);
        grow(&mut self.acc, rows * int8::padded_columns(n));
        if n < NARROW {
            grow(&mut self.wide, rows * NARROW);
        }
    }
}

/// Lengthens `v` to `len` zeros when it is shorter (a no-op once warmed up).
pub(crate) fn grow<T: Clone + Default>(v: &mut Vec<T>, len: usize) {
    if v.len() < len {
        v.resize(len, T::default());
    }
}

/// Layers with fewer outputs are computed as this many (zero-padded weights), so that the f32
/// kernel's narrowest tile (8 columns) serves them instead of a scalar loop.
const NARROW: usize = 8;

/// A linear layer.
#[derive(Debug, Clone)]
pub struct Linear {
    /// Inputs.
    pub k: usize,
    /// Outputs.
    pub n: usize,
    /// `W [k, n]`, f32 (kept in both precisions: the reference and the source of `quant`).
    pub weight: Vec<f32>,
    /// `b [n]`.
    pub bias: Option<Vec<f32>>,
    quant: Option<int8::QuantWeights>,
    /// For `n < 8` in f32: `W` and `b` zero-padded to 8 columns.
    narrow: Option<(Vec<f32>, Vec<f32>)>,
}

impl Linear {
    /// A layer of `weight [k, n]` and `bias [n]` computing in `precision`.
    pub fn new(weight: Vec<f32>, bias: Option<Vec<f32>>, k: usize, n: usize, precision: Precision) -> Linear {
        let quant = (precision == Precision::Int8).then(|| int8::QuantWeights::new(&weight, bias.as_deref(), k, n));
        let narrow = (quant.is_none() && n < NARROW).then(|| {
            let mut w = vec![0f32; k * NARROW];
            for kk in 0..k {
                w[kk * NARROW..kk * NARROW + n].copy_from_slice(&weight[kk * n..(kk + 1) * n]);
            }
            let mut b = vec![0f32; NARROW];
            if let Some(bias) = &bias {
                b[..n].copy_from_slice(bias);
            }
            (w, b)
        });
        Linear { k, n, weight, bias, quant, narrow }
    }

    /// `out [rows, n] = x [rows, k] W + b`.
    pub fn forward(&self, isa: Isa, x: &[f32], out: &mut [f32], scratch: &mut Work) {
        scratch.quantized = (0, 0, 0);
        self.forward_again(isa, x, out, scratch);
    }

    /// [`Linear::forward`] for an input that the previous layer call also read, unchanged since
    /// (the key and value projections of self-attention): in int8 its quantised rows are reused.
    pub fn forward_again(&self, isa: Isa, x: &[f32], out: &mut [f32], scratch: &mut Work) {
        scratch.macs += (x.len() / self.k * self.macs()) as u64;
        match (&self.quant, &self.narrow) {
            (None, Some((w, b))) => {
                let rows = x.len() / self.k;
                scratch.reserve(rows, self.k, self.n);
                let wide = &mut scratch.wide[..rows * NARROW];
                kf32::matmul(isa, x, self.k, w, Some(b), wide);
                for (o, w) in out.chunks_exact_mut(self.n).zip(wide.chunks_exact(NARROW)) {
                    o.copy_from_slice(&w[..self.n]);
                }
            }
            (None, None) => kf32::matmul(isa, x, self.k, &self.weight, self.bias.as_deref(), out),
            (Some(q), _) => {
                let rows = x.len() / self.k;
                scratch.reserve(rows, self.k, self.n);
                let (qr, qs) = (&mut scratch.rows[..rows * q.row_len()], &mut scratch.scales[..rows]);
                let input = (x.as_ptr() as usize, x.len(), self.k);
                if scratch.quantized != input {
                    int8::quantize_rows(isa, x, self.k, qr, qs);
                    scratch.quantized = input;
                }
                int8::matmul(isa, qr, qs, q, out, &mut scratch.acc);
            }
        }
    }

    /// The precision the layer computes in.
    pub fn precision(&self) -> Precision {
        if self.quant.is_some() { Precision::Int8 } else { Precision::F32 }
    }

    /// Multiply-accumulates of one row.
    pub fn macs(&self) -> usize {
        self.k * self.n
    }
}
