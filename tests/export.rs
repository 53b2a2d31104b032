//! `learner export` against our own forward pass: the ONNX graph run by tract on 100
//! observations recorded from the policy's own episode, the safetensors read back, and
//! policy.json's numbers.

use actor::env::Go1Env;
use actor::eval::{TrainedPolicy, load_policy};
use common::config::{ActionMode, Config};
use learner::output::export::{ExportArgs, reference_action, run};
use safetensors::SafeTensors;
use std::path::{Path, PathBuf};
use tract_onnx::prelude::*;

fn checkpoint(name: &str) -> PathBuf {
    common::config::workspace_root().join(format!("results/checkpoints/{name}.ckpt"))
}

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("go1trpo-export-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `n` observations of an episode driven by the policy's deterministic action.
fn record(cfg: &Config, p: &TrainedPolicy, n: usize) -> Vec<Vec<f64>> {
    let mut env = Go1Env::new(cfg, 12345).unwrap();
    let mut obs = env.reset().to_vec();
    let mut a = vec![0.0; cfg.act_dim()];
    let mut out = Vec::new();
    while out.len() < n {
        out.push(obs.clone());
        reference_action(cfg, p, &obs, &mut a);
        if env.step(&a).done() {
            env.reset();
        }
        obs.copy_from_slice(env.obs());
    }
    out
}

fn f32_tensor(st: &SafeTensors, name: &str) -> (Vec<usize>, Vec<f32>) {
    let t = st.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(t.dtype(), safetensors::Dtype::F32, "{name}");
    let v = t
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    (t.shape().to_vec(), v)
}

fn check(name: &str) -> f64 {
    let ck = checkpoint(name);
    let (cfg, p) = load_policy(&ck).unwrap();
    let out = temp(name);
    run(&ExportArgs {
        checkpoint: ck.clone(),
        out: out.clone(),
    })
    .unwrap();

    // ---- ONNX through tract against our f64 forward pass ----
    let mut obs = record(&cfg, &p, 100);
    // and ten far outside the training distribution, where both clips act
    for k in 0..10 {
        obs.push(obs[k].iter().map(|v| 40.0 * v + 3.0).collect());
    }
    let d = cfg.obs_dim();
    let flat: Vec<f32> = obs.iter().flatten().map(|&v| v as f32).collect();
    let model = tract_onnx::onnx()
        .model_for_path(out.join("policy.onnx"))
        .unwrap()
        .into_optimized()
        .unwrap()
        .into_runnable()
        .unwrap();
    let input = Tensor::from_shape(&[obs.len(), d], &flat).unwrap();
    let result = model.run(tvec![input.into()]).unwrap();
    let view = result[0].to_plain_array_view::<f32>().unwrap();
    let got: Vec<f32> = view.iter().copied().collect();
    assert_eq!(got.len(), obs.len() * 12);
    let mut want = vec![0.0; 12];
    let mut max_diff: f64 = 0.0;
    let mut clipped = 0;
    for (i, o) in obs.iter().enumerate() {
        // the reference sees the same f32-rounded observation the graph does
        let o32: Vec<f64> = o.iter().map(|&v| v as f32 as f64).collect();
        reference_action(&cfg, &p, &o32, &mut want);
        for j in 0..12 {
            max_diff = max_diff.max((got[i * 12 + j] as f64 - want[j]).abs());
            if cfg.policy.mode == ActionMode::Residual && want[j].abs() == cfg.policy.alpha {
                clipped += 1;
            }
        }
    }
    assert!(max_diff <= 1e-5, "{name}: max |onnx - ours| = {max_diff:e}");
    if cfg.policy.mode == ActionMode::Residual {
        assert!(clipped > 0, "{name}: the alpha clip was never exercised");
    }

    // ---- safetensors: every tensor back, bit for bit as f32 ----
    let bytes = std::fs::read(out.join("policy.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mlp = p.policy.mlp();
    let mut names = vec!["log_std".to_string(), "obs_mean".into(), "obs_std".into()];
    for l in 0..mlp.num_layers() {
        let (wr, br) = mlp.layer_ranges(l);
        let (fi, fo) = (mlp.sizes()[l], mlp.sizes()[l + 1]);
        let (s, w) = f32_tensor(&st, &format!("net.{}.weight", 2 * l));
        assert_eq!(s, [fo, fi]);
        // PyTorch layout: weight[j][i] multiplies input i into output j
        for j in 0..fo {
            for i in 0..fi {
                assert_eq!(w[j * fi + i], p.params[wr.start + i + j * fi] as f32);
            }
        }
        let (s, b) = f32_tensor(&st, &format!("net.{}.bias", 2 * l));
        assert_eq!(s, [fo]);
        assert_eq!(
            b,
            p.params[br].iter().map(|&v| v as f32).collect::<Vec<_>>()
        );
        names.push(format!("net.{}.weight", 2 * l));
        names.push(format!("net.{}.bias", 2 * l));
    }
    let as32 = |x: &[f64]| x.iter().map(|&v| v as f32).collect::<Vec<_>>();
    assert_eq!(
        f32_tensor(&st, "log_std").1,
        as32(p.policy.split(&p.params).1)
    );
    assert_eq!(f32_tensor(&st, "obs_mean").1, as32(&p.obs_mean));
    assert_eq!(f32_tensor(&st, "obs_std").1, as32(&p.obs_std));
    let mut stored: Vec<String> = st.names().iter().map(|s| s.to_string()).collect();
    stored.sort();
    names.sort();
    assert_eq!(stored, names);

    // ---- policy.json ----
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("policy.json")).unwrap()).unwrap();
    assert_eq!(j["observation"]["dim"], d);
    assert_eq!(j["action"]["alpha"], cfg.policy.alpha);
    assert_eq!(j["control_rate_hz"], 20.0);
    assert_eq!(j["normalizer"]["mean"].as_array().unwrap().len(), d);
    assert_eq!(j["normalizer"]["std"][3].as_f64().unwrap(), p.obs_std[3]);
    assert_eq!(j["prior"]["frequency_hz"], cfg.prior.frequency);
    let layout = j["observation"]["layout"].as_array().unwrap();
    assert_eq!(layout.last().unwrap()["range"][1], d);
    // with [command] the command is the input's last 3 values, and policy.json says so
    match cfg.command_obs_range() {
        Some(r) => {
            assert_eq!(layout.last().unwrap()["name"], "command", "{name}");
            assert_eq!(
                j["command"]["input"]["range"],
                serde_json::json!([r.start, r.end])
            );
            assert_eq!(j["command"]["input"]["onnx_input"], "observation");
            assert_eq!(r.end, d);
        }
        None => assert!(
            j.get("command").is_none(),
            "{name}: paper exports unchanged"
        ),
    }
    std::fs::remove_dir_all(out).ok();
    eprintln!(
        "{name}: max |onnx - ours| = {max_diff:e} over {} observations",
        obs.len()
    );
    max_diff
}

#[test]
fn residual_export_matches_our_forward_pass() {
    let j = check("residual_trpo");
    assert!(j.is_finite());
}

#[test]
fn vanilla_and_phase_exports_match_our_forward_pass() {
    check("vanilla_trpo");
    check("residual_trpo_phase");
}

/// A commanded policy (issue 23; results/checkpoints/residual_trpo_commanded.ckpt, 5M steps of
/// configs/residual_trpo_commanded.toml): the command is part of the ONNX input, and the
/// exported graph matches our forward pass on observations that carry drawn commands.
#[test]
fn commanded_export_takes_the_command_as_input() {
    check("residual_trpo_commanded");
}

#[test]
fn a_file_that_is_not_a_checkpoint_is_refused_by_name() {
    let dir = temp("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("not_a.ckpt");
    std::fs::write(&bad, b"hello").unwrap();
    let e = run(&ExportArgs {
        checkpoint: bad.clone(),
        out: dir.join("out"),
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains(&bad.display().to_string()), "{e}");
    assert!(
        !dir.join("out").exists(),
        "nothing is written for a refused input"
    );
    let _ = Path::new(&dir);
    std::fs::remove_dir_all(dir).ok();
}
