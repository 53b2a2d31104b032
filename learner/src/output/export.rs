//! `learner export`: a trained policy in formats other tools read.
//!
//! - `policy.onnx` (opset 13): input `observation` [batch, obs_dim] f32, the raw state
//!   of the actor's `observation` module (34 values, 36 with the phase, and with `[command]`
//!   the command vx, vy, wz as the last 3: the caller sets it); output `action`
//!   [batch, 12] f32, the deterministic action (the policy's mean). Normalization
//!   (Sub mean, Div std, Clip ±clip) and, in residual mode, the clip of Δa to ±α are in
//!   the graph, so in residual mode the output is clip(Δa, −α, α) and the joint targets
//!   are a_prior(t) + output; in vanilla mode they are q_home + output. In both modes
//!   the simulator also clips the targets to the joint ranges (`policy.json`).
//! - `policy.safetensors`: the raw parameters in f32, PyTorch's layout:
//!   `net.{2l}.weight` [fan_out, fan_in] and `net.{2l}.bias` [fan_out] for layer l (so
//!   they load into `nn.Sequential(Linear, ReLU, Linear, ReLU, Linear)`), `log_std`
//!   [12], `obs_mean` and `obs_std` [obs_dim].
//! - `policy.json`: observation layout and order, action meaning, mode, α, the prior's
//!   parameters and formula, the normalizer, the PD law and the control rate.

use crate::output::onnx_proto::{self as pb, float_tensor, float_value_info, node};
use common::config::{ActionMode, Config, Orientation};
use common::policy_snapshot::{TrainedPolicy, load_policy};
use prost::Message;
use safetensors::tensor::{Dtype, TensorView};
use serde_json::json;
use std::path::{Path, PathBuf};

/// ONNX operator set the graph uses.
pub const OPSET: i64 = 13;
/// ONNX IR version written (the one of ONNX 1.10–1.12; read by every current runtime).
pub const IR_VERSION: i64 = 8;
pub const ONNX_INPUT: &str = "observation";
pub const ONNX_OUTPUT: &str = "action";

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// Training checkpoint (RUN_DIR/checkpoint.ckpt).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Output directory (created): policy.onnx, policy.safetensors, policy.json.
    #[arg(long)]
    pub out: PathBuf,
}

/// The three exported files' contents.
pub struct Exported {
    pub onnx: Vec<u8>,
    pub safetensors: Vec<u8>,
    pub json: serde_json::Value,
}

/// The exported graph's function in f64, from our own code: normalize as the actors
/// do, the policy mean, then clip(·, −α, α) in residual mode.
pub fn reference_action(cfg: &Config, p: &TrainedPolicy, raw_obs: &[f64], out: &mut [f64]) {
    let mut norm = vec![0.0; raw_obs.len()];
    common::normalizer::normalize(&cfg.obs_norm, raw_obs, &p.obs_mean, &p.obs_std, &mut norm);
    let mut ws = p.policy.workspace();
    p.policy.mean_into(&p.params, &norm, &mut ws, out);
    if cfg.policy.mode == ActionMode::Residual {
        let a = cfg.policy.alpha;
        out.iter_mut().for_each(|v| *v = v.clamp(-a, a));
    }
}

fn f32s(x: &[f64]) -> Vec<f32> {
    x.iter().map(|&v| v as f32).collect()
}

fn le_bytes(x: &[f32]) -> Vec<u8> {
    x.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Layer l's weights as a row-major [fan_in, fan_out] matrix (ONNX MatMul's right operand);
/// our flat layout is column-major [fan_in, fan_out], i.e. row-major [fan_out, fan_in].
fn weights_in_out(p: &TrainedPolicy, l: usize) -> (usize, usize, Vec<f32>) {
    let mlp = p.policy.mlp();
    let (fi, fo) = (mlp.sizes()[l], mlp.sizes()[l + 1]);
    let (wr, _) = mlp.layer_ranges(l);
    let w = &p.params[wr];
    let mut out = Vec::with_capacity(fi * fo);
    for i in 0..fi {
        for j in 0..fo {
            out.push(w[i + j * fi] as f32);
        }
    }
    (fi, fo, out)
}

fn onnx_model(cfg: &Config, p: &TrainedPolicy, doc: &str) -> pb::ModelProto {
    let d = cfg.obs_dim() as i64;
    let mut nodes = Vec::new();
    let mut inits = Vec::new();
    let mut x = ONNX_INPUT.to_string();
    if cfg.obs_norm.enabled {
        let c = cfg.obs_norm.clip as f32;
        inits.push(float_tensor("obs_mean", &[d], f32s(&p.obs_mean)));
        inits.push(float_tensor("obs_std", &[d], f32s(&p.obs_std)));
        inits.push(float_tensor("obs_clip_min", &[], vec![-c]));
        inits.push(float_tensor("obs_clip_max", &[], vec![c]));
        nodes.push(node("Sub", &[&x, "obs_mean"], "obs_centered"));
        nodes.push(node("Div", &["obs_centered", "obs_std"], "obs_scaled"));
        nodes.push(node(
            "Clip",
            &["obs_scaled", "obs_clip_min", "obs_clip_max"],
            "obs_normalized",
        ));
        x = "obs_normalized".into();
    }
    let layers = p.policy.mlp().num_layers();
    for l in 0..layers {
        let (fi, fo, w) = weights_in_out(p, l);
        let (_, br) = p.policy.mlp().layer_ranges(l);
        let (wn, bn) = (
            format!("net.{}.weight_t", 2 * l),
            format!("net.{}.bias", 2 * l),
        );
        inits.push(float_tensor(&wn, &[fi as i64, fo as i64], w));
        inits.push(float_tensor(&bn, &[fo as i64], f32s(&p.params[br])));
        let mm = format!("layer{l}_matmul");
        nodes.push(node("MatMul", &[&x, &wn], &mm));
        let last = l + 1 == layers;
        let add = if last && cfg.policy.mode != ActionMode::Residual {
            ONNX_OUTPUT.to_string()
        } else if last {
            "delta_unclipped".to_string()
        } else {
            format!("layer{l}_linear")
        };
        nodes.push(node("Add", &[&mm, &bn], &add));
        x = if last {
            add
        } else {
            let r = format!("layer{l}_relu");
            nodes.push(node("Relu", &[&add], &r));
            r
        };
    }
    if cfg.policy.mode == ActionMode::Residual {
        let a = cfg.policy.alpha as f32;
        inits.push(float_tensor("alpha_min", &[], vec![-a]));
        inits.push(float_tensor("alpha_max", &[], vec![a]));
        nodes.push(node("Clip", &[&x, "alpha_min", "alpha_max"], ONNX_OUTPUT));
    }
    let act = cfg.act_dim() as i64;
    pb::ModelProto {
        ir_version: IR_VERSION,
        producer_name: "go1-trpo".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: doc.into(),
        graph: Some(pb::GraphProto {
            node: nodes,
            name: "go1_policy".into(),
            initializer: inits,
            doc_string: doc.into(),
            input: vec![float_value_info(
                ONNX_INPUT,
                &[None, Some(d)],
                "raw observation (see policy.json)",
            )],
            output: vec![float_value_info(
                ONNX_OUTPUT,
                &[None, Some(act)],
                "deterministic action (see policy.json)",
            )],
        }),
        opset_import: vec![pb::OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        metadata_props: vec![
            pb::StringStringEntryProto {
                key: "mode".into(),
                value: mode_name(cfg.policy.mode).into(),
            },
            pb::StringStringEntryProto {
                key: "alpha".into(),
                value: cfg.policy.alpha.to_string(),
            },
        ],
    }
}

fn mode_name(m: ActionMode) -> &'static str {
    match m {
        ActionMode::Residual => "residual",
        ActionMode::Vanilla => "vanilla",
        ActionMode::VanillaTanh => "vanilla_tanh",
        ActionMode::PriorOnly => "prior_only",
    }
}

fn safetensors_bytes(cfg: &Config, p: &TrainedPolicy) -> anyhow::Result<Vec<u8>> {
    let mlp = p.policy.mlp();
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for l in 0..mlp.num_layers() {
        let (fi, fo) = (mlp.sizes()[l], mlp.sizes()[l + 1]);
        let (wr, br) = mlp.layer_ranges(l);
        // column-major [fan_in, fan_out] is row-major [fan_out, fan_in]: PyTorch's layout
        tensors.push((
            format!("net.{}.weight", 2 * l),
            vec![fo, fi],
            le_bytes(&f32s(&p.params[wr])),
        ));
        tensors.push((
            format!("net.{}.bias", 2 * l),
            vec![fo],
            le_bytes(&f32s(&p.params[br])),
        ));
    }
    let (_, log_std) = p.policy.split(&p.params);
    tensors.push((
        "log_std".into(),
        vec![log_std.len()],
        le_bytes(&f32s(log_std)),
    ));
    tensors.push((
        "obs_mean".into(),
        vec![p.obs_mean.len()],
        le_bytes(&f32s(&p.obs_mean)),
    ));
    tensors.push((
        "obs_std".into(),
        vec![p.obs_std.len()],
        le_bytes(&f32s(&p.obs_std)),
    ));
    let views: Vec<(String, TensorView)> = tensors
        .iter()
        .map(|(n, s, b)| {
            TensorView::new(Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| anyhow::anyhow!("safetensors: {e}"))
        })
        .collect::<Result<_, _>>()?;
    let meta = [
        ("mode", mode_name(cfg.policy.mode).to_string()),
        ("alpha", cfg.policy.alpha.to_string()),
        ("obs_dim", cfg.obs_dim().to_string()),
        ("act_dim", cfg.act_dim().to_string()),
        ("activation", "relu".to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    safetensors::tensor::serialize(views, Some(meta))
        .map_err(|e| anyhow::anyhow!("safetensors: {e}"))
}

fn observation_layout(cfg: &Config) -> serde_json::Value {
    use common::go1::obs::*;
    let r = |r: std::ops::Range<usize>| json!([r.start, r.end]);
    let mut v = vec![
        json!({"name": "base_quat", "range": r(QUAT), "meaning": match cfg.policy.orientation {
            Orientation::Quaternion => "trunk orientation quaternion w, x, y, z (world frame)",
            Orientation::HeadingFree => "trunk orientation quaternion w, x, y, z with the heading taken out: q_psi^-1 q, q_psi the rotation about world z by the z-y-x yaw psi = atan2(2(wz + xy), 1 - 2(y^2 + z^2)), sign so that w >= 0 (docs/commands.md, eq. C8)",
        }}),
        json!({"name": "base_lin_vel", "range": r(LIN_VEL), "meaning": "trunk linear velocity in the body frame, m/s"}),
        json!({"name": "base_ang_vel", "range": r(ANG_VEL), "meaning": "trunk angular velocity in the body frame, rad/s"}),
        json!({"name": "joint_pos", "range": r(JOINT_POS), "meaning": "12 joint angles, rad, legs FR FL RR RL x joints hip thigh calf"}),
        json!({"name": "joint_vel", "range": r(JOINT_VEL), "meaning": "12 joint velocities, rad/s, same order"}),
    ];
    if cfg.policy.phase_in_state {
        v.push(json!({"name": "phase", "range": r(PHASE), "meaning": "sin and cos of the prior phase 2 pi f t"}));
    }
    let history = cfg.history_obs_range();
    if !history.is_empty() {
        v.push(json!({"name": "history", "range": r(history), "meaning": format!("the previous {} control steps, newest first, 24 values each: the 12 joint angles observed then and the 12 joint targets sent after them (rad, joint order as joint_pos); at an episode's start every entry is the first observed joint angles, twice", cfg.policy.history)}));
    }
    if let Some(range) = cfg.command_obs_range() {
        v.push(json!({"name": "command", "range": r(range), "meaning": "the velocity command the policy follows: vx, vy (m/s, heading frame, x forward, y left) and wz (rad/s, counter-clockwise); set by the caller (docs/commands.md)"}));
    }
    serde_json::Value::Array(v)
}

/// With `[command]` or another gait: the command's place in the input and the prior's
/// conditioning on it (eqs. C1–C5 of docs/commands.md). `None` for the paper's configs, whose
/// policy.json stays as it was.
fn command_json(cfg: &Config) -> Option<serde_json::Value> {
    let pr = &cfg.prior;
    let gait_is_trot = pr.phase_offsets.is_none() && pr.gait == common::gait::Gait::Trot;
    if cfg.command.is_none() && gait_is_trot {
        return None;
    }
    let g = &pr.gains;
    Some(json!({
        "input": cfg.command_obs_range().map(|r| json!({"onnx_input": ONNX_INPUT, "range": [r.start, r.end], "order": ["vx", "vy", "wz"]})),
        "ranges": cfg.command.as_ref().map(|c| json!({"vx": c.vx, "vy": c.vy, "wz": c.wz})),
        "gait": pr.gait.name(),
        "phase_offsets": pr.leg_phase_offsets(),
        "prior_conditioning": {
            "frequency": "f(c) = frequency_hz + k_f |vx|; phi = 2 pi integral of f(c) dt (eq. C1)",
            "thigh": "neutral[1] + k_p vx + (a_thigh + k_r min(vx, 0) + side_leg k_ws wz) sin(phi_leg + psi_thigh) + (k_x vx + side_leg k_w wz) sin(phi_leg + psi_s), side +1 right (FR, RR), -1 left, psi_s = stride_phase or psi_thigh when null (eqs. C2', C2'', C3, C5)",
            "hip": "neutral[0] + abduction_sign[leg] a_hip sin(phi_leg) + k_y vy sin(phi_leg + psi_s) (eq. C4')",
            "calf": "as eq. 13",
            "k_x_stride": g.stride,
            "k_p_pitch": g.pitch,
            "k_y_lateral": g.lateral,
            "k_w_turn": g.turn,
            "k_f_frequency": g.frequency,
            "k_r_reverse": g.reverse,
            "k_ws_turn_swing": g.turn_swing,
            "stride_phase": g.stride_phase,
        },
    }))
}

fn policy_json(cfg: &Config, p: &TrainedPolicy) -> serde_json::Value {
    let (_, log_std) = p.policy.split(&p.params);
    let pr = &cfg.prior;
    let (output, targets) = match cfg.policy.mode {
        ActionMode::Residual => (
            "clip(delta_a, -alpha, alpha): the residual added to the prior (eq. 14)",
            "q_target = clip_joint_range(a_prior(t) + action)",
        ),
        ActionMode::Vanilla => (
            "delta_a: the offset from the home pose",
            "q_target = clip_joint_range(q_home + action)",
        ),
        ActionMode::VanillaTanh => (
            "u: the joint target before squashing into the joint range",
            "q_target = (lo + hi) / 2 + (hi - lo) / 2 * tanh(action), [lo, hi] = joint_ranges_rad",
        ),
        ActionMode::PriorOnly => ("ignored", "q_target = clip_joint_range(a_prior(t))"),
    };
    let ranges: Vec<_> = common::go1::JOINT_RANGES
        .iter()
        .map(|(lo, hi)| json!([lo, hi]))
        .collect();
    let mut j = json!({
        "format": "go1-trpo policy export, version 1",
        "checkpoint": {"iteration": p.iteration, "env_steps": p.env_steps},
        "control_rate_hz": 1.0 / cfg.control_dt(),
        "control_dt_s": cfg.control_dt(),
        "physics_timestep_s": cfg.sim.timestep,
        "physics_steps_per_control_step": cfg.sim.frame_skip,
        "observation": {
            "dim": cfg.obs_dim(),
            "layout": observation_layout(cfg),
            "legs": common::prior::LEGS,
            "joints": ["hip", "thigh", "calf"],
        },
        "normalizer": {
            "enabled": cfg.obs_norm.enabled,
            "formula": "clip((observation - mean) / std, -clip, clip)",
            "mean": p.obs_mean,
            "std": p.obs_std,
            "clip": cfg.obs_norm.clip,
        },
        "action": {
            "dim": cfg.act_dim(),
            "mode": mode_name(cfg.policy.mode),
            "alpha": cfg.policy.alpha,
            "onnx_output": output,
            "joint_targets": targets,
            "q_home": common::go1::HOME_LEG,
            "joint_ranges_rad": ranges,
            "order": "legs FR FL RR RL x joints hip thigh calf",
            "deterministic": "the Gaussian policy's mean; training sampled N(mean, exp(log_std)^2)",
            "log_std": log_std,
        },
        "prior": {
            "formula": {
                "phase": "phi_leg = 2 pi f t + offset_leg (offsets FR 0, FL pi, RR pi, RL 0)",
                "hip": "neutral[0] + abduction_sign[leg] * a_hip * sin(phi_leg)",
                "thigh": "neutral[1] + a_thigh * sin(phi_leg + psi_thigh)",
                "calf": "neutral[2] + a_calf * sin(phi_leg + psi_calf)",
                "t": "seconds since the episode's reset, control_dt per step (the target is held over a control step)",
            },
            "frequency_hz": pr.frequency,
            "a_hip": pr.a_hip,
            "a_thigh": pr.a_thigh,
            "a_calf": pr.a_calf,
            "psi_thigh": pr.psi_thigh,
            "psi_calf": pr.psi_calf,
            "neutral": pr.neutral,
            "abduction_sign": pr.abduction_sign,
        },
        "pd": {
            "formula": "tau = clip(kp (q_target - q) - kd qdot, -limit, limit) at every physics step",
            "kp": cfg.sim.kp,
            "kd": cfg.sim.kd,
            "torque_limits_nm": common::go1::TORQUE_LIMITS,
        },
        "network": {
            "sizes": p.policy.mlp().sizes(),
            "activation": "relu on hidden layers, linear output",
        },
        "onnx": {"file": "policy.onnx", "input": ONNX_INPUT, "output": ONNX_OUTPUT, "opset": OPSET, "dtype": "float32"},
        "safetensors": {
            "file": "policy.safetensors",
            "dtype": "float32",
            "tensors": "net.{2l}.weight [out, in], net.{2l}.bias [out] (torch.nn.Sequential of Linear and ReLU), log_std, obs_mean, obs_std",
        },
    });
    if let Some(c) = command_json(cfg) {
        j["command"] = c;
    }
    j
}

/// Build the three files' contents.
pub fn build(cfg: &Config, p: &TrainedPolicy) -> anyhow::Result<Exported> {
    if cfg.policy.mode == ActionMode::PriorOnly {
        return Err(anyhow::anyhow!(
            "the policy's mode is prior_only: there is no policy to export"
        ));
    }
    let doc = format!(
        "go1-trpo {} policy (iteration {}, {} env steps); raw observation in, deterministic action out; see policy.json",
        mode_name(cfg.policy.mode),
        p.iteration,
        p.env_steps
    );
    Ok(Exported {
        onnx: onnx_model(cfg, p, &doc).encode_to_vec(),
        safetensors: safetensors_bytes(cfg, p)?,
        json: policy_json(cfg, p),
    })
}

fn write(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    std::fs::write(path, bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// `learner export`: write the files and print a JSON line naming them.
pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    let (cfg, p) = load_policy(&args.checkpoint)?;
    let e = build(&cfg, &p)
        .map_err(|m| anyhow::anyhow!("checkpoint {}: {m}", args.checkpoint.display()))?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.out.display()))?;
    let files = [
        ("policy.onnx", e.onnx),
        ("policy.safetensors", e.safetensors),
        ("policy.json", serde_json::to_vec_pretty(&e.json)?),
    ];
    let mut sizes = serde_json::Map::new();
    for (name, bytes) in &files {
        write(&args.out.join(name), bytes)?;
        sizes.insert(name.to_string(), bytes.len().into());
    }
    println!(
        "{}",
        json!({"out": args.out, "mode": mode_name(cfg.policy.mode), "bytes": sizes})
    );
    Ok(())
}
