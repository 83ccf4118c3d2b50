//! `cargo run --release --bin bbo_eval -- runs/bbo/<task>.toml [--set k=v] [--spawn]`
fn main() {
    embodied::cli::experiment_main(
        env!("CARGO_BIN_NAME"),
        "BBO policy evaluation: gradient/direct BBO against TD(0), TDC and GTD2 (thesis §3.6.1).",
        embodied::experiments::bbo_eval::run,
    )
}
