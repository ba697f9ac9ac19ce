//! Spaces from Rust to Python: a [`Space`] goes out as a plain description that
//! `hive_rl/spaces.py` turns into Gymnasium's space.

use hive_common::env::{ObsDtype, Space};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// `{"kind": "discrete", "n": n}`, `{"kind": "multi_discrete", "nvec": [...]}` or
/// `{"kind": "box", "low": f32[], "high": f32[], "shape": (...), "dtype": "float32" | "uint8"}`
/// (`dtype` is the observations' element type for an observation space, `float32` for actions).
pub fn describe<'py>(py: Python<'py>, space: &Space, dtype: ObsDtype) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    match space {
        Space::Discrete(n) => {
            d.set_item("kind", "discrete")?;
            d.set_item("n", *n)?;
        }
        Space::MultiDiscrete(nvec) => {
            d.set_item("kind", "multi_discrete")?;
            d.set_item("nvec", nvec.clone())?;
        }
        Space::Box { low, high, shape } => {
            d.set_item("kind", "box")?;
            d.set_item("low", PyArray1::from_slice(py, low))?;
            d.set_item("high", PyArray1::from_slice(py, high))?;
            d.set_item("shape", shape.clone())?;
            d.set_item(
                "dtype",
                match dtype {
                    ObsDtype::F32 => "float32",
                    ObsDtype::U8 => "uint8",
                },
            )?;
        }
    }
    Ok(d)
}
