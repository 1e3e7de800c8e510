//! `cogtraj data compare`'s picture: the five traffic distributions of two datasets, one panel
//! each, as normalised histograms drawn over each other, the KS distance in each panel's title.

use std::path::Path;

use plotters::prelude::*;

use super::{PlotError, draw_error, register_font};
use crate::data::compare::{Comparison, Quantity};

/// Bins per histogram.
const BINS: usize = 40;

/// The share of `values` in each of [`BINS`] bins over `range`; values outside fall in the end
/// bins.
fn shares(values: &[f32], (low, high): (f32, f32)) -> Vec<f64> {
    let mut counts = vec![0usize; BINS];
    for &v in values {
        let bin = ((v - low) / (high - low) * BINS as f32).floor();
        counts[(bin.max(0.0) as usize).min(BINS - 1)] += 1;
    }
    counts.into_iter().map(|c| c as f64 / values.len().max(1) as f64).collect()
}

/// Draws `comparison` to the PNG `path`, 1500 x 900 pixels.
///
/// # Errors
/// [`PlotError`] when the font is missing or the PNG cannot be written.
pub fn draw(comparison: &Comparison, path: &Path) -> Result<(), PlotError> {
    register_font()?;
    let err = draw_error(path);
    let root = BitMapBackend::new(path, (1500, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(&format!("{} (blue) against {} (orange)", comparison.name_a, comparison.name_b), ("sans-serif", 24))
        .map_err(|e| err(&e))?;
    let panels = root.split_evenly((2, 3));
    let colours = [RGBColor(31, 119, 180), RGBColor(255, 127, 14)];
    for (quantity, area) in Quantity::ALL.into_iter().zip(&panels) {
        let range = quantity.plot_range();
        let sides = [&comparison.a.values[quantity as usize], &comparison.b.values[quantity as usize]];
        let histograms: Vec<Vec<f64>> = sides.iter().map(|v| shares(v, range)).collect();
        let top = histograms.iter().flatten().copied().fold(0.01, f64::max) * 1.1;
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{}: KS {:.3}", quantity.label(), comparison.ks(quantity)), ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(range.0..range.1, 0.0..top)
            .map_err(|e| err(&e))?;
        chart.configure_mesh().y_desc("share").disable_mesh().draw().map_err(|e| err(&e))?;
        let width = (range.1 - range.0) / BINS as f32;
        for (histogram, colour) in histograms.iter().zip(colours) {
            let steps = histogram.iter().enumerate().flat_map(|(i, &h)| {
                let x = range.0 + i as f32 * width;
                [(x, h), (x + width, h)]
            });
            chart
                .draw_series([PathElement::new(steps.collect::<Vec<_>>(), colour.stroke_width(2))])
                .map_err(|e| err(&e))?;
        }
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::compare::Samples;

    #[test]
    fn shares_sum_to_one_with_outliers_in_the_end_bins() {
        let s = shares(&[-10.0, 0.05, 1.5, 99.0], (0.0, 4.0));
        assert!((s.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(s[0], 0.5, "-10 and 0.05 in the first bin");
        assert_eq!(s[BINS - 1], 0.25);
    }

    #[test]
    fn a_comparison_is_drawn_to_a_png() {
        if !Path::new(super::super::FONT).exists() {
            eprintln!("skipped: the font is missing (scripts/setup installs it)");
            return;
        }
        let samples = |shift: f32| Samples {
            values: std::array::from_fn(|q| (0..500).map(|i| i as f32 / 100.0 + shift + q as f32).collect()),
        };
        let comparison = Comparison { name_a: "a".into(), name_b: "b".into(), a: samples(0.0), b: samples(1.0) };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("compare.png");
        draw(&comparison, &path).unwrap();
        assert_eq!(&std::fs::read(&path).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    }
}
