# The two commands of the README. Both run scripts/setup.sh first (idempotent: MuJoCo's
# library and the rerun viewer into .deps/), so a fresh machine needs nothing by hand.
.PHONY: run demo test setup bench bench-track bench-updates bench-jax blueprints screenshots

setup:
	bash scripts/setup.sh

# The main job on its default config: iLQG tracks the first seconds of the shared walk clip.
run: setup
	cargo run --release --bin track

demo: setup
	cargo run --release --bin demo

# Every test of the workspace. A one-node Slurm (scripts/slurm_local.sh: Debian's slurm-wlm and
# munge) runs for the sweep tests and is stopped afterwards, whether the tests pass or not; where
# it cannot be installed, those tests print SKIPPED and pass.
test: setup
	bash scripts/slurm_local.sh start || test $$? -eq 77
	status=0; cargo test --workspace || status=$$?; bash scripts/slurm_local.sh stop; exit $$status

bench: setup
	cargo run --release --bin bench_backends

bench-updates: setup
	cargo run --release --bin bench_updates

# The JAX reference of bench-updates, to run side by side on the same machine (issue 4);
# JAX_ARGS="--hidden 64" for other sizes.
# JAX 0.10 + optax from PyPI into .deps/jax-venv.
JAX_VENV := .deps/jax-venv
bench-jax:
	test -x $(JAX_VENV)/bin/python || python3 -m venv $(JAX_VENV)
	$(JAX_VENV)/bin/pip install --quiet "jax[cpu]==0.10.2" "optax==0.2.9"
	$(JAX_VENV)/bin/python scripts/bench_jax_reference.py $(JAX_ARGS)

bench-track: setup
	cargo run --release --bin bench_track

blueprints: setup
	cargo run --release --bin embodied -- blueprints

# A short run of every experiment and a headless screenshot of its recording in its own layout
# (issue 32): runs/out/screenshots/<experiment>.png. Needs Mesa's Vulkan driver (setup installs it
# where apt can).
screenshots: setup
	bash scripts/screenshots.sh
