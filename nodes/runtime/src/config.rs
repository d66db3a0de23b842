//! Typed YAML configuration: load a file, apply `key.path=value` overrides from the command line,
//! deserialize into a `deny_unknown_fields` struct, validate. Every error names the file and the
//! key.

use std::{
    fmt,
    path::{Path, PathBuf},
};

use serde::de::DeserializeOwned;
use serde_yaml_ng::{Mapping, Value};

/// Where a configuration came from, for error messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Origin(pub String);

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// A configuration that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Read {
        /// The file.
        file: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The text is not YAML.
    #[error("{origin}: not valid YAML: {message}")]
    Syntax {
        /// File or other origin.
        origin: Origin,
        /// Parser message, with line and column.
        message: String,
    },
    /// A key is missing, unknown, of the wrong type or out of range.
    #[error("{origin}: key `{key}`: {message}")]
    Key {
        /// File or other origin.
        origin: Origin,
        /// Dotted path of the key, e.g. `watchdog.max_target_age`.
        key: String,
        /// What is wrong with it.
        message: String,
    },
    /// A command-line override is malformed.
    #[error("override `{arg}`: {message}")]
    Override {
        /// The override as given.
        arg: String,
        /// What is wrong with it.
        message: String,
    },
}

/// A problem with one key, found by [`Validate`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyError {
    /// Dotted path of the key.
    pub key: String,
    /// What is wrong with it.
    pub message: String,
}

impl KeyError {
    /// An error about `key`.
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> KeyError {
        KeyError { key: key.into(), message: message.into() }
    }

    /// The same error for a key nested under `prefix`.
    pub fn under(self, prefix: &str) -> KeyError {
        KeyError { key: format!("{prefix}.{}", self.key), message: self.message }
    }
}

/// Checks a deserialized configuration for values serde cannot reject by type alone.
pub trait Validate {
    /// `Err` names the offending key.
    fn validate(&self) -> Result<(), KeyError> {
        Ok(())
    }
}

/// An absent optional section is valid; a present one is checked.
impl<T: Validate> Validate for Option<T> {
    fn validate(&self) -> Result<(), KeyError> {
        self.as_ref().map_or(Ok(()), Validate::validate)
    }
}

/// Declares a node's config file: an optional `runtime:` section ([`crate::RuntimeConfig`]:
/// DDS, clock, heartbeat) beside the node's own sections, unknown keys refused, and its
/// [`Validate`] checking `runtime` and then each section in order, errors under the section's
/// key, then `check = path;` if given (a `fn(&Self) -> Result<(), KeyError>` for rules across
/// sections). Attributes and doc comments pass through (the sections' types must be
/// `Deserialize` and `Validate`; `Option<_>` for optional ones):
///
/// ```
/// # use rpl_runtime::config::{KeyError, Validate};
/// #[derive(Debug, serde::Deserialize)]
/// struct Greeter { name: String }
/// impl Validate for Greeter {
///     fn validate(&self) -> Result<(), KeyError> {
///         if self.name.is_empty() { Err(KeyError::new("name", "empty")) } else { Ok(()) }
///     }
/// }
/// rpl_runtime::node_file! {
///     /// The greeter node's file.
///     #[derive(Debug)]
///     pub struct GreeterFile {
///         /// Whom to greet.
///         pub greeter: Greeter,
///     }
/// }
/// let f: GreeterFile = serde_yaml_ng::from_str("greeter: {name: ''}").unwrap();
/// assert_eq!(f.validate().unwrap_err().key, "greeter.name");
/// ```
#[macro_export]
macro_rules! node_file {
    (
        $(#[$meta:meta])*
        $vis:vis struct $name:ident {
            $( $(#[$fmeta:meta])* $fvis:vis $field:ident : $ty:ty ),* $(,)?
        }
        $( check = $check:path ; )?
    ) => {
        $(#[$meta])*
        #[derive(serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        $vis struct $name {
            /// DDS, clock, heartbeat.
            #[serde(default)]
            pub runtime: $crate::RuntimeConfig,
            $( $(#[$fmeta])* $fvis $field: $ty, )*
        }

        impl $crate::config::Validate for $name {
            fn validate(&self) -> ::std::result::Result<(), $crate::config::KeyError> {
                $crate::config::Validate::validate(&self.runtime)
                    .map_err(|e| e.under("runtime"))?;
                $( $crate::config::Validate::validate(&self.$field)
                    .map_err(|e| e.under(stringify!($field)))?; )*
                $( $check(self)?; )?
                Ok(())
            }
        }
    };
}

/// Loads `path` as a `T`, applying `overrides` (`key.path=yaml-value`) first.
pub fn load<T: DeserializeOwned + Validate>(
    path: &Path,
    overrides: &[String],
) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ConfigError::Read { file: path.to_path_buf(), source })?;
    from_str(&text, Origin(path.display().to_string()), overrides)
}

/// Parses `text` (from `origin`) as a `T`, applying `overrides` first.
pub fn from_str<T: DeserializeOwned + Validate>(
    text: &str,
    origin: Origin,
    overrides: &[String],
) -> Result<T, ConfigError> {
    let mut value: Value = serde_yaml_ng::from_str(text)
        .map_err(|e| ConfigError::Syntax { origin: origin.clone(), message: e.to_string() })?;
    if value.is_null() {
        value = Value::Mapping(Mapping::new());
    }
    for arg in overrides {
        apply_override(&mut value, arg)?;
    }
    let origin = if overrides.is_empty() {
        origin
    } else {
        Origin(format!("{origin} (with overrides {})", overrides.join(" ")))
    };
    let parsed: T = serde_path_to_error::deserialize(value).map_err(|e| {
        let key = e.path().to_string();
        let key = if key == "." { "<root>".to_string() } else { key };
        ConfigError::Key { origin: origin.clone(), key, message: e.into_inner().to_string() }
    })?;
    parsed.validate().map_err(|k| ConfigError::Key { origin, key: k.key, message: k.message })?;
    Ok(parsed)
}

/// Sets `key.path=value` in a YAML tree; the value is parsed as YAML (`1.5`, `true`, `[1, 2]`,
/// `text`). Missing intermediate maps are created; unknown keys are then caught by the typed
/// deserialization.
pub fn apply_override(root: &mut Value, arg: &str) -> Result<(), ConfigError> {
    let err =
        |message: &str| ConfigError::Override { arg: arg.to_string(), message: message.into() };
    let (path, raw) = arg.split_once('=').ok_or_else(|| err("expected key.path=value"))?;
    let path = path.trim();
    if path.is_empty() || path.split('.').any(str::is_empty) {
        return Err(err("empty key"));
    }
    let value: Value =
        serde_yaml_ng::from_str(raw).map_err(|e| err(&format!("value is not YAML: {e}")))?;
    let mut node = root;
    let mut walked = String::new();
    for part in path.split('.') {
        let Value::Mapping(map) = node else {
            return Err(err(&format!("`{walked}` is not a mapping")));
        };
        if !walked.is_empty() {
            walked.push('.');
        }
        walked.push_str(part);
        let key = Value::String(part.to_string());
        if !map.contains_key(&key) {
            map.insert(key.clone(), Value::Mapping(Mapping::new()));
        }
        node = map.get_mut(&key).ok_or_else(|| err("internal: key vanished"))?;
    }
    *node = value;
    Ok(())
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    use super::*;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Watchdog {
        max_target_age: f64,
        #[serde(default)]
        hold_before_damping: f64,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Cfg {
        name: String,
        watchdog: Watchdog,
        #[serde(default)]
        gains: Vec<f32>,
    }

    impl Validate for Cfg {
        fn validate(&self) -> Result<(), KeyError> {
            if self.watchdog.max_target_age <= 0.0 {
                return Err(KeyError::new("watchdog.max_target_age", "must be > 0"));
            }
            Ok(())
        }
    }

    const GOOD: &str = "name: bridge\nwatchdog:\n  max_target_age: 0.05\n";

    fn parse(text: &str, overrides: &[&str]) -> Result<Cfg, ConfigError> {
        let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        from_str(text, Origin("cfg.yaml".into()), &o)
    }

    #[test]
    fn loads_a_good_file() {
        let c = parse(GOOD, &[]).expect("good");
        assert_eq!(c.watchdog.max_target_age, 0.05);
        assert!(c.gains.is_empty());
    }

    #[test]
    fn unknown_key_is_named_with_its_file() {
        let e = parse("name: b\nwatchdog:\n  max_target_age: 1\n  max_target_agee: 2\n", &[])
            .expect_err("unknown");
        let s = e.to_string();
        assert!(s.starts_with("cfg.yaml: key `watchdog"), "{s}");
        assert!(s.contains("unknown field `max_target_agee`"), "{s}");
    }

    #[test]
    fn wrong_type_is_named_with_its_path() {
        let e = parse("name: b\nwatchdog:\n  max_target_age: fast\n", &[]).expect_err("type");
        match e {
            ConfigError::Key { key, origin, .. } => {
                assert_eq!(key, "watchdog.max_target_age");
                assert_eq!(origin.0, "cfg.yaml");
            }
            other => panic!("{other}"),
        }
        let e =
            parse("name: b\nwatchdog: {max_target_age: 1}\ngains: [1, x]\n", &[]).expect_err("seq");
        assert!(e.to_string().contains("key `gains[1]`"), "{e}");
    }

    #[test]
    fn missing_key_is_named() {
        let e = parse("name: b\nwatchdog: {}\n", &[]).expect_err("missing");
        let s = e.to_string();
        assert!(s.contains("key `watchdog`") && s.contains("max_target_age"), "{s}");
    }

    #[test]
    fn validation_error_names_the_key() {
        let e = parse(GOOD, &["watchdog.max_target_age=-1"]).expect_err("invalid");
        let s = e.to_string();
        assert!(s.contains("key `watchdog.max_target_age`: must be > 0"), "{s}");
        assert!(s.contains("with overrides watchdog.max_target_age=-1"), "{s}");
    }

    #[test]
    fn overrides_replace_and_create_values() {
        let c = parse(GOOD, &["watchdog.hold_before_damping=0.5", "gains=[1, 2.5]", "name=x"])
            .expect("overrides");
        assert_eq!(c.watchdog.hold_before_damping, 0.5);
        assert_eq!(c.gains, vec![1.0, 2.5]);
        assert_eq!(c.name, "x");
    }

    #[test]
    fn override_of_an_unknown_key_is_rejected_by_name() {
        let e = parse(GOOD, &["watchdog.nope=1"]).expect_err("unknown");
        assert!(e.to_string().contains("unknown field `nope`"), "{e}");
    }

    #[test]
    fn malformed_overrides_are_rejected() {
        for bad in ["novalue", "=3", "a..b=1"] {
            let e = parse(GOOD, &[bad]).expect_err(bad);
            assert!(matches!(e, ConfigError::Override { .. }), "{bad}: {e}");
        }
        let e = parse(GOOD, &["name.inner=1"]).expect_err("scalar");
        assert!(e.to_string().contains("`name` is not a mapping"), "{e}");
    }

    #[test]
    fn syntax_error_names_the_file() {
        let e = parse("name: [unclosed\n", &[]).expect_err("syntax");
        assert!(e.to_string().starts_with("cfg.yaml: not valid YAML"), "{e}");
    }

    #[test]
    fn unreadable_file_names_the_path() {
        let e = load::<Cfg>(Path::new("/nonexistent/rpl.yaml"), &[]).expect_err("missing");
        assert!(e.to_string().starts_with("/nonexistent/rpl.yaml: cannot read"), "{e}");
    }
}
