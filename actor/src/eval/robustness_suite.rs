//! `actor robustness`: a checkpoint's policy (mean action) under each perturbation alone,
//! every row the same episodes (seeds `seed..seed + episodes`) of the nominal robot but for
//! that one change, reduced to survival, forward speed and return:
//!
//! - pushes of 10 / 20 / 40 / 60 N from each of the four heading-relative directions (the
//!   evaluation's schedule, `pushes.rs`: 0.2 s every 2–4 s);
//! - ground and foot friction 0.4 / 0.6 / 0.9 / 1.2 (`sim.friction`; 0.9 is nominal);
//! - a payload of +0 / +2 / +4 kg on the trunk (`perturb.payload_kg`);
//! - an action latency of 0 / 20 / 40 ms (`perturb.latency_substeps`, in physics substeps);
//! - rough terrain of 0 / 2 / 4 cm (`perturb.terrain` on the rough scene: every grid point's
//!   height uniform in [0, r], a new field for every episode; 0 cm is the flat heightfield).
//!
//! The checkpoint's own training perturbations are dropped first ([`resolve`]). Episodes
//! run on `--threads` threads (default: every core) through [`evaluate`].

use crate::eval::episodes::cores;
use crate::eval::evaluate::{EvalOptions, evaluate, resolve};
use crate::eval::pushes::PushDirection;
use anyhow::Context;
use common::config::Config;
use common::perturb::TerrainConfig;
use common::policy_snapshot::TrainedPolicy;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
pub struct RobustnessArgs {
    /// Training checkpoint (RUN_DIR/checkpoint.ckpt); its config, without its [perturb].
    #[arg(long)]
    checkpoint: PathBuf,
    /// Episodes per row (the same seeds in every row).
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    /// Seed of the first episode (episode k uses seed + k).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the rows as JSON here too.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Only these groups of rows, comma-separated: push, friction, payload, latency, terrain.
    #[arg(long, value_delimiter = ',', value_enum)]
    only: Vec<Group>,
    /// Threads the episodes run on (default: the number of cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Control steps per episode (default: the checkpoint's sim.episode_steps; for quick
    /// checks).
    #[arg(long)]
    episode_steps: Option<usize>,
}

/// A group of rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Group {
    Push,
    Friction,
    Payload,
    Latency,
    Terrain,
}

/// Push sizes of the push rows, N.
pub const PUSH_NEWTONS: [f64; 4] = [10.0, 20.0, 40.0, 60.0];
/// Friction coefficients of the friction rows.
pub const FRICTIONS: [f64; 4] = [0.4, 0.6, 0.9, 1.2];
/// Payloads of the payload rows, kg.
pub const PAYLOADS_KG: [f64; 3] = [0.0, 2.0, 4.0];
/// Latencies of the latency rows, ms.
pub const LATENCIES_MS: [f64; 3] = [0.0, 20.0, 40.0];
/// Roughness of the terrain rows, cm.
pub const TERRAIN_CM: [f64; 3] = [0.0, 2.0, 4.0];

/// One perturbation, alone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Perturbation {
    Push(f64, PushDirection),
    Friction(f64),
    PayloadKg(f64),
    LatencyMs(f64),
    TerrainCm(f64),
}

impl Perturbation {
    pub fn group(&self) -> Group {
        match self {
            Perturbation::Push(..) => Group::Push,
            Perturbation::Friction(_) => Group::Friction,
            Perturbation::PayloadKg(_) => Group::Payload,
            Perturbation::LatencyMs(_) => Group::Latency,
            Perturbation::TerrainCm(_) => Group::Terrain,
        }
    }

    /// The row's name, e.g. `push 20 N left`, `friction 0.4`, `payload +2 kg`,
    /// `latency 40 ms`, `terrain 4 cm`.
    pub fn name(&self) -> String {
        match self {
            Perturbation::Push(f, d) => format!("push {f} N {}", d.name()),
            Perturbation::Friction(mu) => format!("friction {mu}"),
            Perturbation::PayloadKg(kg) => format!("payload +{kg} kg"),
            Perturbation::LatencyMs(ms) => format!("latency {ms} ms"),
            Perturbation::TerrainCm(cm) => format!("terrain {cm} cm"),
        }
    }

    /// `cfg` with this perturbation applied; pushes are evaluation options instead.
    pub fn apply(&self, cfg: &Config) -> anyhow::Result<Config> {
        let mut c = cfg.clone();
        match *self {
            Perturbation::Push(..) => {}
            Perturbation::Friction(mu) => c.sim.friction = mu,
            Perturbation::PayloadKg(kg) => c.perturb.payload_kg = Some([kg, kg]),
            Perturbation::LatencyMs(ms) => {
                let substeps = ms / 1000.0 / c.sim.timestep;
                let n = substeps.round();
                if (substeps - n).abs() > 1e-9 {
                    anyhow::bail!(
                        "a latency of {ms} ms is not a whole number of {} s physics substeps",
                        c.sim.timestep
                    );
                }
                c.perturb.latency_substeps = Some([n as usize, n as usize]);
            }
            Perturbation::TerrainCm(cm) => {
                // the rough scene shipped beside the checkpoint's flat one
                let flat = c.model_path();
                let rough = flat.with_file_name("scene_rough.xml");
                c.perturb.terrain = Some(TerrainConfig {
                    model: rough.to_string_lossy().into_owned(),
                    ..TerrainConfig::fixed(cm / 100.0)
                });
                c.check_model(Path::new("actor robustness"))?;
            }
        }
        c.validate(Path::new("actor robustness"))?;
        Ok(c)
    }
}

/// Every row, in table order.
pub fn all_rows() -> Vec<Perturbation> {
    let mut rows = Vec::new();
    for f in PUSH_NEWTONS {
        for d in PushDirection::FOUR {
            rows.push(Perturbation::Push(f, d));
        }
    }
    rows.extend(FRICTIONS.map(Perturbation::Friction));
    rows.extend(PAYLOADS_KG.map(Perturbation::PayloadKg));
    rows.extend(LATENCIES_MS.map(Perturbation::LatencyMs));
    rows.extend(TERRAIN_CM.map(Perturbation::TerrainCm));
    rows
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct RobustnessRow {
    pub name: String,
    pub group: Group,
    /// The perturbation's size: N, friction coefficient, kg or ms.
    pub value: f64,
    /// With pushes: `forward`, `backward`, `left` or `right`.
    pub push_direction: Option<PushDirection>,
    pub episodes: usize,
    /// Share of the episodes that did not fall.
    pub survival: f64,
    pub mean_forward_velocity: f64,
    pub mean_return: f64,
    pub std_return: f64,
    pub mean_episode_steps: f64,
    /// With pushes: pushes started per episode.
    pub mean_pushes_per_episode: Option<f64>,
}

/// What `actor robustness --json` writes.
#[derive(Debug, Clone, Serialize)]
pub struct RobustnessReport {
    pub checkpoint: String,
    pub checkpoint_iteration: u64,
    pub checkpoint_env_steps: u64,
    pub episodes: usize,
    pub seed: u64,
    pub episode_steps: usize,
    pub rows: Vec<RobustnessRow>,
    pub wall_time_s: f64,
}

/// Evaluate one row.
pub fn run_row(
    cfg: &Config,
    policy: &TrainedPolicy,
    p: Perturbation,
    episodes: usize,
    seed: u64,
    threads: usize,
) -> anyhow::Result<RobustnessRow> {
    let c = p.apply(cfg)?;
    let (push_newtons, push_direction, value) = match p {
        Perturbation::Push(f, d) => (Some(f), d, f),
        Perturbation::Friction(v)
        | Perturbation::PayloadKg(v)
        | Perturbation::LatencyMs(v)
        | Perturbation::TerrainCm(v) => (None, PushDirection::Random, v),
    };
    let opts = EvalOptions {
        episodes,
        seed,
        stochastic: false,
        push_newtons,
        push_direction,
        threads,
        plots: None,
    };
    let r = evaluate(&c, Some(policy), &opts)?;
    Ok(RobustnessRow {
        name: p.name(),
        group: p.group(),
        value,
        push_direction: push_newtons.map(|_| push_direction),
        episodes: r.table.episodes,
        survival: 1.0 - r.table.fall_rate,
        mean_forward_velocity: r.table.mean_forward_velocity,
        mean_return: r.table.mean_return,
        std_return: r.table.std_return,
        mean_episode_steps: r.mean_episode_steps,
        mean_pushes_per_episode: r.mean_pushes_per_episode,
    })
}

/// The rows as a Markdown table.
pub fn table(rows: &[RobustnessRow]) -> String {
    let mut s = String::from(
        "| perturbation | episodes | survival | speed m/s | return |\n|---|---|---|---|---|\n",
    );
    for r in rows {
        s += &format!(
            "| {} | {} | {:.0} % | {:.2} | {:.1} ± {:.1} |\n",
            r.name,
            r.episodes,
            100.0 * r.survival,
            r.mean_forward_velocity,
            r.mean_return,
            r.std_return
        );
    }
    s
}

/// `actor robustness`: the table on stdout, progress on stderr, JSON with `--json`.
pub fn run(args: &RobustnessArgs) -> anyhow::Result<()> {
    if args.episodes == 0 {
        anyhow::bail!("--episodes must be at least 1");
    }
    let (mut cfg, policy) = resolve(Some(&args.checkpoint), None, false)?;
    let policy = policy.expect("a checkpoint gives a policy");
    if let Some(n) = args.episode_steps {
        cfg.sim.episode_steps = n;
        cfg.validate(Path::new("--episode-steps"))?;
    }
    let threads = args.threads.unwrap_or_else(cores);
    let rows: Vec<Perturbation> = all_rows()
        .into_iter()
        .filter(|p| args.only.is_empty() || args.only.contains(&p.group()))
        .collect();
    let t0 = std::time::Instant::now();
    let mut out = Vec::with_capacity(rows.len());
    for (i, p) in rows.iter().enumerate() {
        let t = std::time::Instant::now();
        let r = run_row(&cfg, &policy, *p, args.episodes, args.seed, threads)
            .with_context(|| format!("row `{}`", p.name()))?;
        eprintln!(
            "[{}/{}] {}: survival {:.0} %, {:.2} m/s, return {:.1} ({:.1} s)",
            i + 1,
            rows.len(),
            r.name,
            100.0 * r.survival,
            r.mean_forward_velocity,
            r.mean_return,
            t.elapsed().as_secs_f64()
        );
        out.push(r);
    }
    print!("{}", table(&out));
    if let Some(path) = &args.json {
        let report = RobustnessReport {
            checkpoint: args.checkpoint.display().to_string(),
            checkpoint_iteration: policy.iteration,
            checkpoint_env_steps: policy.env_steps,
            episodes: args.episodes,
            seed: args.seed,
            episode_steps: cfg.sim.episode_steps,
            rows: out,
            wall_time_s: t0.elapsed().as_secs_f64(),
        };
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text + "\n").with_context(|| format!("{}", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::config::workspace_root;

    #[test]
    fn the_rows_are_the_issues_and_each_sets_only_its_change() {
        let rows = all_rows();
        assert_eq!(rows.len(), 16 + 4 + 3 + 3 + 3);
        let base = Config::load(&workspace_root().join("configs/residual_trpo.toml")).unwrap();
        for p in &rows {
            let c = p.apply(&base).unwrap();
            let mut back = c.clone();
            back.sim.friction = base.sim.friction;
            back.perturb = base.perturb.clone();
            assert_eq!(back, base, "{} changes more than itself", p.name());
        }
        let c = Perturbation::LatencyMs(40.0).apply(&base).unwrap();
        assert_eq!(c.perturb.latency_substeps, Some([8, 8]));
        let c = Perturbation::LatencyMs(20.0).apply(&base).unwrap();
        assert_eq!(c.perturb.latency_substeps, Some([4, 4]));
        assert!(Perturbation::LatencyMs(7.0).apply(&base).is_err());
        let c = Perturbation::PayloadKg(2.0).apply(&base).unwrap();
        assert_eq!(c.perturb.payload_kg, Some([2.0, 2.0]));
        assert_eq!(
            Perturbation::Friction(0.4)
                .apply(&base)
                .unwrap()
                .sim
                .friction,
            0.4
        );
        assert_eq!(
            Perturbation::Push(20.0, PushDirection::Left).name(),
            "push 20 N left"
        );
        assert_eq!(Perturbation::PayloadKg(4.0).name(), "payload +4 kg");
        let c = Perturbation::TerrainCm(4.0).apply(&base).unwrap();
        let t = c.perturb.terrain.as_ref().unwrap();
        assert_eq!(t.roughness_m, [0.04, 0.04]);
        assert_eq!(
            c.scene_path(),
            base.model_path().with_file_name("scene_rough.xml")
        );
        assert_eq!(Perturbation::TerrainCm(2.0).name(), "terrain 2 cm");
    }
}
