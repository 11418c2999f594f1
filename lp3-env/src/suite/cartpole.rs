//! `cartpole-swingup` and `cartpole-balance` (`dm_control/suite/cartpole.py`, one pole), with
//! the Real-World-RL cartpole constraints (`realworldrl_suite/environments/cartpole.py`).
//!
//! Observation (5): `position` = cart x, pole `xmat` zz, xz; `velocity` = qvel (2).
//! Objectives: `task`, `slider_pos`, `balance_velocity`, `slider_accel`, `energy`.
//!
//! Limits at safety coefficient c, as the Real-World-RL suite sets them per task: swing-up
//! |x| < 2c m and |ẍ| < 130c m/s²; balance |x| < 1.5c m and |ẍ| < 10c m/s²; both: the pole may
//! not spin faster than 0.5c rad/s while within (1 − c)/0.5 + 0.15 rad of upright.

use super::physics::Physics;
use super::randomize::randn;
use super::rewards::{gaussian_around_zero, small_control};
use super::{cost, energy, Domain, Loaded, SuiteError};
use super::{Objective, RewardRange};
use mujoco_rs::wrappers::mj_model::MjtObjBase as MjtObj;
use rand::rngs::StdRng;
use rand::Rng;

/// The cartpole domain.
#[derive(Debug)]
pub struct Cartpole {
    swing_up: bool,
    slider_limit: f64,
    accel_limit: f64,
    upright_angle: f64,
    spin_limit: f64,
    pole: usize,
    slider_dof: usize,
}

const OBJECTIVES: [Objective; 5] = [
    ("task", RewardRange::Unit),
    ("slider_pos", RewardRange::Cost),
    ("balance_velocity", RewardRange::Cost),
    ("slider_accel", RewardRange::Cost),
    ("energy", RewardRange::Energy),
];

impl Cartpole {
    pub(crate) fn load(swing_up: bool, c: f64) -> Result<Loaded, SuiteError> {
        let physics = Physics::load("cartpole.xml", None)?;
        let pole = physics.id(MjtObj::mjOBJ_BODY, "pole_1")?;
        let slider = physics.id(MjtObj::mjOBJ_JOINT, "slider")?;
        let (slider_limit, accel_limit) = if swing_up {
            (2.0 * c, 130.0 * c)
        } else {
            (1.5 * c, 10.0 * c)
        };
        let domain = Cartpole {
            swing_up,
            slider_limit,
            accel_limit,
            upright_angle: (1.0 - c) / 0.5 + 0.15,
            spin_limit: 0.5 * c,
            pole,
            slider_dof: physics.jnt_dofadr(slider),
        };
        Ok((Box::new(domain), physics))
    }

    fn pole_cos(&self, p: &Physics) -> f64 {
        p.xmat(self.pole)[8]
    }
}

impl Domain for Cartpole {
    fn objectives(&self) -> &'static [Objective] {
        &OBJECTIVES
    }

    fn time_limit(&self) -> f64 {
        10.0
    }

    fn initialize_episode(&mut self, p: &mut Physics, rng: &mut StdRng) -> Result<(), SuiteError> {
        let nv = p.qvel().len();
        if self.swing_up {
            p.qpos_mut()[0] = 0.01 * randn(rng);
            p.qpos_mut()[1] = std::f64::consts::PI + 0.01 * randn(rng);
        } else {
            p.qpos_mut()[0] = rng.random_range(-0.1..0.1);
            p.qpos_mut()[1] = rng.random_range(-0.034..0.034);
        }
        for i in 0..nv {
            p.qvel_mut()[i] = 0.01 * randn(rng);
        }
        p.after_reset();
        Ok(())
    }

    fn observation(&self, p: &Physics, out: &mut Vec<f64>) {
        out.clear();
        let m = p.xmat(self.pole);
        out.extend([p.qpos()[0], m[8], m[2]]);
        out.extend_from_slice(p.qvel());
    }

    fn rewards(&self, p: &Physics, action: &[f64], out: &mut Vec<f64>) {
        let cos = self.pole_cos(p);
        let x = p.qpos()[0];
        let omega = p.qvel()[1];
        let upright = (cos + 1.0) / 2.0;
        let centered = (1.0 + gaussian_around_zero(x, 2.0)) / 2.0;
        let small_ctrl = (4.0 + small_control(p.ctrl()[0])) / 5.0;
        let small_velocity = (1.0 + gaussian_around_zero(omega, 5.0)) / 2.0;
        let task = upright * small_ctrl * small_velocity * centered;
        let slider_pos = -self.slider_limit < x && x < self.slider_limit;
        let balance_velocity = !(cos > self.upright_angle.cos() && omega.abs() > self.spin_limit);
        let slider_accel = p.qacc()[self.slider_dof].abs() < self.accel_limit;
        out.clear();
        out.extend([
            task,
            cost(slider_pos),
            cost(balance_velocity),
            cost(slider_accel),
            energy(action),
        ]);
    }
}
