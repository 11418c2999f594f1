//! Every Control Suite task builds from dm_control's files, has the documented dimensions, and
//! steps with Gymnasium semantics.

use lp3_env::suite::{ControlEnv, TaskOptions};
use lp3_env::{make, make_with, Env, EnvError};

fn control(name: &str) -> ControlEnv {
    ControlEnv::new(name, &TaskOptions::default()).unwrap().unwrap()
}

#[test]
fn dimensions_and_timesteps_match_dm_control() {
    // (task, obs, act, control timestep, substeps), from dm_control 1.0.50.
    for (name, obs, act, dt, sub) in [
        ("cartpole-swingup", 5, 1, 0.01, 1),
        ("cartpole-balance", 5, 1, 0.01, 1),
        ("walker-walk", 24, 6, 0.025, 10),
        ("walker-run", 24, 6, 0.025, 10),
        ("walker-run-mo", 24, 6, 0.025, 10),
        ("quadruped-walk", 78, 12, 0.02, 4),
        ("humanoid-walk", 67, 21, 0.025, 5),
        ("humanoid-run", 67, 21, 0.025, 5),
        ("humanoid-walk-mo", 67, 21, 0.025, 5),
        ("point-mass-easy", 4, 2, 0.02, 1),
    ] {
        let env = control(name);
        let s = env.spec();
        assert_eq!((s.obs_dim, s.action_dim), (obs, act), "{name}");
        assert!((s.control_timestep as f64 - dt).abs() < 1e-9, "{name}");
        assert_eq!(env.physics().n_sub_steps(), sub, "{name}");
        assert_eq!(s.episode_len, 1000, "{name}");
        assert_eq!(s.objectives.len(), s.reward_bounds.len());
    }
}

#[test]
fn episodes_run_to_the_time_limit_and_truncate() {
    let mut env = make("cartpole-swingup").unwrap();
    let obs = env.reset(3).unwrap();
    assert_eq!(obs.len(), 5);
    let mut steps = 0;
    loop {
        let s = env.step(&[0.3]).unwrap();
        steps += 1;
        assert!(!s.terminated);
        assert!(s.rewards[0] >= 0.0 && s.rewards[0] <= 1.0);
        for c in &s.rewards[1..4] {
            assert!(*c == 0.0 || *c == -1.0);
        }
        assert!((s.rewards[4] + 0.3).abs() < 1e-6, "energy is -|a|");
        if s.truncated {
            break;
        }
    }
    assert_eq!(steps, 1000);
    assert_eq!(env.step(&[0.0]).unwrap_err(), EnvError::NotRunning);
}

#[test]
fn bad_actions_are_refused_and_big_ones_clipped() {
    let mut env = make("walker-walk").unwrap();
    env.reset(0).unwrap();
    let mut a = vec![0.0f32; 6];
    a[2] = f32::NAN;
    assert_eq!(env.step(&a).unwrap_err(), EnvError::NonFiniteAction { index: 2 });
    assert!(matches!(env.step(&[0.0; 5]), Err(EnvError::ActionLength { .. })));
    let s = env.step(&[10.0; 6]).unwrap();
    // Clipped to 1 in each of 6 dimensions: energy −sqrt(6).
    assert!((s.rewards[3] + 6f32.sqrt()).abs() < 1e-5);
}

#[test]
fn resets_are_seeded_and_start_out_of_contact_where_dm_control_requires_it() {
    let mut a = control("quadruped-walk");
    let mut b = control("quadruped-walk");
    let oa = a.reset_f64(7).unwrap().to_vec();
    assert_eq!(oa, b.reset_f64(7).unwrap());
    assert_ne!(oa, b.reset_f64(8).unwrap());
    assert_eq!(a.physics().ncon(), 0);
    let mut h = control("humanoid-walk");
    h.reset_f64(1).unwrap();
    assert_eq!(h.physics().ncon(), 0);
}

#[test]
fn safety_coeff_is_checked_and_tightens_the_constraints() {
    let bad = TaskOptions { safety_coeff: 1.5 };
    assert!(matches!(
        make_with("cartpole-swingup", &bad),
        Err(EnvError::Suite(_))
    ));
    // At c = 0 the slider constraint |x| < 0 is violated on every step.
    let strict = TaskOptions { safety_coeff: 0.0 };
    let mut env = make_with("cartpole-swingup", &strict).unwrap();
    env.reset(0).unwrap();
    assert_eq!(env.step(&[0.0]).unwrap().rewards[1], -1.0);
    assert!(matches!(make("no-such-task"), Err(EnvError::UnknownTask(_))));
}

/// The step's rewards from a given state with a zero action.
fn rewards_from(name: &str, qpos: &[f64], qvel: &[f64]) -> Vec<f64> {
    let mut env = control(name);
    let act = vec![0.0; env.physics().act().len()];
    env.reset_to_state(qpos, qvel, &act).unwrap();
    let zero = vec![0.0; env.spec().action_dim];
    env.step_f64(&zero).unwrap().rewards
}

#[test]
fn cartpole_constraints_follow_the_real_world_rl_definitions() {
    // [task, slider_pos, balance_velocity, slider_accel, energy]
    // Upright and spinning at 2 rad/s (> 0.5): balance_velocity violated.
    let r = rewards_from("cartpole-swingup", &[0.0, 0.0], &[0.0, 2.0]);
    assert_eq!((r[1], r[2]), (0.0, -1.0));
    // Hanging down and spinning just as fast: far from upright, so satisfied.
    let r = rewards_from("cartpole-swingup", &[0.0, std::f64::consts::PI], &[0.0, 2.0]);
    assert_eq!(r[2], 0.0);
    // Cart at 2.5 m: outside the swing-up track limit of 2 m (balance: 1.5 m).
    assert_eq!(
        rewards_from("cartpole-swingup", &[2.5, 0.0], &[0.0, 0.0])[1],
        -1.0
    );
    assert_eq!(rewards_from("cartpole-swingup", &[1.8, 0.0], &[0.0, 0.0])[1], 0.0);
    assert_eq!(
        rewards_from("cartpole-balance", &[1.8, 0.0], &[0.0, 0.0])[1],
        -1.0
    );
}

#[test]
fn walker_joint_angle_is_all_joints_within_limits() {
    let env = control("walker-walk");
    let nq = env.physics().qpos().len();
    let nv = env.physics().qvel().len();
    let mut qpos = vec![0.0; nq];
    // [task, joint_velocity, joint_angle, energy]; all joints at 0: inside every range.
    assert_eq!(rewards_from("walker-walk", &qpos, &vec![0.0; nv])[2], 0.0);
    // One knee bent past its limit (−160°..15°) to +40°: violated. The Real-World-RL
    // suite's precedence bug would call this satisfied (other joints are inside).
    qpos[4] = 40f64.to_radians();
    assert_eq!(rewards_from("walker-walk", &qpos, &vec![0.0; nv])[2], -1.0);
    // A hip spinning at 100 rad/s (> 65): joint_velocity violated.
    let mut qvel = vec![0.0; nv];
    qvel[3] = 100.0;
    assert_eq!(rewards_from("walker-walk", &vec![0.0; nq], &qvel)[1], -1.0);
}

/// The step's rewards from a given state with `action`, on `name` at safety coefficient `c`.
fn rewards_after(name: &str, c: f64, qpos: &[f64], qvel: &[f64], action: &[f64]) -> Vec<f64> {
    let mut env = ControlEnv::new(name, &TaskOptions { safety_coeff: c })
        .unwrap()
        .unwrap();
    let act = vec![0.0; env.physics().act().len()];
    env.reset_to_state(qpos, qvel, &act).unwrap();
    env.step_f64(action).unwrap().rewards
}

/// A floating-base model's state: the root at height `z` with orientation `quat`, every
/// hinge at 0 and at rest.
fn floating(env: &ControlEnv, z: f64, quat: [f64; 4]) -> (Vec<f64>, Vec<f64>) {
    let mut qpos = vec![0.0; env.physics().qpos().len()];
    qpos[2] = z;
    qpos[3..7].copy_from_slice(&quat);
    (qpos, vec![0.0; env.physics().qvel().len()])
}

/// `joint`'s (qpos address, dof address).
fn joint(env: &ControlEnv, joint: &str) -> (usize, usize) {
    let p = env.physics();
    let id = p
        .id(mujoco_rs::wrappers::mj_model::MjtObjBase::mjOBJ_JOINT, joint)
        .unwrap();
    (p.jnt_qposadr(id), p.jnt_dofadr(id))
}

const UPRIGHT: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

#[test]
fn quadruped_constraints_follow_the_real_world_rl_definitions() {
    // [task, joint_angle, joint_velocity, upright, energy]; c = 1: |hinge| < 60°,
    // |hinge velocity| < 20 rad/s, torso zz > 0.3. In the air, level, at rest: all met.
    let name = "quadruped-walk";
    let env = control(name);
    let zero = vec![0.0; env.spec().action_dim];
    let (qpos, qvel) = floating(&env, 1.0, UPRIGHT);
    let r = rewards_after(name, 1.0, &qpos, &qvel, &zero);
    assert_eq!(r[1..4], [0.0, 0.0, 0.0], "{r:?}");
    // A hip pitched to 90°, 30° past its range: the joint limit pushes it back, not below 60°.
    let (pitch, _) = joint(&env, "pitch_front_left");
    let mut bent = qpos.clone();
    bent[pitch] = 90f64.to_radians();
    assert_eq!(rewards_after(name, 1.0, &bent, &qvel, &zero)[1], -1.0);
    // A knee turning at 60 rad/s.
    let (_, knee) = joint(&env, "knee_front_left");
    let mut spinning = qvel.clone();
    spinning[knee] = 60.0;
    assert_eq!(rewards_after(name, 1.0, &qpos, &spinning, &zero)[2], -1.0);
    // Upside down (half a turn about x): zz = -1.
    let (flipped, _) = floating(&env, 1.0, [0.0, 1.0, 0.0, 0.0]);
    assert_eq!(rewards_after(name, 1.0, &flipped, &qvel, &zero)[3], -1.0);
    energy_is_minus_the_action_norm(name, 1.0, &qpos, &qvel);
}

/// `name`'s last objective, energy, is −‖a‖₂ of the control applied: −1 for a unit action
/// spread over two actuators, 0 at rest.
fn energy_is_minus_the_action_norm(name: &str, c: f64, qpos: &[f64], qvel: &[f64]) {
    let n = control(name).spec().action_dim;
    let mut a = vec![0.0; n];
    (a[0], a[n - 1]) = (0.6, -0.8);
    let r = rewards_after(name, c, qpos, qvel, &a);
    assert!((r[r.len() - 1] + 1.0).abs() < 1e-12, "{name}: {r:?}");
    let r = rewards_after(name, c, qpos, qvel, &vec![0.0; n]);
    assert_eq!(r[r.len() - 1], 0.0, "{name}: {r:?}");
}

#[test]
fn humanoid_constraints_follow_the_real_world_rl_definitions() {
    // [task, joint_angle, joint_velocity, upright, energy]; c = 0.25: |qpos[7:]| < π/4,
    // |qvel[6:]| < 22.5 rad/s, torso zz > 0.75. In the air, level, at rest: all three met.
    let (name, c) = ("humanoid-walk", 0.25);
    let env = control(name);
    let zero = vec![0.0; env.spec().action_dim];
    let (qpos, qvel) = floating(&env, 2.0, UPRIGHT);
    let r = rewards_after(name, c, &qpos, &qvel, &zero);
    assert_eq!(r[1..4], [0.0, 0.0, 0.0], "{r:?}");
    // A knee bent to -90°, inside its range (-160°, -2°) and past π/4.
    let (knee, _) = joint(&env, "right_knee");
    let mut bent = qpos.clone();
    bent[knee] = -90f64.to_radians();
    assert_eq!(rewards_after(name, c, &bent, &qvel, &zero)[1], -1.0);
    // A hip set turning, read one control step later (coupled into the other hinges and
    // damped): from 40 rad/s some hinge still turns at 24.1 rad/s, past 22.5; from 30 rad/s the
    // fastest turns at 15.7 (measured with MuJoCo 3.17.0).
    let (_, hip) = joint(&env, "right_hip_y");
    for (speed, cost) in [(40.0, -1.0), (30.0, 0.0)] {
        let mut spinning = qvel.clone();
        spinning[hip] = speed;
        assert_eq!(
            rewards_after(name, c, &qpos, &spinning, &zero)[2],
            cost,
            "{speed} rad/s"
        );
    }
    energy_is_minus_the_action_norm(name, c, &qpos, &qvel);
    // Lying on its side (a quarter turn about x): zz = 0.
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let (lying, _) = floating(&env, 2.0, [h, h, 0.0, 0.0]);
    assert_eq!(rewards_after(name, c, &lying, &qvel, &zero)[3], -1.0);
}

#[test]
fn point_mass_energy_is_minus_the_action_norm() {
    // [task, energy]: the Real-World-RL suite has no point-mass constraints; energy is -|a|.
    let env = control("point-mass-easy");
    let (qpos, qvel) = (vec![0.0; 2], vec![0.0; 2]);
    assert_eq!(env.spec().objectives, ["task", "energy"]);
    let r = rewards_after("point-mass-easy", 1.0, &qpos, &qvel, &[0.6, 0.8]);
    assert!((r[1] + 1.0).abs() < 1e-12, "{r:?}");
    assert_eq!(
        rewards_after("point-mass-easy", 1.0, &qpos, &qvel, &[0.0, 0.0])[1],
        0.0
    );
}
