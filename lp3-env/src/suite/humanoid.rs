//! `humanoid-walk`, `humanoid-run` (`dm_control/suite/humanoid.py`, egocentric features) and
//! `humanoid-walk-mo` (paper §5.3), with the Real-World-RL humanoid constraints
//! (`realworldrl_suite/environments/humanoid.py`).
//!
//! Observation (67): `joint_angles` = qpos[7:] (21), `head_height` (1), `extremities` = hands and
//! feet relative to the torso in its frame (12), `torso_vertical` = torso `xmat` zx, zy, zz (3),
//! `com_velocity` (3), `velocity` = qvel (27). Control step 0.025 s = 5 substeps.
//!
//! Objectives of `humanoid-walk` / `humanoid-run`: `task`, `joint_angle`, `joint_velocity`,
//! `upright`, `energy`, at safety coefficient c:
//! * `joint_angle`: max |qpos[7:]| < πc;
//! * `joint_velocity`: max |hinge velocity| < 90c rad/s over qvel[6:], every hinge. (The
//!   Real-World-RL suite slices `qvel[7:]`, which skips the first hinge, `abdomen_z`.)
//! * `upright`: torso zz > 1 − c.
//!
//! Objectives of `humanoid-walk-mo`: `task` (the walk reward), `forward` and `left` (the walk
//! reward's move term applied to the centre-of-mass velocity along +x and along +y alone:
//! tolerance above 1 m/s, margin 1, linear, 0 at the margin), and `energy`.

use super::physics::Physics;
use super::randomize::limited_and_rotational_joints;
use super::rewards::{gaussian_around_zero, small_control, tolerance, Sigmoid, DEFAULT_VALUE_AT_MARGIN};
use super::{cost, energy, max_abs, Domain, Loaded, SuiteError};
use super::{Objective, RewardRange};
use mujoco_rs::wrappers::mj_model::MjtObjBase as MjtObj;
use rand::rngs::StdRng;

const STAND_HEIGHT: f64 = 1.4;

/// Which humanoid task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Move at 1 m/s or faster.
    Walk,
    /// Move at 10 m/s or faster.
    Run,
    /// Walk, with forward and leftward speed and energy as extra objectives.
    WalkMultiObjective,
}

/// The humanoid domain.
#[derive(Debug)]
pub struct Humanoid {
    variant: Variant,
    torso: usize,
    head: usize,
    limbs: [usize; 4],
    subtreelinvel: usize,
    angle_limit: f64,
    velocity_limit: f64,
    upright_min: f64,
}

impl Humanoid {
    pub(crate) fn load(variant: Variant, c: f64) -> Result<Loaded, SuiteError> {
        let physics = Physics::load("humanoid.xml", Some(0.025))?;
        let body = |n: &str| physics.id(MjtObj::mjOBJ_BODY, n);
        let domain = Humanoid {
            variant,
            torso: body("torso")?,
            head: body("head")?,
            limbs: [
                body("left_hand")?,
                body("left_foot")?,
                body("right_hand")?,
                body("right_foot")?,
            ],
            subtreelinvel: physics.id(MjtObj::mjOBJ_SENSOR, "torso_subtreelinvel")?,
            angle_limit: std::f64::consts::PI * c,
            velocity_limit: 90.0 * c,
            upright_min: 1.0 - c,
        };
        Ok((Box::new(domain), physics))
    }

    fn speed(&self) -> f64 {
        match self.variant {
            Variant::Run => 10.0,
            _ => 1.0,
        }
    }
}

/// `(b − a) · M`: a world vector in a body frame (`xmat` row-major, world from body).
fn in_frame(d: [f64; 3], m: &[f64; 9]) -> [f64; 3] {
    [
        d[0] * m[0] + d[1] * m[3] + d[2] * m[6],
        d[0] * m[1] + d[1] * m[4] + d[2] * m[7],
        d[0] * m[2] + d[1] * m[5] + d[2] * m[8],
    ]
}

impl Domain for Humanoid {
    fn objectives(&self) -> &'static [Objective] {
        match self.variant {
            Variant::WalkMultiObjective => &[
                ("task", RewardRange::Unit),
                ("forward", RewardRange::Unit),
                ("left", RewardRange::Unit),
                ("energy", RewardRange::Energy),
            ],
            _ => &[
                ("task", RewardRange::Unit),
                ("joint_angle", RewardRange::Cost),
                ("joint_velocity", RewardRange::Cost),
                ("upright", RewardRange::Cost),
                ("energy", RewardRange::Energy),
            ],
        }
    }

    fn time_limit(&self) -> f64 {
        25.0
    }

    fn initialize_episode(&mut self, p: &mut Physics, rng: &mut StdRng) -> Result<(), SuiteError> {
        // A collision-free random configuration, as dm_control searches for one.
        for _ in 0..10_000 {
            limited_and_rotational_joints(p, rng);
            p.after_reset();
            if p.ncon() == 0 {
                return Ok(());
            }
        }
        Err(SuiteError::Initialization(
            "humanoid: no collision-free configuration in 10000 draws".into(),
        ))
    }

    fn observation(&self, p: &Physics, out: &mut Vec<f64>) {
        out.clear();
        out.extend_from_slice(&p.qpos()[7..]);
        out.push(p.xpos(self.head)[2]);
        let frame = p.xmat(self.torso);
        let origin = p.xpos(self.torso);
        for limb in self.limbs {
            let x = p.xpos(limb);
            out.extend(in_frame(
                [x[0] - origin[0], x[1] - origin[1], x[2] - origin[2]],
                &frame,
            ));
        }
        out.extend([frame[6], frame[7], frame[8]]);
        out.extend_from_slice(p.sensor(self.subtreelinvel));
        out.extend_from_slice(p.qvel());
    }

    fn rewards(&self, p: &Physics, action: &[f64], out: &mut Vec<f64>) {
        let standing = tolerance(
            p.xpos(self.head)[2],
            (STAND_HEIGHT, f64::INFINITY),
            STAND_HEIGHT / 4.0,
            Sigmoid::Gaussian,
            DEFAULT_VALUE_AT_MARGIN,
        );
        let zz = p.xmat(self.torso)[8];
        let upright = tolerance(zz, (0.9, f64::INFINITY), 1.9, Sigmoid::Linear, 0.0);
        let ctrl = p.ctrl();
        let control = (4.0 + ctrl.iter().map(|u| small_control(*u)).sum::<f64>() / ctrl.len() as f64) / 5.0;
        let v = p.sensor(self.subtreelinvel);
        let speed = self.speed();
        let move_term = |x: f64| tolerance(x, (speed, f64::INFINITY), speed, Sigmoid::Linear, 0.0);
        let task = if speed == 0.0 {
            let dont_move = (gaussian_around_zero(v[0], 2.0) + gaussian_around_zero(v[1], 2.0)) / 2.0;
            control * standing * upright * dont_move
        } else {
            let moving = (5.0 * move_term((v[0] * v[0] + v[1] * v[1]).sqrt()) + 1.0) / 6.0;
            control * standing * upright * moving
        };
        out.clear();
        match self.variant {
            Variant::WalkMultiObjective => {
                out.extend([task, move_term(v[0]), move_term(v[1]), energy(action)]);
            }
            _ => {
                let angle_ok = max_abs(p.qpos()[7..].iter().copied()) < self.angle_limit;
                let velocity_ok = max_abs(p.qvel()[6..].iter().copied()) < self.velocity_limit;
                let upright_ok = zz > self.upright_min;
                out.extend([
                    task,
                    cost(angle_ok),
                    cost(velocity_ok),
                    cost(upright_ok),
                    energy(action),
                ]);
            }
        }
    }
}
