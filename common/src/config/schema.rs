//! The machinery behind every config key: a key has a name, a type, a default, a check and a doc line.
//!
//! A config file is TOML; its keys are flattened to dotted names (`ppo.learning_rate`) and each one is
//! checked against the table of known keys before anything runs. `--set key=value` goes through the
//! same path, so a typo on the command line gets the same answer as a typo in a file.

use std::collections::BTreeMap;
use std::fmt;

/// What a key accepts beyond its type.
#[derive(Debug, Clone, Copy)]
pub enum Check {
    /// Any value of the type.
    Any,
    /// A number in `[min, max]`.
    Range(f64, f64),
    /// A number in `(min, max]`: for rates and coefficients that must be positive.
    AboveRange(f64, f64),
    /// One of these strings.
    OneOf(&'static [&'static str]),
}

/// One documented config key.
#[derive(Debug, Clone)]
pub struct KeyDoc {
    pub name: String,
    pub kind: &'static str,
    pub default: toml::Value,
    pub check: Check,
    pub doc: &'static str,
}

impl KeyDoc {
    /// A human line for what the key allows, e.g. `a float in (0, 1]`.
    pub fn allowed(&self) -> String {
        match self.check {
            Check::Any => article(self.kind),
            Check::Range(lo, hi) => format!("{} in [{}, {}]", article(self.kind), fmt_num(lo), fmt_num(hi)),
            Check::AboveRange(lo, hi) => {
                format!("{} in ({}, {}]", article(self.kind), fmt_num(lo), fmt_num(hi))
            }
            Check::OneOf(options) => format!("one of {}", options.join(", ")),
        }
    }
}

/// "a float", "an integer".
fn article(kind: &str) -> String {
    let an = kind.starts_with(['a', 'e', 'i', 'o', 'u']);
    format!("{} {kind}", if an { "an" } else { "a" })
}

fn fmt_num(x: f64) -> String {
    if x == f64::MAX {
        "inf".into()
    } else if x == f64::MIN {
        "-inf".into()
    } else {
        format!("{x}")
    }
}

/// Everything that can be wrong with a config, each naming the key and what is allowed.
#[derive(Debug, Clone, PartialEq)]
pub enum ConfigError {
    Io {
        path: String,
        message: String,
    },
    Syntax {
        path: String,
        message: String,
    },
    UnknownKey {
        key: String,
        closest: Option<String>,
        section_keys: Vec<String>,
    },
    WrongType {
        key: String,
        value: String,
        expected: String,
    },
    OutOfRange {
        key: String,
        value: String,
        allowed: String,
    },
    BadSet {
        arg: String,
    },
    Invalid {
        key: String,
        message: String,
    },
    /// What is wrong with curriculum stage `stage` (from 1), or with the config it makes.
    InStage {
        stage: usize,
        error: Box<ConfigError>,
    },
}

impl ConfigError {
    /// This error, said of curriculum stage `stage` (from 1).
    pub fn in_stage(self, stage: usize) -> ConfigError {
        ConfigError::InStage {
            stage,
            error: Box::new(self),
        }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::Io { path, message } => write!(f, "cannot read config `{path}`: {message}"),
            ConfigError::Syntax { path, message } => {
                write!(f, "config `{path}` is not valid TOML: {message}")
            }
            ConfigError::UnknownKey {
                key,
                closest,
                section_keys,
            } => {
                write!(f, "unknown config key `{key}`")?;
                if let Some(c) = closest {
                    write!(f, " (did you mean `{c}`?)")?;
                }
                write!(f, "; allowed keys here: {}", section_keys.join(", "))?;
                write!(f, "\n  `hive config keys` lists every key with its default")
            }
            ConfigError::WrongType { key, value, expected } => {
                write!(f, "config key `{key}` = {value}: expected {expected}")
            }
            ConfigError::OutOfRange { key, value, allowed } => {
                write!(
                    f,
                    "config key `{key}` = {value} is out of range: expected {allowed}"
                )
            }
            ConfigError::BadSet { arg } => {
                write!(
                    f,
                    "`--set {arg}`: expected key=value, e.g. --set ppo.learning_rate=0.0003"
                )
            }
            ConfigError::Invalid { key, message } => write!(f, "config key `{key}`: {message}"),
            ConfigError::InStage { stage, error } => write!(f, "curriculum stage {stage}: {error}"),
        }
    }
}

impl std::error::Error for ConfigError {}

/// A Rust type that a config key can hold.
pub trait ConfigType: Sized {
    const KIND: &'static str;
    fn from_toml(v: &toml::Value) -> Option<Self>;
    fn to_toml(&self) -> toml::Value;
    /// The number to range-check, if the type is numeric.
    fn as_f64(&self) -> Option<f64> {
        None
    }
}

impl ConfigType for f64 {
    const KIND: &'static str = "float";
    fn from_toml(v: &toml::Value) -> Option<Self> {
        match v {
            toml::Value::Float(x) => Some(*x),
            toml::Value::Integer(i) => Some(*i as f64),
            _ => None,
        }
    }
    fn to_toml(&self) -> toml::Value {
        toml::Value::Float(*self)
    }
    fn as_f64(&self) -> Option<f64> {
        Some(*self)
    }
}

macro_rules! int_config_type {
    ($($t:ty),*) => {$(
        impl ConfigType for $t {
            const KIND: &'static str = "integer";
            fn from_toml(v: &toml::Value) -> Option<Self> {
                match v {
                    toml::Value::Integer(i) => <$t>::try_from(*i).ok(),
                    _ => None,
                }
            }
            fn to_toml(&self) -> toml::Value {
                toml::Value::Integer(*self as i64)
            }
            fn as_f64(&self) -> Option<f64> {
                Some(*self as f64)
            }
        }
    )*};
}
int_config_type!(usize, u64, u32, i64);

impl ConfigType for bool {
    const KIND: &'static str = "boolean";
    fn from_toml(v: &toml::Value) -> Option<Self> {
        v.as_bool()
    }
    fn to_toml(&self) -> toml::Value {
        toml::Value::Boolean(*self)
    }
}

impl ConfigType for String {
    const KIND: &'static str = "string";
    fn from_toml(v: &toml::Value) -> Option<Self> {
        v.as_str().map(str::to_string)
    }
    fn to_toml(&self) -> toml::Value {
        toml::Value::String(self.clone())
    }
}

impl ConfigType for Vec<usize> {
    const KIND: &'static str = "list of integers";
    fn from_toml(v: &toml::Value) -> Option<Self> {
        v.as_array()?
            .iter()
            .map(|x| x.as_integer().and_then(|i| usize::try_from(i).ok()))
            .collect()
    }
    fn to_toml(&self) -> toml::Value {
        toml::Value::Array(self.iter().map(|&x| toml::Value::Integer(x as i64)).collect())
    }
}

impl ConfigType for Vec<f64> {
    const KIND: &'static str = "list of floats";
    fn from_toml(v: &toml::Value) -> Option<Self> {
        v.as_array()?
            .iter()
            .map(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)))
            .collect()
    }
    fn to_toml(&self) -> toml::Value {
        toml::Value::Array(self.iter().map(|&x| toml::Value::Float(x)).collect())
    }
}

/// Dotted key -> value, after flattening a TOML document.
pub type Flat = BTreeMap<String, toml::Value>;

/// Flatten nested tables into dotted keys (`[ppo] learning_rate = 1` -> `ppo.learning_rate`).
pub fn flatten(prefix: &str, table: &toml::Table, out: &mut Flat) {
    for (k, v) in table {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(t) => flatten(&key, t, out),
            other => {
                out.insert(key, other.clone());
            }
        }
    }
}

/// Read one key from the flat map with its type and check; absent means the default.
pub fn take<T: ConfigType>(flat: &Flat, key: &str, default: T, check: Check) -> Result<T, ConfigError> {
    let Some(raw) = flat.get(key) else {
        return Ok(default);
    };
    let value = T::from_toml(raw).ok_or_else(|| ConfigError::WrongType {
        key: key.to_string(),
        value: raw.to_string(),
        expected: article(T::KIND),
    })?;
    let out_of_range = || ConfigError::OutOfRange {
        key: key.to_string(),
        value: raw.to_string(),
        allowed: KeyDoc {
            name: key.into(),
            kind: T::KIND,
            default: default.to_toml(),
            check,
            doc: "",
        }
        .allowed(),
    };
    match check {
        Check::Any => {}
        Check::Range(lo, hi) => {
            let x = value.as_f64().unwrap_or(lo);
            if !(lo..=hi).contains(&x) {
                return Err(out_of_range());
            }
        }
        Check::AboveRange(lo, hi) => {
            let x = value.as_f64().unwrap_or(hi);
            if !(x > lo && x <= hi) {
                return Err(out_of_range());
            }
        }
        Check::OneOf(options) => {
            if let Some(s) = raw.as_str()
                && !options.contains(&s)
            {
                return Err(out_of_range());
            }
        }
    }
    Ok(value)
}

pub use crate::spelling::{closest, edit_distance};

/// Declare a config section: the struct, its key table, and its reader, from one list.
#[macro_export]
macro_rules! config_section {
    (
        $(#[$meta:meta])*
        pub struct $name:ident in $section:literal {
            $( #[doc = $doc:literal] $field:ident : $ty:ty = $default:expr, $check:expr; )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, PartialEq)]
        pub struct $name {
            $( #[doc = $doc] pub $field: $ty, )*
        }

        impl Default for $name {
            fn default() -> Self {
                Self { $( $field: $default, )* }
            }
        }

        impl $name {
            /// The dotted prefix of this section's keys (empty for the top level).
            pub const SECTION: &'static str = $section;

            fn key(field: &str) -> String {
                if $section.is_empty() { field.to_string() } else { format!("{}.{}", $section, field) }
            }

            /// Every key of this section with its type, default, check and doc line.
            pub fn keys() -> Vec<$crate::config::schema::KeyDoc> {
                use $crate::config::schema::ConfigType;
                vec![$( $crate::config::schema::KeyDoc {
                    name: Self::key(stringify!($field)),
                    kind: <$ty as ConfigType>::KIND,
                    default: <$ty as ConfigType>::to_toml(&$default),
                    check: $check,
                    doc: $doc.trim(),
                }, )*]
            }

            /// Read this section from the flattened config, checking every value.
            pub fn from_flat(flat: &$crate::config::schema::Flat)
                -> Result<Self, $crate::config::schema::ConfigError> {
                Ok(Self { $( $field: $crate::config::schema::take(
                    flat, &Self::key(stringify!($field)), $default, $check)?, )* })
            }

            /// This section's values as TOML, for the resolved `config.toml` of a run.
            pub fn to_table(&self) -> toml::Table {
                use $crate::config::schema::ConfigType;
                let mut t = toml::Table::new();
                $( t.insert(stringify!($field).to_string(), self.$field.to_toml()); )*
                t
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edit_distance_counts_edits() {
        assert_eq!(edit_distance("learning_rate", "learning_rate"), 0);
        assert_eq!(edit_distance("learnig_rate", "learning_rate"), 1);
        assert_eq!(edit_distance("abc", "xyz"), 3);
    }

    #[test]
    fn closest_finds_typos_and_wrong_sections() {
        let known = ["ppo.learning_rate", "ppo.gamma", "dqn.gamma", "env"];
        assert_eq!(
            closest("ppo.learnig_rate", known.iter().copied()).as_deref(),
            Some("ppo.learning_rate")
        );
        assert_eq!(
            closest("ppo.gama", known.iter().copied()).as_deref(),
            Some("ppo.gamma")
        );
        assert_eq!(closest("completely_else", known.iter().copied()), None);
    }
}
