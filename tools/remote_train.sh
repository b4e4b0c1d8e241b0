#!/usr/bin/env bash
# One time-limited chunk of training on a (remote) GPU machine, and the run's small files packed
# into one tarball to bring back (docs/training.md, "Training in time-limited chunks").
#
#   bash tools/remote_train.sh [--wheels DIR] [--site DIR] RUN_DIR MINUTES TARBALL [train.py arguments...]
#
# Run it from the repository root. A RUN_DIR that holds a run (its config.json) is resumed
# (`train.py --resume RUN_DIR`, the arguments on top, e.g. `--total-env-steps 400000000`);
# otherwise a new run starts there with the arguments (e.g. `gpu`, or `gpu --warm-start
# results/gpu_hold20_300m --total-env-steps 400000000`). train.py stops after MINUTES of wall
# time at an epoch boundary, then evaluates, checkpoints and exports the policy.
#
# TARBALL (.tgz) gets what is needed to go on or to evaluate elsewhere: policy/, policy-best/,
# policy-top/, policy-time/, the learner snapshot agent/ (for --warm-start), metrics.jsonl,
# config.json, the last lines of the log (train.log.tail) and the card's name (card.txt). The
# checkpoints (GBs: the replay buffer) stay in RUN_DIR for the next chunk's resume on the same
# machine; on another machine, continue with `train.py --warm-start` from the unpacked agent/.
#
# --wheels DIR installs the wheels in DIR (pip, no index, no dependency resolution: the set must
# be complete beside the machine's own JAX) into --site DIR (default: $TMPDIR/locust_mjx_site),
# for a machine that has the GPU's JAX but not this package's other dependencies. Without it the
# python in PATH (or $PYTHON) must already import them. The whole log is RUN_DIR/train.log.
set -euo pipefail
usage="usage: bash tools/remote_train.sh [--wheels DIR] [--site DIR] RUN_DIR MINUTES TARBALL [train.py arguments...]"
wheels="" site="${TMPDIR:-/tmp}/locust_mjx_site"
while [ $# -gt 0 ]; do
    case $1 in
        --wheels) wheels=${2:?--wheels DIR}; shift 2 ;;
        --site) site=${2:?--site DIR}; shift 2 ;;
        -h|--help) echo "$usage"; exit 0 ;;
        *) break ;;
    esac
done
[ $# -ge 3 ] || { echo "$usage" >&2; exit 2; }
run_dir=$1 minutes=$2 tarball=$3; shift 3
python=${PYTHON:-python3}
[[ $minutes =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "remote_train.sh: MINUTES must be a number, not '$minutes'" >&2; exit 2; }
[ -f train.py ] || { echo "remote_train.sh: run it from the repository root (no train.py in $PWD)" >&2; exit 2; }
mkdir -p "$(dirname "$tarball")"
tarball=$(cd "$(dirname "$tarball")" && pwd)/$(basename "$tarball")

if [ -n "$wheels" ]; then
    compgen -G "$wheels/*.whl" > /dev/null || { echo "remote_train.sh: no *.whl in $wheels" >&2; exit 2; }
    "$python" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
        --target "$site" "$wheels"/*.whl
    export PYTHONPATH=$PWD:$site${PYTHONPATH:+:$PYTHONPATH}
fi
export PYTHONUNBUFFERED=1
# MJX's Warp back end allocates GPU memory beside JAX's in the same process: JAX then takes it
# as needed instead of 75% of the card up front
if [[ " $* " == *" --env.impl warp "* || " $* " == *" --env.impl=warp "* ]] \
        || grep -qs '"impl": "warp"' "$run_dir/config.json"; then
    export XLA_PYTHON_CLIENT_PREALLOCATE=${XLA_PYTHON_CLIENT_PREALLOCATE:-false}
fi

if [ -f "$run_dir/config.json" ]; then
    args=("$@" --resume "$run_dir")
else
    args=("$@" --run-dir "$run_dir")
fi
status=0
log=$(mktemp)
"$python" train.py "${args[@]}" --time-limit-min "$minutes" > "$log" 2>&1 || status=$?
if [ -d "$run_dir" ]; then
    { echo "== remote_train.sh $(date -u +%FT%TZ): train.py ${args[*]} --time-limit-min $minutes (exit $status)"
      cat "$log"; } >> "$run_dir/train.log"
    { tr '\r' '\n' < "$log" | grep -v '^ *$' || true; } | tail -40 > "$run_dir/train.log.tail"
    { nvidia-smi --query-gpu=name,driver_version --format=csv,noheader 2>/dev/null \
        || echo "no GPU: $("$python" -c 'import platform; print(platform.processor() or platform.machine())')"; } \
        > "$run_dir/card.txt"
    keep=()
    for f in policy policy-best policy-top policy-time agent metrics.jsonl config.json \
            train.log.tail card.txt; do
        if [ -e "$run_dir/$f" ]; then keep+=("$f"); fi
    done
    tar -czf "$tarball" -C "$run_dir" "${keep[@]}"
    echo "packed ${keep[*]} into $tarball (unpack with: tar -xzf $tarball -C DIR)"
else
    tail -40 "$log" >&2
fi
rm -f "$log"
[ $status -eq 0 ] || echo "remote_train.sh: train.py exited with $status (log: $run_dir/train.log)" >&2
exit $status
