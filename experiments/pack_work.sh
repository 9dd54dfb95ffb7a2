#!/usr/bin/env bash
# An evaluation pack (experiments/eval_pack.py) of checkpoints STEPS of the work directory WORK
# as PREFIX.tgz.00, .01, ..., each under the 16 MiB a file that comes back from a device call;
# they unpack (cat them into tar xz where WORK is relative to) as WORK itself:
#
#   bash experiments/pack_work.sh runs/reproduce-walker2d-40seeds 450 DIR/0-pack-450
#
# Packs of one work directory unpack into one: the later one's logs and sweep.json win.
set -eu -o pipefail
work=$1 steps=$2 prefix=$3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"${PYTHON:-python3}" "$(dirname "$0")"/eval_pack.py work="$work" steps="$steps" out="$tmp/pack"
tar czf - -C "$tmp/pack" --transform "s|^\.|$work|" . | split -b 15M -d - "$prefix.tgz."
