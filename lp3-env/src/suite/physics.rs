//! MuJoCo physics for the Control Suite tasks: loading dm_control's models, stepping the way
//! dm_control steps, and named access to the quantities the tasks read.
//!
//! Stepping follows `dm_control.mujoco.Physics.step` with its default `legacy_step`: for the
//! Euler and implicit integrators, `mj_step2`, then `mj_step` for the remaining substeps, then
//! `mj_step1`, so that positions, orientations and position/velocity sensors agree with the new
//! `qpos`/`qvel` when the task reads them (a plain `mj_step` loop leaves them one substep old).

use super::SuiteError;
use mujoco_rs::mujoco_c::{mjtDisableBit, mjtIntegrator, mjtWarning};
use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_auxiliary::MjVfs;
use mujoco_rs::wrappers::mj_model::MjtObjBase;
use std::path::{Path, PathBuf};

/// Where `cargo xtask setup` puts dm_control's suite (baked at build time from
/// `.cargo/config.toml`); the environment variable `LP3_SUITE_DIR` overrides it at run time.
pub fn suite_dir() -> Result<PathBuf, SuiteError> {
    let dir = std::env::var_os("LP3_SUITE_DIR")
        .map(PathBuf::from)
        .or_else(|| option_env!("LP3_SUITE_DIR").map(PathBuf::from))
        .ok_or_else(|| SuiteError::MissingModels {
            path: PathBuf::from("(LP3_SUITE_DIR unset)"),
        })?;
    if dir.join("cartpole.xml").is_file() && dir.join("common").is_dir() {
        Ok(dir)
    } else {
        Err(SuiteError::MissingModels { path: dir })
    }
}

/// A loaded model and its simulation state.
pub struct Physics {
    data: MjData<Box<MjModel>>,
    n_sub_steps: usize,
    bad_qacc_seen: i32,
}

impl std::fmt::Debug for Physics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Physics")
            .field("nq", &self.model().ffi().nq)
            .field("nv", &self.model().ffi().nv)
            .field("nu", &self.model().ffi().nu)
            .field("n_sub_steps", &self.n_sub_steps)
            .finish()
    }
}

impl Physics {
    /// Loads `file` (e.g. `"walker.xml"`) from the suite directory as it is.
    pub fn load(file: &str, control_timestep: Option<f64>) -> Result<Self, SuiteError> {
        let path = suite_dir()?.join(file);
        let model = MjModel::from_xml(&path).map_err(|e| SuiteError::Load {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        Self::new(model, control_timestep)
    }

    /// Loads `file` after `edit` rewrote its text (dm_control edits some models before loading
    /// them); the includes under `common/` come from the suite directory.
    pub fn load_edited(
        file: &str,
        control_timestep: Option<f64>,
        edit: impl FnOnce(String) -> Result<String, SuiteError>,
    ) -> Result<Self, SuiteError> {
        let dir = suite_dir()?;
        let path = dir.join(file);
        let load_err = |reason: String| SuiteError::Load {
            path: path.clone(),
            reason,
        };
        let text = std::fs::read_to_string(&path).map_err(|e| load_err(e.to_string()))?;
        let text = edit(text)?;
        let mut vfs = MjVfs::new();
        vfs.add_from_buffer(file, text.as_bytes())
            .map_err(|e| load_err(e.to_string()))?;
        for entry in std::fs::read_dir(dir.join("common")).map_err(|e| load_err(e.to_string()))? {
            let entry = entry.map_err(|e| load_err(e.to_string()))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.ends_with(".xml") || name.ends_with(".png") {
                let bytes = std::fs::read(entry.path()).map_err(|e| load_err(e.to_string()))?;
                vfs.add_from_buffer(Path::new("common").join(&name), &bytes)
                    .map_err(|e| load_err(e.to_string()))?;
            }
        }
        let model = MjModel::from_xml_vfs(file, &vfs).map_err(|e| load_err(e.to_string()))?;
        Self::new(model, control_timestep)
    }

    fn new(model: MjModel, control_timestep: Option<f64>) -> Result<Self, SuiteError> {
        let timestep = model.opt().timestep;
        // dm_control's `compute_n_steps`: the control step must be a whole number of substeps.
        let n_sub_steps = match control_timestep {
            None => 1,
            Some(c) => {
                let n = (c / timestep).round();
                if (n * timestep - c).abs() > 1e-8 || n < 1.0 {
                    return Err(SuiteError::ControlTimestep {
                        control: c,
                        physics: timestep,
                    });
                }
                n as usize
            }
        };
        let data = MjData::new(Box::new(model));
        Ok(Physics {
            data,
            n_sub_steps,
            bad_qacc_seen: 0,
        })
    }

    /// The model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// The simulation state.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// Physics substeps per control step.
    pub fn n_sub_steps(&self) -> usize {
        self.n_sub_steps
    }

    /// Seconds per control step.
    pub fn control_timestep(&self) -> f64 {
        self.model().opt().timestep * self.n_sub_steps as f64
    }

    /// `mj_resetData`: the model's initial state, time 0, no warm start.
    pub fn reset(&mut self) {
        self.data.reset();
        self.bad_qacc_seen = 0;
    }

    /// dm_control's `after_reset`: `mj_forward` with actuation disabled.
    pub fn after_reset(&mut self) {
        let flag = mjtDisableBit::mjDSBL_ACTUATION as i32;
        let saved = self.data.model_opt().disableflags;
        self.data.model_opt_mut().disableflags = saved | flag;
        self.data.forward();
        self.data.model_opt_mut().disableflags = saved;
    }

    /// One control step: `ctrl` is written, then the substeps run as dm_control runs them.
    /// Returns false when MuJoCo reported a bad acceleration (it then resets the state itself).
    pub fn step(&mut self, ctrl: &[f64]) -> bool {
        self.data.ctrl_mut().copy_from_slice(ctrl);
        if self.model().opt().integrator == mjtIntegrator::mjINT_RK4 as i32 {
            for _ in 0..self.n_sub_steps {
                self.data.step();
            }
        } else {
            self.data.step2();
            for _ in 1..self.n_sub_steps {
                self.data.step();
            }
        }
        self.data.step1();
        let bad = self.data.warning()[mjtWarning::mjWARN_BADQACC as usize].number;
        let stable = bad == self.bad_qacc_seen;
        self.bad_qacc_seen = bad;
        stable
    }

    /// Writes `ctrl` without stepping.
    pub fn write_ctrl(&mut self, ctrl: &[f64]) {
        self.data.ctrl_mut().copy_from_slice(ctrl);
    }

    /// `n` plain `mj_step` calls (the benchmark's raw loop).
    pub fn raw_steps(&mut self, n: usize) {
        for _ in 0..n {
            self.data.step();
        }
    }

    /// Generalized positions.
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// Generalized positions, writable (call [`Physics::after_reset`] after editing).
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        self.data.qpos_mut()
    }

    /// Generalized velocities.
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// Generalized velocities, writable.
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        self.data.qvel_mut()
    }

    /// Actuator activations (empty where no actuator has dynamics).
    pub fn act(&self) -> &[f64] {
        self.data.act()
    }

    /// Actuator activations, writable.
    pub fn act_mut(&mut self) -> &mut [f64] {
        self.data.act_mut()
    }

    /// Generalized accelerations of the last substep.
    pub fn qacc(&self) -> &[f64] {
        self.data.qacc()
    }

    /// Controls last applied.
    pub fn ctrl(&self) -> &[f64] {
        self.data.ctrl()
    }

    /// Contacts found by the last collision pass.
    pub fn ncon(&self) -> usize {
        self.data.ffi().ncon.max(0) as usize
    }

    /// Id of a named object, or an error naming it.
    pub fn id(&self, kind: MjtObjBase, name: &str) -> Result<usize, SuiteError> {
        self.model()
            .name_to_id(kind, name)
            .ok_or_else(|| SuiteError::MissingElement {
                kind: format!("{kind:?}"),
                name: name.to_owned(),
            })
    }

    /// Body position in the world frame.
    pub fn xpos(&self, body: usize) -> [f64; 3] {
        self.data.xpos()[body]
    }

    /// Body orientation (row-major 3×3, world from body).
    pub fn xmat(&self, body: usize) -> [f64; 9] {
        self.data.xmat()[body]
    }

    /// Geom position in the world frame.
    pub fn geom_xpos(&self, geom: usize) -> [f64; 3] {
        self.data.geom_xpos()[geom]
    }

    /// Center of mass of a body's subtree.
    pub fn subtree_com(&self, body: usize) -> [f64; 3] {
        self.data.subtree_com()[body]
    }

    /// A sensor's reading.
    pub fn sensor(&self, sensor: usize) -> &[f64] {
        let adr = self.model().sensor_adr()[sensor] as usize;
        let dim = self.model().sensor_dim()[sensor] as usize;
        &self.data.sensordata()[adr..adr + dim]
    }

    /// Ids of the sensors of the given types, in id order (dm_control's `_get_sensor_names`).
    pub fn sensors_of_type(&self, types: &[MjtSensor]) -> Vec<usize> {
        self.model()
            .sensor_type()
            .iter()
            .enumerate()
            .filter(|(_, t)| types.contains(t))
            .map(|(i, _)| i)
            .collect()
    }

    /// Ids of the hinge joints, in id order.
    pub fn hinge_joints(&self) -> Vec<usize> {
        self.model()
            .jnt_type()
            .iter()
            .enumerate()
            .filter(|(_, t)| **t == MjtJoint::mjJNT_HINGE)
            .map(|(i, _)| i)
            .collect()
    }

    /// Address of a joint's first position coordinate.
    pub fn jnt_qposadr(&self, joint: usize) -> usize {
        self.model().jnt_qposadr()[joint] as usize
    }

    /// Address of a joint's first velocity coordinate.
    pub fn jnt_dofadr(&self, joint: usize) -> usize {
        self.model().jnt_dofadr()[joint] as usize
    }

    /// The control bounds of every actuator (±∞ where not limited).
    pub fn ctrl_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let m = self.model();
        let nu = m.ffi().nu as usize;
        let limited = m.actuator_ctrllimited();
        let range = m.actuator_ctrlrange();
        (0..nu)
            .map(|i| {
                if limited[i] {
                    (range[i][0], range[i][1])
                } else {
                    (f64::NEG_INFINITY, f64::INFINITY)
                }
            })
            .unzip()
    }
}
