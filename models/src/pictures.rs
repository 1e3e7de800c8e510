//! The `plot prediction`, `plot errors` and `data compare` commands.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use burn::tensor::Device;
use clap::Args;
use cogtraj_models::data::compare::{Comparison, Samples};
use cogtraj_models::data::split::Split;
use cogtraj_models::data::windows::{Dataset, DatasetSpec, Lateral};
use cogtraj_models::data::{cache, read_path};
use cogtraj_models::net::input::{Batch, samples};
use cogtraj_models::plot;
use cogtraj_models::weights;

/// A `.cgds` cache, or source files (CommonRoad, NGSIM CSV, HighD) read into a dataset with the
/// default window spec.
pub fn load_any(path: &Path) -> anyhow::Result<Dataset> {
    Ok(if path.extension().is_some_and(|e| e == cache::EXTENSION) {
        cache::load(path)?
    } else {
        Dataset::build(&read_path(path)?, DatasetSpec::default())
    })
}

/// `cogtraj plot prediction`.
#[derive(Debug, Args)]
pub struct PredictionArgs {
    /// A `.cgds` dataset cache, or source files (see `data stats`).
    dataset: PathBuf,
    /// The weights directory of the model.
    #[arg(long, default_value = "models/weights/cognitive")]
    weights: PathBuf,
    /// Index of the window to draw; by default the first test window with a lane change and a
    /// complete future (or the first with a complete future).
    #[arg(long)]
    window: Option<usize>,
    /// The PNG to write.
    #[arg(long, default_value = "prediction.png")]
    out: PathBuf,
}

/// Runs `cogtraj plot prediction`.
pub fn prediction(args: &PredictionArgs) -> anyhow::Result<()> {
    let dataset = load_any(&args.dataset)?;
    let complete = |i: &usize| dataset.future(&dataset.windows[*i]).iter().all(Option::is_some);
    let index = match args.window {
        Some(i) if i < dataset.windows.len() => i,
        Some(i) => bail!("window {i} does not exist: the dataset has {} windows", dataset.windows.len()),
        None => {
            let test = || (0..dataset.windows.len()).filter(|&i| dataset.windows[i].split == Split::Test);
            test()
                .filter(complete)
                .find(|&i| dataset.windows[i].lateral != Lateral::Keep)
                .or_else(|| test().find(complete))
                .or_else(|| (0..dataset.windows.len()).find(complete))
                .ok_or_else(|| anyhow::anyhow!("the dataset has no window with a complete future"))?
        }
    };
    let window = &dataset.windows[index];
    let device = Device::flex();
    let (network, card) = weights::load(&args.weights, &device).with_context(|| args.weights.display().to_string())?;
    let sample = samples(&dataset, &[window], None, |_| {})?;
    let target = dataset.target(window);
    let now = target.at(window.step).context("the window's target is missing at its step")?;
    let output = network.forward(&Batch::new(&sample.iter().collect::<Vec<_>>(), &card.scale, &device));
    let prediction = cogtraj_models::net::to_predictions(&output, &[[now.s, now.d]], &[target.vehicle]);
    let history: Vec<[f32; 2]> =
        dataset.history(window, window.agent, None).iter().flatten().map(|s| [s.s, s.d]).collect();
    let future: Vec<[f32; 2]> = dataset.future(window).iter().flatten().map(|s| [s.s, s.d]).collect();
    let title = format!(
        "{}: {} - vehicle {} at {:.1} s",
        card.name,
        dataset.scenes[window.recording as usize].name,
        target.vehicle,
        window.step as f64 * 0.2
    );
    plot::prediction::draw(&title, &history, &future, &prediction[0], &args.out)?;
    println!("window {index} drawn to {}", args.out.display());
    Ok(())
}

/// Runs `cogtraj plot errors`.
pub fn errors(figures: &[PathBuf], out: &Path) -> anyhow::Result<()> {
    #[derive(serde::Deserialize)]
    struct Figures {
        errors: plot::errors::ErrorCurves,
    }
    let mut all: Option<plot::errors::ErrorCurves> = None;
    for path in figures {
        let text = std::fs::read_to_string(path).with_context(|| path.display().to_string())?;
        let f: Figures = serde_json::from_str(&text).with_context(|| format!("{}: not a cv.json", path.display()))?;
        match &mut all {
            Some(all) => all.curves.extend(f.errors.curves),
            None => all = Some(f.errors),
        }
    }
    let all = all.context("no figures given")?;
    plot::errors::draw(&all, out)?;
    println!("{} curves drawn to {}", all.curves.len(), out.display());
    Ok(())
}

/// Runs `cogtraj data compare`.
pub fn compare(a: &Path, b: &Path, out: &Path, name_a: Option<String>, name_b: Option<String>) -> anyhow::Result<()> {
    let name = |p: &Path, n: Option<String>| n.unwrap_or_else(|| p.display().to_string());
    let comparison = Comparison {
        name_a: name(a, name_a),
        name_b: name(b, name_b),
        a: Samples::of(&load_any(a)?),
        b: Samples::of(&load_any(b)?),
    };
    let md = out.with_extension("md");
    let png = out.with_extension("png");
    if let Some(dir) = md.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let table = comparison.markdown();
    std::fs::write(&md, &table).with_context(|| md.display().to_string())?;
    plot::histograms::draw(&comparison, &png)?;
    println!("{table}\nwritten to {} and {}", md.display(), png.display());
    Ok(())
}
