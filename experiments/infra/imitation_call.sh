# experiments/imitation.py on the device tool's GPU, for ENV with its sweep stopped after SECONDS:
#   bash experiments/infra/imitation_call.sh ENV SECONDS [KEY=VALUE ...]
# KEY=VALUE go to imitation.py after its defaults here (seeds=1 parts=members), so later ones win.
# The sweep (and parts=ppo's brax PPO, in its ppo/ folder) lives in /tmp/imitation-work/ENV, which
# stays while the machine is warm: a call cut short (its clock, or this script's time limit) is
# continued by the same call again. Every 20 s
# each member's metrics.jsonl is copied to $OUT/live/, so a cut call still returns its curves;
# the kept policies come back as $OUT/ENV-policies.tgz (orbax's folders are too deep for $OUT).
# The results and policies live in /tmp/imitation-work/ENV-results, started from the committed
# experiments/results/imitation/ENV.json and ENV/ on a fresh machine, so parts=evaluate, single
# or ppo add to what an earlier call (on this machine, or committed) left.
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null \
  && export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 || exit
mkdir -p /tmp/w $OUT/live; export TMPDIR=/tmp/w
work=/tmp/imitation-work/$1 results=/tmp/imitation-work/$1-results
# the results of an earlier call on this warm machine, else the committed ones
if [ ! -d $results ]; then
  mkdir -p $results
  [ -f experiments/results/imitation/$1.json ] && cp experiments/results/imitation/$1.json $results/
  [ -d experiments/results/imitation/$1 ] && cp -r experiments/results/imitation/$1 $results/
fi
nvidia-smi --query-gpu=name --format=csv,noheader > $OUT/card.txt
( while sleep 20; do for f in $work/sweep/member-*/metrics.jsonl; do [ -f "$f" ] && cp "$f" $OUT/live/$(basename $(dirname $f)).jsonl; done; done ) &
timeout -s INT 570 python experiments/imitation.py env=$1 seeds=1 parts=members max_seconds=$2 \
  out=$results work=$work "${@:3}" > $OUT/log.txt 2>&1
echo rc=$?
mkdir -p $OUT/imitation; cp $results/$1.json $results/$1.png $OUT/imitation/ 2>/dev/null
[ -d $results/$1 ] && tar czf $OUT/$1-policies.tgz -C $results $1
grep -v "^ *$" $OUT/log.txt | grep -v "^it " | tail -20; grep "^it " $OUT/log.txt | awk 'NR % 50 == 25' | tail -10
