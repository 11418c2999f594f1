//! Judging a policy: episodes through lp3-runtime ([`eval`]), the certificate of the exported
//! p(ε) ([`certify`]), the trade-off front ([`front`], with its measures in [`pareto`]), the
//! plots ([`plot`]) and the policy on the emulated MCU ([`pil`]).

pub mod certify;
pub mod eval;
pub mod front;
pub mod pareto;
pub mod pil;
pub mod plot;
