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
