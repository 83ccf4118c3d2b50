//! Run configurations: TOML files in `runs/` deserialised into typed structs
//! (`#[serde(deny_unknown_fields)]`), with `--set section.key=value` overrides from the CLI and
//! range checks. Every error names the file, the key and the expected form.
use std::fmt::Display;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Serialize;

/// A configuration error: what the user must fix, and where.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("config {path}: cannot be read: {reason}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        reason: String,
    },
    /// The file is not valid TOML.
    #[error("config {path}: not valid TOML: {message}")]
    Syntax {
        /// File.
        path: PathBuf,
        /// Parser message (with line and column).
        message: String,
    },
    /// A `--set` argument is malformed.
    #[error("--set {arg}: {message} (expected KEY=VALUE, e.g. --set train.lr=3e-4)")]
    Override {
        /// The argument.
        arg: String,
        /// What is wrong.
        message: String,
    },
    /// A key has the wrong type or is unknown.
    #[error("config {path}: key `{key}`: {message}")]
    Field {
        /// File.
        path: PathBuf,
        /// Dotted key path.
        key: String,
        /// What was expected.
        message: String,
    },
    /// A value is outside its allowed range.
    #[error("config {path}: key `{key}` = {value}: expected {expected}")]
    Range {
        /// File.
        path: PathBuf,
        /// Dotted key path.
        key: String,
        /// The value given.
        value: String,
        /// The allowed range.
        expected: String,
    },
}

/// Range checks of a config, run after deserialisation.
pub trait Validate {
    /// Reports every out-of-range value to `c`.
    fn validate(&self, c: &mut Checks);
}

/// Collects range violations as `(key, value, expected)`.
#[derive(Default, Debug)]
pub struct Checks {
    errors: Vec<(String, String, String)>,
}

impl Checks {
    /// Requires `lo <= v <= hi`.
    pub fn range<T: PartialOrd + Display>(&mut self, key: &str, v: T, lo: T, hi: T) {
        if !(v >= lo && v <= hi) {
            self.errors.push((
                key.into(),
                v.to_string(),
                format!("a value in [{lo}, {hi}]"),
            ));
        }
    }
    /// Requires `v > 0` (and finite, for floats).
    pub fn positive(&mut self, key: &str, v: f64) {
        if !(v > 0.0 && v.is_finite()) {
            self.errors
                .push((key.into(), v.to_string(), "a finite number > 0".into()));
        }
    }
    /// Requires `v >= 0` and finite.
    pub fn non_negative(&mut self, key: &str, v: f64) {
        if !(v >= 0.0 && v.is_finite()) {
            self.errors
                .push((key.into(), v.to_string(), "a finite number >= 0".into()));
        }
    }
    /// Requires an integer `v >= 1`.
    pub fn at_least_one(&mut self, key: &str, v: usize) {
        if v < 1 {
            self.errors
                .push((key.into(), v.to_string(), "an integer >= 1".into()));
        }
    }
    /// Requires a non-empty list of layer widths, each in `[1, 8192]`.
    pub fn widths(&mut self, key: &str, v: &[usize]) {
        self.require(
            !v.is_empty() && v.iter().all(|&h| (1..=8192).contains(&h)),
            key,
            format!("{v:?}"),
            "a non-empty list of widths in [1, 8192]",
        );
    }
    /// Requires `cond`, else reports `expected`.
    pub fn require(&mut self, cond: bool, key: &str, value: impl Display, expected: &str) {
        if !cond {
            self.errors
                .push((key.into(), value.to_string(), expected.into()));
        }
    }
    /// Prefixes later keys with `section.` while `f` runs (for nested sections).
    pub fn section(&mut self, section: &str, f: impl FnOnce(&mut Checks)) {
        let mut inner = Checks::default();
        f(&mut inner);
        self.errors.extend(
            inner
                .errors
                .into_iter()
                .map(|(k, v, e)| (format!("{section}.{k}"), v, e)),
        );
    }
}

/// A loaded config with the TOML it was resolved from (file + overrides).
#[derive(Debug, Clone)]
pub struct Loaded<T> {
    /// The typed config.
    pub config: T,
    /// Where it came from.
    pub path: PathBuf,
}

/// serde default of a count that is 1 unless a config says otherwise.
pub(crate) fn one() -> usize {
    1
}

/// Reads `path`, applies `overrides` (`a.b=value`, the value parsed as TOML and taken as a
/// string when it is not valid TOML), deserialises into `T` and range-checks it.
pub fn load<T: DeserializeOwned + Validate>(
    path: &Path,
    overrides: &[String],
) -> Result<Loaded<T>, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
        path: path.into(),
        reason: e.to_string(),
    })?;
    from_str(&text, path, overrides)
}

/// As [`load`], from text (`path` only names the source in errors).
pub fn from_str<T: DeserializeOwned + Validate>(
    text: &str,
    path: &Path,
    overrides: &[String],
) -> Result<Loaded<T>, ConfigError> {
    let mut value: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Syntax {
        path: path.into(),
        message: e.to_string().trim().replace('\n', " "),
    })?;
    for arg in overrides {
        apply_override(&mut value, arg)?;
    }
    let de = toml::Value::Table(value);
    let config: T = serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        ConfigError::Field {
            path: path.into(),
            key: if key == "." {
                "(top level)".into()
            } else {
                key
            },
            message: e.into_inner().to_string(),
        }
    })?;
    check(&config, path)?;
    Ok(Loaded {
        config,
        path: path.into(),
    })
}

/// Runs `config`'s range checks; the first violation as an error naming `path` (what
/// [`load`] does after reading, for a config changed since).
pub fn check<T: Validate>(config: &T, path: &Path) -> Result<(), ConfigError> {
    let mut checks = Checks::default();
    config.validate(&mut checks);
    match checks.errors.into_iter().next() {
        Some((key, value, expected)) => Err(ConfigError::Range {
            path: path.into(),
            key,
            value,
            expected,
        }),
        None => Ok(()),
    }
}

fn apply_override(table: &mut toml::Table, arg: &str) -> Result<(), ConfigError> {
    let bad = |m: &str| ConfigError::Override {
        arg: arg.into(),
        message: m.into(),
    };
    let (key, raw) = arg.split_once('=').ok_or_else(|| bad("no `=`"))?;
    let parts: Vec<&str> = key.trim().split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(bad("empty key segment"));
    }
    let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut t) => t.remove("v").expect("parsed table has v"),
        Err(_) => toml::Value::String(raw.to_string()),
    };
    let mut cur = table;
    for p in &parts[..parts.len() - 1] {
        let entry = cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()));
        cur = entry
            .as_table_mut()
            .ok_or_else(|| bad(&format!("`{p}` is a value, not a section")))?;
    }
    cur.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

/// The config as TOML text (for the run folder's `config.toml` snapshot).
pub fn to_toml<T: Serialize>(config: &T) -> String {
    toml::to_string_pretty(config).expect("configs are plain data and always serialise")
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Deserialize, Serialize, Debug)]
    #[serde(deny_unknown_fields)]
    struct Train {
        lr: f64,
        steps: usize,
    }
    #[derive(Deserialize, Serialize, Debug)]
    #[serde(deny_unknown_fields)]
    struct Cfg {
        seed: u64,
        train: Train,
    }
    impl Validate for Cfg {
        fn validate(&self, c: &mut Checks) {
            c.section("train", |c| {
                c.positive("lr", self.train.lr);
                c.range("steps", self.train.steps, 1, 1_000_000);
            });
        }
    }
    const OK: &str = "seed = 1\n[train]\nlr = 0.001\nsteps = 10\n";
    fn load_str(text: &str, sets: &[&str]) -> Result<Loaded<Cfg>, ConfigError> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        from_str(text, Path::new("runs/x.toml"), &sets)
    }

    #[test]
    fn overrides_replace_values_and_keep_types() {
        let c = load_str(OK, &["train.steps=20", "seed=7"]).unwrap().config;
        assert_eq!((c.seed, c.train.steps), (7, 20));
    }

    #[test]
    fn errors_name_file_key_and_expected_form() {
        let e = load_str(
            "seed = 1\n[train]\nlr = 0.001\nsteps = 10\nbogus = 3\n",
            &[],
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("runs/x.toml") && e.contains("train") && e.contains("unknown field `bogus`"),
            "{e}"
        );
        let e = load_str("seed = 1\n[train]\nlr = \"fast\"\nsteps = 10\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("train.lr") && e.contains("expected f64"), "{e}");
        let e = load_str(OK, &["train.steps=0"]).unwrap_err().to_string();
        assert!(
            e.contains("train.steps") && e.contains("[1, 1000000]"),
            "{e}"
        );
        let e = load_str(OK, &["train.lr=-1"]).unwrap_err().to_string();
        assert!(e.contains("train.lr") && e.contains("> 0"), "{e}");
        let e = load_str(OK, &["train"]).unwrap_err().to_string();
        assert!(e.contains("KEY=VALUE"), "{e}");
        let e = load_str("seed = = 1", &[]).unwrap_err().to_string();
        assert!(e.contains("not valid TOML") && e.contains("line 1"), "{e}");
        let e = load_str(OK, &["seed.x=1"]).unwrap_err().to_string();
        assert!(e.contains("not a section"), "{e}");
    }
}
