#!/usr/bin/env bash
# Training runs side by side on one GPU of the device tool, in one call of at most SECONDS:
#
#   bash experiments/infra/side_by_side.sh SECONDS NAME "KEY=VALUE ..." [NAME "KEY=VALUE ..." ...]
#
# Each NAME trains GAIL (lambda_cvar=0 unless its KEY=VALUEs say otherwise) in /tmp/runs/NAME and
# is stopped by SIGINT, with a checkpoint, SECONDS after the call began. A NAME whose directory
# holds a checkpoint already (an earlier call on the same warm machine) is resumed instead, with
# the same KEY=VALUEs (iterations=, say). Every 30 s $OUT/runs.tgz is packed anew with each run's
# log and metrics.jsonl, so a call cut short still returns what its runs logged; timeline.txt
# says when each started and ended.
set -u
END=$(( $1 - SECONDS )); shift
O=/tmp/side_by_side; mkdir -p "$O" /tmp/runs
nvidia-smi --query-gpu=name --format=csv,noheader >> "$O/gpu.txt" 2>&1
git log -1 --format=%H >> "$O/gpu.txt" 2>&1
pack() { tar czhf "$OUT/runs.tgz.tmp" -C "$O" . 2>/dev/null && mv "$OUT/runs.tgz.tmp" "$OUT/runs.tgz"; }
( while sleep 30; do pack; done ) &
PACKER=$!
run() {
    local name=$1 args=$2 dir=/tmp/runs/$1
    echo "$SECONDS start $name $args" >> "$O/timeline.txt"
    if [ -d "$dir/checkpoints" ]; then
        # shellcheck disable=SC2086
        timeout -s INT "$END" python -m rail_jax.train resume="$dir" $args >> "$O/$name.log" 2>&1
    else
        # shellcheck disable=SC2086
        timeout -s INT "$END" python -m rail_jax.train lambda_cvar=0 checkpoint_every=100000 \
            out="$dir" $args >> "$O/$name.log" 2>&1
    fi
    echo "$SECONDS end $name rc=$?" >> "$O/timeline.txt"
}
RUNS=()
while [ $# -ge 2 ]; do
    run "$1" "$2" &
    RUNS+=($!)
    ln -sf "/tmp/runs/$1/metrics.jsonl" "$O/$1.jsonl"
    shift 2
done
wait "${RUNS[@]}"
kill $PACKER
pack
