#!/usr/bin/env bash
# One time-limited training call on the GPU machine of the device tool (docs/training.md,
# "Training across GPU calls"). Run from the repository root there, with the wheels carried in
# .whl/ (../shared/device/README.md; a later call on the same warm machine may leave them out,
# since the first call's install in /tmp/site stays):
#
#   bash tools/device_train.sh RUN_DIR MINUTES [train.py arguments...]
#   bash tools/device_train.sh pack      # here, once: shrink .whl/ to fit the carry limit
#
# The tool carries at most 64,000,000 bytes with the working tree (tools/device_warp.sh says why
# that figure). pack repacks the two largest wheels (tensorstore, mujoco_mjx) as xz tarballs of
# their contents (.whl/NAME.whl.tar.xz, about a third smaller; the originals move to .wpcache/),
# and prints what a call would carry; a call extracts those into the site directory.
#
# A RUN_DIR that holds a run is resumed; otherwise a new run starts there with the arguments
# (e.g. `gpu --warm-start results/x --total-env-steps 200000000`). What is needed to go on
# elsewhere comes back under $OUT as run.tgz: the latest and the best-evaluated policy (policy/,
# policy-best/), the keep_top best-evaluated ones (policy-top/, the gpu preset's 5), the learner
# snapshot (agent/), metrics.jsonl and config.json; beside it card.txt and the log's last lines.
# The 2 GB checkpoint stays on the machine for a --resume in the next call.
set -euo pipefail
LIMIT_BYTES=64000000
if [ "${1:-}" = pack ]; then
    cd "$(git rev-parse --show-toplevel)"
    compgen -G ".whl/*" > /dev/null || { echo "no .whl/: run ../shared/device/fetch-wheels.sh" >&2; exit 2; }
    mkdir -p .wpcache
    for w in .whl/tensorstore-*.whl .whl/mujoco_mjx-*.whl; do
        [ -f "$w" ] || continue
        tmp=$(mktemp -d)
        python3 -m zipfile -e "$w" "$tmp"
        tar -C "$tmp" -cf - . | xz -9 -T0 > "$w.tar.xz.tmp" && mv "$w.tar.xz.tmp" "$w.tar.xz"
        mv "$w" .wpcache/ && rm -rf "$tmp"
    done
    tree=$(git ls-files -co --exclude-standard -z | xargs -0 -r stat -c %s | awk '{s += $1} END {print s + 0}')
    carry=$((tree + $(du -sb .whl | cut -f1)))
    echo "a call carrying .whl: $carry bytes with the working tree (limit $LIMIT_BYTES)"
    [ "$carry" -lt "$LIMIT_BYTES" ] || { echo "over the limit: make the tree smaller" >&2; exit 2; }
    exit 0
fi
run_dir=${1:?RUN_DIR}; minutes=${2:?MINUTES}; shift 2
out=${OUT:?set by the device tool}
# a warm machine keeps /tmp/site from an earlier call (but not .whl/, unless carried again);
# DEVICE_SITE moves it (the tests use that)
site=${DEVICE_SITE:-/tmp/site}
wsite=${DEVICE_WARP_SITE:-/tmp/wsite}  # warp-lang, where tools/device_warp.sh unpacks it
if compgen -G ".whl/*.whl" > /dev/null || compgen -G ".whl/*.whl.tar.xz" > /dev/null; then
    if compgen -G ".whl/*.whl" > /dev/null; then
        python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
            --target "$site" .whl/*.whl
    fi
    for t in .whl/*.whl.tar.xz; do  # wheels repacked by `pack`: their contents, as pip lays them
        if [ -f "$t" ]; then
            python3 -c "import sys, tarfile; tarfile.open(sys.argv[1]).extractall(sys.argv[2])" "$t" "$site"
        fi
    done
elif [ ! -d "$site" ]; then
    echo "device_train.sh: no .whl/*.whl carried and no $site from an earlier call" >&2
    exit 2
fi
export PYTHONPATH=$PWD:$site PYTHONUNBUFFERED=1
# `--env.impl warp` (given, or in the config of the run resumed) needs warp-lang, unpacked into
# /tmp/wsite by tools/device_warp.sh's bench on this warm machine; JAX then leaves the card's
# memory to be taken as needed, beside Warp's
if [[ " $* " == *" --env.impl warp "* || " $* " == *" --env.impl=warp "* ]] || grep -qs '"impl": "warp"' "$run_dir/config.json"; then
    [ -d "$wsite/warp" ] || { echo "device_train.sh: --env.impl warp needs warp-lang in $wsite (tools/device_warp.sh bench)" >&2; exit 2; }
    export PYTHONPATH=$PYTHONPATH:$wsite XLA_PYTHON_CLIENT_PREALLOCATE=false
fi
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader > "$out/card.txt" || true
# a run directory with a config.json is resumed (from its latest checkpoint, or from its start
# or learner snapshot where it was stopped before its first one)
if [ -f "$run_dir/config.json" ]; then
    args=("$@" --resume "$run_dir")
else
    args=("$@" --run-dir "$run_dir")
fi
status=0
python3 train.py "${args[@]}" --time-limit-min "$minutes" > /tmp/train.log 2>&1 || status=$?
{ tr '\r' '\n' < /tmp/train.log | grep -v '^ *$' || true; } | tail -20 > "$out/train.log"
keep=()
for f in policy policy-best policy-top agent metrics.jsonl config.json; do
    if [ -e "$run_dir/$f" ]; then keep+=("$f"); fi
done
if [ ${#keep[@]} -gt 0 ]; then
    tar -czf "$out/run.tgz" -C "$run_dir" "${keep[@]}" || echo "run.tgz: tar failed" >&2
fi
exit $status
