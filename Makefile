# The two commands of the README. Both run scripts/setup.sh first (idempotent: MuJoCo's
# library and the rerun viewer into .deps/), so a fresh machine needs nothing by hand.
.PHONY: run demo test setup bench bench-track bench-updates blueprints

setup:
	bash scripts/setup.sh

# The main job on its default config: iLQG tracks the first seconds of the shared walk clip.
run: setup
	cargo run --release --bin track

demo: setup
	cargo run --release --bin demo

# Every test of the workspace.
test: setup
	cargo test --workspace

bench: setup
	cargo run --release --bin bench_backends

bench-updates: setup
	cargo run --release --bin bench_updates

bench-track: setup
	cargo run --release --bin bench_track

blueprints: setup
	cargo run --release --bin embodied -- blueprints
