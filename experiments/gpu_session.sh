#!/usr/bin/env bash
# One device call's worth of GPU work, inside a wall-clock budget, everything it makes under $OUT.
#
#   BUDGET=570 BENCH="hopper:4096:ppo,phases hopper:256:sweep humanoid:4096" \
#       EXPERTS="hopper walker2d" REPRODUCE="env=hopper seeds=3 ..." bash experiments/gpu_session.sh
#
# BENCH items are ENV:NUM_ENVS[:PARTS]: rail_jax.bench measures raw simulation and training,
# and the comma-separated PARTS add brax's PPO (ppo), the phase split (phases) and the
# 16-member sweep (sweep). EXPERTS train (or resume, where runs/expert-ENV was carried in)
# `rail_jax.expert` in the time left, shared evenly; each ends as $OUT/expert-ENV.tgz holding its
# last checkpoint (and its best evaluation's), expert.json and metrics, so the next call can carry runs/ and go on.
# EVALS (default 50) is brax's number of evaluations over what is left of the run: HalfCheetah's
# (128 episodes of 1,000 steps, about 6 s on an H100) cost twice its training at 50 over 11M steps.
# REPRODUCE runs experiments/reproduce.py with those arguments (';' between runs) in the time left (max_seconds set
# to fit); $OUT/NAME.tgz.00, .01, ... (cat them into tar xz) hold its work directory NAME (work=,
# default runs/reproduce-ENV; carry it to go on) with each member's latest checkpoint, and
# $OUT/NAME-results.tgz, once it has finished, its results (out=, default experiments/results/ENV).
# XLA's compiled programs persist in runs/jax-cache, which comes back as $OUT/jax-cache.tgz (where
# fewer than the 8 files a call brings back are there already): carry
# it to the next call on the same card and its first iteration skips the compile (in each call
# Hopper's sweep took 36-62 s over its first iteration against 2.1 s a later one; on the CPU a
# cached Reacher run's first iteration took 10 s instead of 28).
# Needs: the wheels in .whl (see README, GPU), or in WHEELS, COMMIT set to the commit that was sent.
# PARTS=DIR unpacks the work directory parts committed there (experiments/results/reproduce-runs/).
# PACK=STEPS also returns those checkpoints of each run as an evaluation pack (see below), in
# PACK_SECONDS (default 120) kept from the reproduce's limit; with
# evaluate=false in REPRODUCE, a call that trains a batch's window leaves its evaluation to the next.
set -u
start=$(date +%s)
BUDGET=${BUDGET:-570}
left() { echo $((BUDGET - ($(date +%s) - start))); }

python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site "${WHEELS:-.whl}"/*.whl || exit
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_MEM_FRACTION=.95 \
    JAX_COMPILATION_CACHE_DIR=$PWD/runs/jax-cache
# a work directory carried as the parts it came back in (runs/carry/NAME.tgz.00, ...), which
# travel in less of the 64 MiB than its files, or committed as parts in the folder PARTS names
# (only on a cold machine: a warm one's runs/ is newer)
for p in runs/carry/*.tgz.00 ${PARTS:+"$PARTS"/*.tgz.00}; do [[ -e $p ]] && { cat "${p%.00}".* | tar xz; }; done
rm -rf runs/carry  # a warm machine keeps it, and a later call must not unpack it again
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader

for item in ${BENCH:-}; do
    IFS=: read -r env b parts <<<"$item"
    args="env=$env num_envs=$b out=$OUT/bench-$env.json"
    [[ ,$parts, == *,ppo,* ]] || args+=" ppo=false"
    [[ ,$parts, == *,phases,* ]] || args+=" phases=false"
    [[ ,$parts, == *,sweep,* ]] || args+=" sweep_members=0"
    t=$(( $(left) - 10 ))
    ((t > 60)) || { echo "skip bench $item: ${t}s left"; continue; }
    echo "== bench $args (limit ${t}s)"
    timeout "$t" python3 -m rail_jax.bench $args
done

set -- ${EXPERTS:-}
n=$#
for env in "$@"; do
    share=$(( ($(left) - 30) / n ))
    n=$((n - 1))
    ((share > 90)) || { echo "skip expert $env: ${share}s left"; continue; }
    # EVALS evaluations (checkpoints) over what is left: with 50, one every 1-2M steps, so the
    # command stops soon after max_seconds.
    echo "== expert $env (max_seconds $((share - 75)), limit ${share}s)"
    timeout "$share" python3 -m rail_jax.expert env="$env" out=runs/expert-"$env" num_evals="${EVALS:-50}" \
        max_seconds=$((share - 75))
    d=runs/expert-$env
    last=$(ls -d "$d"/checkpoints/[0-9]*[0-9] 2>/dev/null | sort | tail -1)
    # the best evaluation's checkpoint too: brax's PPO can collapse late (Reacher did at 40.6M)
    best=$(python3 -c "import json,sys; r=[json.loads(l) for l in open(sys.argv[1])]; \
print('%s/checkpoints/%012d' % (sys.argv[2], max(r, key=lambda x: x['eval/episode_reward'])['env_steps']) if r else '')" \
        "$d/metrics.jsonl" "$d" 2>/dev/null)
    [[ -n $best && -d $best && $best != "$last" ]] || best=
    tar czf "$OUT/expert-$env.tgz" $(find "$d" -maxdepth 1 -type f) ${last:+"$last"} ${best:+"$best"}
done
# REPRODUCE may hold several runs separated by ';', taken in turn, each in the time left
IFS=';' read -ra runs <<<"${REPRODUCE:-}"
for run in "${runs[@]}"; do
    [[ -n ${run// /} ]] || continue
    env=$(sed -n 's/.*\benv=\([a-z0-9]*\).*/\1/p' <<<"$run")
    # the run's own work= and out=, else reproduce.py's defaults: a tgz holding another run's
    # directory would leave this one's checkpoints on the device
    work=$(sed -n 's/.*\bwork=\([^ ]*\).*/\1/p' <<<"$run")
    work=${work:-runs/reproduce-$env}
    res=$(sed -n 's/.*\bout=\([^ ]*\).*/\1/p' <<<"$run")
    res=${res:-experiments/results/$env}
    # members that lag behind the others (a command killed mid-save) train to their iteration
    # first, or the sweep cannot resume (22 iterations of 54 Hopper members: about 35 s on an
    # H200 at the 80-member rate, plus a compile of about 50); it may take all but the packing's
    # time, since the reproduce cannot start without it
    [[ -f $work/sweep.json ]] && (( $(left) > 150 )) &&
        timeout $(( $(left) - 40 )) python3 experiments/catch_up.py work="$work"
    # a recipe's demonstrations (Humanoid's) are sampled first, in a process of their own with
    # XLA's deterministic GPU ops: without them two samplings on one H200 differed from the
    # first physics step on (session 66), and every cold call samples anew
    XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_deterministic_ops=true" timeout $(( $(left) - 60 )) \
        python3 -c "import sys; from rail_jax import demos; demos.shipped_path(sys.argv[1])" "$env"
    # what follows it needs time too: with PACK, PACK_SECONDS (default 120) for the pack and the
    # parts (in session 67 a cold call's pack of three checkpoints of 80 Reacher members did not
    # come back in the 80 s its reproduce left)
    after=20
    [[ -n ${PACK:-} ]] && after=$((after + ${PACK_SECONDS:-120}))
    t=$(( $(left) - after ))
    if ((t > 200)); then
        # training stops at max_seconds; evaluation (50 and 10,000 episodes per agent) needs
        # the rest, EVAL_RESERVE seconds (default 150). A call that only trains still needs the
        # start before training (27 s for 80 Hopper members on an H200) and the last save (80
        # members: 17-26 s there), or it is killed mid-save.
        r=${EVAL_RESERVE:-150}
        echo "== reproduce $run (max_seconds $((t - r)), limit ${t}s, at $(( $(date +%s) - start ))s)"
        timeout "$t" python3 experiments/reproduce.py $run max_seconds=$((t - r))
    else
        echo "skip reproduce $run: ${t}s left"
    fi
    # demonstrations sampled on this card from a shipped recipe (Humanoid's 190 MB do not
    # travel) may round differently on another: the digest of their arrays says which ones each
    # call used (the file's SHA-256 also covers the checkout's path in its metadata)
    python3 - <<'PY' | grep '^demos ' | tee -a "$OUT/demos-sha256.txt"
import hashlib, json, numpy as np
from rail_jax.demos import cache_dir, digest
for p in sorted((cache_dir() / "demos").glob("*.npz")):
    with np.load(p) as f:
        expert = json.loads(str(f["meta"])).get("expert")
    print("demos", p.name, "arrays", digest(p), "file", hashlib.sha256(p.read_bytes()).hexdigest(),
          "expert", expert)
PY
    name=$(basename "$work")
    [[ -d $work ]] || continue
    [[ -d $res ]] && tar czf "$OUT/$name-results.tgz" "$res"
    # PACK=450,475,500: those checkpoints of every member as an evaluation pack (eval_pack.py),
    # $OUT/NAME-pack.tgz.00, ..., which unpacks as the work directory: a large batch's window
    # (80 Walker2d members: 3 x 27 MB) does not come back otherwise, and the machine that
    # trained it is gone before the next call (one checkpoint of 80 members: 26 s on the 2-core CPU).
    # It comes first: the evaluation needs it, and only more training would need the parts. The
    # window's first checkpoint, which the carried parts already hold, is better packed
    # beforehand on the CPU (experiments/pack_work.sh): PACK=475,500 then saves the call its time.
    echo "== pack and parts of $work (at $(( $(date +%s) - start ))s)"
    [[ -n ${PACK:-} ]] && bash experiments/pack_work.sh "$work" "$PACK" "$OUT/$name-pack"
    # the work directory with the latest KEEP (default 1) checkpoints that every member holds,
    # cut under the 16 MiB a file that comes back (80 Hopper members hold about 26 MB a
    # checkpoint): a command killed while saving leaves some members one checkpoint ahead, and
    # their latest alone would leave no iteration to resume all of them from
    # (a catch-up killed midway leaves its own folder, whose members are not the sweep's); with
    # no common iteration at all, every checkpoint goes, so that nothing trained is lost
    cs=$(find "$work" -path "$work/catch-up" -prune -o -type d -name checkpoints -print)
    s=$(for c in $cs; do ls "$c" | grep -E '^[0-9]+$' | sort -u; done | sort -n | uniq -c |
        awk -v n="$(wc -w <<<"$cs")" '$1 == n {print $2}' | tail -"${KEEP:-1}")
    [[ -n $s ]] || s=$(for c in $cs; do ls "$c" | grep -E '^[0-9]+$'; done | sort -u)
    { find "$work" -path "$work/catch-up" -prune -o -path '*/checkpoints' -prune -o -type f -print
      for c in $cs; do for i in $s; do [[ -d $c/$i ]] && find "$c/$i" -type f; done; done; } >/tmp/work-files
    tar czf - -T /tmp/work-files | split -b 15M -d - "$OUT/$name.tgz."
done
# a call brings back at most 8 files from $OUT: the compile cache, a saving only, gives way to
# what was made (session 69: results, a pack in 2 parts and the work directory in 3 left the
# last part behind)
files() { find "$OUT" -maxdepth 1 -type f | wc -l; }
if [[ -d runs/jax-cache ]]; then
    if (($(files) < 8)); then tar czf "$OUT/jax-cache.tgz" runs/jax-cache
    else echo "jax-cache.tgz left out: $(files) files under \$OUT already"; fi
fi
(($(files) <= 8)) || echo "warning: $(files) files under \$OUT; a call brings back 8"
echo "== done in $(( $(date +%s) - start ))s"
