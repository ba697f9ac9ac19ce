//! Keyword arguments of `hive_rl.make` as the config's keys: `make("Drone-v0", grid=8)` is the TOML
//! `[drone] grid = 8`, checked by the same code (`Config::from_flat`) so a wrong name or value is refused
//! with the message `hive train` gives for it.

use hive_common::config::Config;
use hive_common::config::schema::Flat;
use hive_common::env::{CONTROL_ENV_IDS, DRONE_ENV_IDS, EnvParams, registry};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

/// The config section the env `id` is built from, if it has parameters.
fn section_of(id: &str) -> Option<&'static str> {
    if DRONE_ENV_IDS.contains(&id) {
        Some("drone")
    } else if CONTROL_ENV_IDS.contains(&id) {
        Some("double_pendulum")
    } else if game_ids().contains(&id) {
        Some("fps")
    } else {
        None
    }
}

/// The FPS levels' ids (asked once: it builds every env).
fn game_ids() -> &'static [&'static str] {
    static IDS: std::sync::OnceLock<Vec<&'static str>> = std::sync::OnceLock::new();
    IDS.get_or_init(registry::game_ids)
}

/// The env's parameters from the options: a bare name is a key of the env's own section
/// (`frame_skip` is `fps.frame_skip` for an FPS level), a dotted one (`**{"fps.frame_skip": 4}`) is
/// taken as written. Only the env's own section may be set: any other key would change nothing.
pub fn env_params(id: &str, options: Option<&Bound<'_, PyDict>>) -> Result<EnvParams, String> {
    if registry::entry(id).is_none() {
        return Err(registry::EnvError::Unknown(registry::UnknownEnv { id: id.into() }).to_string());
    }
    let section = section_of(id);
    let mut flat = Flat::new();
    for (name, value) in options.into_iter().flat_map(|d| d.iter()) {
        let name: String = name
            .extract()
            .map_err(|_| format!("option names are strings, not {name}"))?;
        let key = match (name.contains('.'), section) {
            (true, _) => name.clone(),
            (false, Some(s)) => format!("{s}.{name}"),
            (false, None) => return Err(format!("`{id}` has no options (given `{name}`)")),
        };
        if section.is_none_or(|s| key.split('.').next() != Some(s)) {
            let allowed = section.map_or("none".into(), |s| format!("the keys of [{s}]"));
            return Err(format!(
                "`{key}` is not an option of `{id}`: its options are {allowed}"
            ));
        }
        flat.insert(key.clone(), toml_of(&key, &value)?);
    }
    let cfg = Config::from_flat(&flat).map_err(|e| e.to_string())?;
    Ok(cfg.env_params())
}

/// A Python value as the TOML value a config file would hold.
fn toml_of(key: &str, v: &Bound<'_, PyAny>) -> Result<toml::Value, String> {
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract().unwrap_or_default()));
    }
    if v.is_instance_of::<PyInt>() {
        return v
            .extract::<i64>()
            .map(toml::Value::Integer)
            .map_err(|_| format!("config key `{key}` = {v}: does not fit a 64-bit integer"));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract().unwrap_or_default()));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract().unwrap_or_default()));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items = v.try_iter().map_err(|e| e.to_string())?;
        let values = items
            .map(|x| x.map_err(|e| e.to_string()).and_then(|x| toml_of(key, &x)))
            .collect::<Result<Vec<_>, _>>()?;
        return Ok(toml::Value::Array(values));
    }
    // NumPy scalars and anything else that is a number.
    if let Ok(i) = v.call_method0("__index__").and_then(|i| i.extract::<i64>()) {
        return Ok(toml::Value::Integer(i));
    }
    if let Ok(x) = v.call_method0("__float__").and_then(|x| x.extract::<f64>()) {
        return Ok(toml::Value::Float(x));
    }
    Err(format!(
        "config key `{key}` = {v}: expected a bool, number, string or list"
    ))
}
