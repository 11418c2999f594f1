//! dm_control's `randomizers.randomize_limited_and_rotational_joints`.

use super::physics::Physics;
use mujoco_rs::prelude::MjtJoint;
use rand::rngs::StdRng;
use rand::Rng;
use rand_distr::StandardNormal;

/// Limited hinges and slides: uniform in their range. Unlimited hinges: uniform in [−π, π].
/// Unlimited balls: uniform on the unit 3-sphere; limited balls: a random axis turned by up to
/// the limit. Free joints: the orientation from `rand(4)` normalized (dm_control keeps this
/// quirk for benchmark continuity), position untouched.
pub fn limited_and_rotational_joints(physics: &mut Physics, rng: &mut StdRng) {
    let m = physics.model();
    let joints: Vec<(MjtJoint, bool, [f64; 2], usize)> = (0..m.ffi().njnt as usize)
        .map(|j| {
            (
                m.jnt_type()[j],
                m.jnt_limited()[j],
                m.jnt_range()[j],
                physics.jnt_qposadr(j),
            )
        })
        .collect();
    let qpos = physics.qpos_mut();
    for (kind, limited, [lo, hi], adr) in joints {
        match (kind, limited) {
            (MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE, true) => qpos[adr] = rng.random_range(lo..hi),
            (MjtJoint::mjJNT_HINGE, false) => {
                qpos[adr] = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI)
            }
            (MjtJoint::mjJNT_BALL, true) => {
                let axis = unit(rng, 3);
                let angle: f64 = rng.random::<f64>() * hi;
                let (s, c) = (angle / 2.0).sin_cos();
                qpos[adr..adr + 4].copy_from_slice(&[c, axis[0] * s, axis[1] * s, axis[2] * s]);
            }
            (MjtJoint::mjJNT_BALL, false) => qpos[adr..adr + 4].copy_from_slice(&unit(rng, 4)),
            (MjtJoint::mjJNT_FREE, _) => {
                let q: Vec<f64> = (0..4).map(|_| rng.random::<f64>()).collect();
                let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                for i in 0..4 {
                    qpos[adr + 3 + i] = q[i] / n;
                }
            }
            _ => {}
        }
    }
}

/// A vector of `n` standard normals, normalized.
pub fn unit(rng: &mut StdRng, n: usize) -> Vec<f64> {
    let v: Vec<f64> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    v.iter().map(|x| x / norm).collect()
}

/// A standard normal draw.
pub fn randn(rng: &mut StdRng) -> f64 {
    rng.sample(StandardNormal)
}
