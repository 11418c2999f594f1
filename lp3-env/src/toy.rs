//! The paper's toy domains (§5.1): one state, one action `a ∈ [−4, 4]`, two objectives, one-step
//! episodes.

use super::{checked_clip, Env, EnvError, EnvSpec, Step};

/// Which two-objective function.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Function {
    /// `r1 = −a²`, `r2 = −(a−2)²`: convex front for `a ∈ [0, 2]`.
    Schaffer,
    /// `r1 = exp(−(a−1)²) − 1`, `r2 = exp(−(a+1)²) − 1`: concave front for `a ∈ [−1, 1]`.
    FonsecaFleming,
}

impl Function {
    /// The two rewards of action `a`.
    pub fn rewards(self, a: f32) -> [f32; 2] {
        match self {
            Function::Schaffer => [-(a * a), -((a - 2.0) * (a - 2.0))],
            Function::FonsecaFleming => [(-(a - 1.0).powi(2)).exp() - 1.0, (-(a + 1.0).powi(2)).exp() - 1.0],
        }
    }

    /// The action that maximizes `r1` subject to `r2 ≥ beta`, and its rewards.
    pub fn constrained_optimum(self, beta: f32) -> (f32, [f32; 2]) {
        let a = match self {
            // r2 ≥ β ⇔ |a − 2| ≤ sqrt(−β); r1 is best at a = 0, so a = max(0, 2 − sqrt(−β)).
            Function::Schaffer => (2.0 - (-beta).max(0.0).sqrt()).max(0.0),
            // r2 ≥ β ⇔ a ≥ −1 + sqrt(−ln(1 + β)); r1 is best at a = 1, so the smallest such a,
            // capped at 1.
            Function::FonsecaFleming => (-1.0 + (-(1.0 + beta).ln()).max(0.0).sqrt()).min(1.0),
        };
        (a, self.rewards(a))
    }
}

/// A toy task.
#[derive(Debug, Clone)]
pub struct Toy {
    function: Function,
    spec: EnvSpec,
    running: bool,
}

impl Toy {
    fn new(function: Function, name: &'static str, bounds: (f32, f32)) -> Self {
        Toy {
            function,
            spec: EnvSpec {
                name,
                obs_dim: 1,
                action_dim: 1,
                action_low: vec![-4.0],
                action_high: vec![4.0],
                objectives: vec!["r1", "r2"],
                reward_bounds: vec![bounds, bounds],
                episode_len: 1,
                control_timestep: 0.0,
            },
            running: false,
        }
    }

    /// `toy-schaffer`.
    pub fn schaffer() -> Self {
        Toy::new(Function::Schaffer, "toy-schaffer", (-36.0, 0.0))
    }

    /// `toy-fonseca-fleming`.
    pub fn fonseca_fleming() -> Self {
        Toy::new(Function::FonsecaFleming, "toy-fonseca-fleming", (-1.0, 0.0))
    }

    /// The function.
    pub fn function(&self) -> Function {
        self.function
    }
}

impl Env for Toy {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, _seed: u64) -> Result<Vec<f32>, EnvError> {
        self.running = true;
        Ok(vec![1.0])
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        if !self.running {
            return Err(EnvError::NotRunning);
        }
        let a = checked_clip(&self.spec, action)?;
        self.running = false;
        Ok(Step {
            obs: vec![1.0],
            rewards: self.function.rewards(a[0]).to_vec(),
            terminated: true,
            truncated: false,
        })
    }
}

/// The toy function behind a task name, for reporting optima.
pub fn function_of(task: &str) -> Option<Function> {
    match task {
        "toy-schaffer" => Some(Function::Schaffer),
        "toy-fonseca-fleming" => Some(Function::FonsecaFleming),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rewards_and_optima_match_the_formulas() {
        assert_eq!(Function::Schaffer.rewards(1.0), [-1.0, -1.0]);
        let (a, r) = Function::FonsecaFleming.constrained_optimum(-0.5);
        // a* = -1 + sqrt(ln 2) ≈ -0.1674; the constraint is active there.
        assert!((a - (-1.0 + 2f32.ln().sqrt())).abs() < 1e-6);
        assert!((r[1] + 0.5).abs() < 1e-5);
        let (a, _) = Function::Schaffer.constrained_optimum(-1.0);
        assert_eq!(a, 1.0);
        // A loose threshold leaves r1's own optimum feasible.
        assert_eq!(Function::Schaffer.constrained_optimum(-9.0).0, 0.0);
        assert_eq!(Function::FonsecaFleming.constrained_optimum(-0.99).0, 1.0);
    }

    #[test]
    fn steps_clip_refuse_and_end_the_episode() {
        let mut env = Toy::schaffer();
        assert_eq!(env.step(&[0.0]), Err(EnvError::NotRunning));
        env.reset(0).unwrap();
        assert_eq!(env.step(&[f32::NAN]), Err(EnvError::NonFiniteAction { index: 0 }));
        assert_eq!(
            env.step(&[1.0, 2.0]),
            Err(EnvError::ActionLength {
                expected: 1,
                found: 2
            })
        );
        let s = env.step(&[10.0]).unwrap();
        assert_eq!(s.rewards, vec![-16.0, -4.0], "clipped to 4");
        assert!(s.terminated && !s.truncated);
        assert_eq!(env.step(&[0.0]), Err(EnvError::NotRunning));
    }
}
