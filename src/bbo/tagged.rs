//! Config tables with a tag key that picks their variant: `algorithm = "..."` of a
//! `[[methods]]` entry, `lower_level = "..."` of gradient BBO, `name = "..."` of
//! `bbo_eval`'s `[task]`. Each variant's keys are one struct with `deny_unknown_fields`.
//!
//! serde's derived internally tagged enums would do the dispatch, but they buffer the table
//! and so lose the key path of an error inside it (`invalid type: string "x", expected f64`,
//! without the key). Here the tag is read first and the other keys are then read into the
//! variant's struct with their path tracked, so an error names the variant and the key:
//! `algorithm `td0`: unknown field `fast_lr`, expected `lr``,
//! `task `puddle`: key `grid`: invalid type: string "x", expected usize`.
use serde::de::{DeserializeOwned, Deserializer, Error as _};
use serde::Deserialize;

/// The keys of a table other than its tag, and the variant they belong to (for errors).
pub struct Keys {
    table: toml::Table,
    variant: String,
}

/// Reads a table and takes its tag key `key` out, parsed as `T` (a fieldless enum of the
/// variant names, whose error lists them). Without the key: `default` when given, else a
/// `missing field` error. `label` names the variant in errors (`task `puddle``).
pub fn split<'de, T, D>(
    d: D,
    key: &'static str,
    label: &str,
    default: Option<&str>,
) -> Result<(T, Keys), D::Error>
where
    T: DeserializeOwned,
    D: Deserializer<'de>,
{
    let mut table = toml::Table::deserialize(d)?;
    let (value, note) = match (table.remove(key), default) {
        (Some(v), _) => (v, ""),
        (None, Some(d)) => (toml::Value::String(d.into()), " (the default)"),
        (None, None) => return Err(D::Error::missing_field(key)),
    };
    let name = match &value {
        toml::Value::String(s) => s.clone(),
        v => v.to_string(),
    };
    let tag = T::deserialize(value)
        .map_err(|e| D::Error::custom(format_args!("key `{key}`: {}", e.message().trim())))?;
    let variant = format!("{label} `{name}`{note}");
    Ok((tag, Keys { table, variant }))
}

impl Keys {
    /// The keys read into the variant's struct `S`.
    pub fn read<S: DeserializeOwned, E: serde::de::Error>(self) -> Result<S, E> {
        let variant = self.variant;
        serde_path_to_error::deserialize(toml::Value::Table(self.table)).map_err(|e| {
            let path = e.path().to_string();
            let message = e.into_inner().message().trim().to_string();
            // serde's `unknown field `k`` already names the key
            if path == "." || message.contains(&format!("`{path}`")) {
                E::custom(format_args!("{variant}: {message}"))
            } else {
                E::custom(format_args!("{variant}: key `{path}`: {message}"))
            }
        })
    }
}

/// `Deserialize` through [`split`] and a `name()` with the config spelling, for an enum whose
/// every variant wraps the one struct of its keys:
/// `tagged_enum!(Algorithm, tag "algorithm", label "algorithm", { Td0 = "td0", .. })`.
macro_rules! tagged_enum {
    ($ty:ident, tag $key:literal, label $label:literal, { $($variant:ident = $name:literal),+ $(,)? }) => {
        impl<'de> serde::Deserialize<'de> for $ty {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                /// The variant names (serde's error lists them).
                #[derive(serde::Deserialize)]
                enum Tag {
                    $(#[serde(rename = $name)] $variant,)+
                }
                let (tag, keys) = $crate::bbo::tagged::split(d, $key, $label, None)?;
                Ok(match tag {
                    $(Tag::$variant => $ty::$variant(keys.read()?),)+
                })
            }
        }

        impl $ty {
            /// The config spelling of the variant.
            pub fn name(&self) -> &'static str {
                match self {
                    $($ty::$variant(_) => $name,)+
                }
            }
        }
    };
}
pub(crate) use tagged_enum;
