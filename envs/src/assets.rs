//! Paths of the MJCF files bundled in `envs/assets/`.
use std::path::PathBuf;

/// The `envs/assets` directory of this crate's source tree.
pub fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets")
}

/// `envs/assets/<name>`.
pub fn path(name: &str) -> PathBuf {
    dir().join(name)
}
