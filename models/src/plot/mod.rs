//! The project's pictures, as PNG: a recorded scene ([`scene`]), a window's predicted modes
//! ([`prediction`]), RMSE against horizon for several models ([`errors`]) and the traffic
//! distributions of two datasets ([`histograms`]).

pub mod errors;
pub mod histograms;
pub mod prediction;
mod scene;

use plotters::prelude::*;

pub use scene::scene;

/// Where the plot's font is read from; Debian's `fonts-dejavu-core` installs it.
pub const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Why a plot could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The font is missing.
    #[error("cannot read the font {FONT} ({0}); install Debian's fonts-dejavu-core")]
    Font(std::io::Error),
    /// Features could not be computed.
    #[error(transparent)]
    Features(#[from] crate::features::FeatureError),
    /// Drawing or writing the PNG failed.
    #[error("drawing {path} failed: {problem}")]
    Draw {
        /// The PNG.
        path: String,
        /// What went wrong.
        problem: String,
    },
}

/// Registers [`FONT`] as plotters' `sans-serif`, once per process: every plot of the project
/// (here and in the load-test report) draws its text with it.
///
/// # Errors
/// [`PlotError::Font`] when the font file cannot be read or is not a font.
pub fn register_font() -> Result<(), PlotError> {
    static REGISTERED: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            let bytes = std::fs::read(FONT).map_err(|e| e.to_string())?;
            // Registered once per process and kept for its lifetime, as plotters requires.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).map_err(|_| "not a font".to_owned())
        })
        .clone()
        .map_err(|e| PlotError::Font(std::io::Error::other(e)))
}

/// The error of a failed plotters call while drawing `path`.
pub(crate) fn draw_error(path: &std::path::Path) -> impl Fn(&dyn std::fmt::Display) -> PlotError + '_ {
    move |e| PlotError::Draw { path: path.display().to_string(), problem: e.to_string() }
}

/// The series labels of `chart` in its upper left corner, on a white box: the legend every line
/// plot of the project draws.
pub(crate) fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    path: &std::path::Path,
) -> Result<(), PlotError> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| draw_error(path)(&e))
}
