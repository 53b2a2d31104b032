#!/usr/bin/env bash
# Side by side: our TRPO (`learner train`) against sb3-contrib's TRPO on the same MJCF,
# reward, termination and hyperparameters, through scripts/reference/go1_env.py (a Gymnasium
# environment over the `mujoco` package that reproduces actor/src/env/go1_env.rs). Optional: not
# part of the test suite.
#
#   scripts/compare_reference.sh [--seeds K] [--steps N] [--config FILE] [--out DIR]
#                                [--episodes E] [--eval-seed S] [--bin-dir DIR]
#                                [--only sb3|ours] [--force]
#
#   --seeds K      seeds 1..K of each (default 3)
#   --steps N      env steps per run (default 300000; ours runs ceil(N / batch_steps) iterations)
#   --config FILE  experiment config (default configs/residual_trpo.toml)
#   --out DIR      run directories DIR/sb3_sK and DIR/ours_sK, the figure and the table
#                  (default runs/reference)
#   --episodes E   evaluation episodes of each final policy, mean action (default 100)
#   --eval-seed S  episode k of an evaluation uses seed S + k (default 100000)
#   --bin-dir DIR  use the actor and learner binaries in DIR (default: build them)
#   --only X       run only sb3's or only our side (the figure and table use what exists)
#   --force        train again even where a finished run exists
#
# Python: REFERENCE_VENV=/path uses an existing virtual environment that has sb3-contrib,
# gymnasium and mujoco; otherwise .venv-reference/ in the repository (git-ignored) is
# created and sb3-contrib==2.9.2, gymnasium and mujoco==3.17.0 are installed into it from
# PyPI (torch comes with sb3; pip's PIP_INDEX_URL / PIP_EXTRA_INDEX_URL apply, e.g. for
# CPU-only torch wheels).
#
# Steps: (1) the prior alone in both environments, with reset noise (4 episodes each) and
# without it (1 episode, which must be the same trajectory in both); (2) K seeds of
# sb3-contrib TRPO (scripts/reference/train_sb3.py), one after the other, each writing
# metrics.csv with our column names and eval.json; (3) the same seeds of
# `learner train --config FILE`, each evaluated with `actor eval`; (4) both learning curves
# in DIR/learning_curves.png (`learner plot`) and the table of training return every 100k
# steps, end-to-end env steps/s and the evaluation (DIR/comparison.md, DIR/comparison.json).
# Everything runs in sequence, so the steps/s of both are measured in the same session.
set -euo pipefail

seeds=3
steps=300000
config=configs/residual_trpo.toml
out=runs/reference
episodes=100
eval_seed=100000
bin_dir=
only=
force=0

usage() { sed -n '2,32p' "$0" | sed 's/^# \{0,1\}//'; }
while [[ $# -gt 0 ]]; do
  case "$1" in
    --seeds) seeds=$2; shift 2 ;;
    --steps) steps=$2; shift 2 ;;
    --config) config=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --episodes) episodes=$2; shift 2 ;;
    --eval-seed) eval_seed=$2; shift 2 ;;
    --bin-dir) bin_dir=$2; shift 2 ;;
    --only) only=$2; shift 2 ;;
    --force) force=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "compare_reference.sh: unknown argument $1" >&2; usage >&2; exit 2 ;;
  esac
done
for v in seeds steps episodes eval_seed; do
  [[ ${!v} =~ ^[0-9]+$ ]] || { echo "compare_reference.sh: --${v//_/-} must be a non-negative integer, got '${!v}'" >&2; exit 2; }
done
(( seeds >= 1 && steps >= 1 )) || { echo "compare_reference.sh: --seeds and --steps must be >= 1" >&2; exit 2; }
[[ -z $only || $only == sb3 || $only == ours ]] || { echo "compare_reference.sh: --only takes sb3 or ours" >&2; exit 2; }

# Paths given relative to the caller's directory; then work from the repository root.
out=$(realpath -m "$out")
config=$(realpath -m "$config")
[[ -n $bin_dir ]] && bin_dir=$(realpath -m "$bin_dir")
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
[[ -f $config ]] || { echo "compare_reference.sh: no config $config" >&2; exit 2; }
log() { echo "compare_reference: $(date +%T) $*" >&2; }

# ---- Python environment ----
if [[ -n ${REFERENCE_VENV:-} ]]; then
  venv=$REFERENCE_VENV
  [[ -x $venv/bin/python ]] || { echo "compare_reference.sh: REFERENCE_VENV=$venv has no bin/python" >&2; exit 2; }
else
  venv=$root/.venv-reference
  if ! "$venv/bin/python" -c 'import sb3_contrib, gymnasium, mujoco' 2> /dev/null; then
    log "creating $venv (sb3-contrib==2.9.2, gymnasium, mujoco==3.17.0 from PyPI)"
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --upgrade pip
    "$venv/bin/python" -m pip install --quiet "sb3-contrib==2.9.2" gymnasium "mujoco==3.17.0"
  fi
fi
py=$venv/bin/python
"$py" - <<'PY' >&2
import sb3_contrib, gymnasium, mujoco, torch
print(f"compare_reference: python packages: sb3-contrib {sb3_contrib.__version__}, gymnasium {gymnasium.__version__}, "
      f"mujoco {mujoco.__version__}, torch {torch.__version__}")
if sb3_contrib.__version__ != "2.9.2" or mujoco.__version__ != "3.17.0":
    print("compare_reference: warning: not the pinned sb3-contrib 2.9.2 / mujoco 3.17.0")
PY

# ---- our binaries ----
if [[ -z $bin_dir ]]; then
  bash scripts/setup.sh >&2
  cargo build --release -p actor -p learner >&2
  bin_dir=$root/target/release
fi
actor=$bin_dir/actor
learner=$bin_dir/learner
for b in "$actor" "$learner"; do
  [[ -x $b ]] || { echo "compare_reference.sh: no executable $b" >&2; exit 2; }
done
export GO1TRPO_ACTOR_BIN=$actor
mkdir -p "$out"

# The last line of a command's stdout (a JSON object) into a file, atomically; the rest of
# its output stays visible on stderr.
last_line_to() {
  local file=$1; shift
  local tmp=$file.tmp.$$
  if ! "$@" | awk '{ print | "cat 1>&2"; last = $0 } END { close("cat 1>&2"); print last }' > "$tmp" \
     || ! "$py" -c 'import json,sys; json.load(open(sys.argv[1]))' "$tmp" 2> /dev/null; then
    echo "compare_reference.sh: failed, or no JSON summary from: $*" >&2
    rm -f "$tmp"
    return 1
  fi
  mv "$tmp" "$file"
}
json_field() { "$py" -c 'import json,sys; v=json.load(open(sys.argv[1])).get(sys.argv[2]); print("" if v is None else v)' "$1" "$2"; }
batch=$("$py" -c 'import sys; sys.path.insert(0, "scripts/reference"); from go1_env import load_config; print(load_config(sys.argv[1])["trpo"]["batch_steps"])' "$config")
iters=$(( (steps + batch - 1) / batch ))

# ---- (1) the prior alone in both environments ----
log "prior alone, 4 episodes with reset noise (seeds 0..3)"
prior_dir=$out/prior_check
mkdir -p "$prior_dir"
"$actor" prior --config "$config" --episodes 4 > "$prior_dir/ours.json"
"$py" scripts/reference/check_prior.py --config "$config" --episodes 4 > "$prior_dir/python.json"
log "prior alone, 1 episode without reset noise (the same trajectory in both)"
"$py" scripts/reference/check_prior.py --config "$config" --episodes 1 --reset-noise 0 \
  --write-config "$prior_dir/no_noise.toml" > "$prior_dir/python_no_noise.json"
"$actor" prior --config "$prior_dir/no_noise.toml" --episodes 1 > "$prior_dir/ours_no_noise.json"
"$py" - "$prior_dir" <<'PY'
import json, pathlib, sys
d = pathlib.Path(sys.argv[1])
r = {k: json.loads((d / f"{k}.json").read_text()) for k in ("ours", "python", "ours_no_noise", "python_no_noise")}
print("prior alone (da = 0)            return     velocity (m/s)  falls")
for k, name in (("ours", "actor prior, 4 episodes"), ("python", "go1_env.py, 4 episodes"),
                ("ours_no_noise", "actor prior, no reset noise"), ("python_no_noise", "go1_env.py, no reset noise")):
    print(f"  {name:29s} {r[k]['mean_return']:10.4f} {r[k]['mean_forward_velocity']:12.6f} {r[k]['fall_rate']:8.2f}")
same = abs(r["ours_no_noise"]["mean_return"] - r["python_no_noise"]["mean_return"]) < 1e-6
print("  no-noise trajectories " + ("agree" if same else "DIFFER: the Python environment is not ours"))
if not same:
    sys.exit(1)
PY

# ---- (2) sb3-contrib TRPO ----
if [[ $only != ours ]]; then
  for (( s = 1; s <= seeds; s++ )); do
    d=$out/sb3_s$s
    if (( ! force )) && [[ -f $d/run_info.json && -f $d/eval.json ]] \
       && [[ $("$py" -c 'import json,sys; print(json.load(open(sys.argv[1]))["total_steps"])' "$d/run_info.json") == "$steps" ]] \
       && [[ $(json_field "$d/eval.json" episodes) == "$episodes" ]]; then
      log "sb3 seed $s: finished run exists, skipping"
      continue
    fi
    log "sb3 seed $s: training $steps steps"
    rm -rf "$d"
    "$py" scripts/reference/train_sb3.py --config "$config" --seed "$s" --total-steps "$steps" \
      --run-dir "$d" --eval-episodes "$episodes" --eval-seed "$eval_seed" > "$d.summary.tmp"
    mv "$d.summary.tmp" "$d/train_summary.json"
  done
fi

# ---- (3) ours ----
if [[ $only != sb3 ]]; then
  for (( s = 1; s <= seeds; s++ )); do
    d=$out/ours_s$s
    if (( ! force )) && [[ -f $d/train_summary.json && -f $d/eval.json ]] \
       && [[ $(json_field "$d/train_summary.json" interrupted) == False ]] \
       && (( $(json_field "$d/train_summary.json" iterations) == iters )) \
       && [[ $(json_field "$d/eval.json" episodes) == "$episodes" ]]; then
      log "ours seed $s: finished run exists, skipping"
      continue
    fi
    log "ours seed $s: training $iters iterations"
    rm -rf "$d"
    mkdir -p "$d"
    last_line_to "$d/train_summary.json" "$learner" train --config "$config" --seed "$s" \
      --iterations "$iters" --run-dir "$d" --progress-every 30
    log "ours seed $s: evaluating $episodes episodes"
    last_line_to "$d/eval.json" "$actor" eval --checkpoint "$d/checkpoint.ckpt" \
      --episodes "$episodes" --seed "$eval_seed"
  done
fi

# ---- (4) figure and table ----
dirs=()
groups=()
for g in sb3 ours; do
  present=0
  for (( s = 1; s <= seeds; s++ )); do
    [[ -f $out/${g}_s$s/metrics.csv ]] && { dirs+=("$out/${g}_s$s"); present=1; }
  done
  (( present )) && groups+=("$g")
done
if (( ${#dirs[@]} )); then
  "$learner" plot --runs "${dirs[@]}" --out "$out/learning_curves.png"
  log "learning curves: $out/learning_curves.png (sb3 = sb3-contrib TRPO, ours = learner train)"
fi
milestones=()
for (( m = 100000; m <= steps; m += 100000 )); do milestones+=("$m"); done
(( ${#milestones[@]} )) || milestones=("$steps")
labels=()
for g in "${groups[@]}"; do
  [[ $g == sb3 ]] && labels+=("sb3-contrib TRPO") || labels+=("ours (learner train)")
done
if (( ${#groups[@]} )); then
  "$py" scripts/reference/summarize.py --runs-dir "$out" --groups "${groups[@]}" --labels "${labels[@]}" \
    --seeds $(seq 1 "$seeds") --milestones "${milestones[@]}" \
    --json "$out/comparison.json" --markdown "$out/comparison.md"
  log "table: $out/comparison.md"
fi
