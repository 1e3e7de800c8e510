//! Encoding and decoding a prediction set of 40 targets with 9 modes (the remote form sent over
//! zenoh, about 183 KB), median of 2000 runs each; and the plain copy of its targets that the
//! server's frame loop makes for the zenoh thread instead of encoding them itself.

use std::time::Instant;

use cogtraj_proto::{PredictionHeader, PredictionSet, TargetPrediction, codec};

fn median_us(mut f: impl FnMut()) -> f64 {
    let mut times: Vec<f64> = (0..2000)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

fn main() {
    let targets: Vec<TargetPrediction> = (0..40u32)
        .map(|i| {
            let mut t = TargetPrediction::default();
            t.reset(i, 9);
            for (m, mode) in t.modes.iter_mut().enumerate() {
                t.probabilities[m] = 1.0 / 9.0;
                for (k, step) in mode.iter_mut().enumerate() {
                    step.mu_s = (i * 100 + k as u32) as f32;
                    step.sigma_s = 1.0 + m as f32;
                }
            }
            t
        })
        .collect();
    let set = PredictionSet { header: PredictionHeader { target_count: 40, ..PredictionHeader::default() }, targets };
    let mut buffer = Vec::new();
    let encode = median_us(|| codec::encode_prediction_set_into(std::hint::black_box(set.view()), &mut buffer));
    let bytes = codec::encode_prediction_set(set.view());
    let decode = median_us(|| {
        std::hint::black_box(codec::decode_prediction_set(std::hint::black_box(&bytes)).expect("valid"));
    });
    let mut copy: Vec<TargetPrediction> = Vec::with_capacity(set.targets.len());
    let copied = median_us(|| {
        copy.clear();
        copy.extend_from_slice(std::hint::black_box(&set.targets));
        std::hint::black_box(&copy);
    });
    println!("prediction set of 40 targets x 9 modes, {} bytes (median of 2000):", bytes.len());
    println!(
        "  encode {encode:.1} us ({:.2} GB/s), decode {decode:.1} us ({:.2} GB/s)",
        bytes.len() as f64 / encode / 1e3,
        bytes.len() as f64 / decode / 1e3
    );
    let size = std::mem::size_of_val(set.targets.as_slice());
    println!(
        "  copy of the targets ({size} bytes, what the frame loop does for zenoh) {copied:.1} us ({:.2} GB/s)",
        size as f64 / copied / 1e3
    );
}
