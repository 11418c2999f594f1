//! What a run gets when it names only its task, algorithm and constraints
//! ([`TrainConfig::for_run`]): on the Control Suite, the protocol that trains the paper's
//! Table 1 rows on one workstation. Each value says why it is what it is; the measurements are
//! in `docs/algorithms.md` §7.

use super::{Algorithm, PreferenceFitness, TrainConfig};
use crate::objective::{Constraint, ConstraintKind};

/// The per-domain part of the Control Suite defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlDefaults {
    /// The domain: the task name's part before its first `-` (`*`: every other domain).
    pub domain: &'static str,
    /// Learner steps (one environment step each).
    pub steps: usize,
    /// Support of p(ε) on a constrained objective (LP3[MO-MPO-D]).
    pub support: &'static [f32],
    /// The share (numerator, denominator) of the steps p(ε) stays uniform before Module 2
    /// moves it; `None`: uniform all run (Module 2 only scores it).
    pub preference_warmup: Option<(usize, usize)>,
}

/// The Control Suite defaults by domain; the last entry covers every domain not named.
pub const CONTROL_DEFAULTS: [ControlDefaults; 4] = [
    ControlDefaults {
        domain: "cartpole",
        // Swing-up and balance are learned by 60k; the cost then shapes the swing, slowly:
        // on seed 1 the default violated by 32.5 at 100k and met the limit at every percentile,
        // every support point certified, at 150k (docs/runs/issue30, E3 and E5).
        steps: 150_000,
        // Below the balance_velocity cost's cliff near ε = 0.1, where the pole stops being
        // balanced.
        support: &[0.005, 0.01, 0.015, 0.02, 0.03, 0.04, 0.05],
        preference_warmup: Some((3, 5)),
    },
    ControlDefaults {
        domain: "walker",
        // The cost reshapes a gait slowly: at 200k runs that walked still violated, by 266k
        // the same run met the limit with the task unchanged.
        steps: 300_000,
        // Forty times below cartpole's top: on 0.005-0.05 the walker learned slowly and
        // crouched (over-safe); on 0.0005-0.02 it learned fast.
        support: &[0.0005, 0.001, 0.002, 0.003, 0.005, 0.01, 0.02],
        // Within a run the cost hardly depends on ε: p(ε) stays uniform and certification
        // keeps the points that meet the limit.
        preference_warmup: None,
    },
    ControlDefaults {
        domain: "quadruped",
        // It walks by 60k; the cost was met from 75k on and the whole support by 150k
        // (docs/runs/issue30, Q1).
        steps: 150_000,
        // Past the task's own ε = 0.1: on 0.0005-0.02 (p(ε) uniform, 300k) it walked at
        // 989-997 and ignored the cost (-994 to -996, docs/runs/issue31/quadruped-rwrl); up to
        // 0.5, Module 2 followed the cost down the support and every point met the limit
        // (998.2 / 0.0 at the median, Q1).
        support: &[0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5],
        preference_warmup: Some((1, 5)),
    },
    ControlDefaults {
        domain: "*",
        // Not measured on these domains: the walker's, the other many-jointed body.
        steps: 300_000,
        support: &[0.0005, 0.001, 0.002, 0.003, 0.005, 0.01, 0.02],
        preference_warmup: None,
    },
];

impl ControlDefaults {
    /// The entry for `task` (a Control Suite task name).
    pub fn of(task: &str) -> &'static ControlDefaults {
        let domain = task.split('-').next().unwrap_or(task);
        CONTROL_DEFAULTS
            .iter()
            .find(|d| d.domain == domain)
            .unwrap_or(&CONTROL_DEFAULTS[CONTROL_DEFAULTS.len() - 1])
    }
}

impl TrainConfig {
    /// The defaults for `task` and `algo`, before any constraint is known.
    ///
    /// - Toy tasks are one-step: n-step returns are irrelevant (n = 1) and the Q range is the
    ///   reward range.
    /// - Control Suite tasks learn at Acme's replay ratio: one actor thread, one update per
    ///   environment step on batches of 256 (each transition sampled about 256 times), from
    ///   5,000 transitions on, with 5-step returns.
    pub fn for_task(task: &str, algo: Algorithm) -> Self {
        let mut c = TrainConfig {
            task: task.to_owned(),
            algo,
            ..TrainConfig::default()
        };
        if task.starts_with("toy-") {
            c.n_step = 1;
            // LS and the temperature must see Q on a known scale for one-step tasks: the
            // Lagrange multiplier moves by Adam steps of lr_preference.
            c.preference_init = if algo == Algorithm::Ls { 1.0 } else { 0.1 };
            // One state and no dynamics to destabilize: Acme's mean trust region (1e-3) only
            // slows the toy runs down (measured: LS on Schaffer with r2 >= -0.25 reached
            // r1 -2.65 / r2 -0.58 after 1500 steps at 1e-3, r1 -2.40 / r2 -0.20 at 1e-2).
            c.epsilon_mean = 1e-2;
        } else {
            control_suite(&mut c);
        }
        c
    }

    /// The defaults for a run of `algo` on `task` under `constraints` (as on the CLI): the
    /// [`TrainConfig::for_task`] defaults, and on Control Suite tasks the part of the protocol
    /// that depends on the constraints.
    ///
    /// LP3[MO-MPO-D] trains an inequality `c >= β` (or `c <= β`) with the equality fitness
    /// (8) at the same threshold, as the paper's Table 1 does ("so that it converges to a
    /// single policy"), and certifies the inequality by a one-sided 95 % margin (1.645
    /// standard errors), so that a point on the threshold is not exported on the luck of a
    /// few episodes. Its Module 2 scores p(ε) on measured episodes of the deterministic policy
    /// (the one deployed and judged).
    pub fn for_run(task: &str, algo: Algorithm, constraints: &[String]) -> Self {
        let mut c = TrainConfig::for_task(task, algo);
        c.constraints = constraints.to_vec();
        if task.starts_with("toy-") || algo != Algorithm::MoMpoD || constraints.is_empty() {
            return c;
        }
        let (trained, certified): (Vec<String>, Vec<String>) =
            constraints.iter().map(|t| as_equality(t)).unzip();
        if trained != certified {
            c.certify_constraints = certified;
        }
        c.constraints = trained;
        c.certify_confidence = 1.645;
        let d = ControlDefaults::of(task);
        c.preference_support = d.support.to_vec();
        c.preference_warmup = d
            .preference_warmup
            .map_or(c.steps, |(num, den)| c.steps * num / den);
        c.preference_fitness = PreferenceFitness::Episodes;
        c.fitness_every = 1000;
        c.fitness_episodes = 2;
        c
    }

    /// Sets the run's length, and with it p(ε)'s warm-up where that is still the default
    /// share of the old length ([`ControlDefaults::preference_warmup`]), so that `--steps`
    /// shortens or lengthens the whole schedule.
    pub fn set_steps(&mut self, steps: usize) {
        let d = ControlDefaults::of(&self.task);
        let default_share = self.algo == Algorithm::MoMpoD
            && !self.task.starts_with("toy-")
            && self.preference_warmup == d.warmup(self.steps);
        if default_share {
            self.preference_warmup = d.warmup(steps);
        }
        self.steps = steps;
    }
}

impl ControlDefaults {
    /// The warm-up for a run of `steps` learner steps.
    pub fn warmup(&self, steps: usize) -> usize {
        self.preference_warmup
            .map_or(steps, |(num, den)| steps * num / den)
    }
}

/// `(trained, certified)` for one constraint: an inequality is trained as the equality at its
/// threshold and certified as given; anything else (or text that does not parse, which the
/// run refuses with its own error) is trained and certified as given.
fn as_equality(text: &str) -> (String, String) {
    match text.parse::<Constraint>() {
        Ok(Constraint {
            objective,
            kind: ConstraintKind::AtLeast(b) | ConstraintKind::AtMost(b),
        }) => (format!("{objective}=={b}"), text.to_owned()),
        _ => (text.to_owned(), text.to_owned()),
    }
}

/// The Control Suite part of [`TrainConfig::for_task`].
fn control_suite(c: &mut TrainConfig) {
    let d = ControlDefaults::of(&c.task);
    c.steps = d.steps;
    // Acme's replay ratio. Measured on cartpole-swingup: it learns in 20k-60k environment
    // steps, where 16 environment steps per update on batches of 128 (8 samples per insert)
    // had not begun to swing up by 30k.
    c.env_steps_per_update = 1;
    c.batch = 256;
    c.replay_min = 5000;
    c.replay_max = 1_000_000;
    // One actor thread: the learner keeps the other core, and the samples-per-insert limiter
    // holds the ratio.
    c.actors = 1;
    c.n_step = 5;
    // Smaller networks and a larger learning rate than Acme's (256-256-256 / 512-512-256,
    // 1e-4): with Acme's rate and 256-256 networks the cartpole task return stayed near 0
    // after 8000 updates; these fit a workstation.
    c.policy_hidden = vec![64, 64];
    c.critic_hidden = vec![128, 128];
    c.lr_policy = 1e-3;
    c.lr_critic = 1e-3;
    // The mean's trust region, summed over action dimensions: 1e-3 per dimension for the
    // walker (6 dimensions), where 1e-2 per dimension evaluated at 76 against 335; cartpole
    // (1 dimension) learns at 6e-3 where 1e-3 stayed at 156.
    c.epsilon_mean = 6e-3;
    c.target_update_period = 100;
    // Module 2 of a single learned preference (Q̄) reads the newest 1,000 transitions: one
    // episode at this ratio.
    c.fitness_window = 1000;
    if c.algo == Algorithm::Ls {
        // λ follows measured episodes of the deterministic policy (the one exported), in
        // small steps. On walker-walk, seed 0, 100k: 919.7 / -59.9; with Q̄ of the exploring
        // transitions (which violate while the gait is learned) λ climbed past 1 and the task
        // stalled: 548.5 / -60.4 at the same step size, 351.2 / -52.7 at 300k with steps of
        // 1e-2 (docs/runs/issue30, L1-L3).
        c.preference_fitness = PreferenceFitness::Episodes;
        c.fitness_every = 1000;
        c.fitness_episodes = 2;
        c.lr_preference = 1e-4;
    }
    c.log_every = 1000;
    c.checkpoint_every = 1000;
    c.eval_episodes = 10;
    c.certify_episodes = 5;
    // The curve of the exported policy: 20 points on a 100k run, 2 episodes of 1000 steps each.
    c.eval_every = 5000;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Table 1 protocol: MO-MPO-D trains the equality and certifies the inequality by a
    /// 95 % margin on the domain's support; LS trains the inequality as given.
    #[test]
    fn a_constrained_control_run_gets_the_table_1_protocol() {
        let c = TrainConfig::for_run(
            "cartpole-swingup",
            Algorithm::MoMpoD,
            &["balance_velocity>=-100".into()],
        );
        c.validate().unwrap();
        assert_eq!(c.constraints, ["balance_velocity==-100"]);
        assert_eq!(c.certify_constraints, ["balance_velocity>=-100"]);
        assert_eq!(c.certify_confidence, 1.645);
        assert_eq!(c.preference_support, CONTROL_DEFAULTS[0].support);
        assert_eq!((c.steps, c.preference_warmup), (150_000, 90_000));
        assert_eq!((c.env_steps_per_update, c.batch, c.actors), (1, 256, 1));
        assert_eq!(c.preference_fitness, PreferenceFitness::Episodes);
        let w = TrainConfig::for_run("walker-walk", Algorithm::MoMpoD, &["joint_velocity<=5".into()]);
        assert_eq!(w.constraints, ["joint_velocity==5"]);
        assert_eq!(w.certify_constraints, ["joint_velocity<=5"]);
        assert_eq!((w.steps, w.preference_warmup), (300_000, 300_000));
        let q = TrainConfig::for_run("quadruped-walk", Algorithm::MoMpoD, &["joint_angle>=-100".into()]);
        assert_eq!(q.preference_support, [0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5]);
        assert_eq!((q.steps, q.preference_warmup), (150_000, 30_000));
        let ls = TrainConfig::for_run("walker-walk", Algorithm::Ls, &["joint_velocity>=-100".into()]);
        assert_eq!(ls.constraints, ["joint_velocity>=-100"]);
        assert!(ls.certify_constraints.is_empty());
        assert_eq!(ls.preference_fitness, PreferenceFitness::Episodes);
        assert_eq!(ls.lr_preference, 1e-4);
        // An equality or an interval is trained as given; toy tasks keep their own defaults.
        let eq = TrainConfig::for_run(
            "cartpole-swingup",
            Algorithm::MoMpoD,
            &["balance_velocity==-50".into()],
        );
        assert!(eq.certify_constraints.is_empty());
        let toy = TrainConfig::for_run("toy-schaffer", Algorithm::MoMpoD, &["r2>=-0.5".into()]);
        assert_eq!(toy.constraints, ["r2>=-0.5"]);
        assert_eq!(toy.certify_confidence, 0.0);
    }

    /// `--steps` moves the default warm-up with it, and leaves a warm-up set by hand alone.
    #[test]
    fn the_default_warmup_is_a_share_of_the_steps() {
        let mut c = TrainConfig::for_run(
            "cartpole-swingup",
            Algorithm::MoMpoD,
            &["balance_velocity>=-100".into()],
        );
        c.set_steps(10_000);
        assert_eq!((c.steps, c.preference_warmup), (10_000, 6_000));
        c.preference_warmup = 100;
        c.set_steps(20_000);
        assert_eq!((c.steps, c.preference_warmup), (20_000, 100));
        let mut w = TrainConfig::for_run("walker-walk", Algorithm::MoMpoD, &["joint_velocity>=-100".into()]);
        w.set_steps(50_000);
        assert_eq!(w.preference_warmup, 50_000);
    }

    #[test]
    fn unnamed_domains_take_the_general_entry() {
        assert_eq!(ControlDefaults::of("cartpole-balance").domain, "cartpole");
        assert_eq!(ControlDefaults::of("walker-run-mo").domain, "walker");
        assert_eq!(ControlDefaults::of("quadruped-walk").domain, "quadruped");
        assert_eq!(ControlDefaults::of("humanoid-walk").domain, "*");
    }
}
