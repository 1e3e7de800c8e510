//! The inference engine against burn's forward on the same weights (the shipped model):
//! engine-f32 must give every output within 1e-4 (absolute; relative for the sigmas) on every
//! instruction set of this CPU, and engine-int8 must keep the RMSE at every horizon and the
//! minADE within 2 % of f32. Run on synthetic traffic (always), on SUMO traffic (generated here),
//! and on the real US-101 maps when `../shared` is there.

mod support;

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use cogtraj_models::data::State;
use cogtraj_models::data::sumo::{self, SumoSpec};
use cogtraj_models::data::windows::{Dataset, DatasetSpec, FUTURE};
use cogtraj_models::engine::{BLOCK_TARGETS, Engine, EngineError, Isa, Precision, ProjectionCache};
use cogtraj_models::eval::{Accumulator, Report};
use cogtraj_models::features::online::OnlineFeatures;
use cogtraj_models::net::budget::Projections;
use cogtraj_models::net::input::{Batch, Sample, samples};
use cogtraj_models::net::window::{SlotWindow, SlotWindows};
use cogtraj_models::net::{CognitiveConfig, NetworkConfig, to_predictions};
use cogtraj_models::weights;
use cogtraj_proto::TargetPrediction;

const BATCH: usize = 64;

fn shipped() -> PathBuf {
    cogtraj_proto::package_dir!().join("weights/cognitive")
}

/// The smaller variant that ships beside the model.
fn small() -> PathBuf {
    cogtraj_proto::package_dir!().join("weights/cognitive-small")
}

fn windows_of(dataset: &Dataset, most: usize) -> Vec<Sample> {
    let step = dataset.windows.len().div_ceil(most).max(1);
    let windows: Vec<_> = dataset.windows.iter().step_by(step).collect();
    samples(dataset, &windows, None, |_| {}).expect("finite recordings")
}

fn burn_forward(dir: &Path, samples: &[Sample]) -> Vec<TargetPrediction> {
    let device = Device::flex();
    let (network, card) = weights::load(dir, &device).expect("weights");
    let mut out = Vec::new();
    for chunk in samples.chunks(BATCH) {
        let refs: Vec<&Sample> = chunk.iter().collect();
        let ids: Vec<u32> = chunk.iter().map(|s| s.vehicles[0]).collect();
        let output = network.forward(&Batch::new(&refs, &card.scale, &device));
        out.extend(to_predictions(&output, &vec![[0.0; 2]; chunk.len()], &ids));
    }
    out
}

fn engine_forward(engine: &mut Engine, samples: &[Sample]) -> Vec<TargetPrediction> {
    let mut out = vec![TargetPrediction::default(); samples.len()];
    for (chunk, slots) in samples.chunks(BATCH).zip(out.chunks_mut(BATCH)) {
        let refs: Vec<&Sample> = chunk.iter().collect();
        let ids: Vec<u32> = chunk.iter().map(|s| s.vehicles[0]).collect();
        engine.forward(&refs, &ids, slots);
    }
    out
}

/// The largest differences over every output: (means m, sigmas relative, correlations,
/// probabilities).
fn worst_difference(a: &[TargetPrediction], b: &[TargetPrediction]) -> [f32; 4] {
    let mut worst = [0f32; 4];
    for (p, q) in a.iter().zip(b) {
        assert_eq!((p.agent_id, p.mode_count), (q.agent_id, q.mode_count));
        for m in 0..p.mode_count as usize {
            worst[3] = worst[3].max((p.probabilities[m] - q.probabilities[m]).abs());
            for (x, y) in p.modes[m].iter().zip(&q.modes[m]) {
                worst[0] = worst[0].max((x.mu_s - y.mu_s).abs()).max((x.mu_d - y.mu_d).abs());
                let rel = |u: f32, v: f32| (u - v).abs() / v.abs().max(1e-6);
                worst[1] = worst[1].max(rel(x.sigma_s, y.sigma_s)).max(rel(x.sigma_d, y.sigma_d));
                worst[2] = worst[2].max((x.rho - y.rho).abs());
            }
        }
    }
    worst
}

fn assert_f32_parity(samples: &[Sample], what: &str) {
    assert_f32_parity_of(&shipped(), samples, what);
}

/// [`assert_f32_parity`] for the weights in `dir`.
fn assert_f32_parity_of(dir: &Path, samples: &[Sample], what: &str) {
    assert!(samples.len() > 50, "{what}: only {} windows", samples.len());
    let reference = burn_forward(dir, samples);
    for isa in Isa::available() {
        let mut engine = Engine::load_with(dir, Precision::F32, isa).expect("weights");
        let worst = worst_difference(&engine_forward(&mut engine, samples), &reference);
        eprintln!(
            "{what}, {} windows, {isa:?}: worst mu {:.2e} m, sigma {:.2e} (relative), rho {:.2e}, p {:.2e}",
            samples.len(),
            worst[0],
            worst[1],
            worst[2],
            worst[3]
        );
        assert!(worst.iter().all(|&w| w <= 1e-4), "{what} on {isa:?}: {worst:?}");
    }
}

/// The evaluation protocol on predictions given as offsets from each target's position.
fn evaluate(samples: &[Sample], predictions: &[TargetPrediction]) -> Report {
    let mut acc = Accumulator::default();
    for (s, p) in samples.iter().zip(predictions) {
        let [s0, d0] = s.position();
        let mut absolute = *p;
        for mode in &mut absolute.modes {
            for step in mode.iter_mut() {
                (step.mu_s, step.mu_d) = (step.mu_s + s0, step.mu_d + d0);
            }
        }
        let future: [Option<State>; FUTURE] = std::array::from_fn(|k| {
            s.future[k].map(|[ds, dd]| State {
                s: s0 + ds,
                d: d0 + dd,
                v_s: 0.0,
                v_d: 0.0,
                a_s: 0.0,
                a_d: 0.0,
                lane: 0,
            })
        });
        acc.add(&absolute, &future);
    }
    acc.report()
}

fn assert_int8_accuracy(samples: &[Sample], what: &str) {
    assert_int8_accuracy_of(&shipped(), samples, what);
}

/// [`assert_int8_accuracy`] for the weights in `dir`.
fn assert_int8_accuracy_of(dir: &Path, samples: &[Sample], what: &str) {
    let f32 = engine_forward(&mut Engine::load(dir, Precision::F32).unwrap(), samples);
    let int8 = engine_forward(&mut Engine::load(dir, Precision::Int8).unwrap(), samples);
    let (a, b) = (evaluate(samples, &f32), evaluate(samples, &int8));
    eprintln!("{what}: f32 RMSE {:?} minADE {:.4}; int8 RMSE {:?} minADE {:.4}", a.rmse, a.min_ade, b.rmse, b.min_ade);
    for h in 0..5 {
        let ratio = b.rmse[h] / a.rmse[h];
        assert!(
            (ratio - 1.0).abs() <= 0.02,
            "{what}: RMSE at {} s: int8 {} against f32 {}",
            h + 1,
            b.rmse[h],
            a.rmse[h]
        );
    }
    assert!((b.min_ade / a.min_ade - 1.0).abs() <= 0.02, "{what}: minADE int8 {} f32 {}", b.min_ade, a.min_ade);
}

#[test]
fn engine_f32_matches_burn_on_synthetic_windows() {
    let dataset = Dataset::build(&[support::synthetic()], DatasetSpec::default());
    assert_f32_parity(&windows_of(&dataset, 600), "synthetic");
    assert_f32_parity_of(&small(), &windows_of(&dataset, 600), "synthetic, cognitive-small");
}

/// Sizes come from the model card: a network of other sizes than the shipped one (every block
/// resized, decoder GroupNorm groups of 4 and 8 channels), freshly initialised and saved as
/// training saves it, loads into the engine and matches burn.
#[test]
fn a_resized_network_needs_no_engine_change() {
    let dataset = Dataset::build(&[support::synthetic()], DatasetSpec::default());
    let samples = windows_of(&dataset, 200);
    let mut card = weights::ModelCard::read(&shipped().join("model.json")).unwrap();
    for (d_model, d_priority, d_decoder, groups, heads) in [(16, 24, 16, 2, 2), (24, 16, 24, 6, 3)] {
        let config = CognitiveConfig::new()
            .with_d_model(d_model)
            .with_d_priority(d_priority)
            .with_d_decoder(d_decoder)
            .with_decoder_groups(groups)
            .with_heads(heads);
        card.network = NetworkConfig::Cognitive(config);
        let dir = tempfile::tempdir().unwrap();
        weights::save(&card.network.init(&Device::flex()), &mut card, dir.path()).unwrap();
        let what = format!("{d_model}/{d_priority}/{d_decoder}, {groups} groups, {heads} heads");
        assert_f32_parity_of(dir.path(), &samples, &what);
    }
}

#[test]
fn engine_matches_burn_and_int8_keeps_accuracy_on_sumo_traffic() {
    let recordings = {
        let dir = tempfile::tempdir().unwrap();
        let venv = cogtraj_proto::package_dir!().join("../.venv/sumo");
        let spec = SumoSpec { runs: 1, first_seed: 21, seconds: 120.0, warmup_s: 60.0, ..SumoSpec::default() };
        sumo::generate(&spec, dir.path(), &venv, |_| {}).expect("SUMO runs")
    };
    let dataset = Dataset::build(&recordings, DatasetSpec::default());
    let windows = windows_of(&dataset, 3000);
    assert_f32_parity(&windows[..600.min(windows.len())], "SUMO");
    assert_int8_accuracy(&windows, "SUMO");
}

#[test]
fn engine_matches_burn_and_int8_keeps_accuracy_on_real_maps() {
    let Some(dir) = support::shared_commonroad() else { return };
    let recordings = cogtraj_models::data::read_path(&dir).expect("all files load");
    let dataset = Dataset::build(&recordings, DatasetSpec::default());
    let windows = windows_of(&dataset, usize::MAX);
    assert_f32_parity(&windows, "US-101");
    assert_int8_accuracy(&windows, "US-101");
    assert_int8_accuracy_of(&small(), &windows, "US-101, cognitive-small");
}

/// `net/budget.rs` counts exactly the multiply-accumulates the engine tallies as it runs, on
/// the windows of one moment of a scene (so agents repeat between windows and the DBP LSTM is
/// shared), in both precisions.
#[test]
fn the_budget_is_the_work_the_engine_performs() {
    let dataset = Dataset::build(&[support::synthetic()], DatasetSpec { window_stride: 1, ..DatasetSpec::default() });
    let step = dataset.windows[dataset.windows.len() / 2].step;
    let windows: Vec<_> = dataset.windows.iter().filter(|w| w.recording == 0 && w.step == step).collect();
    let samples = samples(&dataset, &windows, None, |_| {}).unwrap();
    assert!(samples.len() > 20, "{} windows", samples.len());
    let card = weights::ModelCard::read(&shipped().join("model.json")).unwrap();
    let cogtraj_models::net::NetworkConfig::Cognitive(config) = &card.network else { panic!("the shipped model") };
    let agents: Vec<usize> = samples.iter().map(|s| s.agents).collect();
    let distinct = samples.iter().flat_map(|s| s.vehicles.iter()).collect::<std::collections::BTreeSet<_>>().len();
    let rows = agents.iter().sum();
    let budget = config.frame_macs(&agents, distinct, Projections::every_step(rows, distinct));
    for precision in [Precision::F32, Precision::Int8] {
        let mut engine = Engine::load(&shipped(), precision).unwrap();
        let ids: Vec<u32> = samples.iter().map(|s| s.vehicles[0]).collect();
        engine.forward(&samples, &ids, &mut vec![TargetPrediction::default(); samples.len()]);
        assert_eq!(engine.macs() as f64, budget.total(), "{precision:?}: {budget:?}");
    }
}

/// Two threads taking a frame's blocks of targets in turn answer as one thread does, bit for
/// bit, in both precisions, pass after pass (which thread takes which block varies).
#[test]
fn two_threads_answer_as_one() {
    let dataset = Dataset::build(&[support::synthetic()], DatasetSpec { window_stride: 1, ..DatasetSpec::default() });
    let middle = dataset.windows[dataset.windows.len() / 2].step;
    let frame = frames_at(&dataset, &[middle]).remove(0);
    assert!(frame.len() > 2 * BLOCK_TARGETS, "{} windows: more than two blocks", frame.len());
    let ids: Vec<u32> = frame.iter().map(|s| s.vehicles[0]).collect();
    for precision in [Precision::F32, Precision::Int8] {
        let mut one = Engine::load(&shipped(), precision).unwrap();
        let mut two = Engine::load(&shipped(), precision).unwrap().with_threads(2);
        assert_eq!(two.threads(), 2, "the helper started");
        let mut want = vec![TargetPrediction::default(); frame.len()];
        one.forward(&frame, &ids, &mut want);
        for pass in 0..20 {
            let mut got = vec![TargetPrediction::default(); frame.len()];
            two.forward(&frame, &ids, &mut got);
            assert!(want == got, "{precision:?}, pass {pass}: two threads answer otherwise");
        }
    }
}

/// The windows of recording 0 at each of the steps `steps`, one frame per step.
fn frames_at(dataset: &Dataset, steps: &[i64]) -> Vec<Vec<Sample>> {
    steps
        .iter()
        .map(|&step| {
            let windows: Vec<_> = dataset.windows.iter().filter(|w| w.recording == 0 && w.step == step).collect();
            samples(dataset, &windows, None, |_| {}).unwrap()
        })
        .collect()
}

/// Past steps' projections reused across a stream's frames, and the recurrences run ahead
/// between frames (`Engine::prepare`), change no answer, bit for bit, in both precisions, on one
/// and two threads: over consecutive steps (one-step slides), the same step again, a skipped
/// step and a frame without targets. A slide reuses at least 80 % of the projections (agents
/// that enter a window need all 16 steps) and resumes at least 80 % of the sequences from the
/// state run ahead, the same step reuses every projection, and the budget counts exactly the
/// work the engine did in each frame and each `prepare` (on one thread; two share the DBP LSTM
/// within each block of targets only).
#[test]
fn cached_projections_change_no_answer() {
    let dataset = Dataset::build(&[support::synthetic()], DatasetSpec { window_stride: 1, ..DatasetSpec::default() });
    let middle = dataset.windows[dataset.windows.len() / 2].step;
    let steps = [middle, middle + 1, middle + 2, middle + 2, middle + 4, middle + 5, middle + 6];
    let mut frames = frames_at(&dataset, &steps);
    frames.insert(5, Vec::new());
    let card = weights::ModelCard::read(&shipped().join("model.json")).unwrap();
    let cogtraj_models::net::NetworkConfig::Cognitive(config) = &card.network else { panic!("the shipped model") };
    for precision in [Precision::F32, Precision::Int8] {
        for threads in [1, 2] {
            let load = || Engine::load(&shipped(), precision).unwrap().with_threads(threads);
            let (mut plain, mut cached, mut ahead) = (load(), load(), load());
            let (mut cache, mut ahead_cache) = (ProjectionCache::new(), ProjectionCache::new());
            for (k, frame) in frames.iter().enumerate() {
                let ids: Vec<u32> = frame.iter().map(|s| s.vehicles[0]).collect();
                let mut want = vec![TargetPrediction::default(); frame.len()];
                let (mut got, mut got_ahead) = (want.clone(), want.clone());
                plain.forward(frame, &ids, &mut want);
                cached.forward_cached(&mut cache, frame, &ids, &mut got);
                ahead.forward_cached(&mut ahead_cache, frame, &ids, &mut got_ahead);
                let what = format!("{precision:?}, {threads} threads, frame {k}");
                assert!(want == got, "{what}: cached answers differ");
                assert!(want == got_ahead, "{what}: answers resumed from states run ahead differ");
                let ((projected, behaviour_projected), (reused, _)) = (cache.projected(), cache.reused());
                assert_eq!((cache.projected(), cache.reused()), (ahead_cache.projected(), ahead_cache.reused()));
                let (resumed, behaviour_resumed) = ahead_cache.resumed();
                let rows: usize = frame.iter().map(|s| s.agents).sum();
                assert_eq!(projected + reused, 16 * rows, "{what}");
                // Without a prepare, only the same window again resumes (from the state its
                // first run stored); after one, the state is the next window's.
                let same_again = if k == 3 { rows } else { 0 };
                assert_eq!(cache.resumed().0, same_again, "{what}: resumed without a prepare");
                match k {
                    0 => assert_eq!((reused, resumed), (0, 0), "{what}: nothing to reuse yet"),
                    3 => assert_eq!((projected, resumed), (0, 0), "{what}: the same step again, prepared for the next"),
                    4 => assert_eq!(resumed, 0, "{what}: a skipped step"),
                    1 | 2 | 6 | 7 => {
                        assert!(reused * 5 >= 4 * 16 * rows, "{what}: {reused} of {}", 16 * rows);
                        assert!(resumed * 5 >= 4 * rows, "{what}: {resumed} of {rows} resumed");
                    }
                    _ => {}
                }
                let agents: Vec<usize> = frame.iter().map(|s| s.agents).collect();
                let distinct = frame.iter().flat_map(|s| s.vehicles.iter()).collect::<std::collections::BTreeSet<_>>();
                let one_thread = threads == 1;
                if one_thread {
                    // Two threads share the DBP LSTM within each block of targets only.
                    let (priority_resumed, behaviour_resumed_here) = cache.resumed();
                    let projections = Projections {
                        priority: projected,
                        behaviour: behaviour_projected,
                        priority_resumed,
                        behaviour_resumed: behaviour_resumed_here,
                    };
                    let budget = config.frame_macs(&agents, distinct.len(), projections);
                    assert_eq!(cached.macs() as f64, budget.total(), "{what}");
                    let projections = Projections { priority_resumed: resumed, behaviour_resumed, ..projections };
                    let budget = config.frame_macs(&agents, distinct.len(), projections);
                    assert_eq!(ahead.macs() as f64, budget.total(), "{what}, resumed");
                }
                assert!(!plain.prepare(&mut ahead_cache), "{what}: a cache another engine filled is not prepared");
                assert_eq!(ahead.prepare(&mut ahead_cache), !frame.is_empty(), "{what}: whether there was work");
                if one_thread && !frame.is_empty() {
                    assert_eq!(ahead.macs() as f64, config.prepare_macs(rows, distinct.len()), "{what}, prepare");
                }
                // A second prepare finds the work done.
                assert!(!ahead.prepare(&mut ahead_cache), "{what}, prepared twice");
                assert_eq!(ahead.macs(), 0, "{what}, prepared twice");
            }
        }
    }
}

/// A server's windows read in place from its feature cache (`SlotWindows`) give the engine the
/// same answers, bit for bit, as the same windows copied into samples, in both precisions, on
/// one and two threads, frame after frame with the projections cached.
#[test]
fn windows_read_in_place_answer_as_their_samples() {
    let dataset = Dataset::build(&[support::synthetic()], DatasetSpec::default());
    let scenes = &dataset.scenes[0];
    for precision in [Precision::F32, Precision::Int8] {
        for threads in [1, 2] {
            let mut from_samples = Engine::load(&shipped(), precision).unwrap().with_threads(threads);
            let mut in_place = Engine::load(&shipped(), precision).unwrap().with_threads(threads);
            let (mut cache_samples, mut cache_in_place) = (ProjectionCache::new(), ProjectionCache::new());
            let mut online = OnlineFeatures::new();
            let mut compared = 0;
            for step in 0..120 {
                let frame: Vec<(u32, State)> =
                    scenes.agents.iter().filter_map(|a| a.at(step).map(|s| (a.vehicle, *s))).collect();
                online.observe(step, &frame).unwrap();
                if step < 30 {
                    continue;
                }
                let mut windows = vec![SlotWindow::default(); frame.len()];
                let mut ids = Vec::new();
                for ((id, _), window) in frame.iter().zip(&mut windows) {
                    window.fill(&online, *id).unwrap();
                    ids.push(*id);
                }
                let samples: Vec<Sample> = windows
                    .iter()
                    .zip(&ids)
                    .map(|(w, &id)| Sample::from_slots(w.slots(), &online, &online.history(id), &[None; FUTURE], 0))
                    .collect();
                let mut want = vec![TargetPrediction::default(); ids.len()];
                let mut got = want.clone();
                from_samples.forward_cached(&mut cache_samples, &samples, &ids, &mut want);
                let slot_windows = SlotWindows { windows: &windows, features: &online };
                in_place.forward_cached(&mut cache_in_place, &slot_windows, &ids, &mut got);
                assert!(want == got, "{precision:?}, {threads} threads, step {step}");
                compared += ids.len();
            }
            assert!(compared > 1000, "{compared} windows");
        }
    }
}

/// A missing directory, a changed or truncated tensor file (its digest no longer the card's), a
/// truncated file under a card without digests, and a card of other sizes are refused, each
/// with the file named.
#[test]
fn bad_weights_are_refused_naming_the_file() {
    let err = Engine::load(Path::new("/nonexistent/weights"), Precision::Int8).unwrap_err();
    assert!(err.to_string().contains("/nonexistent/weights/model.json"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    for file in ["model.json", "model.safetensors"] {
        std::fs::copy(shipped().join(file), dir.path().join(file)).unwrap();
    }
    let tensors = dir.path().join("model.safetensors");
    let bytes = std::fs::read(&tensors).unwrap();
    let mut changed = bytes.clone();
    let middle = changed.len() / 2;
    changed[middle] ^= 1;
    for (what, content) in [("one bit changed", changed), ("truncated", bytes[..bytes.len() / 2].to_vec())] {
        std::fs::write(&tensors, &content).unwrap();
        let err = Engine::load(dir.path(), Precision::F32).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("model.safetensors") && text.contains("SHA-256"), "{what}: {text}");
    }

    // Without digests in the card, the parser refuses the truncated file.
    let card_path = dir.path().join("model.json");
    let mut card = weights::ModelCard::read(&card_path).unwrap();
    card.digests.clear();
    card.write(&card_path).unwrap();
    let err = Engine::load(dir.path(), Precision::F32).unwrap_err();
    assert!(matches!(err, EngineError::Format { .. }) && err.to_string().contains("model.safetensors"), "{err}");

    // The card says d_model 48: every tensor has the wrong shape for it.
    std::fs::write(&tensors, &bytes).unwrap();
    let card = std::fs::read_to_string(&card_path).unwrap();
    let resized = card.replacen("\"d_model\": 32", "\"d_model\": 48", 1);
    assert_ne!(card, resized, "the card names d_model");
    std::fs::write(&card_path, resized).unwrap();
    let err = Engine::load(dir.path(), Precision::F32).unwrap_err();
    assert!(matches!(err, EngineError::Tensor { .. }) && err.to_string().contains("shape"), "{err}");
}

/// The shipped cards' digests are those of the shipped files, and burn's loader checks them too.
#[test]
fn the_shipped_digests_hold_and_burn_checks_them() {
    for dir in [shipped(), small()] {
        let card = weights::ModelCard::read(&dir.join("model.json")).unwrap();
        for file in ["model.bpk", "model.safetensors"] {
            assert_eq!(card.digests.get(file), Some(&weights::digest_of(&dir.join(file)).unwrap()), "{file}");
        }
    }
    let dir = tempfile::tempdir().unwrap();
    for file in ["model.json", "model.bpk"] {
        std::fs::copy(shipped().join(file), dir.path().join(file)).unwrap();
    }
    let record = dir.path().join("model.bpk");
    let mut bytes = std::fs::read(&record).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&record, bytes).unwrap();
    let err = weights::load(dir.path(), &Device::flex()).unwrap_err().to_string();
    assert!(err.contains("model.bpk") && err.contains("SHA-256"), "{err}");
}
