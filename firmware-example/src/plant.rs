//! A small plant simulated in `f32`: a damped mass on a spring, pushed by the policy.

/// Integration step, seconds (the loop runs at 100 Hz).
pub const DT: f32 = 0.01;

/// State of the mass: position (m) and velocity (m/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    /// Position.
    pub position: f32,
    /// Velocity.
    pub velocity: f32,
}

impl Plant {
    /// The initial state of every run.
    pub const INITIAL: Plant = Plant {
        position: 0.5,
        velocity: 0.0,
    };

    /// The observation the policy sees: `[position, velocity]`.
    pub fn observe(&self) -> [f32; 2] {
        [self.position, self.velocity]
    }

    /// One explicit-Euler step. `action[0]` is a force in [-1, 1] (scaled by 2 N); `action[1]`
    /// in [-1, 1] sets the damping between 0.5 and 1.0 N·s/m. The spring constant is 1 N/m.
    pub fn step(&mut self, action: &[f32; 2]) {
        let [force, damping] = *action;
        let damping = 0.5 + 0.25 * (damping + 1.0);
        let accel = 2.0 * force - damping * self.velocity - self.position;
        self.velocity += DT * accel;
        self.position += DT * self.velocity;
    }

    /// True when both state values are finite.
    pub fn is_finite(&self) -> bool {
        self.position.is_finite() && self.velocity.is_finite()
    }
}
