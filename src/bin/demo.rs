//! `cargo run --release --bin demo -- [runs/demo/default.toml] [--set k=v] [--spawn]`
fn main() {
    embodied::cli::experiment_main(
        env!("CARGO_BIN_NAME"),
        "Foundation demo: cart-pole and MountainCar rollouts in rerun, and a checkpointed model fit.",
        embodied::experiments::demo::run,
    )
}
