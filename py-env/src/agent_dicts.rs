//! The PettingZoo dict API's common case done in Rust: reading one action
//! per agent out of a dict, and building the five per-agent dicts of a
//! step. The Python wrapper spent about two thirds of `env.step` on this
//! bookkeeping; here it is C calls without the interpreter in between.
//!
//! Only the common case is handled: every agent alive, and every action a
//! finite float32 numpy vector of the right length. Anything else is left
//! to the Python wrapper, which checks it and names what is wrong.

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyList, PyTuple};

use env_core::{StepInfo, VehicleStep};

/// Number of keys in an agent's info dict: the six per-world values
/// (team_sensing_reward, penalty_total, coverage_fraction, covered_events,
/// hour, step), then battery, sensing, penalty and cost.
pub const INFO_KEYS: usize = 10;

/// Copies the action of each of `agents` from the dict `actions` into
/// `out` (`agents.len() x act_dim`). Returns `false`, with `out` partly
/// written, when the fast path does not apply: `actions` is not a dict, has
/// other keys, or an action is not a finite float32 numpy vector of
/// `act_dim` values (a list, another dtype, a NaN, an array another thread
/// is writing). The caller then takes the checking path.
pub fn gather_actions(
    actions: &Bound<'_, PyAny>,
    agents: &Bound<'_, PyList>,
    act_dim: usize,
    out: &mut [f32],
) -> PyResult<bool> {
    let Ok(actions) = actions.cast::<PyDict>() else {
        return Ok(false);
    };
    // Same length and every agent found: the same key set.
    if actions.len() != agents.len() || out.len() != agents.len() * act_dim {
        return Ok(false);
    }
    for (agent, row) in agents.iter().zip(out.chunks_exact_mut(act_dim)) {
        let Some(value) = actions.get_item(&agent)? else {
            return Ok(false);
        };
        let Ok(array) = value.cast::<PyArray1<f32>>() else {
            return Ok(false);
        };
        // A shared borrow: refused (and left to the checking path) while
        // Rust code elsewhere writes this array.
        let Ok(array) = array.try_readonly() else {
            return Ok(false);
        };
        if array.len() != act_dim {
            return Ok(false);
        }
        for (dst, &src) in row.iter_mut().zip(array.as_array().iter()) {
            if !src.is_finite() {
                return Ok(false);
            }
            *dst = src;
        }
    }
    Ok(true)
}

/// The per-world part of every agent's info, in the order of the first six
/// info keys: (team_sensing_reward, penalty_total, coverage_fraction,
/// covered_events, hour, step). Both dict-API paths read it from here.
pub fn world_info_values(i: &StepInfo) -> [f64; 6] {
    [
        i.team_sensing_reward as f64,
        i.penalty_total as f64,
        i.coverage_fraction as f64,
        i.covered_events as f64,
        i.hour as f64,
        i.step as f64,
    ]
}

/// What one world's step left for the dicts, read from the batch.
pub struct OneWorldStep<'a> {
    /// Per vehicle.
    pub rewards: &'a [f32],
    /// Per vehicle: alive, battery, sensing and penalty.
    pub vehicles: &'a [VehicleStep],
    /// The world's own values.
    pub world: &'a StepInfo,
    /// Whether the episode ended on its step limit.
    pub truncated: bool,
}

/// The five dicts of a dict-API step for a world whose agents were all
/// alive before it, and the agents alive after it (none once truncated):
/// `(observations, rewards, terminations, truncations, infos, agents)`.
/// Each observation is a row view of `obs` (`[N, D]`); the other values
/// are Python floats and bools, as the wrapper's own path gives them.
pub fn step_dicts<'py>(
    py: Python<'py>,
    agents: &Bound<'py, PyList>,
    info_keys: &Bound<'py, PyTuple>,
    obs: &Bound<'py, PyArray2<f32>>,
    step: OneWorldStep<'_>,
) -> PyResult<Bound<'py, PyTuple>> {
    let OneWorldStep {
        rewards,
        vehicles,
        world,
        truncated,
    } = step;
    let keys: Vec<Bound<'py, PyAny>> = info_keys.iter().collect();
    if keys.len() != INFO_KEYS {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "info_keys has {} keys, expected {INFO_KEYS}",
            keys.len()
        )));
    }
    let common = PyDict::new(py);
    for (key, value) in keys.iter().zip(world_info_values(world)) {
        common.set_item(key, PyFloat::new(py, value))?;
    }
    let observations = PyDict::new(py);
    let rew = PyDict::new(py);
    let terms = PyDict::new(py);
    let truncs = PyDict::new(py);
    let infos = PyDict::new(py);
    let alive_after = PyList::empty(py);
    let truncated_value = PyBool::new(py, truncated);
    let per_agent = agents.iter().zip(vehicles).zip(rewards).enumerate();
    for (i, ((agent, v), &reward)) in per_agent {
        observations.set_item(&agent, obs.get_item(i)?)?;
        rew.set_item(&agent, PyFloat::new(py, reward as f64))?;
        terms.set_item(&agent, PyBool::new(py, !v.alive))?;
        truncs.set_item(&agent, truncated_value)?;
        let info = common.copy()?;
        info.set_item(&keys[6], PyFloat::new(py, v.battery as f64))?;
        info.set_item(&keys[7], PyFloat::new(py, v.sensing as f64))?;
        info.set_item(&keys[8], PyFloat::new(py, v.penalty as f64))?;
        info.set_item(&keys[9], PyFloat::new(py, v.cost as f64))?;
        infos.set_item(&agent, info)?;
        if v.alive && !truncated {
            alive_after.append(&agent)?;
        }
    }
    PyTuple::new(
        py,
        [
            observations.into_any(),
            rew.into_any(),
            terms.into_any(),
            truncs.into_any(),
            infos.into_any(),
            alive_after.into_any(),
        ],
    )
}
