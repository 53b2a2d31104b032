//! The learner binary. Each subcommand is one enum variant whose arguments live in the
//! module that implements it, and one match arm calling that module's `run`.

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "learner", about = "Residual TRPO learner for the Go1")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Time one full update and one Fisher-vector product on a synthetic batch.
    Bench(learner::bench::update::BenchArgs),
    /// Train: start and supervise the actors, run TRPO, log metrics, checkpoint.
    Train(learner::train::TrainArgs),
    /// Export a checkpoint's policy: policy.onnx (raw observation in, deterministic
    /// action out), policy.safetensors (f32 weights) and policy.json (its meaning).
    Export(learner::output::export::ExportArgs),
    /// Rollout throughput of N actor processes against one process without IPC.
    BenchRollout(learner::bench::rollout::BenchRolloutArgs),
    /// Ingest capacity: env steps/s of validated chunks from N `actor synth` processes,
    /// which send ready-made chunks without simulating; prints one JSON line.
    BenchIngest(learner::bench::ingest::BenchIngestArgs),
    /// End-to-end training speed against the physics limit (cores × single-environment
    /// steps/s), both measured in one run; prints one JSON line.
    BenchTrain(learner::bench::train::BenchTrainArgs),
    /// Draw learning curves (episode return against env steps, mean and min–max over the
    /// seeds of each configuration) from run directories' metrics.csv, as in Fig. 2.
    Plot {
        /// Run directories; `NAME_seedK` (or `NAME/seedK`) directories form one curve NAME.
        #[arg(long, num_args = 1.., required = true)]
        runs: Vec<std::path::PathBuf>,
        /// Output PNG.
        #[arg(long)]
        out: std::path::PathBuf,
    },
}

fn main() {
    let cli = Cli::parse();
    common::log::init("learner");
    let result = match cli.command {
        Command::Bench(args) => learner::bench::update::run(&args),
        Command::Train(args) => train(&args),
        Command::Export(args) => learner::output::export::run(&args),
        Command::BenchRollout(args) => learner::bench::rollout::run(&args),
        Command::BenchIngest(args) => learner::bench::ingest::run(&args),
        Command::BenchTrain(args) => learner::bench::train::run(&args),
        Command::Plot { runs, out } => {
            common::plot::learning_curves(&out, &common::curves::label_runs(&runs))
                .map_err(anyhow::Error::from)
        }
    };
    if let Err(e) = result {
        // the command's result, not a diagnostic: printed whatever RUST_LOG says
        eprintln!("learner: error: {e:#}");
        std::process::exit(1);
    }
}

/// SIGINT/SIGTERM/SIGHUP (a closed terminal or an ended session must not lose the run):
/// the first finishes or abandons the iteration in flight, writes a checkpoint and stops
/// the actors; a second exits at once (rc 130), removing the run's shared memory first
/// (its actors then find the learner gone and exit). Every file of the run is the
/// owner's alone.
fn train(args: &learner::train::TrainArgs) -> anyhow::Result<()> {
    common::private::owner_only_umask();
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    use std::io::Read;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    let term = Arc::new(AtomicBool::new(false));
    // every delivery writes one byte to the socket (two signals never merge into one, as
    // they may in a set of pending signals); a thread blocked on reading it (no polling)
    // counts them
    let (mut rx, tx) = std::os::unix::net::UnixStream::pair()?;
    for sig in [SIGINT, SIGTERM, SIGHUP] {
        signal_hook::low_level::pipe::register(sig, tx.try_clone()?)?;
    }
    drop(tx);
    let flag = term.clone();
    std::thread::spawn(move || {
        let mut buf = [0u8; 16];
        let mut seen = 0usize;
        while let Ok(n) = rx.read(&mut buf) {
            if n == 0 {
                return;
            }
            seen += n;
            flag.store(true, Ordering::SeqCst);
            if seen >= 2 {
                learner::train::remove_shared_files();
                eprintln!("learner: second signal: exiting at once, no final checkpoint");
                std::process::exit(130);
            }
        }
    });
    let summary = learner::train::train(args, term)?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}
