#!/bin/bash
# Interleaved rounds: old (pinned, before the tanh) vs new bench_updates vs JAX, at 2x256 and 2x64.
cd /work/main
OLD=$HOME/.cache/embodied/pinned-2026-12-25/bench_updates
NEW=$HOME/.cache/embodied/target/release/bench_updates
JAX=".deps/jax-venv/bin/python scripts/bench_jax_reference.py"
OUT=/tmp/bench_out; mkdir -p $OUT
PIDS=$(pgrep -f "pinned-2026-12-25/(bbac|bbo_eval) |release/apes bc" | tr '\n' ' ')
echo "pausing $PIDS"; kill -STOP $PIDS
trap "kill -CONT $PIDS" EXIT
for round in 1 2 3; do
  for h in 256 64; do
    if [ $((round % 2)) = 1 ]; then order="old new"; else order="new old"; fi
    for which in $order; do
      B=$OLD; [ $which = new ] && B=$NEW
      $B --secs 3 --hidden $h,$h | sed "s/^/{\"tag\":\"$which\",\"round\":$round,\"h\":$h} /" >> $OUT/${ROUNDS:-rounds}.txt
    done
    $JAX --secs 3 --hidden $h 2>/dev/null | sed "s/^/{\"tag\":\"jax\",\"round\":$round,\"h\":$h} /" >> $OUT/${ROUNDS:-rounds}.txt
  done
done
echo finished
