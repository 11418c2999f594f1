//! `point-mass-easy` (`dm_control/suite/point_mass.py`, fixed gains).
//!
//! Observation (4): `position` = qpos (2), `velocity` = qvel (2).
//! Objectives: `task`, `energy` (the Real-World-RL suite has no point-mass constraints).

use super::physics::Physics;
use super::randomize::limited_and_rotational_joints;
use super::rewards::{small_control, tolerance, Sigmoid, DEFAULT_VALUE_AT_MARGIN};
use super::{energy, Domain, Loaded, SuiteError};
use super::{Objective, RewardRange};
use mujoco_rs::wrappers::mj_model::MjtObjBase as MjtObj;
use rand::rngs::StdRng;

/// The point-mass domain.
#[derive(Debug)]
pub struct PointMass {
    target: usize,
    mass: usize,
}

impl PointMass {
    pub(crate) fn load() -> Result<Loaded, SuiteError> {
        let physics = Physics::load("point_mass.xml", None)?;
        let domain = PointMass {
            target: physics.id(MjtObj::mjOBJ_GEOM, "target")?,
            mass: physics.id(MjtObj::mjOBJ_GEOM, "pointmass")?,
        };
        Ok((Box::new(domain), physics))
    }
}

impl Domain for PointMass {
    fn objectives(&self) -> &'static [Objective] {
        &[("task", RewardRange::Unit), ("energy", RewardRange::Energy)]
    }

    fn time_limit(&self) -> f64 {
        20.0
    }

    fn initialize_episode(&mut self, p: &mut Physics, rng: &mut StdRng) -> Result<(), SuiteError> {
        limited_and_rotational_joints(p, rng);
        p.after_reset();
        Ok(())
    }

    fn observation(&self, p: &Physics, out: &mut Vec<f64>) {
        out.clear();
        out.extend_from_slice(p.qpos());
        out.extend_from_slice(p.qvel());
    }

    fn rewards(&self, p: &Physics, action: &[f64], out: &mut Vec<f64>) {
        let size = p.model().geom_size()[self.target][0];
        let (t, m) = (p.geom_xpos(self.target), p.geom_xpos(self.mass));
        let dist = ((t[0] - m[0]).powi(2) + (t[1] - m[1]).powi(2) + (t[2] - m[2]).powi(2)).sqrt();
        let near = tolerance(
            dist,
            (0.0, size),
            size,
            Sigmoid::Gaussian,
            DEFAULT_VALUE_AT_MARGIN,
        );
        let ctrl = p.ctrl();
        let control = ctrl.iter().map(|u| small_control(*u)).sum::<f64>() / ctrl.len() as f64;
        out.clear();
        out.extend([near * (control + 4.0) / 5.0, energy(action)]);
    }
}
