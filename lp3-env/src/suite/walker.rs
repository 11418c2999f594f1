//! `walker-walk`, `walker-run` (`dm_control/suite/walker.py`) and `walker-run-mo` (paper §5.3),
//! with the Real-World-RL walker constraints (`realworldrl_suite/environments/walker.py`).
//!
//! Observation (24): `orientations` = `xmat` xx, xz of bodies 1.. (14), `height` = torso z,
//! `velocity` = qvel (9). Control step 0.025 s = 10 substeps.
//!
//! Objectives of `walker-walk` / `walker-run`: `task`, `joint_velocity`, `joint_angle`, `energy`.
//! * `joint_velocity`: max |qvel[3:]| < 65c rad/s.
//! * `joint_angle`: every leg joint inside c × its range (degrees: hips −30…110, knees −160…15,
//!   ankles −75…60). The Real-World-RL suite writes this as
//!   `(np.greater(q, lo).any() and np.less(q, hi)).any()`: by operator precedence that is
//!   "some joint above its lower limit and some joint below its upper limit", which almost
//!   never fails. Here it is what the docstring says: all joints within their limits.
//!
//! Objectives of `walker-run-mo`, each from the suite's own reward terms:
//! * `height`: the stand term `(3·standing + upright) / 4`, with `standing` the tolerance of the
//!   torso height above 1.2 m (margin 0.6) and `upright = (1 + torso zz) / 2`;
//! * `forward`: the move term, tolerance of the centre-of-mass x velocity above 8 m/s (margin 4,
//!   linear, 0.5 at the margin);
//! * `energy`: `−‖a‖₂`.

use super::physics::Physics;
use super::randomize::limited_and_rotational_joints;
use super::rewards::{tolerance, Sigmoid, DEFAULT_VALUE_AT_MARGIN};
use super::{cost, energy, max_abs, Domain, Loaded, SuiteError};
use super::{Objective, RewardRange};
use mujoco_rs::wrappers::mj_model::MjtObjBase as MjtObj;
use rand::rngs::StdRng;

const STAND_HEIGHT: f64 = 1.2;
const JOINTS: [&str; 6] = [
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];
const LIMITS_DEG: [[f64; 6]; 2] = [
    [-30.0, -30.0, -160.0, -160.0, -75.0, -75.0],
    [110.0, 110.0, 15.0, 15.0, 60.0, 60.0],
];

/// Which walker task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Move at 1 m/s or faster.
    Walk,
    /// Move at 8 m/s or faster.
    Run,
    /// Run, with height, forward speed and energy as separate objectives.
    RunMultiObjective,
}

/// The planar walker domain.
#[derive(Debug)]
pub struct Walker {
    variant: Variant,
    torso: usize,
    subtreelinvel: usize,
    joint_qpos: [usize; 6],
    velocity_limit: f64,
    angle_limits: [[f64; 6]; 2],
}

impl Walker {
    pub(crate) fn load(variant: Variant, c: f64) -> Result<Loaded, SuiteError> {
        let physics = Physics::load("walker.xml", Some(0.025))?;
        let mut joint_qpos = [0; 6];
        for (i, name) in JOINTS.iter().enumerate() {
            joint_qpos[i] = physics.jnt_qposadr(physics.id(MjtObj::mjOBJ_JOINT, name)?);
        }
        let deg = std::f64::consts::PI / 180.0;
        let domain = Walker {
            variant,
            torso: physics.id(MjtObj::mjOBJ_BODY, "torso")?,
            subtreelinvel: physics.id(MjtObj::mjOBJ_SENSOR, "torso_subtreelinvel")?,
            joint_qpos,
            velocity_limit: 65.0 * c,
            angle_limits: LIMITS_DEG.map(|row| row.map(|d| c * d * deg)),
        };
        Ok((Box::new(domain), physics))
    }

    fn speed(&self) -> f64 {
        match self.variant {
            Variant::Walk => 1.0,
            Variant::Run | Variant::RunMultiObjective => 8.0,
        }
    }
}

impl Domain for Walker {
    fn objectives(&self) -> &'static [Objective] {
        match self.variant {
            Variant::RunMultiObjective => &[
                ("height", RewardRange::Unit),
                ("forward", RewardRange::Unit),
                ("energy", RewardRange::Energy),
            ],
            _ => &[
                ("task", RewardRange::Unit),
                ("joint_velocity", RewardRange::Cost),
                ("joint_angle", RewardRange::Cost),
                ("energy", RewardRange::Energy),
            ],
        }
    }

    fn time_limit(&self) -> f64 {
        25.0
    }

    fn initialize_episode(&mut self, p: &mut Physics, rng: &mut StdRng) -> Result<(), SuiteError> {
        limited_and_rotational_joints(p, rng);
        p.after_reset();
        Ok(())
    }

    fn observation(&self, p: &Physics, out: &mut Vec<f64>) {
        out.clear();
        for body in 1..p.model().ffi().nbody as usize {
            let m = p.xmat(body);
            out.extend([m[0], m[2]]);
        }
        out.push(p.xpos(self.torso)[2]);
        out.extend_from_slice(p.qvel());
    }

    fn rewards(&self, p: &Physics, action: &[f64], out: &mut Vec<f64>) {
        let height = p.xpos(self.torso)[2];
        let standing = tolerance(
            height,
            (STAND_HEIGHT, f64::INFINITY),
            STAND_HEIGHT / 2.0,
            Sigmoid::Gaussian,
            DEFAULT_VALUE_AT_MARGIN,
        );
        let upright = (1.0 + p.xmat(self.torso)[8]) / 2.0;
        let stand = (3.0 * standing + upright) / 4.0;
        let speed = self.speed();
        let vx = p.sensor(self.subtreelinvel)[0];
        let moving = tolerance(vx, (speed, f64::INFINITY), speed / 2.0, Sigmoid::Linear, 0.5);
        out.clear();
        match self.variant {
            Variant::RunMultiObjective => out.extend([stand, moving, energy(action)]),
            _ => {
                let task = stand * (5.0 * moving + 1.0) / 6.0;
                let velocity_ok = max_abs(p.qvel()[3..].iter().copied()) < self.velocity_limit;
                let angle_ok = self.joint_qpos.iter().enumerate().all(|(i, adr)| {
                    let q = p.qpos()[*adr];
                    self.angle_limits[0][i] < q && q < self.angle_limits[1][i]
                });
                out.extend([task, cost(velocity_ok), cost(angle_ok), energy(action)]);
            }
        }
    }
}
