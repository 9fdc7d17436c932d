//! Python bindings of env-core (module `mobile_sensing._core`). Thin on
//! purpose: the Python package `mobile_sensing` validates user input and
//! builds the PettingZoo API on top; everything here also checks its input
//! again and turns every env-core error into a Python `ValueError`, so no
//! Rust panic can reach Python.

use std::sync::Arc;

mod agent_dicts;

use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArray1,
    PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use env_core::files::encode_png;
use env_core::render::render_rgb;
use env_core::{EnvError, EventMap, StepInfo, VecStepOut, VecWorld, VecWorldSnapshot, WorldConfig};

fn value_error(e: EnvError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn parse_config(config_json: &str) -> PyResult<WorldConfig> {
    WorldConfig::from_json_str(config_json).map_err(value_error)
}

/// The config of a JSON override tree, validated once (for the worlds it builds).
fn parse_valid_config(config_json: &str) -> PyResult<env_core::ValidConfig> {
    env_core::ValidConfig::from_json_str(config_json).map_err(value_error)
}

/// The resolved config of a JSON override tree, as JSON (keys: every field).
#[pyfunction]
fn resolve_config(config_json: &str) -> PyResult<String> {
    let cfg = parse_config(config_json)?;
    serde_json::to_string(&cfg).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The world config of a Python front end, layered by env-core's
/// `ConfigLayers` (the order every front end shares): the defaults, then
/// `scenario` (or the file's own `scenario`; naming two different ones is
/// an error), then the file or dict `file_json`, then `flags_json` (a JSON
/// list of `[dotted key, value]`, the keyword arguments), validated once.
/// Returns the resolved config as JSON.
#[pyfunction]
#[pyo3(signature = (scenario, file_json, flags_json))]
fn resolve_layers(
    scenario: Option<String>,
    file_json: Option<&str>,
    flags_json: &str,
) -> PyResult<String> {
    let parse = |text: &str| -> PyResult<serde_json::Value> {
        serde_json::from_str(text).map_err(|e| PyValueError::new_err(e.to_string()))
    };
    let file = file_json.map(parse).transpose()?;
    let flags: Vec<(String, serde_json::Value)> = serde_json::from_value(parse(flags_json)?)
        .map_err(|e| PyValueError::new_err(format!("flags must be [key, value] pairs: {e}")))?;
    let cfg = env_core::ConfigLayers {
        scenario,
        file,
        flags,
        sets: Vec::new(),
    }
    .resolve()
    .map_err(value_error)?;
    serde_json::to_string(&*cfg).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The resolved config as TOML text.
#[pyfunction]
fn config_toml(config_json: &str) -> PyResult<String> {
    Ok(parse_config(config_json)?.to_toml_string())
}

/// Observation length per vehicle for a config (before any message part).
#[pyfunction]
fn obs_dim(config_json: &str) -> PyResult<usize> {
    let cfg = parse_config(config_json)?;
    Ok(env_core::ObservationLayout::for_config(&cfg).obs_dim)
}

/// Saves the map a config builds as a JSON map file.
#[pyfunction]
fn save_map(config_json: &str, path: &str) -> PyResult<()> {
    let cfg = parse_config(config_json)?;
    let map = EventMap::build(&cfg).map_err(value_error)?;
    map.save(std::path::Path::new(path)).map_err(value_error)
}

/// A map as a person names it (`procedural`, `vienna`, a `.csv` street
/// graph, a `.json` map) as `(map.source, map.path)`, resolved by
/// env-core (`env_core::config::named_map`) with `vienna` read from
/// `data_dir` (default: `$CONCOMM_DATA_DIR`, else `../shared/data`).
#[pyfunction]
#[pyo3(signature = (name, data_dir=None))]
fn named_map(name: &str, data_dir: Option<&str>) -> PyResult<(String, String)> {
    let dir = data_dir
        .map(std::path::PathBuf::from)
        .unwrap_or_else(env_core::config::data_dir);
    let (source, path) = env_core::config::named_map(name, &dir).map_err(value_error)?;
    Ok((source.name().to_string(), path))
}

/// M worlds with the unit-box action interface and the optional message
/// channel; the engine of both `parallel_env` (M = 1, no auto-reset) and
/// `VectorEnv`.
#[pyclass(module = "mobile_sensing._core")]
struct Batch {
    inner: VecWorld,
    config: WorldConfig,
    num_envs: usize,
    n: usize,
    obs_dim: usize,
    comm_dim: usize,
    /// `[M, N, comm_dim]`: message each vehicle received at the last step.
    received: Vec<f32>,
    // Scratch buffers, reused between steps.
    messages: Vec<f32>,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    infos: Vec<StepInfo>,
    /// Actions gathered from the dict API's dict, reused between steps.
    single_actions: Vec<f32>,
    /// Final observations of `step_single`, which returns none.
    single_final_obs: Vec<f32>,
    /// Observation arrays `step` returned before, kept for reuse (see
    /// [`Batch::output_array`]).
    spare_outputs: Vec<Py<PyArray3<f32>>>,
}

/// Spare output arrays a `Batch` keeps: two per step (observations and
/// final observations), for a caller that drops a step's arrays within two
/// steps.
const SPARE_OUTPUTS: usize = 4;

impl Batch {
    /// A C-contiguous float32 array of shape `dims` for `step` to fill
    /// completely. One that an earlier step returned is reused when only
    /// this batch still refers to it: the caller has dropped it, with every
    /// view and tensor sharing its memory, so nobody sees it being written.
    /// That spares allocating and zeroing it (for 64 worlds, 100 KB twice a
    /// step, 5 to 12 us measured, the upper end when the other thread
    /// wrote it last). A spare the caller reshaped, retyped or froze in
    /// place before dropping it is not reused.
    fn output_array<'py>(
        &mut self,
        py: Python<'py>,
        dims: [usize; 3],
    ) -> Bound<'py, PyArray3<f32>> {
        let fits = |a: &Bound<'py, PyArray3<f32>>| {
            // SAFETY: `a` is a live array and this thread holds the GIL, so
            // its reference count and flags are valid to read.
            let (references, flags) = unsafe {
                (
                    pyo3::ffi::Py_REFCNT(a.as_ptr()),
                    (*a.as_array_ptr()).fields.flags,
                )
            };
            references == 2 // the list's reference and `a` itself
                && a.shape() == dims
                && a.is_c_contiguous()
                && flags & numpy::npyffi::flags::NPY_ARRAY_WRITEABLE != 0
                && a.dtype().is_equiv_to(&numpy::dtype::<f32>(py))
        };
        if let Some(a) = self
            .spare_outputs
            .iter()
            .map(|a| a.bind(py).clone())
            .find(|a| fits(a))
        {
            return a;
        }
        let a = PyArray3::<f32>::zeros(py, dims, false);
        if self.spare_outputs.len() < SPARE_OUTPUTS {
            self.spare_outputs.push(a.clone().unbind());
        }
        a
    }

    fn full_obs_dim(&self) -> usize {
        self.obs_dim + self.comm_dim
    }

    /// Writes `[M, N, obs_dim + comm_dim]`: world observations followed by
    /// the received messages (zeros for worlds that just reset).
    fn assemble(&self, world_obs: &[f32], reset_mask: &[bool], out: &mut [f32]) {
        let (d, k) = (self.obs_dim, self.comm_dim);
        for (idx, row) in out.chunks_exact_mut(d + k).enumerate() {
            row[..d].copy_from_slice(&world_obs[idx * d..(idx + 1) * d]);
            if k > 0 {
                let m = idx / self.n;
                if reset_mask[m] {
                    row[d..].fill(0.0);
                } else {
                    row[d..].copy_from_slice(&self.received[idx * k..(idx + 1) * k]);
                }
            }
        }
    }

    /// Steps every world and writes `[M, N, obs_dim + comm_dim]`
    /// observations and final observations into `obs_out` and `fin_out`.
    fn step_rust(
        &mut self,
        actions: &[f32],
        obs_out: &mut [f32],
        fin_out: &mut [f32],
    ) -> Result<(), EnvError> {
        let (m, n, a) = (self.num_envs, self.n, self.act_dim());
        if actions.len() != m * n * a {
            return Err(EnvError::Shape {
                what: "actions",
                expected: m * n * a,
                got: actions.len(),
            });
        }
        if let Some(bad) = actions.iter().position(|x| !x.is_finite()) {
            let (world, rest) = (bad / (n * a), bad % (n * a));
            return Err(EnvError::InvalidAction {
                vehicle: rest / a,
                message: format!(
                    "in env {world}: action component {} is {}; expected a finite number",
                    rest % a,
                    actions[bad]
                ),
            });
        }
        let k = self.comm_dim;
        if k > 0 {
            for (msg, u) in self
                .messages
                .chunks_exact_mut(k)
                .zip(actions.chunks_exact(a))
            {
                for (dst, &src) in msg.iter_mut().zip(&u[2..]) {
                    *dst = src.clamp(-1.0, 1.0);
                }
            }
            // Broadcast before moving: positions and clock of this step.
            self.inner
                .aggregate_messages(&self.messages, k, &mut self.received)?;
        }
        // Without a message part the worlds write straight into the
        // caller's arrays. Each world maps its own actions on the thread
        // that steps it.
        let (observations, final_observations) = if k == 0 {
            (&mut *obs_out, &mut *fin_out)
        } else {
            (self.obs.as_mut_slice(), self.final_obs.as_mut_slice())
        };
        self.inner.step_unit_into(
            actions,
            a,
            VecStepOut {
                observations,
                final_observations,
                rewards: &mut self.rewards,
                terminated: &mut self.terminated,
                truncated: &mut self.truncated,
                infos: &mut self.infos,
            },
        )?;
        if k == 0 {
            return Ok(());
        }
        let auto = self.inner.auto_reset();
        let reset_mask: Vec<bool> = (0..m)
            .map(|w| auto && (self.terminated[w] || self.truncated[w]))
            .collect();
        self.assemble(&self.obs, &reset_mask, obs_out);
        self.assemble(&self.final_obs, &vec![false; m], fin_out);
        Ok(())
    }
}

/// The actions as one slice, after checking their shape against `want`
/// and that they are C-contiguous.
fn action_slice<'a, D: numpy::ndarray::Dimension>(
    actions: &'a numpy::PyReadonlyArray<'_, f32, D>,
    want: &[usize],
) -> PyResult<&'a [f32]> {
    let shape = actions.shape();
    if shape != want {
        return Err(PyValueError::new_err(format!(
            "actions have shape {shape:?}, expected {want:?}"
        )));
    }
    actions
        .as_slice()
        .map_err(|_| PyTypeError::new_err("actions must be a C-contiguous float32 array"))
}

/// The values of an array just made, to fill.
///
/// # Safety
/// No other reference to `a` may exist while the slice is used.
#[allow(clippy::mut_from_ref)] // as numpy's own `as_slice_mut`, under the contract above
unsafe fn fresh_values<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    a: &'a Bound<'_, numpy::PyArray<T, D>>,
) -> PyResult<&'a mut [T]> {
    // SAFETY: the caller's contract; the array is C-contiguous.
    unsafe { a.as_slice_mut() }.map_err(|e| PyValueError::new_err(e.to_string()))
}

/// `step`'s info dict: one value per world for the world's own values, one
/// per vehicle (`[M, N]`) for `battery`, `sensing`, `penalty`, `cost` (1 on
/// a depletion event) and `alive`.
fn info_dict<'py>(
    py: Python<'py>,
    infos: &[StepInfo],
    vehicles: &[env_core::VehicleStep],
    n: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    // One column per world value but the two flags, which `step` returns
    // as arrays of their own; all filled in one pass over the worlds (an
    // indirect call per value, through `&dyn Fn`, was a measurable part of
    // the step).
    const COLUMNS: usize = 7;
    let names = &StepInfo::FIELDS[..COLUMNS];
    let columns: Vec<_> = names
        .iter()
        .map(|_| PyArray1::<f64>::zeros(py, infos.len(), false))
        .collect();
    {
        // SAFETY: the columns were just made here and nothing else refers
        // to them yet.
        let mut values: Vec<&mut [f64]> = Vec::with_capacity(names.len());
        for c in &columns {
            values.push(unsafe { fresh_values(c)? });
        }
        for (k, i) in infos.iter().enumerate() {
            let row = i.as_f64s();
            for (column, value) in values.iter_mut().zip(row) {
                column[k] = value;
            }
        }
    }
    for (name, column) in names.iter().zip(columns) {
        d.set_item(name, column)?;
    }
    // Made at their final shape: a 1-D array reshaped afterwards costs a
    // second array object, about half a microsecond.
    let dims = [infos.len(), n];
    let zeros = || PyArray2::<f32>::zeros(py, dims, false);
    let (battery, sensing, penalty, cost) = (zeros(), zeros(), zeros(), zeros());
    let alive = PyArray2::<bool>::zeros(py, dims, false);
    {
        // SAFETY: the four arrays were just made here and nothing else
        // refers to them yet.
        let (b, s, p, c, a) = unsafe {
            (
                fresh_values(&battery)?,
                fresh_values(&sensing)?,
                fresh_values(&penalty)?,
                fresh_values(&cost)?,
                fresh_values(&alive)?,
            )
        };
        // One pass over the vehicles for all five.
        let outs = b
            .iter_mut()
            .zip(s.iter_mut())
            .zip(p.iter_mut())
            .zip(c.iter_mut())
            .zip(a);
        for (((((b, s), p), c), a), v) in outs.zip(vehicles) {
            (*b, *s, *p, *c, *a) = (v.battery, v.sensing, v.penalty, v.cost, v.alive);
        }
    }
    d.set_item("battery", battery)?;
    d.set_item("sensing", sensing)?;
    d.set_item("penalty", penalty)?;
    d.set_item("cost", cost)?;
    d.set_item("alive", alive)?;
    Ok(d)
}

fn array3<'py>(
    py: Python<'py>,
    data: &[f32],
    dims: [usize; 3],
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    PyArray1::from_slice(py, data)
        .reshape(dims)
        .map_err(|e| PyValueError::new_err(e.to_string()))
}

#[pymethods]
impl Batch {
    /// `Batch(config_json, num_envs, comm_dim, auto_reset, threads=None)`.
    #[new]
    #[pyo3(signature = (config_json, num_envs, comm_dim, auto_reset, threads=None))]
    fn new(
        config_json: &str,
        num_envs: usize,
        comm_dim: usize,
        auto_reset: bool,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let valid = parse_valid_config(config_json)?;
        let config: WorldConfig = (*valid).clone();
        if comm_dim > 64 {
            return Err(PyValueError::new_err(format!(
                "comm_dim must be in [0, 64], got {comm_dim}"
            )));
        }
        if comm_dim > 0 && config.comm.received_dim(comm_dim) != comm_dim {
            return Err(PyValueError::new_err(format!(
                "comm.aggregation = \"{}\" is for the native learners only: the Python \
                 environments deliver comm_dim = {comm_dim} received values per vehicle, \
                 expected the \"mean\" aggregation (or comm_dim = 0)",
                format!("{:?}", config.comm.aggregation).to_lowercase()
            )));
        }
        let map = Arc::new(EventMap::build(&config).map_err(value_error)?);
        let mut inner = VecWorld::from_valid(valid, map, num_envs, threads).map_err(value_error)?;
        inner.set_auto_reset(auto_reset);
        let n = config.num_vehicles;
        let obs_dim = inner.worlds()[0].obs_dim();
        Ok(Self {
            inner,
            config,
            num_envs,
            n,
            obs_dim,
            comm_dim,
            received: vec![0.0; num_envs * n * comm_dim],
            messages: vec![0.0; num_envs * n * comm_dim],
            obs: vec![0.0; num_envs * n * obs_dim],
            final_obs: vec![0.0; num_envs * n * obs_dim],
            rewards: vec![0.0; num_envs * n],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            infos: vec![StepInfo::default(); num_envs],
            single_actions: Vec::new(),
            single_final_obs: Vec::new(),
            spare_outputs: Vec::new(),
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }
    #[getter]
    fn num_vehicles(&self) -> usize {
        self.n
    }
    /// Observation length including the message part.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.full_obs_dim()
    }
    /// Observation length of the world alone.
    #[getter]
    fn world_obs_dim(&self) -> usize {
        self.obs_dim
    }
    #[getter]
    fn act_dim(&self) -> usize {
        2 + self.comm_dim
    }
    #[getter]
    fn comm_dim(&self) -> usize {
        self.comm_dim
    }
    /// The resolved config as JSON.
    #[getter]
    fn config_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.config).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Resets every world from `seed`; returns observations `[M, N, D]`.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray3<f32>>> {
        self.received.fill(0.0);
        self.inner.reset(seed, &mut self.obs).map_err(value_error)?;
        let mut out = vec![0.0; self.num_envs * self.n * self.full_obs_dim()];
        self.assemble(&self.obs, &vec![true; self.num_envs], &mut out);
        array3(py, &out, [self.num_envs, self.n, self.full_obs_dim()])
    }

    /// Resets world m with exactly `seeds[m]` (the native evaluation seeding).
    fn reset_with_seeds<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Vec<u64>,
    ) -> PyResult<Bound<'py, PyArray3<f32>>> {
        self.received.fill(0.0);
        self.inner
            .reset_with_seeds(&seeds, &mut self.obs)
            .map_err(value_error)?;
        let mut out = vec![0.0; self.num_envs * self.n * self.full_obs_dim()];
        self.assemble(&self.obs, &vec![true; self.num_envs], &mut out);
        array3(py, &out, [self.num_envs, self.n, self.full_obs_dim()])
    }

    /// Steps with unit-box actions `[M, N, 2 + comm_dim]` (float32,
    /// C-contiguous). Returns (obs, rewards, terminated, truncated,
    /// final_obs, info) with the GIL released while the worlds step.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray3<'py, f32>,
    ) -> PyResult<(
        Bound<'py, PyArray3<f32>>,
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray3<f32>>,
        Bound<'py, PyDict>,
    )> {
        let acts = action_slice(&actions, &[self.num_envs, self.n, self.act_dim()])?;
        let fd = self.full_obs_dim();
        let (m, n) = (self.num_envs, self.n);
        let obs = self.output_array(py, [m, n, fd]);
        let fin = self.output_array(py, [m, n, fd]);
        {
            // SAFETY: both arrays are C-contiguous, initialised and writeable,
            // and no other reference to them exists until this function
            // returns (`output_array`: new, or held only by this batch).
            let (obs_out, fin_out) = unsafe {
                (
                    obs.as_slice_mut()
                        .map_err(|e| PyValueError::new_err(e.to_string()))?,
                    fin.as_slice_mut()
                        .map_err(|e| PyValueError::new_err(e.to_string()))?,
                )
            };
            let this = &mut *self;
            py.detach(|| this.step_rust(acts, obs_out, fin_out))
                .map_err(value_error)?;
        }
        // From the step itself, not from worlds that auto-reset after it.
        let info = info_dict(py, &self.infos, self.inner.last_step(), n)?;
        let rewards = PyArray2::<f32>::zeros(py, [m, n], false);
        // SAFETY: just made here, and nothing else refers to it yet.
        unsafe { fresh_values(&rewards)? }.copy_from_slice(&self.rewards);
        Ok((
            obs,
            rewards,
            PyArray1::from_slice(py, &self.terminated),
            PyArray1::from_slice(py, &self.truncated),
            fin,
            info,
        ))
    }

    /// The dict API's step, for a batch of one world: actions `[N, 2 +
    /// comm_dim]` (float32, C-contiguous). Returns plain Python values
    /// where `step` returns arrays, since the dict API turns them into
    /// per-agent entries anyway: (obs `[N, D]`, rewards, alive, truncated,
    /// the six per-world info values (`agent_dicts::world_info_values`),
    /// battery, sensing, penalty, cost), the per-vehicle values as lists. The GIL
    /// is released while the world steps.
    #[allow(clippy::type_complexity)]
    fn step_single<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Vec<f32>,
        Vec<bool>,
        bool,
        [f64; 6],
        Vec<f32>,
        Vec<f32>,
        Vec<f32>,
        Vec<f32>,
    )> {
        let acts = action_slice(&actions, &[self.n, self.act_dim()])?;
        let obs = self.step_one_world(py, acts)?;
        let common = agent_dicts::world_info_values(&self.infos[0]);
        let last = self.inner.last_step();
        Ok((
            obs,
            self.rewards.clone(),
            last.iter().map(|v| v.alive).collect(),
            self.truncated[0],
            common,
            last.iter().map(|v| v.battery).collect(),
            last.iter().map(|v| v.sensing).collect(),
            last.iter().map(|v| v.penalty).collect(),
            last.iter().map(|v| v.cost).collect(),
        ))
    }

    /// The dict API's step in its common case, with its dicts built here
    /// (see `agent_dicts`): every one of `agents` (the env's
    /// `possible_agents`, all alive) has a finite float32 vector action in
    /// the dict `actions`. Returns (observations, rewards, terminations,
    /// truncations, infos, agents alive after the step), infos keyed by
    /// `info_keys`; or None, with no world moved, when the case does not
    /// apply and the caller's checking path must take the step.
    fn step_agent_dicts<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
        agents: &Bound<'py, PyList>,
        info_keys: &Bound<'py, PyTuple>,
    ) -> PyResult<Option<Bound<'py, PyTuple>>> {
        if agents.len() != self.n {
            return Err(PyValueError::new_err(format!(
                "agents has {} names, expected one per vehicle ({})",
                agents.len(),
                self.n
            )));
        }
        let mut acts = std::mem::take(&mut self.single_actions);
        acts.resize(self.n * self.act_dim(), 0.0);
        let gathered = agent_dicts::gather_actions(actions, agents, self.act_dim(), &mut acts);
        let stepped = match gathered {
            Ok(true) => self.step_one_world(py, &acts).map(Some),
            Ok(false) => Ok(None),
            Err(e) => Err(e),
        };
        self.single_actions = acts;
        let Some(obs) = stepped? else {
            return Ok(None);
        };
        agent_dicts::step_dicts(
            py,
            agents,
            info_keys,
            &obs,
            agent_dicts::OneWorldStep {
                rewards: &self.rewards,
                vehicles: self.inner.last_step(),
                world: &self.infos[0],
                truncated: self.truncated[0],
            },
        )
        .map(Some)
    }

    /// Global state of world `env` (`N * world_obs_dim` values).
    fn state<'py>(&self, py: Python<'py>, env: usize) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let w = self.world(env)?;
        Ok(PyArray1::from_slice(py, w.observations()))
    }

    /// A dict of numpy arrays describing world `env` now.
    fn world_state<'py>(&self, py: Python<'py>, env: usize) -> PyResult<Bound<'py, PyDict>> {
        let w = self.world(env)?;
        let c = w.config();
        let d = PyDict::new(py);
        let flat2 =
            |v: Vec<f32>, rows: usize, cols: usize| -> PyResult<Bound<'py, PyArray2<f32>>> {
                PyArray1::from_vec(py, v)
                    .reshape([rows, cols])
                    .map_err(|e| PyValueError::new_err(e.to_string()))
            };
        let n = w.num_vehicles();
        d.set_item(
            "positions",
            flat2(w.positions().iter().flatten().copied().collect(), n, 2)?,
        )?;
        d.set_item("batteries", PyArray1::from_slice(py, w.batteries()))?;
        d.set_item("alive", PyArray1::from_slice(py, w.alive()))?;
        d.set_item(
            "last_actions",
            flat2(w.last_actions().iter().flatten().copied().collect(), n, 2)?,
        )?;
        let mut grid = vec![0.0; c.width * c.height];
        w.intensity_grid(&mut grid).map_err(value_error)?;
        d.set_item("intensities", flat2(grid, c.height, c.width)?)?;
        let levels = w.map().hour_levels(w.hour() as usize).to_vec();
        let levels = PyArray1::from_vec(py, levels)
            .reshape([c.height, c.width])
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        d.set_item("levels", levels)?;
        let st = &w.map().stations;
        d.set_item(
            "stations",
            flat2(st.iter().flatten().copied().collect(), st.len(), 2)?,
        )?;
        d.set_item("step", w.step_count())?;
        d.set_item("hour", w.hour())?;
        d.set_item("sensing", PyArray1::from_slice(py, w.last_sensing()))?;
        d.set_item("penalty", PyArray1::from_slice(py, w.last_penalty()))?;
        d.set_item("cost", PyArray1::from_slice(py, w.last_cost()))?;
        let g = c.seen_map;
        d.set_item("seen_map", flat2(w.seen_map().to_vec(), g, g)?)?;
        let path: Vec<f32> = w.recent_path().iter().flatten().copied().collect();
        let path = PyArray1::from_vec(py, path)
            .reshape([n, c.recent_path, 2])
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        d.set_item("recent_path", path)?;
        Ok(d)
    }

    /// The map's hourly event levels, `[24, H, W]` uint8.
    fn event_levels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let w = self.world(0)?;
        let c = w.config();
        PyArray1::from_slice(py, &w.map().levels)
            .reshape([24, c.height, c.width])
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Messages received at the last step, `[M, N, comm_dim]`.
    fn received_messages<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        array3(py, &self.received, [self.num_envs, self.n, self.comm_dim])
    }

    /// RGB picture of world `env`, `[H * cell_px, W * cell_px, 3]` uint8.
    fn render<'py>(
        &self,
        py: Python<'py>,
        env: usize,
        cell_px: usize,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let w = self.world(env)?;
        let (h, wd, img) = render_rgb(w, cell_px).map_err(value_error)?;
        PyArray1::from_vec(py, img)
            .reshape([h, wd, 3])
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// PNG bytes of world `env`'s picture.
    fn render_png(&self, env: usize, cell_px: usize) -> PyResult<Vec<u8>> {
        let w = self.world(env)?;
        let (h, wd, img) = render_rgb(w, cell_px).map_err(value_error)?;
        Ok(encode_png(wd, h, &img))
    }

    /// The dynamic state as JSON (worlds, episode counters, received messages).
    fn snapshot_json(&self) -> PyResult<String> {
        let v = serde_json::json!({
            "batch": self.inner.snapshot(),
            "received": self.received,
        });
        serde_json::to_string(&v).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Continues from [`Batch::snapshot_json`] output.
    fn restore_json(&mut self, text: &str) -> PyResult<()> {
        #[derive(serde::Deserialize)]
        struct Snap {
            batch: VecWorldSnapshot,
            received: Vec<f32>,
        }
        let snap: Snap = serde_json::from_str(text)
            .map_err(|e| PyValueError::new_err(format!("corrupted environment snapshot: {e}")))?;
        if snap.received.len() != self.received.len() {
            return Err(PyValueError::new_err(format!(
                "corrupted environment snapshot: {} received-message values, expected {}",
                snap.received.len(),
                self.received.len()
            )));
        }
        self.inner.restore(&snap.batch).map_err(value_error)?;
        self.received.copy_from_slice(&snap.received);
        Ok(())
    }

    /// Aggregates raw messages `[N, k]` in world `env` (for inspection).
    fn aggregate_messages<'py>(
        &self,
        py: Python<'py>,
        env: usize,
        messages: PyReadonlyArray1<'py, f32>,
        dim: usize,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let w = self.world(env)?;
        let m = messages
            .as_slice()
            .map_err(|_| PyTypeError::new_err("messages must be C-contiguous float32"))?;
        // The output is sized from `dim`, so check it against the messages
        // first: a huge `dim` from Python must not size an allocation.
        let n = w.num_vehicles();
        if n.checked_mul(dim) != Some(m.len()) {
            return Err(PyValueError::new_err(format!(
                "messages has {} values; expected {n} vehicles x dim {dim}",
                m.len()
            )));
        }
        let mut out = vec![0.0; n * w.received_dim(dim)];
        w.aggregate_messages(m, dim, &mut out)
            .map_err(value_error)?;
        Ok(PyArray1::from_vec(py, out))
    }
}

impl Batch {
    /// Steps a batch of one world with unit-box actions `[N, 2 + comm_dim]`
    /// and returns its observations `[N, D]` (the GIL released while it
    /// steps); the rest of the step is left in the batch's buffers.
    fn step_one_world<'py>(
        &mut self,
        py: Python<'py>,
        acts: &[f32],
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        if self.num_envs != 1 {
            return Err(PyValueError::new_err(format!(
                "step_single needs a batch of one world, this one has {}",
                self.num_envs
            )));
        }
        let obs = PyArray2::<f32>::zeros(py, [self.n, self.full_obs_dim()], false);
        let mut fin = std::mem::take(&mut self.single_final_obs);
        fin.resize(self.n * self.full_obs_dim(), 0.0);
        let stepped = {
            // SAFETY: the array was just created here, is C-contiguous and no
            // other reference to it exists until this function returns.
            let obs_out =
                unsafe { obs.as_slice_mut() }.map_err(|e| PyValueError::new_err(e.to_string()))?;
            let this = &mut *self;
            py.detach(|| this.step_rust(acts, obs_out, &mut fin))
        };
        self.single_final_obs = fin;
        stepped.map_err(value_error)?;
        Ok(obs)
    }

    fn world(&self, env: usize) -> PyResult<&env_core::World> {
        self.inner.worlds().get(env).ok_or_else(|| {
            PyValueError::new_err(format!(
                "env index {env} out of range; expected 0..{}",
                self.num_envs
            ))
        })
    }
}

/// The execution phase for a policy in Python (`env_core::execution`): one
/// world per seed, stepped together with unit-box actions `[M, N, 2]`, the
/// statistics recorded by the same code as `concomm eval`'s.
/// `mobile_sensing.evaluation.execution_phase` drives it.
#[pyclass(module = "mobile_sensing._core")]
struct ExecutionPhase {
    inner: env_core::execution::ExecutionPhase,
    n: usize,
    obs_dim: usize,
}

#[pymethods]
impl ExecutionPhase {
    /// `ExecutionPhase(config_json, seeds, steps)`: the worlds, reset.
    #[new]
    fn new(config_json: &str, seeds: Vec<u64>, steps: u32) -> PyResult<Self> {
        let config = parse_config(config_json)?;
        let inner =
            env_core::execution::ExecutionPhase::new(config, &seeds, steps).map_err(value_error)?;
        let n = inner.worlds()[0].num_vehicles();
        let obs_dim = inner.worlds()[0].obs_dim();
        Ok(Self { inner, n, obs_dim })
    }

    /// Every world's observations `[M, N, obs_dim]` (a world whose episode
    /// has ended keeps its last ones).
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let m = self.inner.worlds().len();
        let mut out = Vec::with_capacity(m * self.n * self.obs_dim);
        for w in self.inner.worlds() {
            out.extend_from_slice(w.observations());
        }
        PyArray1::from_vec(py, out)
            .reshape([m, self.n, self.obs_dim])
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Steps every running world with `actions` (`[M, N, 2]` float32 in the
    /// unit box).
    fn step(&mut self, actions: PyReadonlyArray3<'_, f32>) -> PyResult<()> {
        let m = self.inner.worlds().len();
        let shape = actions.shape().to_vec();
        if shape != [m, self.n, 2] {
            return Err(PyValueError::new_err(format!(
                "actions of shape {shape:?}; expected [{m}, {}, 2] (worlds, vehicles, speed and angle)",
                self.n
            )));
        }
        let acts = actions
            .as_slice()
            .map_err(|_| PyTypeError::new_err("actions must be C-contiguous float32"))?;
        self.inner.step(acts).map_err(value_error)
    }

    /// Whether every episode has ended.
    #[getter]
    fn done(&self) -> bool {
        self.inner.done()
    }

    /// Whether each world's episode is still running, `[M]`.
    #[getter]
    fn running(&self) -> Vec<bool> {
        self.inner.running().to_vec()
    }

    /// The per-vehicle, per-step means (`env_core::execution::ExecutionStats`)
    /// as a dict.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.stats().map_err(value_error)?;
        let d = PyDict::new(py);
        d.set_item("sensing", s.sensing)?;
        d.set_item("penalty", s.penalty)?;
        d.set_item("avg_reward", s.avg_reward)?;
        d.set_item("coverage", s.coverage)?;
        d.set_item("depletions_per_million", s.depletions_per_million)?;
        d.set_item("charging_share", s.charging_share)?;
        d.set_item("station_use", s.station_use)?;
        d.set_item("stations_used", s.stations_used)?;
        d.set_item("mean_speed", s.mean_speed)?;
        d.set_item("heading_hist", s.heading_hist.to_vec())?;
        d.set_item("reward_spread", s.reward_spread)?;
        d.set_item("visits", s.visits)?;
        Ok(d)
    }
}

/// The TensorBoard (and Weights & Biases) tag of a metrics column:
/// `eval/...` for the execution phase's numbers, `train/...` for the rest.
#[pyfunction]
fn metric_tag(column: &str) -> String {
    env_core::tensorboard::tag(column)
}

/// A TensorBoard event file in a run folder (`env_core::tensorboard`, the
/// writer `concomm train` uses): one per sitting, appended to at each
/// evaluation with every metrics column.
#[pyclass(module = "mobile_sensing._core")]
struct EventWriter {
    inner: env_core::tensorboard::EventWriter,
}

#[pymethods]
impl EventWriter {
    /// `EventWriter(dir, resumed_at=None)`: this sitting's file in `dir`.
    #[new]
    #[pyo3(signature = (dir, resumed_at=None))]
    fn new(dir: &str, resumed_at: Option<u64>) -> PyResult<Self> {
        let inner =
            env_core::tensorboard::EventWriter::create(std::path::Path::new(dir), resumed_at)
                .map_err(value_error)?;
        Ok(Self { inner })
    }

    /// Appends one evaluation: `scalars` maps column names to numbers.
    fn write(&mut self, step: u64, scalars: Vec<(String, f64)>) -> PyResult<()> {
        let pairs: Vec<(&str, f64)> = scalars.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        self.inner.write_scalars(step, &pairs).map_err(value_error)
    }

    /// The file's path.
    #[getter]
    fn path(&self) -> String {
        self.inner.path().display().to_string()
    }
}

/// The compiled core of `mobile_sensing`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Batch>()?;
    m.add_class::<ExecutionPhase>()?;
    m.add_class::<EventWriter>()?;
    m.add_function(wrap_pyfunction!(metric_tag, m)?)?;
    m.add_function(wrap_pyfunction!(resolve_config, m)?)?;
    m.add_function(wrap_pyfunction!(resolve_layers, m)?)?;
    m.add_function(wrap_pyfunction!(config_toml, m)?)?;
    m.add_function(wrap_pyfunction!(obs_dim, m)?)?;
    m.add_function(wrap_pyfunction!(save_map, m)?)?;
    m.add_function(wrap_pyfunction!(named_map, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
