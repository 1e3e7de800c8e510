//! The engine's element-wise kernels and its recurrent int8 product at the decoder's sizes (64
//! targets, 9 modes: 576 sequences, 14,400 step rows, hidden size 32), each timed as the fastest
//! of many runs, which a shared, noisy host disturbs far less than a median:
//! `cargo run --release -p cogtraj-perf --example kernel_probe`. Compare binaries built before
//! and after a change, run alternately.

use std::time::Instant;

use cogtraj_models::engine::Isa;
use cogtraj_models::engine::kernels::int8;
use cogtraj_models::engine::norm::{Affine, GroupNorm, LayerNorm};

/// The fastest of `runs` calls of `f`, microseconds.
fn fastest(runs: usize, mut f: impl FnMut()) -> f64 {
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e6
        })
        .fold(f64::MAX, f64::min)
}

/// `n` values in about `[-1.7, 1.7]`.
fn values(n: usize) -> Vec<f32> {
    (0..n).map(|i| ((i * 7919 % 1000) as f32 - 500.0) / 300.0).collect()
}

fn main() {
    let isa = Isa::detect();
    println!("kernels on {}", isa.name());
    let (sequences, step_rows, h) = (576, 14_400, 32);
    let affine = Affine { gamma: values(h), beta: values(h) };
    let group = GroupNorm { affine: affine.clone(), groups: 4 };
    let layer = LayerNorm(affine);
    let source = values(step_rows * h);
    let mut x = source.clone();
    let copy = fastest(300, || x.copy_from_slice(&source));
    let norm = fastest(300, || {
        x.copy_from_slice(&source);
        group.forward(isa, &mut x);
    });
    println!("GroupNorm (groups of 8), {step_rows} x {h}: {:.1} us", norm - copy);
    let mut y = source[..550 * h].to_vec();
    let norm = fastest(3000, || {
        y.copy_from_slice(&source[..550 * h]);
        layer.forward(isa, &mut y);
    });
    println!("LayerNorm, 550 x {h} (with the copy of its input): {norm:.2} us");
    #[cfg(target_arch = "x86_64")]
    if isa != Isa::Portable {
        let (gates, input) = (values(sequences * 4 * h), values(sequences * 4 * h));
        let (mut c, mut hidden) = (vec![0f32; sequences * h], vec![0f32; sequences * h]);
        use cogtraj_models::engine::kernels::math::x86::lstm_cell_avx2;
        let cell = fastest(3000, || {
            // SAFETY: `Isa::detect` chose AVX2 or better only where the CPU has AVX2 and FMA.
            unsafe { lstm_cell_avx2::<false>(&gates, &Some(&input[..]), &mut c, &mut hidden, h) }
        });
        let relaxed = fastest(3000, || {
            // SAFETY: as above.
            unsafe { lstm_cell_avx2::<true>(&gates, &Some(&input[..]), &mut c, &mut hidden, h) }
        });
        println!("LSTM cell (AVX2), {sequences} x {h}: {cell:.2} us, relaxed (int8) {relaxed:.2} us");
        if isa == Isa::Avx512Vnni {
            use cogtraj_models::engine::kernels::math::x86::lstm_cell;
            let cell = fastest(3000, || {
                // SAFETY: `Isa::detect` chose AVX-512 only where the CPU has it.
                unsafe { lstm_cell::<false>(&gates, &Some(&input[..]), &mut c, &mut hidden, h) }
            });
            let relaxed = fastest(3000, || {
                // SAFETY: as above.
                unsafe { lstm_cell::<true>(&gates, &Some(&input[..]), &mut c, &mut hidden, h) }
            });
            println!("LSTM cell (AVX-512), {sequences} x {h}: {cell:.2} us, relaxed (int8) {relaxed:.2} us");
        }
    }
    let (mut q, mut scales) = (vec![0i8; step_rows * h], vec![0f32; step_rows]);
    let quantize = fastest(300, || int8::quantize_rows(isa, &source, h, &mut q, &mut scales));
    println!("int8 row quantisation, {step_rows} x {h}: {quantize:.1} us");
    // The engine's products at 64 targets (rows, k, n): the recurrences' step, the decoder's
    // MLP over one step's hidden states and its output layer over all steps, the LSTMs' input
    // projection.
    for (rows, k, n) in [(sequences, h, 4 * h), (sequences, h, h), (step_rows, h, 5), (step_rows / 2, 12, 4 * h)] {
        let weights = int8::QuantWeights::new(&values(k * n), None, k, n);
        let x = values(rows * k);
        let (mut q, mut scales) = (vec![0i8; rows * k.div_ceil(4) * 4], vec![0f32; rows]);
        int8::quantize_rows(isa, &x, k, &mut q, &mut scales);
        let (mut out, mut acc) = (vec![0f32; rows * n], vec![0i32; rows * int8::padded_columns(n)]);
        let product = fastest(1000, || int8::matmul(isa, &q, &scales, &weights, &mut out, &mut acc));
        let rate = (rows * k * n) as f64 / product / 1e3;
        println!("int8 product, {rows} x {k} x {n}: {product:.2} us ({rate:.1} G MAC/s)");
    }
}
