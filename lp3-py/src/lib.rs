//! `import lp3`: lp3 policies in Python, evaluated by lp3-runtime (the same code, so the same
//! bits, as the Rust runtime and the firmware).
//!
//! ```python
//! import lp3, numpy as np
//! p = lp3.Policy.load("policy.lp3")
//! a = p.act(np.zeros(p.observation_dim), percentile=0.5)   # one observation -> one action
//! A = p.act(np.zeros((32, p.observation_dim)), eps=[0.1, 0.05])   # a batch
//! ```
//!
//! Every error is a Python exception carrying lp3's message: `lp3.Lp3Error` (a `ValueError`)
//! for a file, observation or preference the runtime refuses, `OSError` for an unreadable file.

use lp3_model_format::{Layer, Role};
use lp3_runtime::{Preference, PreferenceSelector};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

pyo3::create_exception!(
    lp3,
    Lp3Error,
    PyValueError,
    "A model file, observation or preference that lp3 refuses; the message says what is wrong."
);

type RuntimePolicy<'a> = lp3_runtime::Policy<'a>;

self_cell::self_cell!(
    /// The file's bytes and the validated policy that borrows them.
    struct Loaded {
        owner: Vec<u8>,
        #[covariant]
        dependent: RuntimePolicy,
    }
);

/// An lp3 policy file, validated and ready to act.
#[pyclass(frozen, name = "Policy", module = "lp3")]
struct Policy {
    inner: Loaded,
}

fn lp3_error(e: impl std::fmt::Display) -> PyErr {
    Lp3Error::new_err(e.to_string())
}

/// `x` as a C-contiguous float32 numpy array (lists, float64 arrays and scalars convert).
fn f32_array<'py>(x: &Bound<'py, PyAny>, what: &str) -> PyResult<PyReadonlyArrayDyn<'py, f32>> {
    let numpy = x.py().import("numpy")?;
    let array = numpy
        .call_method1("ascontiguousarray", (x, "float32"))
        .map_err(|e| lp3_error(format!("{what}: not convertible to a float32 array: {e}")))?;
    array.extract().map_err(|e| lp3_error(format!("{what}: {e}")))
}

/// The rows of a `[n]` or `[batch, n]` array with `n == width`; whether it was batched.
fn rows<'a>(
    x: &'a PyReadonlyArrayDyn<'_, f32>,
    width: usize,
    what: &str,
) -> PyResult<(Vec<&'a [f32]>, bool)> {
    let values = x.as_slice().map_err(lp3_error)?;
    let batched = match x.ndim() {
        1 => false,
        2 => true,
        n => return Err(lp3_error(format!("{what}: expected 1 or 2 dimensions, got {n}"))),
    };
    let found = x.shape().last().copied().unwrap_or(0);
    if found != width {
        return Err(lp3_error(format!(
            "{what}: {found} values per row, the policy takes {width}"
        )));
    }
    if width == 0 {
        return Err(lp3_error(format!("{what}: empty rows")));
    }
    Ok((values.chunks(width).collect(), batched))
}

/// The preference of each row: one for all rows, or one per row.
enum Preferences {
    Shared(Preference),
    PerRow(Vec<Preference>),
}

impl Preferences {
    fn get(&self, row: usize) -> &Preference {
        match self {
            Preferences::Shared(p) => p,
            Preferences::PerRow(v) => &v[row],
        }
    }
}

impl Policy {
    fn policy(&self) -> &RuntimePolicy<'_> {
        self.inner.borrow_dependent()
    }

    /// The selector after `percentile`: a float for every learned p(ε), or a dict
    /// `{objective name: percentile}`; `None` keeps every distribution at its median.
    fn selector(&self, percentile: Option<&Bound<'_, PyAny>>) -> PyResult<PreferenceSelector<'_, '_>> {
        let policy = self.policy();
        let mut selector = policy.selector();
        let Some(p) = percentile else {
            return Ok(selector);
        };
        if let Ok(map) = p.cast::<PyDict>() {
            for (name, q) in map.iter() {
                let name: String = name
                    .extract()
                    .map_err(|_| lp3_error("percentile: keys must be objective names"))?;
                let q: f32 = q
                    .extract()
                    .map_err(|_| lp3_error("percentile: values must be numbers"))?;
                selector
                    .set_percentile_by_name(&name, q)
                    .map_err(|e| lp3_error(format!("percentile of {name:?}: {e}")))?;
            }
            return Ok(selector);
        }
        let q: f32 = p
            .extract()
            .map_err(|_| lp3_error("percentile: a number in [0, 1] or a dict {objective: percentile}"))?;
        let dists = &policy.model().preference.distributions;
        if dists.is_empty() {
            return Err(lp3_error(
                "percentile given, but this policy has no learned p(ε): pass eps=, or neither for its preference",
            ));
        }
        for d in dists.iter() {
            selector
                .set_percentile(d.objective as usize, q)
                .map_err(lp3_error)?;
        }
        Ok(selector)
    }

    fn preferences(
        &self,
        count: usize,
        percentile: Option<&Bound<'_, PyAny>>,
        eps: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Preferences> {
        let policy = self.policy();
        let Some(eps) = eps else {
            return Ok(Preferences::Shared(*self.selector(percentile)?.preference()));
        };
        if percentile.is_some() {
            return Err(lp3_error("give percentile= or eps=, not both"));
        }
        let array = f32_array(eps, "eps")?;
        let (rows, batched) = rows(&array, policy.objective_count(), "eps")?;
        let check = |row: &[f32]| policy.preference(row).map_err(|e| lp3_error(format!("eps: {e}")));
        if !batched {
            return Ok(Preferences::Shared(check(rows[0])?));
        }
        if rows.len() != count {
            return Err(lp3_error(format!(
                "eps: {} rows for {count} observations",
                rows.len()
            )));
        }
        Ok(Preferences::PerRow(
            rows.into_iter().map(check).collect::<PyResult<_>>()?,
        ))
    }

    /// Runs `f(row index, obs row, preference, outputs)` on every row; returns the outputs as
    /// arrays of `[batch, action_dim]` (or `[action_dim]` for one observation).
    fn each_row<'py, const N: usize>(
        &self,
        obs: &Bound<'py, PyAny>,
        percentile: Option<&Bound<'py, PyAny>>,
        eps: Option<&Bound<'py, PyAny>>,
        f: impl Fn(
            &RuntimePolicy<'_>,
            &[f32],
            &Preference,
            &mut [f32],
            &mut [&mut [f32]; N],
        ) -> Result<(), String>,
    ) -> PyResult<Vec<Bound<'py, PyAny>>> {
        let policy = self.policy();
        let array = f32_array(obs, "obs")?;
        let (rows, batched) = rows(&array, policy.observation_dim(), "obs")?;
        let prefs = self.preferences(rows.len(), percentile, eps)?;
        let a = policy.action_dim();
        let mut outs: [Vec<f32>; N] = std::array::from_fn(|_| vec![0.0; rows.len() * a]);
        let mut scratch = vec![0.0; policy.scratch_len()];
        for (i, row) in rows.iter().enumerate() {
            let mut row_outs = outs.each_mut().map(|o| &mut o[i * a..(i + 1) * a]);
            f(policy, row, prefs.get(i), &mut scratch, &mut row_outs).map_err(|e| match batched {
                true => lp3_error(format!("row {i}: {e}")),
                false => lp3_error(e),
            })?;
        }
        let py = obs.py();
        outs.into_iter()
            .map(|v| {
                Ok(match batched {
                    true => Array2::from_shape_vec((rows.len(), a), v)
                        .map_err(lp3_error)?
                        .into_pyarray(py)
                        .into_any(),
                    false => Array1::from_vec(v).into_pyarray(py).into_any(),
                })
            })
            .collect()
    }
}

#[pymethods]
impl Policy {
    /// Reads and validates a model file (layout, CRC, every array); raises `Lp3Error` with the
    /// reason if it is not a valid lp3 file.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        let bytes = std::fs::read(&path).map_err(|e| {
            let message = format!("cannot read {}: {e}", path.display());
            match e.kind() {
                std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(message),
                _ => PyOSError::new_err(message),
            }
        })?;
        Self::validated(bytes).map_err(|e| lp3_error(format!("{}: {e}", path.display())))
    }

    /// Validates a model file's bytes.
    #[staticmethod]
    fn from_bytes(data: Vec<u8>) -> PyResult<Self> {
        Self::validated(data).map_err(lp3_error)
    }

    /// Number of observation values `act` takes per row.
    #[getter]
    fn observation_dim(&self) -> usize {
        self.policy().observation_dim()
    }

    /// Number of action values `act` returns per row.
    #[getter]
    fn action_dim(&self) -> usize {
        self.policy().action_dim()
    }

    /// The objectives' names, in the order of every ε.
    #[getter]
    fn objectives(&self) -> Vec<String> {
        self.policy()
            .model()
            .objectives
            .iter()
            .map(|o| o.name.to_owned())
            .collect()
    }

    /// Whether the learned p(ε) was certified before export: every percentile of the dial
    /// selects a support point whose policy met its constraints by the trainer's margin. False
    /// when the check failed (the file stores p(ε) as learned) and when there was none.
    #[getter]
    fn certified(&self) -> bool {
        self.policy().certified()
    }

    /// The file's certification record: `{"status": "held" | "failed" | "not_checked",
    /// "certified", and for a check "episodes", "confidence", "points_held", "points"}`.
    fn certification<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.policy().certification();
        let d = PyDict::new(py);
        d.set_item("status", c.name())?;
        d.set_item("certified", c.certified())?;
        if let Some(check) = c.check() {
            d.set_item("episodes", check.episodes)?;
            d.set_item("confidence", check.confidence)?;
            d.set_item("points_held", check.points_held)?;
            d.set_item("points", check.points)?;
        }
        Ok(d)
    }

    /// The task the policy was trained on.
    #[getter]
    fn task(&self) -> String {
        self.policy().model().provenance.task.to_owned()
    }

    /// The deterministic action (the Gaussian mean within the bounds) for one observation
    /// `[obs_dim]` or a batch `[batch, obs_dim]`. The preference: `eps` (one ε per objective,
    /// `[objectives]` for every row or `[batch, objectives]`), or `percentile` of each learned
    /// p(ε) (a number, or a dict `{objective: percentile}`), or neither: every p(ε) at its
    /// median, or the file's preference.
    #[pyo3(signature = (obs, percentile=None, eps=None))]
    fn act<'py>(
        &self,
        obs: &Bound<'py, PyAny>,
        percentile: Option<&Bound<'py, PyAny>>,
        eps: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mut out = self.each_row::<1>(obs, percentile, eps, |p, row, pref, scratch, [action]| {
            p.act(row, pref, scratch, action).map_err(|e| e.to_string())
        })?;
        Ok(out.remove(0))
    }

    /// `(mean, std)` of π(·|s, ε), unclipped, with the same arguments as `act`.
    #[pyo3(signature = (obs, percentile=None, eps=None))]
    fn gaussian<'py>(
        &self,
        obs: &Bound<'py, PyAny>,
        percentile: Option<&Bound<'py, PyAny>>,
        eps: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let mut out = self.each_row::<2>(obs, percentile, eps, |p, row, pref, scratch, [mean, std]| {
            p.gaussian(row, pref, scratch, mean, std)
                .map_err(|e| e.to_string())
        })?;
        let std = out.remove(1);
        Ok((out.remove(0), std))
    }

    /// The ε (one per objective) that `percentile` selects, as `act` would use it.
    #[pyo3(signature = (percentile=None))]
    fn preference<'py>(
        &self,
        py: Python<'py>,
        percentile: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let values = self.selector(percentile)?.preference().values().to_vec();
        Ok(Array1::from_vec(values).into_pyarray(py).into_any())
    }

    /// Each learned p(ε): `[{"objective", "support", "probabilities"}]` (empty for a
    /// single-preference policy).
    fn preference_distribution<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let model = self.policy().model();
        let list = PyList::empty(py);
        for d in model.preference.distributions.iter() {
            let entry = PyDict::new(py);
            entry.set_item("objective", model.objectives[d.objective as usize].name)?;
            entry.set_item("support", d.support.iter().collect::<Vec<f32>>())?;
            entry.set_item("probabilities", d.probabilities.iter().collect::<Vec<f32>>())?;
            list.append(entry)?;
        }
        Ok(list)
    }

    /// What the file holds (as `lp3 inspect` shows it), with its golden self-test's result.
    fn inspect<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let policy = self.policy();
        let model = policy.model();
        let d = PyDict::new(py);
        let p = &model.provenance;
        d.set_item("task", p.task)?;
        d.set_item("algorithm", p.algorithm)?;
        d.set_item("seed", p.seed)?;
        d.set_item("training_steps", p.training_steps)?;
        d.set_item("trainer_version", p.trainer_version)?;
        d.set_item("observation_dim", policy.observation_dim())?;
        d.set_item("action_dim", policy.action_dim())?;
        let objectives = PyList::empty(py);
        for o in model.objectives.iter() {
            let entry = PyDict::new(py);
            entry.set_item("name", o.name)?;
            match &o.role {
                Role::Task => entry.set_item("role", "task")?,
                Role::Constrained(c) => {
                    entry.set_item("role", "constrained")?;
                    entry.set_item("constraint", format!("{}{}", o.name, c.kind))?;
                }
            }
            objectives.append(entry)?;
        }
        d.set_item("objectives", objectives)?;
        d.set_item("preference_kind", model.preference.kind.name())?;
        d.set_item(
            "preference_base",
            model.preference.base.iter().collect::<Vec<f32>>(),
        )?;
        d.set_item("preference_distribution", self.preference_distribution(py)?)?;
        d.set_item("certification", self.certification(py)?)?;
        let layers: Vec<String> = model.network.layers.iter().map(describe).collect();
        d.set_item("layers", layers)?;
        d.set_item("head", model.head.name())?;
        d.set_item("action_low", model.action.low.iter().collect::<Vec<f32>>())?;
        d.set_item("action_high", model.action.high.iter().collect::<Vec<f32>>())?;
        d.set_item("clip", model.action.clip.name())?;
        d.set_item("golden_cases", model.golden.count)?;
        d.set_item("self_test_passed", self.self_test().is_ok())?;
        Ok(d)
    }

    /// Runs the file's golden cases through the runtime and compares every action bit; returns
    /// the number of cases checked, or raises `Lp3Error` naming the first mismatch.
    fn self_test(&self) -> PyResult<u32> {
        let policy = self.policy();
        let mut scratch = vec![0.0; policy.scratch_len()];
        let mut out = vec![0.0; policy.action_dim()];
        let checked = policy.self_test(&mut scratch, &mut out).map_err(lp3_error)?;
        Ok(checked as u32)
    }

    /// The file's golden cases, as the exporting runtime computed them:
    /// `{"obs": [n, obs_dim], "eps": [n, objectives], "action": [n, action_dim]}` (float32;
    /// `action` holds the exact expected bits).
    fn golden_cases<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let policy = self.policy();
        let (o, k, a) = (
            policy.observation_dim(),
            policy.objective_count(),
            policy.action_dim(),
        );
        let golden = policy.model().golden;
        let n = golden.count as usize;
        let (mut obs, mut eps, mut action) = (Vec::new(), Vec::new(), Vec::new());
        for row in golden.cases.rows(o + k + a).take(n) {
            let values: Vec<f32> = row.iter().collect();
            obs.extend_from_slice(&values[..o]);
            eps.extend_from_slice(&values[o..o + k]);
            action.extend_from_slice(&values[o + k..]);
        }
        let d = PyDict::new(py);
        for (name, values, width) in [("obs", obs, o), ("eps", eps, k), ("action", action, a)] {
            let array = Array2::from_shape_vec((n, width), values).map_err(lp3_error)?;
            d.set_item(name, array.into_pyarray(py))?;
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let model = self.policy().model();
        format!(
            "lp3.Policy(task={:?}, algorithm={:?}, observation_dim={}, action_dim={}, objectives={:?})",
            model.provenance.task,
            model.provenance.algorithm,
            self.observation_dim(),
            self.action_dim(),
            self.objectives()
        )
    }
}

impl Policy {
    fn validated(bytes: Vec<u8>) -> Result<Self, lp3_model_format::FormatError> {
        let inner = Loaded::try_new(bytes, |b| lp3_runtime::Policy::from_bytes(b))?;
        Ok(Policy { inner })
    }
}

fn describe(layer: &Layer<'_>) -> String {
    match layer {
        Layer::Linear { input, output, .. } => format!("linear {input}->{output}"),
        Layer::LinearF16 { input, output, .. } => format!("linear {input}->{output} f16"),
        Layer::LayerNorm { dim, .. } => format!("layer_norm {dim}"),
        Layer::Tanh => "tanh".to_owned(),
        Layer::Elu => "elu".to_owned(),
        Layer::Relu => "relu".to_owned(),
    }
}

#[pymodule]
fn lp3(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Policy>()?;
    m.add("Lp3Error", m.py().get_type::<Lp3Error>())?;
    // The digest of the sources this module was built from (`source_digest.rs`).
    m.add("__source_digest__", env!("LP3_SOURCE_DIGEST"))?;
    Ok(())
}
