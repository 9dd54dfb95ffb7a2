# One rail_jax.sweep on the device tool's GPU, stopped by SIGINT (with a checkpoint) after
# SECONDS; every 20 s each member's metrics.jsonl is copied to $OUT/live/, so a call cut short
# still returns its curves:  bash experiments/infra/sweep_call.sh SECONDS KEY=VALUE ...
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl && export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 || exit
mkdir -p $OUT/live
nvidia-smi --query-gpu=name --format=csv,noheader > $OUT/card.txt
git log -1 --format=%H >> $OUT/card.txt 2>/dev/null
( while sleep 20; do for f in /tmp/sweep/member-*/metrics.jsonl; do [ -f "$f" ] && cp "$f" $OUT/live/$(basename $(dirname $f)).jsonl; done; done ) &
timeout -s INT "$1" python -m rail_jax.sweep out=/tmp/sweep checkpoint_every=100000 "${@:2}" > $OUT/log.txt 2>&1
echo rc=$?
for f in /tmp/sweep/member-*/metrics.jsonl; do cp "$f" $OUT/live/$(basename $(dirname $f)).jsonl; done
cp /tmp/sweep/*.json* $OUT/ 2>/dev/null; grep -v "^ *$" $OUT/log.txt | tail -15
