//! Learning curves as in the paper's Fig. 2: episode return against environment steps, the mean
//! over the seeds of each configuration as a line and their min–max spread as a band. The data
//! come from [`crate::curves`]; without a loadable font the picture is drawn without text.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{FONT, PlotError, fonts_available, label_colour};
use crate::curves::{CurveError, METRICS_FILE, SeedBand, read_metrics_csv, seed_band};

/// Pixel size of the picture.
pub const LEARNING_CURVES_SIZE: (u32, u32) = (1000, 620);

/// Draws the learning curves to the PNG at `out_png`: for each (label, run directories) pair the
/// mean episode return over its seeds against env steps, with the min–max band over the seeds.
/// A directory whose `metrics.csv` holds no finished episode yet adds nothing; a label with no
/// point at all is an error, as is a missing file or column.
pub fn learning_curves(out_png: &Path, runs: &[(String, Vec<PathBuf>)]) -> Result<(), PlotError> {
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
            ))
            .into());
        }
        bands.push((label.clone(), dirs.len(), band));
    }
    if bands.is_empty() {
        return Err(CurveError::Empty("no runs given".into()).into());
    }
    if let Some(dir) = out_png.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| CurveError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let root = BitMapBackend::new(out_png, LEARNING_CURVES_SIZE).into_drawing_area();
    draw_learning_curves(&root, &bands, fonts_available()).map_err(|e| PlotError::Draw {
        path: out_png.to_path_buf(),
        message: e.to_string(),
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
    use crate::curves::test_files::{scratch, write};
    use crate::curves::{METRICS_FILE, SeedBand, read_metrics_csv, seed_band};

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
        assert!(
            matches!(err, PlotError::Data(CurveError::Empty(_))),
            "{err}"
        );
        let err = learning_curves(&base.join("x.png"), &[]).unwrap_err();
        assert!(matches!(err, PlotError::Data(CurveError::Empty(_))));
    }
}
