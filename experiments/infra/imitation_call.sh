# experiments/imitation.py on the device tool's GPU, for ENV with its sweep stopped after SECONDS:
#   bash experiments/infra/imitation_call.sh ENV SECONDS [KEY=VALUE ...]
# KEY=VALUE go to imitation.py after its defaults here (seeds=1 parts=members), so later ones win.
# The sweep lives in /tmp/imitation-work/ENV, which stays while the machine is warm: a call cut
# short (its clock, or this script's time limit) is continued by the same call again. Every 20 s
# each member's metrics.jsonl is copied to $OUT/live/, so a cut call still returns its curves;
# the kept policies come back as $OUT/ENV-policies.tgz (orbax's folders are too deep for $OUT).
# A results file from an earlier call, under experiments/results/imitation/, is copied in first
# (with its policies when the call does not train), so parts=evaluate, single or ppo add to it.
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl 2>/dev/null \
  && export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 || exit
mkdir -p /tmp/w $OUT/live $OUT/imitation; export TMPDIR=/tmp/w
work=/tmp/imitation-work/$1
[ -f experiments/results/imitation/$1.json ] && cp experiments/results/imitation/$1.json $OUT/imitation/
parts=members; for a in "${@:3}"; do case $a in parts=*) parts=${a#parts=};; esac; done
# the policies too, for a call that evaluates them without training them again
case ,$parts, in *,members,*) ;; *) [ -d experiments/results/imitation/$1 ] && cp -r experiments/results/imitation/$1 $OUT/imitation/;; esac
nvidia-smi --query-gpu=name --format=csv,noheader > $OUT/card.txt
( while sleep 20; do for f in $work/sweep/member-*/metrics.jsonl; do [ -f "$f" ] && cp "$f" $OUT/live/$(basename $(dirname $f)).jsonl; done; done ) &
timeout -s INT 570 python experiments/imitation.py env=$1 seeds=1 parts=members max_seconds=$2 \
  out=$OUT/imitation work=$work "${@:3}" > $OUT/log.txt 2>&1
echo rc=$?
[ -d $OUT/imitation/$1 ] && tar czf $OUT/$1-policies.tgz -C $OUT/imitation $1 && rm -rf $OUT/imitation/$1
grep -v "^ *$" $OUT/log.txt | grep -v "^it " | tail -20; grep "^it " $OUT/log.txt | awk 'NR % 50 == 1' | tail -10
