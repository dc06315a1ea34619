#!/usr/bin/env bash
# Small runs of every env's experiment, two certificates and a sweep, for a before/after
# comparison of a refactor (issue 26): run it on both commits, then
#   python scripts/compare_results.py BEFORE_DIR AFTER_DIR
# usage: scripts/behaviour_baseline.sh OUT_DIR [MNIST_ROOT]   (venv active, from the repo root)
# MNIST_ROOT should be the same absolute path for both runs: the MNIST config hash covers it.
set -u
OUT=$1; MNIST=${2:-tests/data/mnist}; mkdir -p "$OUT"
C="nice -n 10 python -m cil_torchrl.cli"
T="--logger none --no-progress"
run() { name=$1; shift; echo "== $name"; $C "$@" --out "$OUT/$name" $T > "$OUT/$name.log" 2>&1 || echo "FAILED $name rc=$?"; }
runc() { name=$1; shift; echo "== $name"; $C "$@" --out "$OUT/$name" --no-progress > "$OUT/$name.log" 2>&1 || echo "FAILED $name rc=$?"; }
S="--episodes 8 --eval-episodes 8 --seeds 2 --num-envs 4 --epochs 2"
run ssh experiment single-step-highway --episodes 16 --eval-episodes 16 --seeds 2 --num-envs 4 --epochs 2
run highway experiment highway --horizon 4 $S
run highway-mdp experiment highway-mdp --horizon 4 $S
run highway-gru experiment highway --horizon 4 $S --imitator gru --view identified
run racetrack experiment racetrack --horizon 3 --episodes 4 --eval-episodes 4 --seeds 2 --num-envs 2 --epochs 2
run lunar experiment lunar-lander --horizon 6 $S --window 1
run lunarc experiment lunar-lander-continuous --horizon 6 $S --window 1
run copycat experiment copycat --horizon 4 $S
run merge experiment merge --horizon 3 --episodes 4 --eval-episodes 4 --seeds 1 --num-envs 2 --epochs 1 --window 1
run roundabout experiment roundabout --horizon 3 --episodes 4 --eval-episodes 4 --seeds 1 --num-envs 2 --epochs 1 --window 1
run mnist experiment mnist --mnist-root "$MNIST" --episodes 400 --eval-episodes 200 --seeds 2
runc cert-highway certify highway --horizon 4 --episodes 32 --eval-episodes 32 --num-envs 8
runc cert-ssh certify single-step-highway --episodes 32 --eval-episodes 32 --num-envs 8
run sweep sweep --envs highway,copycat --strengths 0,1 --horizon 3 --episodes 8 --eval-episodes 8 --seeds 2 --num-envs 4 --epochs 2 --max-concurrent 2
echo done
