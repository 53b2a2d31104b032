#!/usr/bin/env bash
# Reproduce the paper's experiments: train every config for K seeds with a budget of env
# steps, evaluate every final checkpoint, and write results/results.{json,md} with Table I,
# the residual-bound ablation, the prior-only row, gait metrics, push survival and plots.
#
#   scripts/reproduce.sh [--budget-steps N] [--seeds K] [--configs "a b c"] [--out DIR]
#                        [--runs-dir DIR] [--episodes E] [--eval-seed S] [--push-newtons F]
#                        [--actors A] [--threads T] [--bin-dir DIR] [--video-seconds S]
#                        [--robustness-episodes R]
#
# Runs go to RUNS_DIR/<config>_seed<k> (default runs/reproduce). Interrupted runs resume: a run
# directory with a checkpoint but no completed training summary for this budget is continued
# with `learner train --resume`; a completed one is skipped, and so is an evaluation that
# already exists for the same checkpoint, episodes and seed. Ctrl-C stops the script after the
# learner has written its checkpoint; run the same command again to continue.
#
# Outputs (DIR, default results): results.json, results.md, learning_curves.png (vanilla
# against residual, Fig. 2), learning_curves_alpha.png (the α ablation), plots/<config>/ (gait
# diagram and FR joint trajectories of the best seed), raw/ (evaluation JSON of the prior and
# the push evaluations), checkpoints/<config>.ckpt (the best seed's final checkpoint),
# videos/<config>.mp4 (S seconds, default 10, of the best seed's policy; git-ignored) and
# gifs/{residual_trpo,vanilla_trpo}.gif (5 s or S if shorter, 320x180 at 10 fps: the
# README's); --video-seconds 0 renders nothing. With --robustness-episodes R (default 0: off),
# `actor robustness` runs on every best checkpoint (R episodes a row: pushes, friction, payload,
# latency, terrain) into robustness/<config>.json, and robustness.md puts them side by side.
set -euo pipefail

budget=4000000
seeds=3
configs="vanilla_trpo residual_trpo alpha_0.05 alpha_0.1 alpha_0.5 residual_trpo_phase"
out=results
runs_dir=runs/reproduce
episodes=100
eval_seed=100000
push_newtons=20
actors=$(nproc)
threads=$(nproc)
bin_dir=
video_seconds=10
robustness_episodes=0

usage() { sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'; }
while [[ $# -gt 0 ]]; do
  case "$1" in
    --budget-steps) budget=$2; shift 2 ;;
    --seeds) seeds=$2; shift 2 ;;
    --configs) configs=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --runs-dir) runs_dir=$2; shift 2 ;;
    --episodes) episodes=$2; shift 2 ;;
    --eval-seed) eval_seed=$2; shift 2 ;;
    --push-newtons) push_newtons=$2; shift 2 ;;
    --actors) actors=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --bin-dir) bin_dir=$2; shift 2 ;;
    --video-seconds) video_seconds=$2; shift 2 ;;
    --robustness-episodes) robustness_episodes=$2; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "reproduce.sh: unknown argument $1" >&2; usage >&2; exit 2 ;;
  esac
done
for v in budget seeds episodes eval_seed actors threads robustness_episodes; do
  [[ ${!v} =~ ^[0-9]+$ ]] || { echo "reproduce.sh: --${v//_/-} must be a non-negative integer, got '${!v}'" >&2; exit 2; }
done
[[ $push_newtons =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "reproduce.sh: --push-newtons must be a number >= 0" >&2; exit 2; }
[[ $video_seconds =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "reproduce.sh: --video-seconds must be a number >= 0" >&2; exit 2; }
(( seeds >= 1 && episodes >= 1 && budget >= 1 )) || { echo "reproduce.sh: --seeds, --episodes and --budget-steps must be >= 1" >&2; exit 2; }

# Paths given relative to the caller's directory; then work from the repository root.
out=$(realpath -m "$out")
runs_dir=$(realpath -m "$runs_dir")
[[ -n $bin_dir ]] && bin_dir=$(realpath -m "$bin_dir")
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
for c in $configs; do
  [[ -f configs/$c.toml ]] || { echo "reproduce.sh: no config configs/$c.toml" >&2; exit 2; }
done

if [[ -z $bin_dir ]]; then
  cargo build --release -p actor -p learner >&2
  bin_dir=$root/target/release
fi
actor=$bin_dir/actor
learner=$bin_dir/learner
for b in "$actor" "$learner"; do
  [[ -x $b ]] || { echo "reproduce.sh: no executable $b" >&2; exit 2; }
done
export GO1TRPO_ACTOR_BIN=$actor
report=(python3 "$root/scripts/reproduce_report.py")
mkdir -p "$out/raw" "$out/checkpoints" "$out/plots" "$runs_dir"
log() { echo "reproduce: $(date +%T) $*" >&2; }

# The last line of a command's stdout (the JSON summary) into a file, atomically.
last_line_to() {
  local file=$1; shift
  local tmp=$file.tmp.$$
  # progress lines stay visible on stderr
  if ! "$@" | awk '{ print | "cat 1>&2"; last = $0 } END { close("cat 1>&2"); print last }' > "$tmp" \
     || ! python3 -c 'import json,sys; json.load(open(sys.argv[1]))' "$tmp" 2> /dev/null; then
    echo "reproduce.sh: failed, or no JSON summary from: $*" >&2
    rm -f "$tmp"
    return 1
  fi
  mv "$tmp" "$file"
}

json_field() { python3 -c 'import json,sys; v=json.load(open(sys.argv[1])).get(sys.argv[2]); print("" if v is None else v)' "$1" "$2"; }

batch_steps() {
  python3 -c 'import tomllib,sys; print(tomllib.load(open(sys.argv[1],"rb")).get("trpo",{}).get("batch_steps",800))' "configs/$1.toml"
}

# ---- training ----
for c in $configs; do
  iters=$(( (budget + $(batch_steps "$c") - 1) / $(batch_steps "$c") ))
  for (( s = 0; s < seeds; s++ )); do
    d=$runs_dir/${c}_seed$s
    summary=$d/train_summary.json
    if [[ -f $d/checkpoint.ckpt && -f $summary ]] \
       && [[ $(json_field "$summary" interrupted) == False ]] \
       && (( $(json_field "$summary" iterations) >= iters )); then
      log "$c seed $s: complete ($iters iterations), skipping"
      continue
    fi
    if [[ -f $d/checkpoint.ckpt ]]; then
      log "$c seed $s: resuming to $iters iterations"
      train=(--resume)
    else
      log "$c seed $s: training $iters iterations"
      train=(--config "configs/$c.toml" --seed "$s")
    fi
    mkdir -p "$d"
    last_line_to "$summary" "$learner" train "${train[@]}" --iterations "$iters" \
      --run-dir "$d" --actors "$actors" --progress-every 30
    if [[ $(json_field "$summary" interrupted) != False ]]; then
      log "$c seed $s: interrupted; run the same command again to resume"
      exit 130
    fi
  done
done

# ---- evaluation of every final checkpoint ----
eval_args=(--episodes "$episodes" --seed "$eval_seed" --threads "$threads")
for c in $configs; do
  for (( s = 0; s < seeds; s++ )); do
    d=$runs_dir/${c}_seed$s
    e=$d/eval.json
    if [[ -f $e && $e -nt $d/checkpoint.ckpt ]] \
       && [[ $(json_field "$e" episodes) == "$episodes" && $(json_field "$e" seed) == "$eval_seed" ]]; then
      log "$c seed $s: evaluation exists"
      continue
    fi
    log "$c seed $s: evaluating $episodes episodes"
    last_line_to "$e" "$actor" eval --checkpoint "$d/checkpoint.ckpt" "${eval_args[@]}"
  done
done
# the same episodes with actions sampled from the policy (the paper does not say which)
for c in $configs; do
  for (( s = 0; s < seeds; s++ )); do
    d=$runs_dir/${c}_seed$s
    e=$d/eval_stochastic.json
    if [[ -f $e && $e -nt $d/checkpoint.ckpt ]] \
       && [[ $(json_field "$e" episodes) == "$episodes" && $(json_field "$e" seed) == "$eval_seed" ]]; then
      continue
    fi
    log "$c seed $s: evaluating $episodes episodes with sampled actions"
    last_line_to "$e" "$actor" eval --checkpoint "$d/checkpoint.ckpt" "${eval_args[@]}" --stochastic
  done
done

# the prior under the contacts of the configs: the reference model's when the first is a
# *_ref config, ours otherwise
prior_cfg=configs/residual_trpo.toml
first=${configs%% *}
[[ $first == *_ref ]] && prior_cfg=configs/residual_trpo_ref.toml
log "prior only ($prior_cfg): evaluating $episodes episodes"
last_line_to "$out/raw/prior_only.json" "$actor" eval --prior-only --config "$prior_cfg" \
  "${eval_args[@]}" --plots "$out/plots/prior_only"
if [[ $push_newtons != 0 ]]; then
  last_line_to "$out/raw/prior_only_push.json" "$actor" eval --prior-only \
    --config "$prior_cfg" "${eval_args[@]}" --push-newtons "$push_newtons"
fi

# ---- best seed per config: checkpoint copy, plots, pushes ----
for c in $configs; do
  best=$("${report[@]}" best --runs-dir "$runs_dir" --config "$c" --seeds "$seeds")
  log "$c: best seed ${best##*_seed}"
  cp "$best/checkpoint.ckpt" "$out/checkpoints/$c.ckpt.tmp" && mv "$out/checkpoints/$c.ckpt.tmp" "$out/checkpoints/$c.ckpt"
  "$actor" eval --checkpoint "$best/checkpoint.ckpt" --episodes 1 --seed "$eval_seed" --threads 1 \
    --plots "$out/plots/$c" > /dev/null
  if [[ $push_newtons != 0 ]]; then
    last_line_to "$out/raw/${c}_push.json" "$actor" eval --checkpoint "$best/checkpoint.ckpt" \
      "${eval_args[@]}" --push-newtons "$push_newtons"
  fi
done

# ---- the robustness table of the best seeds ----
if (( robustness_episodes > 0 )); then
  mkdir -p "$out/robustness"
  tables=()
  for c in $configs; do
    r="$out/robustness/$c.json"
    # a report newer than the checkpoint, with these episodes, is kept
    if [[ ! $r -nt $out/checkpoints/$c.ckpt || $(json_field "$r" episodes) != "$robustness_episodes" ]]; then
      log "$c: actor robustness, $robustness_episodes episodes a row"
      "$actor" robustness --checkpoint "$out/checkpoints/$c.ckpt" --episodes "$robustness_episodes" \
        --threads "$threads" --json "$r.tmp" > /dev/null && mv "$r.tmp" "$r"
    fi
    tables+=("$c=$r")
  done
  python3 scripts/robustness_suite_table.py "${tables[@]}" > "$out/robustness.md.tmp" && mv "$out/robustness.md.tmp" "$out/robustness.md"
  log "wrote $out/robustness.md"
fi

# ---- videos of the best seeds (headless: EGL with Mesa's llvmpipe) ----
if [[ $video_seconds != 0 && $video_seconds != 0.0 ]]; then
  gif_seconds=$(awk -v s="$video_seconds" 'BEGIN { print (s < 5) ? s : 5 }')
  mkdir -p "$out/videos" "$out/gifs"
  for c in $configs; do
    log "$c: rendering $out/videos/$c.mp4"
    "$actor" render --checkpoint "$out/checkpoints/$c.ckpt" --out "$out/videos/$c.mp4" \
      --seconds "$video_seconds" --seed "$eval_seed" > /dev/null
    if [[ $c == residual_trpo || $c == vanilla_trpo ]]; then
      "$actor" render --checkpoint "$out/checkpoints/$c.ckpt" --out "$out/gifs/$c.gif" \
        --seconds "$gif_seconds" --width 320 --height 180 --fps 10 --seed "$eval_seed" > /dev/null
    fi
  done
fi

# ---- learning curves ----
curves() {
  local png=$1; shift
  local dirs=() present=0
  for c in "$@"; do
    [[ " $configs " == *" $c "* ]] || continue
    present=$((present + 1))
    for (( s = 0; s < seeds; s++ )); do dirs+=("$runs_dir/${c}_seed$s"); done
  done
  (( present >= 2 )) || return 0  # a comparison needs two configs
  "$learner" plot --runs "${dirs[@]}" --out "$png" \
    || log "learning curves $png not drawn (see the message above)"
}
curves "$out/learning_curves.png" vanilla_trpo residual_trpo
curves "$out/learning_curves_alpha.png" alpha_0.05 alpha_0.1 residual_trpo alpha_0.5
curves "$out/learning_curves_phase.png" residual_trpo residual_trpo_phase

# ---- tables ----
"${report[@]}" report --runs-dir "$runs_dir" --out "$out" --out-rel "$(realpath -m --relative-to="$root" "$out")" \
  --configs "$configs" --seeds "$seeds" --budget-steps "$budget" --episodes "$episodes" \
  --eval-seed "$eval_seed" --push-newtons "$push_newtons"
log "wrote $out/results.md and $out/results.json"
