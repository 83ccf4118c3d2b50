# The two commands of the README. Both run scripts/setup.sh first (idempotent: MuJoCo's
# library and the rerun viewer into .deps/), so a fresh machine needs nothing by hand.
.PHONY: run test setup bench blueprints

setup:
	bash scripts/setup.sh

# The main job on its default config.
run: setup
	cargo run --release --bin demo

# Every test of the workspace.
test: setup
	cargo test --workspace

bench: setup
	cargo run --release --bin bench_backends

blueprints: setup
	cargo run --release --bin embodied -- blueprints
