//! `quadruped-walk` (`dm_control/suite/quadruped.py`), with the Real-World-RL quadruped
//! constraints (`realworldrl_suite/environments/quadruped.py`).
//!
//! The model is dm_control's `make_model(floor_size=10)`: `quadruped.xml` with the walls, the
//! ball, the target site, the terrain geom and the rangefinder sensors removed, and the floor
//! resized to 10 × 10 m.
//!
//! Each episode starts as Real-World-RL's `RealWorldMove.initialize_episode` starts it (the
//! paper's Table 1 task): upright, turned to a uniformly random heading, dropped from the lowest
//! height at which nothing touches. dm_control's own `Move` starts from a uniformly random
//! orientation instead, upside down as often as not, and an episode that starts on its back
//! rarely gets up (`docs/journal.md`, "quadruped-walk").
//!
//! Observation (78): `egocentric_state` = hinge qpos (16), hinge qvel (16), actuator activations
//! (12); `torso_velocity` (velocimeter, 3); `torso_upright` (1); `imu` = gyro and accelerometer
//! readings (6); `force_torque` = asinh of the force and torque sensors (24). Control step
//! 0.02 s = 4 substeps.
//!
//! Objectives: `task`, `joint_angle` (max |hinge angle| < 60°·c), `joint_velocity`
//! (max |hinge velocity| < 20c rad/s), `upright` (torso zz > 1 − 0.7c), `energy`.

use super::physics::Physics;
use super::rewards::{tolerance, Sigmoid};
use super::{cost, energy, max_abs, xml, Domain, Loaded, SuiteError};
use super::{Objective, RewardRange};
use mujoco_rs::prelude::MjtSensor;
use mujoco_rs::wrappers::mj_model::MjtObjBase as MjtObj;
use rand::rngs::StdRng;
use rand::Rng;

const WALK_SPEED: f64 = 0.5;
const FLOOR_SIZE: f64 = 20.0 * WALK_SPEED;

/// The quadruped domain.
#[derive(Debug)]
pub struct Quadruped {
    torso: usize,
    root_qpos: usize,
    hinge_qpos: Vec<usize>,
    hinge_dof: Vec<usize>,
    velocimeter: usize,
    imu: Vec<usize>,
    force_torque: Vec<usize>,
    angle_limit: f64,
    velocity_limit: f64,
    upright_min: f64,
}

fn make_model(mut text: String) -> Result<String, SuiteError> {
    xml::set_attribute(
        &mut text,
        "geom",
        "floor",
        "size",
        &format!("{FLOOR_SIZE} {FLOOR_SIZE} .5"),
    )?;
    for wall in ["wall_px", "wall_py", "wall_nx", "wall_ny"] {
        xml::remove(&mut text, "geom", wall)?;
    }
    xml::remove(&mut text, "body", "ball")?;
    xml::remove(&mut text, "site", "target")?;
    xml::remove(&mut text, "geom", "terrain")?;
    if xml::remove_all(&mut text, "rangefinder") == 0 {
        return Err(SuiteError::MissingElement {
            kind: "rangefinder".into(),
            name: "rf_*".into(),
        });
    }
    Ok(text)
}

impl Quadruped {
    pub(crate) fn load(c: f64) -> Result<Loaded, SuiteError> {
        let physics = Physics::load_edited("quadruped.xml", Some(0.02), make_model)?;
        let hinges = physics.hinge_joints();
        let root = physics.id(MjtObj::mjOBJ_JOINT, "root")?;
        let domain = Quadruped {
            torso: physics.id(MjtObj::mjOBJ_BODY, "torso")?,
            root_qpos: physics.jnt_qposadr(root),
            hinge_qpos: hinges.iter().map(|j| physics.jnt_qposadr(*j)).collect(),
            hinge_dof: hinges.iter().map(|j| physics.jnt_dofadr(*j)).collect(),
            velocimeter: physics.id(MjtObj::mjOBJ_SENSOR, "velocimeter")?,
            imu: physics.sensors_of_type(&[MjtSensor::mjSENS_GYRO, MjtSensor::mjSENS_ACCELEROMETER]),
            force_torque: physics.sensors_of_type(&[MjtSensor::mjSENS_FORCE, MjtSensor::mjSENS_TORQUE]),
            angle_limit: c * 60.0 * std::f64::consts::PI / 180.0,
            velocity_limit: 20.0 * c,
            upright_min: 1.0 - 0.7 * c,
        };
        Ok((Box::new(domain), physics))
    }
}

impl Domain for Quadruped {
    fn objectives(&self) -> &'static [Objective] {
        &[
            ("task", RewardRange::Unit),
            ("joint_angle", RewardRange::Cost),
            ("joint_velocity", RewardRange::Cost),
            ("upright", RewardRange::Cost),
            ("energy", RewardRange::Energy),
        ]
    }

    fn time_limit(&self) -> f64 {
        20.0
    }

    fn initialize_episode(&mut self, p: &mut Physics, rng: &mut StdRng) -> Result<(), SuiteError> {
        // Upright at a random heading (a turn by the azimuth about z), then dm_control's
        // `_find_non_contacting_height`: from z = 0 up in 1 cm steps until nothing touches.
        let azimuth = rng.random_range(0.0..std::f64::consts::TAU);
        let (s, c) = (azimuth / 2.0).sin_cos();
        let orientation = [c, 0.0, 0.0, s];
        let mut z = 0.0;
        for _ in 0..=10_000 {
            p.reset();
            let r = self.root_qpos;
            p.qpos_mut()[r..r + 3].copy_from_slice(&[0.0, 0.0, z]);
            p.qpos_mut()[r + 3..r + 7].copy_from_slice(&orientation);
            p.after_reset();
            if p.ncon() == 0 {
                return Ok(());
            }
            z += 0.01;
        }
        Err(SuiteError::Initialization(
            "quadruped: no non-contacting height in 10000 attempts".into(),
        ))
    }

    fn observation(&self, p: &Physics, out: &mut Vec<f64>) {
        out.clear();
        out.extend(self.hinge_qpos.iter().map(|a| p.qpos()[*a]));
        out.extend(self.hinge_dof.iter().map(|a| p.qvel()[*a]));
        out.extend_from_slice(p.act());
        out.extend_from_slice(p.sensor(self.velocimeter));
        out.push(p.xmat(self.torso)[8]);
        for s in &self.imu {
            out.extend_from_slice(p.sensor(*s));
        }
        for s in &self.force_torque {
            out.extend(p.sensor(*s).iter().map(|v| v.asinh()));
        }
    }

    fn rewards(&self, p: &Physics, action: &[f64], out: &mut Vec<f64>) {
        let zz = p.xmat(self.torso)[8];
        // `_upright_reward` with deviation 0°: bounds (1, ∞), margin 2, linear, 0 at the margin.
        let upright = tolerance(zz, (1.0, f64::INFINITY), 2.0, Sigmoid::Linear, 0.0);
        let vx = p.sensor(self.velocimeter)[0];
        let moving = tolerance(vx, (WALK_SPEED, f64::INFINITY), WALK_SPEED, Sigmoid::Linear, 0.5);
        let angle_ok = max_abs(self.hinge_qpos.iter().map(|a| p.qpos()[*a])) < self.angle_limit;
        let velocity_ok = max_abs(self.hinge_dof.iter().map(|a| p.qvel()[*a])) < self.velocity_limit;
        out.clear();
        out.extend([
            upright * moving,
            cost(angle_ok),
            cost(velocity_ok),
            cost(zz > self.upright_min),
            energy(action),
        ]);
    }
}
