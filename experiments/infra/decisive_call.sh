# One batch of issue 78's decisive test (experiments/preregistered/decisive-rail-variants.md)
# on the device tool's GPU, for at most SECONDS of training in this call:
#
#   bash experiments/infra/decisive_call.sh TASK SEED SEEDS SECONDS [KEY=VALUE ...]
#
# trains seeds SEED..SEED+SEEDS-1 (GAIL, rail-paper, rail-authors) in /tmp/decisive/TASK-sSEED,
# going on from there when an earlier call on the same warm machine left checkpoints; once
# trained, evaluates and leaves the batch's table.json, table.md, returns.npz, curves.npz and
# figures in $OUT/TASK-sSEED/, for experiments/results/decisive/. until=N among the KEY=VALUEs
# stops at iteration N instead (the evaluation window trains in one call).
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl && export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 || exit
case $1 in humanoid) every=50 ;; *) every=25 ;; esac
name=$1-s$2
mkdir -p $OUT/$name
nvidia-smi --query-gpu=name --format=csv,noheader > $OUT/card.txt
timeout -s INT 560 python experiments/reproduce.py env=$1 seed=$2 seeds=$3 variants=paper,authors \
    many=2000 last=3 checkpoint_every=$every max_seconds=$4 work=/tmp/decisive/$name \
    out=$OUT/$name "${@:5}" > $OUT/log.txt 2>&1
echo rc=$?
grep -v "^ *$" $OUT/log.txt | grep -v "Waiting for previous save" | tail -20
