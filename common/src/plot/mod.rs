//! Every picture of the project (PNG, plotters bitmap backend), behind the `plot` feature so
//! that crates that draw nothing do not build plotters: evaluation pictures of one episode
//! ([`gait`]) and learning curves ([`learning_curves`], from the data of [`crate::curves`]).
//!
//! Text needs a system font (plotters' `ttf` feature, through fontconfig). Where no font can be
//! loaded the pictures are drawn without any text (no axis labels, captions or legend) and a
//! warning is printed once on stderr, so that a machine without fonts still gets its plots.

pub mod gait;
pub mod learning_curves;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

pub use learning_curves::learning_curves;

/// Why a picture could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// There was nothing to draw.
    #[error("nothing to plot for {path}: {reason}")]
    Empty {
        /// The PNG that was asked for.
        path: PathBuf,
        /// What was missing.
        reason: String,
    },
    /// The data behind a picture could not be read.
    #[error(transparent)]
    Data(#[from] crate::curves::CurveError),
    /// Drawing or writing the file failed.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The PNG that was asked for.
        path: PathBuf,
        /// The backend's message.
        message: String,
    },
}

/// The font family every picture uses.
pub const FONT: &str = "sans-serif";

/// Whether a system font can be loaded for text (checked once per process).
pub fn fonts_available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        let probe = FontDesc::new(FontFamily::Name(FONT), 14.0, FontStyle::Normal).box_size("FR");
        match probe {
            Ok(_) => true,
            Err(e) => {
                tracing::warn!(
                    "no system font can be loaded ({e}); drawing without text \
                     (Debian: apt-get install -y fontconfig fonts-dejavu-core)"
                );
                false
            }
        }
    })
}

/// Colours of the two diagonal pairs: FR and RL share one, FL and RR the other, so a trot
/// shows as two alternating colours.
pub fn leg_colour(leg: usize) -> RGBColor {
    const BLUE: RGBColor = RGBColor(31, 119, 180);
    const ORANGE: RGBColor = RGBColor(230, 120, 20);
    if leg == 0 || leg == 3 { BLUE } else { ORANGE }
}

pub(crate) type DrawResult = Result<(), Box<dyn std::error::Error>>;

pub(crate) fn finish(path: &Path, result: DrawResult) -> Result<(), PlotError> {
    result.map_err(|e| PlotError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

pub(crate) fn create_parent(path: &Path) -> Result<(), PlotError> {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => {
            std::fs::create_dir_all(dir).map_err(|e| PlotError::Draw {
                path: path.to_path_buf(),
                message: format!("cannot create {}: {e}", dir.display()),
            })
        }
        _ => Ok(()),
    }
}

/// Line colours, one per label in order: purple and pink first, as in Fig. 2.
const PALETTE: [RGBColor; 6] = [
    RGBColor(120, 60, 170),
    RGBColor(230, 80, 150),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(230, 120, 20),
    RGBColor(140, 86, 75),
];

/// The colour of the `i`-th label.
pub fn label_colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}
