//! TensorBoard event files of a run against its metrics.csv.

use learner::output::tensorboard::{event_files, read_events, scalars};
use std::path::Path;
use system_tests::metrics_rows;

/// The run has one event file; every record's CRCs check; after the file version there
/// is one event per metrics.csv row, at step = env_steps, with a `train/<column>` scalar
/// for every non-empty cell equal to the cell (as f32). Returns the event file.
pub fn assert_tensorboard_matches_metrics(run: &Path) -> std::path::PathBuf {
    let files = event_files(&run.join("tb"));
    assert_eq!(files.len(), 1, "{files:?}");
    let events = read_events(&files[0]).unwrap_or_else(|e| panic!("{e}"));
    let header: Vec<String> = std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = metrics_rows(run);
    assert_eq!(
        events.len(),
        rows.len() + 1,
        "one event per row after the file version"
    );
    let steps_col = header.iter().position(|c| c == "env_steps").unwrap();
    for (row, ev) in rows.iter().zip(&events[1..]) {
        assert_eq!(ev.step.to_string(), row[steps_col]);
        let got = scalars(ev);
        let want: Vec<(&str, f32)> = header
            .iter()
            .zip(row)
            .filter(|(_, c)| !c.is_empty())
            .map(|(h, c)| (h.as_str(), c.parse::<f64>().unwrap() as f32))
            .collect();
        assert_eq!(got, want, "step {}", ev.step);
    }
    files[0].clone()
}

/// A copy of the event file with one byte flipped in its middle is reported as damaged.
pub fn assert_flipped_byte_is_detected(file: &Path) {
    let mut bytes = std::fs::read(file).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x01;
    let copy = file.with_extension("flipped");
    std::fs::write(&copy, &bytes).unwrap();
    let e = read_events(&copy).expect_err("a flipped byte must be detected");
    let msg = e.to_string();
    assert!(
        msg.contains("CRC mismatch") && msg.contains("flipped"),
        "{msg}"
    );
    std::fs::remove_file(copy).ok();
}
