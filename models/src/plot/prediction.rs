//! `cogtraj plot prediction`: one window as a predictor sees it. The target's 3 s of history
//! (black), its true 5 s future (green), and every predicted mode (blue), each line as wide as
//! its probability, with the 1-sigma ellipse of its Gaussian at 1, 2, 3, 4 and 5 s. Road-aligned
//! metres: `s` along the road to the right, `d` across, up; the two axes have different scales.

use std::path::Path;

use cogtraj_proto::TargetPrediction;
use plotters::prelude::*;

use super::{PlotError, draw_error, draw_legend, register_font};
use crate::eval::HORIZON_STEPS;

/// The points of the 1-sigma ellipse of a bivariate Gaussian centred at `mu` with deviations
/// `sigma` and correlation `rho`: `mu + (sigma_s u, sigma_d (rho u + sqrt(1 - rho²) v))` for
/// `(u, v)` on the unit circle, whose covariance is the Gaussian's.
pub fn ellipse(mu: [f32; 2], sigma: [f32; 2], rho: f32, points: usize) -> Vec<(f32, f32)> {
    let rho = rho.clamp(-0.999, 0.999);
    (0..=points)
        .map(|i| {
            let a = i as f32 / points as f32 * std::f32::consts::TAU;
            let (u, v) = (a.cos(), a.sin());
            (mu[0] + sigma[0] * u, mu[1] + sigma[1] * (rho * u + (1.0 - rho * rho).sqrt() * v))
        })
        .collect()
}

/// Draws `prediction` with the target's `history` and true `future` (road coordinates, metres)
/// to the PNG `path`, 1400 x 700 pixels, titled `title`.
///
/// # Errors
/// [`PlotError`] when the font is missing or the PNG cannot be written.
pub fn draw(
    title: &str,
    history: &[[f32; 2]],
    future: &[[f32; 2]],
    prediction: &TargetPrediction,
    path: &Path,
) -> Result<(), PlotError> {
    register_font()?;
    let err = draw_error(path);
    let modes: Vec<_> = prediction.modes().collect();
    let mut xs: Vec<f32> = history.iter().chain(future).map(|p| p[0]).collect();
    let mut ys: Vec<f32> = history.iter().chain(future).map(|p| p[1]).collect();
    for (_, steps) in &modes {
        for &k in &HORIZON_STEPS {
            let s = steps[k];
            xs.extend([s.mu_s - s.sigma_s, s.mu_s + s.sigma_s]);
            ys.extend([s.mu_d - s.sigma_d, s.mu_d + s.sigma_d]);
        }
    }
    let range = |v: &[f32], pad: f32| {
        let (lo, hi) =
            v.iter().filter(|x| x.is_finite()).fold((f32::MAX, f32::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
        if lo > hi { (-1.0, 1.0) } else { (lo - pad, hi + pad) }
    };
    let (x0, x1) = range(&xs, 5.0);
    let (y0, y1) = range(&ys, 1.0);
    let root = BitMapBackend::new(path, (1400, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(&e))?;
    chart.configure_mesh().x_desc("s, along the road (m)").y_desc("d, across (m)").draw().map_err(|e| err(&e))?;
    let blue = RGBColor(31, 119, 180);
    // Future lines start where the history ends, at the current position.
    let now: Vec<(f32, f32)> = history.last().map(|p| (p[0], p[1])).into_iter().collect();
    for (i, (p, steps)) in modes.iter().enumerate() {
        let line: Vec<(f32, f32)> = now.iter().copied().chain(steps.iter().map(|s| (s.mu_s, s.mu_d))).collect();
        let width = 1 + (10.0 * p) as u32;
        let series =
            chart.draw_series([PathElement::new(line, blue.mix(0.35 + 0.65 * f64::from(*p)).stroke_width(width))]);
        let series = series.map_err(|e| err(&e))?;
        if i == 0 {
            series
                .label("predicted modes (width: probability), 1-sigma at 1..5 s")
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(4)));
        }
        for &k in &HORIZON_STEPS {
            let s = steps[k];
            let outline = ellipse([s.mu_s, s.mu_d], [s.sigma_s, s.sigma_d], s.rho, 48);
            chart
                .draw_series([PathElement::new(outline, blue.mix(0.2 + 0.6 * f64::from(*p)).stroke_width(1))])
                .map_err(|e| err(&e))?;
        }
    }
    let path_of = |points: &[[f32; 2]]| points.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>();
    let green = RGBColor(44, 160, 44);
    let truth: Vec<(f32, f32)> = now.iter().copied().chain(path_of(future)).collect();
    chart
        .draw_series([PathElement::new(truth, green.stroke_width(3))])
        .map_err(|e| err(&e))?
        .label("true future (5 s)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], green.stroke_width(3)));
    chart
        .draw_series([PathElement::new(path_of(history), BLACK.stroke_width(3))])
        .map_err(|e| err(&e))?
        .label("history (3 s)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(3)));
    draw_legend(&mut chart, path)?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cogtraj_proto::GaussianStep;

    /// With rho = 0 the ellipse's extremes are at mu +- sigma on each axis.
    #[test]
    fn the_ellipse_has_the_gaussians_deviations() {
        let e = ellipse([10.0, 1.0], [2.0, 0.5], 0.0, 64);
        let max_x = e.iter().map(|p| p.0).fold(f32::MIN, f32::max);
        let max_y = e.iter().map(|p| p.1).fold(f32::MIN, f32::max);
        assert!((max_x - 12.0).abs() < 1e-4 && (max_y - 1.5).abs() < 1e-4);
        // Correlated: the lateral extreme is still sigma_d.
        let e = ellipse([0.0, 0.0], [2.0, 0.5], 0.8, 720);
        let max_y = e.iter().map(|p| p.1).fold(f32::MIN, f32::max);
        assert!((max_y - 0.5).abs() < 1e-3, "{max_y}");
    }

    #[test]
    fn a_prediction_is_drawn_to_a_png() {
        if !Path::new(super::super::FONT).exists() {
            eprintln!("skipped: the font is missing (scripts/setup installs it)");
            return;
        }
        let mut p = TargetPrediction::default();
        p.reset(1, 2);
        p.probabilities[..2].copy_from_slice(&[0.7, 0.3]);
        for m in 0..2 {
            for (k, step) in p.modes[m].iter_mut().enumerate() {
                let t = (k + 1) as f32 * 0.2;
                *step =
                    GaussianStep { mu_s: 20.0 * t, mu_d: m as f32 * t, sigma_s: 0.3 * t, sigma_d: 0.1 * t, rho: 0.2 };
            }
        }
        let history: Vec<[f32; 2]> = (0..16).map(|k| [-3.0 * (15 - k) as f32, 0.0]).collect();
        let future: Vec<[f32; 2]> = (1..=25).map(|k| [4.0 * k as f32, 0.0]).collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("prediction.png");
        draw("t", &history, &future, &p, &path).unwrap();
        assert_eq!(&std::fs::read(&path).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    }
}
