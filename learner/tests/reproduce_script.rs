//! `scripts/reproduce.sh` end to end with a tiny budget (2 iterations, 1 seed, 2 configs,
//! 3 evaluation episodes, 2 actors): results.json and results.md with the expected content,
//! best-seed checkpoints that `actor eval` can read, plots, and a second invocation that skips
//! the finished runs. Also: the ablation configs differ from residual_trpo.toml only where
//! they say so.

use common::config::{Config, workspace_root};
use common::policy_snapshot::PolicySnapshot;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin_dir() -> PathBuf {
    let learner = Path::new(env!("CARGO_BIN_EXE_learner"));
    let dir = learner.parent().unwrap().to_path_buf();
    // The actor binary is built by `cargo test --workspace` (or `cargo build -p actor`), not
    // by `cargo test -p learner`; refuse a missing or stale one with a clear message.
    let actor = dir.join("actor");
    let ok = Command::new(&actor)
        .args(["eval", "--help"])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        ok,
        "{} is missing or has no `eval` subcommand: build it first (cargo build -p actor, with the \
         same profile as this test), or run cargo test --workspace",
        actor.display()
    );
    dir
}

fn run_script(out: &Path, runs: &Path, bins: &Path) -> std::process::Output {
    Command::new("bash")
        .arg(workspace_root().join("scripts/reproduce.sh"))
        .args(["--budget-steps", "1600", "--seeds", "1"])
        .args(["--configs", "vanilla_trpo residual_trpo"])
        .args(["--episodes", "3", "--actors", "2", "--threads", "2"])
        .args(["--push-newtons", "20", "--video-seconds", "0.25"])
        .arg("--out")
        .arg(out)
        .arg("--runs-dir")
        .arg(runs)
        .arg("--bin-dir")
        .arg(bins)
        .output()
        .expect("bash runs")
}

fn tail(bytes: &[u8]) -> String {
    let s = String::from_utf8_lossy(bytes);
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(40)..].join("\n")
}

fn is_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
}

const TABLE_KEYS: [&str; 5] = [
    "mean_return",
    "std_return",
    "mean_forward_velocity",
    "std_forward_velocity",
    "fall_rate",
];
const GAIT_KEYS: [&str; 6] = [
    "gait_frequency_hz",
    "diagonal_pairing",
    "symmetry_index",
    "mean_abs_jerk",
    "lateral_drift_m",
    "duty_factor",
];

#[test]
fn reproduce_script_end_to_end_with_a_tiny_budget() {
    let bins = bin_dir();
    let tmp = std::env::temp_dir().join(format!("go1trpo-reproduce-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let (out, runs) = (tmp.join("results"), tmp.join("runs"));
    let first = run_script(&out, &runs, &bins);
    assert!(
        first.status.success(),
        "reproduce.sh failed:\n{}",
        tail(&first.stderr)
    );

    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(r["budget_steps"], 1600);
    assert_eq!(r["iterations"], 2);
    assert_eq!(r["episodes"], 3);
    assert_eq!(
        r["missing"].as_array().unwrap().len(),
        0,
        "{}",
        r["missing"]
    );
    assert_eq!(r["paper"]["table1"]["residual_trpo"]["mean_return"], 2300.0);
    for name in ["vanilla_trpo", "residual_trpo"] {
        let c = &r["configs"][name];
        let run = &c["runs"][0];
        assert_eq!(run["iterations"], 2, "{name}");
        assert_eq!(run["env_steps"], 1600, "{name}");
        let ev = &run["eval"];
        assert_eq!(ev["episodes"], 3, "{name}");
        assert_eq!(ev["checkpoint_iteration"], 2, "{name}");
        for k in TABLE_KEYS.iter().chain(&GAIT_KEYS) {
            assert!(ev.get(*k).is_some(), "{name}: eval lacks {k}");
            assert!(
                c["aggregate"].get(*k).is_some(),
                "{name}: aggregate lacks {k}"
            );
        }
        assert_eq!(c["aggregate"]["mean_return"], ev["mean_return"], "one seed");
        let push = &c["push_best_seed"];
        assert_eq!(push["push_newtons"], 20.0);
        let survival = push["push_survival_rate"].as_f64().unwrap();
        assert_eq!(survival, 1.0 - push["fall_rate"].as_f64().unwrap());
        // the best seed's checkpoint is a training checkpoint `actor eval` can read
        let ck = out.join("checkpoints").join(format!("{name}.ckpt"));
        let snap: PolicySnapshot = common::checkpoint::load_prefix(&ck).unwrap();
        assert_eq!(snap.iteration, 2);
        is_png(&out.join("plots").join(name).join("gait_diagram.png"));
        is_png(&out.join("plots").join(name).join("joint_trajectories.png"));
    }
    assert_eq!(r["prior_only"]["controller"], "prior_only");
    assert_eq!(r["prior_only"]["episodes"], 3);
    assert!(r["prior_only_push"]["push_survival_rate"].is_number());
    is_png(&out.join("learning_curves.png"));
    // the videos of the best seeds: an MP4 per config and the README's GIFs
    for name in ["vanilla_trpo", "residual_trpo"] {
        let mp4 = std::fs::read(out.join("videos").join(format!("{name}.mp4"))).unwrap();
        assert_eq!(&mp4[4..8], b"ftyp", "{name}.mp4");
        let gif = std::fs::read(out.join("gifs").join(format!("{name}.gif"))).unwrap();
        assert_eq!(&gif[..6], b"GIF89a", "{name}.gif");
    }

    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    for needle in [
        "## Table I",
        "| Avg. episode return | 156.3 ± 42.1 |",
        "| 2300.0 ± 200.0 |",
        "| Fall rate | 80.0 % |",
        "| 0.05 | 0.51 |",
        "| 0.5 | 0.40 |",
        "| prior only (Δa = 0) | 1 × 3 |",
        "| residual_trpo | 1 × 3 |",
        "diagonal pairing",
        "learning_curves.png",
    ] {
        assert!(md.contains(needle), "results.md lacks {needle:?}:\n{md}");
    }

    // A second invocation finds both runs complete and trains nothing.
    let ckpt = runs.join("residual_trpo_seed0/checkpoint.ckpt");
    let before = std::fs::metadata(&ckpt).unwrap().modified().unwrap();
    let second = run_script(&out, &runs, &bins);
    assert!(second.status.success(), "{}", tail(&second.stderr));
    let log = String::from_utf8_lossy(&second.stderr);
    for name in ["vanilla_trpo", "residual_trpo"] {
        assert!(
            log.contains(&format!("{name} seed 0: complete (2 iterations), skipping")),
            "{}",
            tail(&second.stderr)
        );
    }
    assert_eq!(
        std::fs::metadata(&ckpt).unwrap().modified().unwrap(),
        before
    );
    let _ = std::fs::remove_dir_all(&tmp);
}

#[test]
fn ablation_configs_differ_from_residual_trpo_only_where_they_say() {
    let dir = workspace_root().join("configs");
    let base = Config::load(&dir.join("residual_trpo.toml")).unwrap();
    for alpha in [0.05, 0.1, 0.5] {
        let cfg = Config::load(&dir.join(format!("alpha_{alpha}.toml"))).unwrap();
        let mut expected = base.clone();
        expected.policy.alpha = alpha;
        expected.policy.init_log_std = f64::ln(alpha);
        assert_eq!(cfg, expected, "alpha_{alpha}.toml");
    }
    let cfg = Config::load(&dir.join("residual_trpo_phase.toml")).unwrap();
    let mut expected = base.clone();
    expected.policy.phase_in_state = true;
    assert_eq!(cfg, expected);
    assert_eq!(cfg.obs_dim(), 36);
}

#[test]
fn reference_contact_configs_differ_from_their_twins_only_in_the_contacts() {
    use common::config::ContactModel;
    let dir = workspace_root().join("configs");
    for twin in ["residual_trpo", "vanilla_trpo", "vanilla_home_trpo"] {
        let base = Config::load(&dir.join(format!("{twin}.toml"))).unwrap();
        let cfg = Config::load(&dir.join(format!("{twin}_ref.toml"))).unwrap();
        let mut expected = base.clone();
        expected.sim.contact = ContactModel::EllipticHighImpratio;
        assert_eq!(cfg, expected, "{twin}_ref.toml");
    }
}
