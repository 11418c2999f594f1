//! The processor-in-the-loop controller: what the `pil` firmware does with each frame from the
//! host, the same on every target (the MCU's UART and clock stay in the binary).
//!
//! Every control step gets exactly one answer ([`ToHost`]), whatever went wrong:
//! - an observation frame for the expected step: the policy's action at the dial's percentile;
//! - a frame that fails its COBS decoding, CRC or body: the fault is counted and the step is
//!   answered with the **safe action** (`held`), the action closest to zero within the model's
//!   bounds (zero force, zero torque on the Control Suite tasks);
//! - no frame before the deadline: counted as missing, answered with the safe action;
//! - an observation for a step already answered (a late or repeated frame): counted as out of
//!   order and dropped, since its step has had its answer.
//!
//! A dial frame moves every learned p(ε) to a percentile; the next answer acknowledges it
//! ([`DialState`]), or says it was refused (a model without p(ε), a percentile outside [0, 1]).

use lp3_pil::{decode, DialState, Faults, FrameError, ToController, ToHost, MAX_ACTION};
use lp3_runtime::{ActError, Policy, Preference, PreferenceSelector};

/// The controller's state between frames.
pub struct Controller<'p, 'm> {
    policy: &'p Policy<'m>,
    selector: PreferenceSelector<'p, 'm>,
    percentile: f32,
    expected: u32,
    faults: Faults,
    dial: DialState,
    started: bool,
}

impl<'p, 'm> Controller<'p, 'm> {
    /// A controller at `percentile` of every learned p(ε) (the file's preference when it has
    /// none), expecting step 0.
    pub fn new(policy: &'p Policy<'m>, percentile: f32) -> Self {
        let mut c = Controller {
            policy,
            selector: policy.selector(),
            percentile,
            expected: 0,
            faults: Faults::default(),
            dial: DialState::Unchanged,
            started: false,
        };
        c.set_percentile(percentile);
        c.dial = DialState::Unchanged;
        c
    }

    /// Whether the first observation has arrived (the deadline runs only from then on).
    pub fn started(&self) -> bool {
        self.started
    }

    /// Handles one received frame. `act` evaluates the policy for an observation at a
    /// preference into the action and returns the instructions it took. Returns the answer to
    /// send, if the frame calls for one.
    pub fn on_frame(
        &mut self,
        frame: Result<&mut [u8], FrameError>,
        act: impl FnOnce(&Policy<'m>, &[f32], &Preference, &mut [f32]) -> Result<u32, ActError>,
    ) -> Option<ToHost> {
        match frame.and_then(decode::<ToController>) {
            Err(_) => {
                self.faults.corrupt += 1;
                self.started.then(|| self.held())
            }
            Ok(ToController::Dial { percentile }) => {
                self.set_percentile(percentile);
                None
            }
            Ok(ToController::Observation { step, values }) => {
                if self.started && step < self.expected {
                    self.faults.out_of_order += 1;
                    return None;
                }
                if self.started && step > self.expected {
                    self.faults.out_of_order += 1;
                }
                self.started = true;
                self.expected = step;
                let mut action = [0.0f32; MAX_ACTION];
                let dim = self.policy.action_dim().min(MAX_ACTION);
                let pref = self.selector.preference();
                match act(self.policy, &values, pref, &mut action[..dim]) {
                    Ok(instructions) => Some(self.answer(&action[..dim], false, instructions)),
                    Err(_) => {
                        self.faults.corrupt += 1;
                        Some(self.held())
                    }
                }
            }
        }
    }

    /// The deadline passed without an observation: counts it and answers with the safe action.
    pub fn on_deadline(&mut self) -> ToHost {
        self.faults.missing += 1;
        self.held()
    }

    fn set_percentile(&mut self, q: f32) {
        let model = self.policy.model();
        let objectives = model
            .preference
            .distributions
            .iter()
            .map(|d| d.objective as usize);
        let mut any = false;
        let mut ok = (0.0..=1.0).contains(&q);
        if ok {
            for k in objectives {
                any = true;
                ok &= self.selector.set_percentile(k, q).is_ok();
            }
        }
        self.dial = if ok && any {
            self.percentile = q;
            DialState::Applied
        } else {
            DialState::Refused
        };
    }

    fn held(&mut self) -> ToHost {
        let mut action = [0.0f32; MAX_ACTION];
        let spec = &self.policy.model().action;
        let dim = self.policy.action_dim().min(MAX_ACTION);
        for (a, (low, high)) in action.iter_mut().zip(spec.low.iter().zip(spec.high.iter())) {
            // No `clamp`: it has a panic path, and the release firmware links without one.
            *a = if 0.0 < low {
                low
            } else if 0.0 > high {
                high
            } else {
                0.0
            };
        }
        self.answer(&action[..dim], true, 0)
    }

    fn answer(&mut self, action: &[f32], held: bool, instructions: u32) -> ToHost {
        let frame = ToHost {
            step: self.expected,
            action: action.iter().copied().collect(),
            held,
            percentile: self.percentile,
            dial: self.dial,
            faults: self.faults,
            instructions,
        };
        self.dial = DialState::Unchanged;
        self.expected = self.expected.wrapping_add(1);
        frame
    }
}
