//! `cogtraj plot errors`: RMSE of the most likely mode against the horizon (1 to 5 s), one line
//! per model, with its 95 % bootstrap interval as error bars where it has one.

use std::path::Path;

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use super::{PlotError, draw_error, draw_legend, register_font};

/// One model's RMSE curve; `None` where no window reaches a horizon (JSON has no NaN).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorCurve {
    /// The model's name.
    pub model: String,
    /// RMSE at 1..5 s, metres.
    pub rmse: [Option<f64>; 5],
    /// 95 % interval of each, metres.
    pub interval: [Option<(f64, f64)>; 5],
}

impl ErrorCurve {
    /// A curve from figures that may hold NaN where a horizon has no window.
    pub fn new(model: String, rmse: [f64; 5], interval: [(f64, f64); 5]) -> Self {
        let finite = |v: f64| v.is_finite().then_some(v);
        Self { model, rmse: rmse.map(finite), interval: interval.map(|(lo, hi)| finite(lo).zip(finite(hi))) }
    }
}

/// Curves of several models on the same windows, with what they were measured on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorCurves {
    /// What the windows are (the plot's title).
    pub title: String,
    /// One curve per model.
    pub curves: Vec<ErrorCurve>,
}

/// A palette that tells up to ten lines apart.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Draws `curves` to the PNG `path`, 1100 x 700 pixels.
///
/// # Errors
/// [`PlotError`] when the font is missing or the PNG cannot be written.
pub fn draw(curves: &ErrorCurves, path: &Path) -> Result<(), PlotError> {
    register_font()?;
    let err = draw_error(path);
    let top = curves
        .curves
        .iter()
        .flat_map(|c| c.rmse.iter().flatten().copied().chain(c.interval.iter().flatten().map(|p| p.1)))
        .fold(1.0, f64::max)
        * 1.08;
    let root = BitMapBackend::new(path, (1100, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(&curves.title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.8f64..5.2, 0.0..top)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("horizon (s)")
        .y_desc("RMSE of the most likely mode (m)")
        .x_labels(5)
        .draw()
        .map_err(|e| err(&e))?;
    for (i, curve) in curves.curves.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        // Each model a little to the side, so that error bars do not hide each other.
        let shift = (i as f64 - curves.curves.len() as f64 / 2.0) * 0.02;
        let points: Vec<(f64, f64)> =
            curve.rmse.iter().enumerate().filter_map(|(h, r)| r.map(|r| (h as f64 + 1.0 + shift, r))).collect();
        chart
            .draw_series([PathElement::new(points.clone(), colour.stroke_width(2))])
            .map_err(|e| err(&e))?
            .label(&curve.model)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3)));
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled()))).map_err(|e| err(&e))?;
        // A vertical bar from the low to the high end with short caps.
        for (h, (lo, hi)) in curve.interval.iter().enumerate().filter_map(|(h, i)| i.map(|i| (h, i))) {
            let x = h as f64 + 1.0 + shift;
            let cap = 0.03;
            let lines =
                [vec![(x, lo), (x, hi)], vec![(x - cap, lo), (x + cap, lo)], vec![(x - cap, hi), (x + cap, hi)]];
            chart
                .draw_series(lines.into_iter().map(|l| PathElement::new(l, colour.stroke_width(1))))
                .map_err(|e| err(&e))?;
        }
    }
    draw_legend(&mut chart, path)?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curves_are_drawn_to_a_png_and_read_back_from_json() {
        let curves = ErrorCurves {
            title: "t".into(),
            curves: vec![
                ErrorCurve::new("a".into(), [0.5, 1.5, 2.5, 4.0, 6.0], [(f64::NAN, f64::NAN); 5]),
                ErrorCurve::new(
                    "b".into(),
                    [0.4, 1.2, 2.2, 3.5, f64::NAN],
                    [(0.3, 0.5), (1.0, 1.4), (2.0, 2.4), (3.0, 4.0), (f64::NAN, f64::NAN)],
                ),
            ],
        };
        let json = serde_json::to_string(&curves).unwrap();
        let back: ErrorCurves = serde_json::from_str(&json).unwrap();
        assert_eq!(back, curves);
        assert_eq!(back.curves[1].rmse[4], None, "NaN is written as null and read back as None");
        if !Path::new(super::super::FONT).exists() {
            eprintln!("skipped drawing: the font is missing (scripts/setup installs it)");
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("errors.png");
        draw(&curves, &path).unwrap();
        assert_eq!(&std::fs::read(&path).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    }
}
