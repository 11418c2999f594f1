//! The control loop, identical on the MCU and on the host.

use crate::plant::Plant;
use lp3_runtime::{ActError, Policy, PreferenceError};

/// Control steps per run.
pub const STEPS: usize = 400;
/// Step at which the preference switches from cautious to bold.
pub const SWITCH_AT: usize = STEPS / 2;
/// Objective whose learned p(ε) the operator moves.
pub const CONSTRAINED_OBJECTIVE: usize = 1;
/// Percentile of the first half: a small KL bound on the constraint objective (cautious).
pub const CAUTIOUS: f32 = 0.1;
/// Percentile of the second half (bold).
pub const BOLD: f32 = 0.9;

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Step index.
    pub index: usize,
    /// The ε component of [`CONSTRAINED_OBJECTIVE`] in force.
    pub preference: f32,
    /// Observation given to the policy.
    pub obs: [f32; 2],
    /// Action applied.
    pub action: [f32; 2],
}

/// Why the loop stopped early.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopError {
    /// The model does not have the plant's shape (2 observations, 2 actions).
    WrongShape,
    /// The preference could not be selected.
    Preference(PreferenceError),
    /// The policy refused an input.
    Act(ActError),
    /// An action was outside its bounds (never happens with a valid model; checked anyway).
    OutOfBounds,
    /// The plant state became non-finite.
    PlantDiverged,
}

/// Runs [`STEPS`] steps from [`Plant::INITIAL`]: `wait` is called before each step (the MCU
/// sleeps until its SysTick), `on_step` after it. Returns the final plant state.
pub fn run(
    policy: &Policy<'_>,
    scratch: &mut [f32],
    mut wait: impl FnMut(),
    mut on_step: impl FnMut(&Step),
) -> Result<Plant, LoopError> {
    if policy.observation_dim() != 2 || policy.action_dim() != 2 {
        return Err(LoopError::WrongShape);
    }
    let mut selector = policy.selector();
    selector
        .set_percentile(CONSTRAINED_OBJECTIVE, CAUTIOUS)
        .map_err(LoopError::Preference)?;
    let action_spec = &policy.model().action;
    let mut plant = Plant::INITIAL;
    for index in 0..STEPS {
        if index == SWITCH_AT {
            selector
                .set_percentile(CONSTRAINED_OBJECTIVE, BOLD)
                .map_err(LoopError::Preference)?;
        }
        wait();
        let obs = plant.observe();
        let mut action = [0.0f32; 2];
        policy
            .act(&obs, selector.preference(), scratch, &mut action)
            .map_err(LoopError::Act)?;
        let bounds = action_spec.low.iter().zip(action_spec.high.iter());
        for (a, (low, high)) in action.iter().zip(bounds) {
            if !(*a >= low && *a <= high) {
                return Err(LoopError::OutOfBounds);
            }
        }
        plant.step(&action);
        if !plant.is_finite() {
            return Err(LoopError::PlantDiverged);
        }
        let preference = selector
            .preference()
            .values()
            .get(CONSTRAINED_OBJECTIVE)
            .copied()
            .unwrap_or(0.0);
        on_step(&Step {
            index,
            preference,
            obs,
            action,
        });
    }
    Ok(plant)
}

/// The line the firmware prints for a step: `step NNN eps XXXXXXXX act XXXXXXXX XXXXXXXX`
/// (ε and actions as raw `f32` bits in hex), so host and MCU can be compared by text.
pub fn step_line(step: &Step, line: &mut crate::text::Line) {
    line.clear();
    line.push_str("step ");
    line.push_dec(step.index as u32);
    line.push_str(" eps ");
    line.push_hex(step.preference.to_bits());
    line.push_str(" act");
    for a in step.action {
        line.push_str(" ");
        line.push_hex(a.to_bits());
    }
}
