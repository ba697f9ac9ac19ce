//! `hive_rl._hive`: the Rust half of the Python package `hive_rl` (see `docs/python.md`). Each class
//! is a thin hold on the Rust piece that does the work: [`env::PyEnv`] on one registry env,
//! [`vec::PyVecEnv`] on common's `VecEnv`, [`policy::PyPolicy`] on a checkpoint's network. The GIL is released while Rust steps, and every refusal
//! (a wrong id, option, action) is a `hive_rl.HiveError` carrying the message the `hive` command gives.

use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

mod env;
mod options;
mod policy;
mod space;
mod vec;

create_exception!(
    _hive,
    HiveError,
    PyValueError,
    "What Hive refused (an unknown env id, a wrong option or action, a bad checkpoint), in the words of the `hive` command."
);

/// Every registered env: `(id, summary, observation kind, action kind, draws)`, as `hive env list`.
#[pyfunction]
fn registry() -> Vec<(&'static str, &'static str, &'static str, &'static str, bool)> {
    hive_common::env::registry::ENTRIES
        .iter()
        .map(|e| (e.id, e.summary, e.observation, e.action, e.scene))
        .collect()
}

#[pymodule]
fn _hive(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("HiveError", m.py().get_type::<HiveError>())?;
    m.add_function(wrap_pyfunction!(registry, m)?)?;
    m.add_class::<env::PyEnv>()?;
    m.add_class::<vec::PyVecEnv>()?;
    m.add_class::<policy::PyPolicy>()?;
    Ok(())
}
