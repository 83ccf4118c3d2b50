#!/usr/bin/env bash
# `make screenshots`: a short run of every experiment, then its recording opened headless in
# the rerun viewer at a laptop's size with the experiment's own layout, saved as
# runs/out/screenshots/<name>.png (issue 32). The runs are small versions of the shipped
# configs (a few seconds to a minute each); what they show is the layout, not a result.
# Needs the viewer and a Vulkan driver (scripts/setup.sh installs both where it can).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${SCREENSHOTS_OUT:-runs/out/screenshots}
SIZE=${SCREENSHOTS_SIZE:-1400x900}
MOTIONS=${EMBODIED_MOTIONS:-../shared/motions/cmu}
RERUN=${EMBODIED_RERUN:-.deps/venv/bin/rerun}
command -v "$RERUN" >/dev/null || { echo "screenshots: no rerun viewer at $RERUN (run scripts/setup.sh)" >&2; exit 2; }
cargo build --release --bin demo --bin track --bin bbac --bin bbo_eval --bin apes
BIN=${CARGO_TARGET_DIR:-target}/release
mkdir -p "$OUT"

# NAME RUN_DIR: the run's recording, headless, to $OUT/NAME.png
shot() {
    local name=$1 dir=$2
    # RUST_LOG=error: the viewer's notices (software renderer, gRPC port) would cover the top
    # right views as notification toasts
    RUST_LOG=error "$RERUN" --headless "$dir/recording.rrd" --screenshot-to "$OUT/$name.png" \
        --window-size "$SIZE" >"$OUT/$name.viewer.log" 2>&1 \
        || { echo "screenshots: the viewer failed on $dir (see $OUT/$name.viewer.log)" >&2; exit 1; }
    echo "$OUT/$name.png"
}
# NAME BIN ARGS...: a fresh run into $OUT/runs/NAME
fresh() {
    local name=$1 bin=$2
    shift 2
    rm -rf "$OUT/runs/$name"
    "$BIN/$bin" "$@" --out "$OUT/runs/$name" >"$OUT/$name.run.log" 2>&1 \
        || { echo "screenshots: $bin $* failed (see $OUT/$name.run.log)" >&2; exit 1; }
}

fresh demo demo --set rollout.cartpole_steps=200 --set rollout.mountaincar_steps=200 \
    --set model.steps=1000 --set model.eval_every=50
shot demo "$OUT/runs/demo"

if [ -d "$MOTIONS" ]; then
    fresh track track --motion "$MOTIONS/CMU-CMU-137-137_40_poses.xml" --seconds 1
    shot track "$OUT/runs/track"
    fresh track_eval track --eval "$MOTIONS" --seconds 0.3
    shot track_eval "$OUT/runs/track_eval"
else
    echo "screenshots: no motion clips at $MOTIONS: track skipped (set EMBODIED_MOTIONS)" >&2
fi

fresh bbac bbac runs/bbac/mountaincar.toml --set 'seeds=[0]' --set train.total_steps=3000 \
    --set train.learning_starts=500 --set train.eval_every=1000 --set diagnostics.every=1500 \
    --set train.checkpoint_every=3000
shot bbac "$OUT/runs/bbac"

fresh bbo_eval bbo_eval runs/bbo/mountaincar.toml --set seeds=2 --set steps=2000 \
    --set eval_every=200 --set task.transitions=5000 --set task.mc_rollouts=2
shot bbo_eval "$OUT/runs/bbo_eval"

bc=(--set 'seeds=[0]' --set 'priors=["apes", "h1"]' --set 'model.hidden=[64, 64]'
    --set bc.episodes=200 --set bc.warmup_episodes=16 --set schedule.eval_episodes=8
    --set schedule.log_every=20 --set schedule.checkpoint_every=200)
# a smaller mask penalty than the thesis' so that 200 episodes already keep some mask cells
fresh apes_bc apes bc runs/apes/corridor_bc.toml "${bc[@]}" --set bc.alpha_m=0.001
shot apes_bc "$OUT/runs/apes_bc"
fresh apes_bc_cubestack apes bc runs/apes/cubestack_bc.toml "${bc[@]}"
shot apes_bc_cubestack "$OUT/runs/apes_bc_cubestack"
fresh apes_transfer apes transfer runs/apes/corridor_semisparse4.toml \
    --set "prior=\"$OUT/runs/apes_bc/priors/apes\"" --set 'variant="apes"' --set 'seeds=[0]' \
    --set 'model.hidden=[64, 64]' \
    --set schedule.env_steps=3000 --set schedule.warmup_episodes=16 --set schedule.eval_every=10 \
    --set schedule.checkpoint_every=3000
shot apes_transfer "$OUT/runs/apes_transfer"
