//! Evaluation pictures of one episode: the footfall (gait) diagram of the four legs and the
//! joint trajectories of one leg, gait prior (eqs. 7–13) against the executed target (eq. 14).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{DrawResult, FONT, PlotError, create_parent, finish, fonts_available, leg_colour};
use crate::prior::{JOINTS, LEGS};

/// Draws the footfall chart of the first `seconds` seconds of an episode to the PNG at `path`:
/// one row per leg (FR, FL, RR, RL from the top), a filled bar while the foot touches the floor,
/// time on the x axis. Step `t` covers the time interval [t dt, (t + 1) dt).
pub fn gait_diagram(
    path: &Path,
    contacts: &[[bool; 4]],
    dt: f64,
    seconds: f64,
) -> Result<(), PlotError> {
    gait_diagram_with(path, contacts, dt, seconds, fonts_available())
}

/// Contact runs of one leg as half-open step ranges [start, end).
fn contact_runs(contacts: &[[bool; 4]], leg: usize) -> Vec<(usize, usize)> {
    let mut runs = Vec::new();
    let mut start = None;
    for (t, c) in contacts.iter().enumerate() {
        match (c[leg], start) {
            (true, None) => start = Some(t),
            (false, Some(s)) => {
                runs.push((s, t));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        runs.push((s, contacts.len()));
    }
    runs
}

/// Pixel size of the gait diagram.
pub const GAIT_DIAGRAM_SIZE: (u32, u32) = (1000, 330);
/// Pixel size of the joint trajectory picture.
pub const JOINT_TRAJECTORIES_SIZE: (u32, u32) = (1000, 800);

fn gait_diagram_with(
    path: &Path,
    contacts: &[[bool; 4]],
    dt: f64,
    seconds: f64,
    text: bool,
) -> Result<(), PlotError> {
    let steps = contacts.len().min((seconds / dt).round().max(0.0) as usize);
    if steps == 0 || dt <= 0.0 {
        return Err(PlotError::Empty {
            path: path.to_path_buf(),
            reason: format!(
                "{} contact steps, dt {dt}, {seconds} s asked",
                contacts.len()
            ),
        });
    }
    create_parent(path)?;
    let root = BitMapBackend::new(path, GAIT_DIAGRAM_SIZE).into_drawing_area();
    finish(path, draw_gait_diagram(&root, &contacts[..steps], dt, text))
}

fn draw_gait_diagram(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    contacts: &[[bool; 4]],
    dt: f64,
    text: bool,
) -> DrawResult {
    let span = contacts.len() as f64 * dt;
    root.fill(&WHITE)?;
    let mut builder = ChartBuilder::on(root);
    builder.margin(12);
    if text {
        builder
            .caption("Gait diagram (foot contacts)", (FONT, 22))
            .set_label_area_size(LabelAreaPosition::Left, 50)
            .set_label_area_size(LabelAreaPosition::Bottom, 45);
    }
    let mut chart = builder.build_cartesian_2d(0.0..span, (0u32..3u32).into_segmented())?;
    // Row 3 is drawn at the top: leg `l` sits in row 3 - l.
    let row = |leg: usize| 3 - leg as u32;
    if text {
        chart
            .configure_mesh()
            .disable_y_mesh()
            .light_line_style(TRANSPARENT)
            .x_desc("time (s)")
            .x_labels((span.ceil() as usize + 1).min(30))
            .y_label_formatter(&|v| match v {
                SegmentValue::CenterOf(r) if *r < 4 => LEGS[3 - *r as usize].to_string(),
                _ => String::new(),
            })
            .label_style((FONT, 16))
            .draw()?;
    } else {
        // No font: a frame and a grid line every second stand in for the mesh.
        chart.plotting_area().draw(&Rectangle::new(
            [
                (0.0, SegmentValue::Exact(0)),
                (span, SegmentValue::Exact(4)),
            ],
            ShapeStyle::from(&BLACK).stroke_width(1),
        ))?;
        for s in 1..=(span.floor() as usize) {
            chart.draw_series(LineSeries::new(
                [
                    (s as f64, SegmentValue::Exact(0)),
                    (s as f64, SegmentValue::Exact(4)),
                ],
                BLACK.mix(0.2),
            ))?;
        }
    }
    for leg in 0..4 {
        let colour = leg_colour(leg);
        let r = row(leg);
        chart.draw_series(contact_runs(contacts, leg).into_iter().map(|(a, b)| {
            let mut bar = Rectangle::new(
                [
                    (a as f64 * dt, SegmentValue::Exact(r)),
                    (b as f64 * dt, SegmentValue::Exact(r + 1)),
                ],
                colour.filled(),
            );
            bar.set_margin(6, 6, 0, 0);
            bar
        }))?;
    }
    root.present()?;
    Ok(())
}

/// Draws the trajectories of one leg's hip, thigh and calf (one panel each, time on the x axis)
/// to the PNG at `path`: the gait prior's targets (eqs. 7–13, dashed grey), the executed targets
/// (prior plus residual, eq. 14, blue) and, if given, the measured joint angles (red). The series
/// are cut to the shortest of them.
pub fn joint_trajectories(
    path: &Path,
    dt: f64,
    prior: &[[f64; 3]],
    executed_target: &[[f64; 3]],
    measured: Option<&[[f64; 3]]>,
) -> Result<(), PlotError> {
    joint_trajectories_with(
        path,
        dt,
        prior,
        executed_target,
        measured,
        fonts_available(),
    )
}

/// Lower and upper bound of the values of joint `j` over the series, padded by 5 %.
fn joint_range(series: &[&[[f64; 3]]], j: usize) -> (f64, f64) {
    let (lo, hi) = series
        .iter()
        .flat_map(|s| s.iter().map(|q| q[j]))
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(0.01);
    (lo - pad, hi + pad)
}

fn joint_trajectories_with(
    path: &Path,
    dt: f64,
    prior: &[[f64; 3]],
    executed_target: &[[f64; 3]],
    measured: Option<&[[f64; 3]]>,
    text: bool,
) -> Result<(), PlotError> {
    let mut n = prior.len().min(executed_target.len());
    if let Some(m) = measured {
        n = n.min(m.len());
    }
    if n < 2 || dt <= 0.0 {
        return Err(PlotError::Empty {
            path: path.to_path_buf(),
            reason: format!("{n} common steps (need 2), dt {dt}"),
        });
    }
    create_parent(path)?;
    let prior = &prior[..n];
    let executed = &executed_target[..n];
    let measured = measured.map(|m| &m[..n]);
    let root = BitMapBackend::new(path, JOINT_TRAJECTORIES_SIZE).into_drawing_area();
    finish(
        path,
        draw_joint_trajectories(root, dt, prior, executed, measured, text),
    )
}

fn draw_joint_trajectories(
    root: DrawingArea<BitMapBackend<'_>, Shift>,
    dt: f64,
    prior: &[[f64; 3]],
    executed: &[[f64; 3]],
    measured: Option<&[[f64; 3]]>,
    text: bool,
) -> DrawResult {
    let span = (prior.len() - 1) as f64 * dt;
    let mut all: Vec<&[[f64; 3]]> = vec![prior, executed];
    all.extend(measured);
    root.fill(&WHITE)?;
    let root = if text {
        root.titled("Joint trajectories of one leg", (FONT, 22))?
    } else {
        root
    };
    let panels: Vec<DrawingArea<_, Shift>> = root.split_evenly((3, 1));
    for (j, panel) in panels.iter().enumerate() {
        let (lo, hi) = joint_range(&all, j);
        let mut builder = ChartBuilder::on(panel);
        builder.margin(10);
        if text {
            builder
                .set_label_area_size(LabelAreaPosition::Left, 60)
                .set_label_area_size(LabelAreaPosition::Bottom, 35);
        }
        let mut chart = builder.build_cartesian_2d(0.0..span, lo..hi)?;
        if text {
            chart
                .configure_mesh()
                .x_desc(if j == 2 { "time (s)" } else { "" })
                .y_desc(format!("{} (rad)", JOINTS[j]))
                .label_style((FONT, 14))
                .draw()?;
        } else {
            chart.plotting_area().draw(&Rectangle::new(
                [(0.0, lo), (span, hi)],
                ShapeStyle::from(&BLACK).stroke_width(1),
            ))?;
        }
        let points = |s: &[[f64; 3]]| -> Vec<(f64, f64)> {
            s.iter()
                .enumerate()
                .map(|(t, q)| (t as f64 * dt, q[j]))
                .collect()
        };
        let grey = RGBColor(110, 110, 110);
        let blue = RGBColor(31, 119, 180);
        let red = RGBColor(214, 39, 40);
        chart
            .draw_series(DashedLineSeries::new(
                points(prior),
                8,
                5,
                grey.stroke_width(2),
            ))?
            .label("prior")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], grey.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(points(executed), blue.stroke_width(2)))?
            .label("executed target")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], blue.stroke_width(2)));
        if let Some(m) = measured {
            chart
                .draw_series(LineSeries::new(points(m), red.stroke_width(1)))?
                .label("measured")
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], red.stroke_width(1)));
        }
        if text && j == 0 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.4))
                .label_font((FONT, 14))
                .draw()?;
        }
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    const DT: f64 = 0.05;
    const GREY: RGBColor = RGBColor(110, 110, 110);
    const BLUE: RGBColor = RGBColor(31, 119, 180);
    const RED: RGBColor = RGBColor(214, 39, 40);

    fn scratch(name: &str) -> PathBuf {
        std::env::temp_dir()
            .join(format!("common-plots-{}", std::process::id()))
            .join(name)
    }

    /// FR and RL down 11 of every 20 steps, FL and RR the other 11 (one step of overlap).
    fn trot(steps: usize) -> Vec<[bool; 4]> {
        (0..steps)
            .map(|t| {
                let a = t % 20 < 11;
                let b = (t + 10) % 20 < 11;
                [a, b, b, a]
            })
            .collect()
    }

    fn count_colour(px: &[u8], c: RGBColor) -> usize {
        px.chunks(3)
            .filter(|p| p[0] == c.0 && p[1] == c.1 && p[2] == c.2)
            .count()
    }

    /// Renders the gait diagram into memory and returns the RGB pixels.
    fn gait_pixels(contacts: &[[bool; 4]], text: bool) -> Vec<u8> {
        let (w, h) = GAIT_DIAGRAM_SIZE;
        let mut buf = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            draw_gait_diagram(&root, contacts, DT, text).unwrap();
        }
        buf
    }

    /// Width and height from a PNG's signature and IHDR chunk.
    fn png_size(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
        assert_eq!(&bytes[12..16], b"IHDR");
        let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
        (be(16), be(20))
    }

    #[test]
    fn contact_runs_are_half_open_ranges() {
        let c: Vec<[bool; 4]> = [true, true, false, true, false, false, true]
            .iter()
            .map(|&x| [x, false, true, !x])
            .collect();
        assert_eq!(contact_runs(&c, 0), vec![(0, 2), (3, 4), (6, 7)]);
        assert_eq!(contact_runs(&c, 1), vec![]);
        assert_eq!(contact_runs(&c, 2), vec![(0, 7)]);
        assert_eq!(contact_runs(&c, 3), vec![(2, 3), (4, 6)]);
    }

    #[test]
    fn gait_diagram_fills_bars_in_pair_colours() {
        for text in [true, false] {
            let text = text && fonts_available();
            let contacts = &trot(400)[..80];
            let px = gait_pixels(contacts, text);
            let blue = count_colour(&px, leg_colour(0));
            let orange = count_colour(&px, leg_colour(1));
            // Both pairs are down 44 of the 80 steps over two rows each: equal filled areas.
            assert!(blue > 20_000, "blue {blue}");
            let ratio = blue as f64 / orange as f64;
            assert!((ratio - 1.0).abs() < 0.03, "blue {blue} orange {orange}");
            // A foot that never touches leaves its row empty: half the orange area disappears.
            let mut lifted = contacts.to_vec();
            lifted.iter_mut().for_each(|c| c[1] = false);
            let orange_lifted = count_colour(&gait_pixels(&lifted, text), leg_colour(1));
            let half = orange_lifted as f64 / orange as f64;
            assert!((half - 0.5).abs() < 0.03, "lifted/orange {half}");
            // A foot down all the time fills its whole row: 80/44 of its trotting area.
            let mut planted = contacts.to_vec();
            planted.iter_mut().for_each(|c| c[0] = true);
            let blue_planted = count_colour(&gait_pixels(&planted, text), leg_colour(0));
            let gain = blue_planted as f64 / blue as f64;
            assert!(
                (gain - 0.5 * (1.0 + 80.0 / 44.0)).abs() < 0.03,
                "gain {gain}"
            );
        }
    }

    #[test]
    fn gait_diagram_writes_a_png_of_the_asked_length() {
        let path = scratch("gait.png");
        gait_diagram(&path, &trot(400), DT, 4.0).unwrap();
        assert_eq!(png_size(&path), GAIT_DIAGRAM_SIZE);
    }

    #[test]
    fn pictures_without_text_are_written_too() {
        let path = scratch("gait-no-text.png");
        gait_diagram_with(&path, &trot(400), DT, 4.0, false).unwrap();
        assert_eq!(png_size(&path), GAIT_DIAGRAM_SIZE);
        let (prior, executed, measured) = leg_series(120);
        let path = scratch("joints-no-text.png");
        joint_trajectories_with(&path, DT, &prior, &executed, Some(&measured), false).unwrap();
        assert_eq!(png_size(&path), JOINT_TRAJECTORIES_SIZE);
    }

    /// Run by [`a_machine_without_fonts_still_gets_pictures`] in a child process whose
    /// fontconfig sees no font at all.
    #[test]
    #[ignore = "run in a child process without fonts"]
    fn no_font_child() {
        // Only meaningful inside the child (e.g. not under `--include-ignored`).
        let Ok(dir) = std::env::var("COMMON_PLOTS_CHILD_DIR") else {
            return;
        };
        let dir = PathBuf::from(dir);
        // the binaries' stderr diagnostics, so that the warning shows as it would there
        crate::log::init("plots");
        assert!(!fonts_available(), "the child process should see no font");
        gait_diagram(&dir.join("gait.png"), &trot(100), DT, 4.0).unwrap();
        let (prior, executed, measured) = leg_series(60);
        joint_trajectories(
            &dir.join("joints.png"),
            DT,
            &prior,
            &executed,
            Some(&measured),
        )
        .unwrap();
    }

    #[test]
    fn a_machine_without_fonts_still_gets_pictures() {
        let dir = scratch("no-fonts");
        std::fs::create_dir_all(&dir).unwrap();
        let conf = dir.join("fonts.conf");
        std::fs::write(
            &conf,
            "<?xml version=\"1.0\"?>\n<fontconfig></fontconfig>\n",
        )
        .unwrap();
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "plot::gait::tests::no_font_child",
                "--exact",
                "--ignored",
                "--nocapture",
            ])
            .env("FONTCONFIG_FILE", &conf)
            .env("COMMON_PLOTS_CHILD_DIR", &dir)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "child failed:\n{stdout}\n{stderr}");
        assert!(stdout.contains("1 passed"), "child ran no test:\n{stdout}");
        assert!(stderr.contains("no system font"), "no warning:\n{stderr}");
        assert_eq!(png_size(&dir.join("gait.png")), GAIT_DIAGRAM_SIZE);
        assert_eq!(png_size(&dir.join("joints.png")), JOINT_TRAJECTORIES_SIZE);
    }

    #[test]
    fn empty_input_is_a_clear_error() {
        let path = scratch("empty.png");
        let err = gait_diagram(&path, &[], DT, 3.0).unwrap_err();
        assert!(err.to_string().contains("nothing to plot"), "{err}");
        let err = joint_trajectories(&path, DT, &[[0.0; 3]], &[], None).unwrap_err();
        assert!(matches!(err, PlotError::Empty { .. }));
    }

    type Leg = Vec<[f64; 3]>;

    /// Prior, executed target and measured angles of one leg: 1 Hz sinusoids and a residual.
    fn leg_series(n: usize) -> (Leg, Leg, Leg) {
        let prior: Vec<[f64; 3]> = (0..n)
            .map(|t| {
                let p = 2.0 * std::f64::consts::PI * t as f64 * DT;
                [
                    0.1 * p.sin(),
                    0.8 + 0.4 * (p - 0.78).sin(),
                    -1.5 + 0.6 * (p - 1.05).sin(),
                ]
            })
            .collect();
        let executed: Vec<[f64; 3]> = prior
            .iter()
            .enumerate()
            .map(|(t, q)| q.map(|v| v + 0.1 * (0.3 * t as f64).sin()))
            .collect();
        let measured: Vec<[f64; 3]> = executed.iter().map(|q| q.map(|v| v * 0.95)).collect();
        (prior, executed, measured)
    }

    fn joint_pixels(
        prior: &[[f64; 3]],
        executed: &[[f64; 3]],
        measured: Option<&[[f64; 3]]>,
        text: bool,
    ) -> Vec<u8> {
        let (w, h) = JOINT_TRAJECTORIES_SIZE;
        let mut buf = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            draw_joint_trajectories(root, DT, prior, executed, measured, text).unwrap();
        }
        buf
    }

    #[test]
    fn joint_trajectories_draw_every_series() {
        let (prior, executed, measured) = leg_series(120);
        for text in [true, false] {
            let text = text && fonts_available();
            let px = joint_pixels(&prior, &executed, Some(&measured), text);
            for colour in [GREY, BLUE, RED] {
                let n = count_colour(&px, colour);
                assert!(n > 400, "{colour:?}: {n} pixels");
            }
            let px = joint_pixels(&prior, &executed, None, text);
            assert_eq!(count_colour(&px, RED), 0, "no measured series, no red");
        }
        let path = scratch("joints.png");
        joint_trajectories(&path, DT, &prior, &executed, Some(&measured)).unwrap();
        assert_eq!(png_size(&path), JOINT_TRAJECTORIES_SIZE);
    }
}
