//! `actor`: the Go1 environment's command line — the rollout worker (`run`), the prior
//! baseline, evaluation, rendering and the speed benchmark. Each subcommand is one enum
//! variant whose arguments live in the module that implements it, and one match arm
//! calling that module's `run`.

use actor::{bench, eval, host, rollout};
use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "actor",
    version,
    about = "Go1 trotting environment: prior baseline, benchmark, rollout worker, evaluation"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Roll out the trot prior alone (Δa = 0) and print Table I statistics as JSON.
    Prior(eval::prior::PriorArgs),
    /// One rollout worker of a running learner (`learner train` starts these itself;
    /// start more by hand to add cores to a running training).
    Run(rollout::worker::RunArgs),
    /// This host's actors for a learner on another host, over the Zenoh bridge: runs
    /// `go1-bridge host` with these arguments (--connect tcp/HOST:PORT --actors N
    /// --credentials FILE); see the README's "Running across hosts".
    Host(host::HostArgs),
    /// A rollout worker that simulates nothing: it answers each weights version with a
    /// valid ready-made chunk of the steps asked of it (`learner bench-ingest` starts these).
    Synth(rollout::synthetic::SynthArgs),
    /// Render one evaluation episode (the policy's mean action) offscreen to an H.264
    /// MP4 or a GIF, with a camera tracking the trunk from the side; prints JSON.
    Render(eval::render::RenderArgs),
    /// Measure env steps/s against bare mj_step/s of the same model; prints JSON.
    Bench(bench::BenchArgs),
    /// Evaluate a training checkpoint (its mean action unless --stochastic), or the prior
    /// alone with --prior-only: Table I statistics, gait metrics and, with
    /// --push-newtons, the push survival rate; the last line printed is one JSON object.
    Eval(eval::evaluate::EvalArgs),
    /// Each perturbation alone on the same episodes (pushes of 10/20/40/60 N from four
    /// directions, friction 0.4-1.2, payload +0/+2/+4 kg, latency 0/20/40 ms): survival,
    /// speed and return per row; a table on stdout, progress on stderr, JSON with --json.
    Robustness(eval::robustness_suite::RobustnessArgs),
}

fn main() -> ExitCode {
    let cmd = Cli::parse().cmd;
    common::log::init(match &cmd {
        Cmd::Run(args) => args.log_name(),
        Cmd::Synth(args) => args.log_name(),
        _ => "actor".to_string(),
    });
    if matches!(cmd, Cmd::Run(_) | Cmd::Synth(_)) {
        // what a run's actor creates (iceoryx2's files included) is its owner's alone
        common::private::owner_only_umask();
    }
    let result = match cmd {
        Cmd::Prior(args) => eval::prior::run(&args),
        Cmd::Run(args) => rollout::worker::run(&args),
        Cmd::Synth(args) => rollout::synthetic::run(&args),
        Cmd::Render(args) => eval::render::run(&args),
        Cmd::Bench(args) => bench::run(&args),
        Cmd::Host(args) => host::run(&args),
        Cmd::Eval(args) => eval::evaluate::run(&args),
        Cmd::Robustness(args) => eval::robustness_suite::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // the command's result, not a diagnostic: printed whatever RUST_LOG says
            eprintln!("actor: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
