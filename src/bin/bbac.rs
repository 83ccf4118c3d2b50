//! `cargo run --release --bin bbac -- [runs/bbac/mountaincar.toml] [--set algo=sac] [--set k=v]`
fn main() {
    embodied::cli::experiment_main(
        env!("CARGO_BIN_NAME"),
        "Deep exploration on sparse rewards: RP-BBAC, BAC, SAC, SAC* and SAC+ICM (thesis §3.6.2).",
        embodied::experiments::bbac::run,
    )
}
