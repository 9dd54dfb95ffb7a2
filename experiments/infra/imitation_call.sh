# experiments/imitation.py on the device tool's GPU, for ENV with its sweep stopped after SECONDS;
# every 20 s each member's metrics.jsonl is copied to $OUT/live/, so a call cut short still
# returns its curves:  bash experiments/infra/imitation_call.sh ENV SECONDS [KEY=VALUE ...]
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl && export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 || exit
mkdir -p /tmp/w $OUT/live; export TMPDIR=/tmp/w
nvidia-smi --query-gpu=name --format=csv,noheader > $OUT/card.txt
( while sleep 20; do for f in /tmp/w/*/sweep/member-*/metrics.jsonl; do [ -f "$f" ] && cp "$f" $OUT/live/$(basename $(dirname $f)).jsonl; done; done ) &
timeout -s INT 585 python experiments/imitation.py env=$1 seeds=1 parts=members max_seconds=$2 out=$OUT/imitation "${@:3}" > $OUT/log.txt 2>&1
echo rc=$?; grep -v "^ *$" $OUT/log.txt | tail -40
