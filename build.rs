//! Embeds MuJoCo's library directory as an rpath so the binaries and tests of embodied and envs (whose Cargo.toml names this file) run without LD_LIBRARY_PATH.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    match std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        Ok(dir) => println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}"),
        Err(_) => println!("cargo::warning=MUJOCO_DYNAMIC_LINK_DIR is unset: run scripts/setup.sh (or `make test`) first"),
    }
}
