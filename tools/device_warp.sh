#!/usr/bin/env bash
# MJX's Warp back end on the device tool's GPU: warp-lang's wheel (149 MB) is larger than what
# one device call may carry (64 MiB with the working tree, counted below), so it travels in pieces over
# consecutive calls on the same warm machine (docs/performance.md, "MJX's Warp backend").
#
#   bash tools/device_warp.sh pack       # here, once: writes .wpb/ and .wp1/ ... .wpN/ (git-excluded)
#   device call 1, carry [".wpb", ".wp1"]:  bash tools/device_warp.sh stage 1
#   device call k, carry [".wpk"]:          bash tools/device_warp.sh stage k     (1 < k < N)
#   device call N, carry [".wpN"]:          bash tools/device_warp.sh bench N [bench arguments]
#
# pack needs the wheels of ../shared/device/fetch-wheels.sh in .whl/. It drops warp-clang.so (the
# CPU kernel compiler, which warp loads only when it is there; the GPU path compiles with NVRTC)
# and warp's tests and examples, recompresses with xz (kept in .wpcache/ for the next pack), and
# splits so that each call stays under the limit with the working tree as it is now. .wpb/ is
# .whl/ without the wheels the bench's backend section does not import (orbax and tensorstore,
# tensorboardX, SB3). stage installs those wheels into /tmp/site when carried and keeps its piece
# in /tmp (a carried path is gone in the next call, /tmp stays while the machine is warm); bench
# joins the pieces, checks them against pack's checksum, unpacks warp into /tmp/wsite and runs
# `python3 -m locust_mjx.bench --sections backend` (or the sections its arguments name) into $OUT.
# After it, on the same warm machine, tools/device_train.sh trains with `--env.impl warp`.
set -euo pipefail
WARP=warp-lang==1.18.0
# The tool says 64 MiB, but a 63.8 MiB (66.9 MB) call was refused on 2026-12-13 and a 59.2 MiB
# (62.1 MB) one went: taken as 64,000,000 bytes, which is what both fit.
LIMIT_BYTES=64000000
MARGIN_BYTES=500000
site=${DEVICE_SITE:-/tmp/site}  # where the wheels go, as in device_train.sh
cmd=${1:?pack, stage K or bench N}; shift

pack() {
    root=$(git rev-parse --show-toplevel); cd "$root"
    compgen -G ".whl/*.whl" > /dev/null || { echo "no .whl/: run ../shared/device/fetch-wheels.sh" >&2; exit 2; }
    grep -qxF "/.wp*/" .git/info/exclude 2>/dev/null || echo "/.wp*/" >> .git/info/exclude
    rm -rf .wpb .wp[0-9]* && mkdir -p .wpb .wpcache
    cp .whl/* .wpb/  # wheels, and those tools/device_train.sh pack repacked (*.whl.tar.xz)
    rm -f .wpb/tensorstore-* .wpb/orbax_checkpoint-* .wpb/tensorboardx-* .wpb/stable_baselines3-* \
        .wpb/humanize-* .wpb/simplejson-* .wpb/aiofiles-*
    archive=.wpcache/${WARP/==/-}.tar.xz
    if [ ! -s "$archive" ]; then
        tmp=$(mktemp -d)
        python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
            --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_34_x86_64 \
            -d "$tmp/wheel" "$WARP"
        mkdir -p "$tmp/x" && (cd "$tmp/x" && python3 -m zipfile -e "$tmp"/wheel/*.whl .)
        tar --exclude=warp/bin/warp-clang.so --exclude=warp/tests --exclude=warp/examples \
            -C "$tmp/x" -cf - . | xz -9 -T0 > "$archive.tmp" && mv "$archive.tmp" "$archive"
        rm -rf "$tmp"
    fi
    # what travels besides the carried paths: tracked and untracked, not ignored, files
    tree=$(git ls-files -co --exclude-standard -z | xargs -0 -r stat -c %s 2>/dev/null \
        | awk '{s += $1} END {print s + 0}')
    room=$((LIMIT_BYTES - MARGIN_BYTES - tree))
    first=$((room - $(du -sb .wpb | cut -f1)))
    total=$(stat -c %s "$archive") sum=$(sha256sum "$archive" | cut -d' ' -f1)
    [ "$first" -gt 0 ] || { echo "no room for a piece beside the wheels: make the tree smaller" >&2; exit 2; }
    k=1 offset=0 size=$first
    while [ "$offset" -lt "$total" ]; do
        mkdir -p ".wp$k"
        dd if="$archive" of=".wp$k/p" bs=1M iflag=skip_bytes,count_bytes skip="$offset" \
            count="$size" status=none
        echo "$sum" > ".wp$k/sha256"
        offset=$((offset + size)) size=$room k=$((k + 1))
    done
    n=$((k - 1))
    echo "$n pieces for $((total / 1048576)) MiB (tree $((tree / 1048576)) MiB); device calls, back to back:"
    echo "  carry [\".wpb\", \".wp1\"]: bash tools/device_warp.sh stage 1"
    for k in $(seq 2 $((n - 1))); do echo "  carry [\".wp$k\"]: bash tools/device_warp.sh stage $k"; done
    echo "  carry [\".wp$n\"]: bash tools/device_warp.sh bench $n --backend-envs 8192 --backend-steps 500"
}

stage() {
    k=${1:?piece number}
    if compgen -G ".wpb/*.whl" > /dev/null; then
        python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
            --target "$site" .wpb/*.whl
    fi
    for t in .wpb/*.whl.tar.xz; do
        if [ -f "$t" ]; then
            python3 -c "import sys, tarfile; tarfile.open(sys.argv[1]).extractall(sys.argv[2])" "$t" "$site"
        fi
    done
    [ -f ".wp$k/p" ] || { echo "piece $k was not carried (carry .wp$k)" >&2; exit 2; }
    mkdir -p /tmp/pieces && cp ".wp$k/p" "/tmp/pieces/$k"
    nvidia-smi --query-gpu=name,driver_version --format=csv,noheader 2>/dev/null || true
}

bench() {
    n=${1:?number of pieces}; shift
    out=${OUT:?set by the device tool}
    stage "$n" > /dev/null
    [ -d "$site" ] || { echo "no $site: run stage 1 on this machine first" >&2; exit 2; }
    for k in $(seq 1 "$n"); do
        [ -f "/tmp/pieces/$k" ] || { echo "no piece $k on this machine: run stage $k first" >&2; exit 2; }
        cat "/tmp/pieces/$k"
    done > /tmp/warp.tar.xz
    echo "$(cat ".wp$n/sha256")  /tmp/warp.tar.xz" | sha256sum -c -
    mkdir -p /tmp/wsite
    python3 -c "import tarfile; tarfile.open('/tmp/warp.tar.xz').extractall('/tmp/wsite')"
    # JAX takes 75% of the card up front by default; Warp allocates beside it in the same process
    export PYTHONPATH=$PWD:$site:/tmp/wsite PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
    nvidia-smi --query-gpu=name,driver_version --format=csv,noheader > "$out/card.txt" 2>/dev/null || true
    # the backend section unless the arguments name sections (e.g. --sections backend backend_train)
    sections=(--sections backend)
    for a in "$@"; do [ "$a" = --sections ] && sections=(); done
    python3 -m locust_mjx.bench "${sections[@]}" --json "$out/backend.json" "$@" 2>&1 \
        | tee "$out/backend.log"
}

case $cmd in
    pack) pack ;;
    stage) stage "$@" ;;
    bench) bench "$@" ;;
    *) echo "unknown command $cmd: pack, stage K or bench N" >&2; exit 2 ;;
esac
