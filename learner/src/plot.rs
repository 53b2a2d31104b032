//! Learning curves as in the paper's Fig. 2: episode return against environment steps, the mean
//! over the seeds of each configuration as a line and their min–max spread as a band, read from
//! each run directory's `metrics.csv`.
//!
//! `metrics.csv` is parsed by header name: only `env_steps` and `mean_return` are used, other
//! columns may come in any order, and an empty or `NaN` return (an iteration in which no episode
//! finished) is skipped. Text falls back as in [`actor::plots`]: without a loadable font the
//! picture is drawn without text.

use std::path::{Path, PathBuf};

use actor::plots::{FONT, PlotError, fonts_available};
use plotters::coord::Shift;
use plotters::prelude::*;

/// The file each run directory holds.
pub const METRICS_FILE: &str = "metrics.csv";
/// Pixel size of the picture.
pub const LEARNING_CURVES_SIZE: (u32, u32) = (1000, 620);

/// Why learning curves could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum CurveError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The header lacks a column that the curves need.
    #[error("{path}: no column `{column}` in the header")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
    },
    /// A row could not be parsed.
    #[error("{path}, line {line}: {reason}")]
    BadRow {
        /// The file.
        path: PathBuf,
        /// One-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// Nothing to draw.
    #[error("no learning curve to draw: {0}")]
    Empty(String),
    /// Drawing failed.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// One run's curve: (env_steps, mean_return) pairs with a finite return, sorted by env_steps
/// (of rows with equal env_steps, as after a resumed run, the last one is kept).
pub fn read_metrics_csv(path: &Path) -> Result<Vec<(f64, f64)>, CurveError> {
    let text = std::fs::read_to_string(path).map_err(|source| CurveError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(CurveError::MissingColumn {
            path: path.to_path_buf(),
            column: "env_steps",
        });
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let column = |name: &'static str| {
        names
            .iter()
            .position(|n| *n == name)
            .ok_or(CurveError::MissingColumn {
                path: path.to_path_buf(),
                column: name,
            })
    };
    let (steps_col, return_col) = (column("env_steps")?, column("mean_return")?);
    let rows: Vec<(usize, &str)> = lines.collect();
    let mut points = Vec::new();
    for (k, &(index, line)) in rows.iter().enumerate() {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = |reason: String| CurveError::BadRow {
            path: path.to_path_buf(),
            line: index + 1,
            reason,
        };
        if fields.len() != names.len() {
            // A run stopped while writing leaves a short last line: skip it.
            if k + 1 == rows.len() && fields.len() < names.len() {
                break;
            }
            return Err(bad(format!(
                "{} fields where the header has {}",
                fields.len(),
                names.len()
            )));
        }
        let number = |col: usize| -> Result<f64, CurveError> {
            let cell = fields[col];
            if cell.is_empty() {
                return Ok(f64::NAN);
            }
            cell.parse::<f64>()
                .map_err(|e| bad(format!("`{}` = `{cell}`: {e}", names[col])))
        };
        let (steps, ret) = (number(steps_col)?, number(return_col)?);
        if steps.is_finite() && ret.is_finite() {
            points.push((steps, ret));
        }
    }
    // Stable sort, then keep the last of equal env_steps.
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut unique: Vec<(f64, f64)> = Vec::with_capacity(points.len());
    for p in points {
        match unique.last_mut() {
            Some(last) if last.0 == p.0 => *last = p,
            _ => unique.push(p),
        }
    }
    Ok(unique)
}

/// The seeds of one configuration on a common env_steps grid.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedBand {
    /// The union of the seeds' env_steps, ascending.
    pub env_steps: Vec<f64>,
    /// Mean return over the seeds whose curve spans that step (linear interpolation between a
    /// seed's own points; a seed contributes nowhere outside its first and last point).
    pub mean: Vec<f64>,
    /// Smallest return over those seeds.
    pub min: Vec<f64>,
    /// Largest return over those seeds.
    pub max: Vec<f64>,
    /// How many seeds span that step.
    pub seeds: Vec<usize>,
}

/// Linear interpolation of a sorted curve at `x`; `None` outside its span.
fn interpolate(curve: &[(f64, f64)], x: f64) -> Option<f64> {
    let (first, last) = (curve.first()?, curve.last()?);
    if x < first.0 || x > last.0 {
        return None;
    }
    let i = curve.partition_point(|p| p.0 < x);
    let hi = curve[i];
    if hi.0 == x || i == 0 {
        return Some(hi.1);
    }
    let lo = curve[i - 1];
    Some(lo.1 + (hi.1 - lo.1) * (x - lo.0) / (hi.0 - lo.0))
}

/// Mean and min–max of several seeds' curves (each as from [`read_metrics_csv`]).
pub fn seed_band(curves: &[Vec<(f64, f64)>]) -> SeedBand {
    let mut grid: Vec<f64> = curves.iter().flatten().map(|p| p.0).collect();
    grid.sort_by(f64::total_cmp);
    grid.dedup();
    let mut band = SeedBand {
        env_steps: Vec::new(),
        mean: Vec::new(),
        min: Vec::new(),
        max: Vec::new(),
        seeds: Vec::new(),
    };
    for x in grid {
        let values: Vec<f64> = curves.iter().filter_map(|c| interpolate(c, x)).collect();
        if values.is_empty() {
            continue;
        }
        band.env_steps.push(x);
        band.mean
            .push(values.iter().sum::<f64>() / values.len() as f64);
        band.min
            .push(values.iter().copied().fold(f64::INFINITY, f64::min));
        band.max
            .push(values.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        band.seeds.push(values.len());
    }
    band
}

/// Groups run directories into labelled configurations: a directory named like a seed
/// (`seed3`, `s3`, `3`) takes its parent's name, and a trailing `_seed3`, `-seed3`, `_s3` or
/// `-s3` is cut; directories with the same label form one group, in order of first appearance.
pub fn label_runs(dirs: &[PathBuf]) -> Vec<(String, Vec<PathBuf>)> {
    fn is_seed(s: &str) -> bool {
        let digits = s
            .strip_prefix("seed")
            .or_else(|| s.strip_prefix('s'))
            .unwrap_or(s);
        !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())
    }
    let mut groups: Vec<(String, Vec<PathBuf>)> = Vec::new();
    for dir in dirs {
        let name = |p: &Path| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| p.display().to_string())
        };
        let own = name(dir);
        let label = if is_seed(&own) {
            dir.parent().map(name).unwrap_or(own)
        } else {
            match own.rfind(['_', '-']) {
                Some(cut) if cut > 0 && is_seed(&own[cut + 1..]) => own[..cut].to_string(),
                _ => own,
            }
        };
        match groups.iter_mut().find(|(l, _)| *l == label) {
            Some((_, members)) => members.push(dir.clone()),
            None => groups.push((label, vec![dir.clone()])),
        }
    }
    groups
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

/// Draws the learning curves to the PNG at `out_png`: for each (label, run directories) pair the
/// mean episode return over its seeds against env steps, with the min–max band over the seeds.
/// A directory whose `metrics.csv` holds no finished episode yet adds nothing; a label with no
/// point at all is an error, as is a missing file or column.
pub fn learning_curves(out_png: &Path, runs: &[(String, Vec<PathBuf>)]) -> Result<(), CurveError> {
    let mut bands = Vec::new();
    for (label, dirs) in runs {
        let curves = dirs
            .iter()
            .map(|d| read_metrics_csv(&d.join(METRICS_FILE)))
            .collect::<Result<Vec<_>, _>>()?;
        let band = seed_band(&curves);
        if band.env_steps.is_empty() {
            return Err(CurveError::Empty(format!(
                "`{label}` ({} run directories) has no finished episode",
                dirs.len()
            )));
        }
        bands.push((label.clone(), dirs.len(), band));
    }
    if bands.is_empty() {
        return Err(CurveError::Empty("no runs given".into()));
    }
    if let Some(dir) = out_png.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| CurveError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let root = BitMapBackend::new(out_png, LEARNING_CURVES_SIZE).into_drawing_area();
    draw_learning_curves(&root, &bands, fonts_available()).map_err(|e| {
        CurveError::Plot(PlotError::Draw {
            path: out_png.to_path_buf(),
            message: e.to_string(),
        })
    })
}

/// Env steps as a short label: 1.5M, 200k, 900.
fn steps_label(x: f64) -> String {
    if x.abs() >= 1e6 {
        format!("{}M", (x / 1e5).round() / 10.0)
    } else if x.abs() >= 1e3 {
        format!("{}k", (x / 1e2).round() / 10.0)
    } else {
        format!("{x}")
    }
}

fn draw_learning_curves(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    bands: &[(String, usize, SeedBand)],
    text: bool,
) -> Result<(), Box<dyn std::error::Error>> {
    let all = || bands.iter().map(|(_, _, b)| b);
    let x_max = all()
        .flat_map(|b| b.env_steps.iter().copied())
        .fold(0.0, f64::max)
        .max(1.0);
    let x_min = all()
        .flat_map(|b| b.env_steps.iter().copied())
        .fold(x_max, f64::min)
        .min(0.0);
    let y_lo = all()
        .flat_map(|b| b.min.iter().copied())
        .fold(f64::INFINITY, f64::min);
    let y_hi = all()
        .flat_map(|b| b.max.iter().copied())
        .fold(f64::NEG_INFINITY, f64::max);
    let pad = ((y_hi - y_lo) * 0.05).max(1.0);
    root.fill(&WHITE)?;
    let mut builder = ChartBuilder::on(root);
    builder.margin(15);
    if text {
        builder
            .caption("Learning curves (mean and min–max over seeds)", (FONT, 22))
            .set_label_area_size(LabelAreaPosition::Left, 70)
            .set_label_area_size(LabelAreaPosition::Bottom, 50);
    }
    let mut chart = builder.build_cartesian_2d(x_min..x_max, (y_lo - pad)..(y_hi + pad))?;
    if text {
        chart
            .configure_mesh()
            .light_line_style(TRANSPARENT)
            .x_desc("environment steps")
            .y_desc("episode return")
            .x_label_formatter(&|x| steps_label(*x))
            .y_label_formatter(&|y| {
                if y_hi - y_lo > 20.0 {
                    format!("{y:.0}")
                } else {
                    format!("{y:.2}")
                }
            })
            .label_style((FONT, 15))
            .draw()?;
    } else {
        chart.plotting_area().draw(&Rectangle::new(
            [(x_min, y_lo - pad), (x_max, y_hi + pad)],
            ShapeStyle::from(&BLACK).stroke_width(1),
        ))?;
    }
    for (i, (_, _, band)) in bands.iter().enumerate() {
        let colour = label_colour(i);
        let outline: Vec<(f64, f64)> = band
            .env_steps
            .iter()
            .zip(&band.max)
            .map(|(&x, &y)| (x, y))
            .chain(
                band.env_steps
                    .iter()
                    .zip(&band.min)
                    .rev()
                    .map(|(&x, &y)| (x, y)),
            )
            .collect();
        chart.draw_series(std::iter::once(Polygon::new(outline, colour.mix(0.2))))?;
    }
    for (i, (label, runs, band)) in bands.iter().enumerate() {
        let colour = label_colour(i);
        let line: Vec<(f64, f64)> = band
            .env_steps
            .iter()
            .zip(&band.mean)
            .map(|(&x, &y)| (x, y))
            .collect();
        chart
            .draw_series(LineSeries::new(line, colour.stroke_width(2)))?
            .label(format!(
                "{label} ({runs} seed{})",
                if *runs == 1 { "" } else { "s" }
            ))
            .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 18, y + 4)], colour.filled()));
    }
    if text {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .label_font((FONT, 16))
            .draw()?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir()
            .join(format!("learner-plot-{}", std::process::id()))
            .join(name);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn write(dir: &Path, csv: &str) -> PathBuf {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join(METRICS_FILE), csv).unwrap();
        dir.to_path_buf()
    }

    #[test]
    fn csv_is_read_by_header_name_skipping_missing_returns() {
        let dir = scratch("parse");
        write(
            &dir,
            "iteration,mean_return,kl,env_steps,std_return\n\
             0,,0.01,1000,\n\
             1,NaN,0.01,2000,nan\n\
             2, 12.5 ,0.01,3000,1\n\
             \n\
             3,20,0.01,4000,1\n\
             3,21,0.01,4000,1\n\
             4,30,0.0",
        );
        // Rows 0 and 1 have no return; the duplicate step keeps its last row; the cut last line
        // of an interrupted run is skipped.
        let curve = read_metrics_csv(&dir.join(METRICS_FILE)).unwrap();
        assert_eq!(curve, vec![(3000.0, 12.5), (4000.0, 21.0)]);
    }

    #[test]
    fn bad_files_are_clear_errors() {
        let dir = scratch("bad");
        let path = write(&dir, "iteration,env_steps\n0,100\n").join(METRICS_FILE);
        let err = read_metrics_csv(&path).unwrap_err();
        assert!(err.to_string().contains("mean_return"), "{err}");
        let path = write(&dir, "env_steps,mean_return\n100,abc\n200,1\n").join(METRICS_FILE);
        let err = read_metrics_csv(&path).unwrap_err();
        assert!(matches!(err, CurveError::BadRow { line: 2, .. }), "{err}");
        let path = write(&dir, "env_steps,mean_return\n100,1,7\n200,1\n").join(METRICS_FILE);
        assert!(matches!(
            read_metrics_csv(&path),
            Err(CurveError::BadRow { line: 2, .. })
        ));
        let err = read_metrics_csv(&dir.join("absent.csv")).unwrap_err();
        assert!(matches!(err, CurveError::Io { .. }));
    }

    #[test]
    fn band_is_mean_min_max_over_interpolated_seeds() {
        let a = vec![(0.0, 0.0), (100.0, 10.0), (200.0, 20.0)];
        let b = vec![(0.0, 4.0), (200.0, 8.0)];
        let c = vec![(50.0, 1.0), (300.0, 1.0)];
        let band = seed_band(&[a, b, c]);
        assert_eq!(band.env_steps, vec![0.0, 50.0, 100.0, 200.0, 300.0]);
        assert_eq!(band.seeds, vec![2, 3, 3, 3, 1]);
        // At 100: a = 10, b interpolates to 6, c = 1.
        assert!((band.mean[2] - 17.0 / 3.0).abs() < 1e-12);
        assert_eq!((band.min[2], band.max[2]), (1.0, 10.0));
        // At 50: a = 5, b = 5, c = 1.
        assert!((band.mean[1] - 11.0 / 3.0).abs() < 1e-12);
        // At 0 only a and b have started; at 300 only c remains.
        assert_eq!((band.mean[0], band.min[0], band.max[0]), (2.0, 0.0, 4.0));
        assert_eq!((band.mean[4], band.min[4], band.max[4]), (1.0, 1.0, 1.0));
    }

    #[test]
    fn run_directories_are_grouped_by_label() {
        let dirs: Vec<PathBuf> = [
            "runs/vanilla_trpo_seed0",
            "runs/residual_trpo/seed0",
            "runs/vanilla_trpo_seed1",
            "runs/residual_trpo/seed1",
            "runs/alpha_0.05-s2",
            "runs/plain",
        ]
        .iter()
        .map(PathBuf::from)
        .collect();
        let groups = label_runs(&dirs);
        let labels: Vec<(&str, usize)> =
            groups.iter().map(|(l, d)| (l.as_str(), d.len())).collect();
        assert_eq!(
            labels,
            vec![
                ("vanilla_trpo", 2),
                ("residual_trpo", 2),
                ("alpha_0.05", 1),
                ("plain", 1)
            ]
        );
    }

    fn two_configs(base: &Path) -> Vec<(String, Vec<PathBuf>)> {
        // Vanilla stays low, residual climbs; three seeds each, 20 iterations of 50k steps.
        let mut runs = Vec::new();
        for (label, start, slope) in [("vanilla", -50.0, 0.1), ("residual", 400.0, 1.5)] {
            let mut dirs = Vec::new();
            for seed in 0..3 {
                let mut csv = String::from("iteration,env_steps,mean_return,mean_length\n");
                for it in 0..20 {
                    let steps = 50_000 * (it + 1);
                    let ret = start + slope * (it as f64) * 60.0 + 40.0 * (seed as f64 - 1.0);
                    let cell = if it == 0 && seed == 0 {
                        String::new()
                    } else {
                        format!("{ret}")
                    };
                    csv += &format!("{it},{steps},{cell},1000\n");
                }
                dirs.push(write(&base.join(format!("{label}_seed{seed}")), &csv));
            }
            runs.push((label.to_string(), dirs));
        }
        runs
    }

    #[test]
    fn curves_are_drawn_in_each_label_colour() {
        let base = scratch("draw");
        let runs = two_configs(&base);
        let bands: Vec<(String, usize, SeedBand)> = runs
            .iter()
            .map(|(l, dirs)| {
                let curves: Vec<_> = dirs
                    .iter()
                    .map(|d| read_metrics_csv(&d.join(METRICS_FILE)).unwrap())
                    .collect();
                (l.clone(), dirs.len(), seed_band(&curves))
            })
            .collect();
        // Residual at the last iteration: 400 + 1.5 * 19 * 60 = 2110, seeds 40 apart.
        let last = &bands[1].2;
        assert_eq!(*last.env_steps.last().unwrap(), 1_000_000.0);
        assert!((last.mean.last().unwrap() - 2110.0).abs() < 1e-9);
        assert_eq!((last.max.last().unwrap() - last.min.last().unwrap()), 80.0);
        for text in [true, false] {
            let (w, h) = LEARNING_CURVES_SIZE;
            let mut buf = vec![0u8; (w * h * 3) as usize];
            {
                let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
                draw_learning_curves(&root, &bands, text && fonts_available()).unwrap();
            }
            for i in 0..2 {
                let c = label_colour(i);
                let n = buf
                    .chunks(3)
                    .filter(|p| p[0] == c.0 && p[1] == c.1 && p[2] == c.2)
                    .count();
                assert!(n > 1000, "label {i}: {n} pixels");
            }
        }
        let out = base.join("curves.png");
        learning_curves(&out, &runs).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
        assert_eq!((be(16), be(20)), LEARNING_CURVES_SIZE);
    }

    #[test]
    fn step_labels_are_short() {
        assert_eq!(steps_label(1_500_000.0), "1.5M");
        assert_eq!(steps_label(4_000_000.0), "4M");
        assert_eq!(steps_label(250_000.0), "250k");
        assert_eq!(steps_label(900.0), "900");
    }

    #[test]
    fn a_label_without_any_finished_episode_is_an_error() {
        let base = scratch("empty");
        let dir = write(
            &base.join("r0"),
            "iteration,env_steps,mean_return\n0,100,\n",
        );
        let err = learning_curves(&base.join("x.png"), &[("r".into(), vec![dir])]).unwrap_err();
        assert!(matches!(err, CurveError::Empty(_)), "{err}");
        let err = learning_curves(&base.join("x.png"), &[]).unwrap_err();
        assert!(matches!(err, CurveError::Empty(_)));
    }
}
