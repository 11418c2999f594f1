//! A human-readable description of a policy, for inspection tools (`core::fmt`, no allocation).

use crate::policy::Policy;
use crate::preference::percentile_point;
use core::fmt;
use lp3_model_format::{Certification, GaussianHead, Layer, ReturnUnit, Role, FORMAT_VERSION};

/// Displays a policy's header, objectives, dimensions, network and learned preferences.
/// Made by [`Policy::summary`].
pub struct Summary<'p, 'a>(pub(crate) &'p Policy<'a>);

impl fmt::Display for Summary<'_, '_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let m = self.0.model();
        let p = &m.provenance;
        writeln!(f, "format        lp3 model, version {FORMAT_VERSION}")?;
        writeln!(
            f,
            "provenance    task {}, algorithm {}, seed {}, {} training steps, trainer {}",
            p.task, p.algorithm, p.seed, p.training_steps, p.trainer_version
        )?;
        writeln!(f, "objectives")?;
        for (i, o) in m.objectives.iter().enumerate() {
            write!(f, "  [{i}] {:<20} ", o.name)?;
            match &o.role {
                Role::Task => writeln!(f, "task")?,
                Role::Constrained(c) => {
                    write!(f, "constrained: J{}", c.kind)?;
                    match c.unit {
                        ReturnUnit::EpisodeReturn => writeln!(f, " (per-episode return)")?,
                        ReturnUnit::DiscountedReturn { gamma } => {
                            writeln!(f, " (discounted return, gamma {gamma})")?
                        }
                    }
                }
            }
        }
        writeln!(
            f,
            "observation   {} values; action {} values in [{:?}, {:?}], clip {:?}",
            self.0.observation_dim(),
            self.0.action_dim(),
            m.action.low.get(0).unwrap_or(0.0),
            m.action.high.get(0).unwrap_or(0.0),
            m.action.clip
        )?;
        write!(f, "network       ")?;
        let mut params = 0usize;
        for (i, layer) in m.network.layers.iter().enumerate() {
            if i > 0 {
                write!(f, " -> ")?;
            }
            match layer {
                Layer::Linear { input, output, .. } => {
                    params += (*input as usize + 1) * *output as usize;
                    write!(f, "linear {input}x{output}")?
                }
                Layer::LinearF16 { input, output, .. } => {
                    params += (*input as usize + 1) * *output as usize;
                    write!(f, "linear {input}x{output} f16")?
                }
                Layer::LayerNorm { dim, .. } => {
                    params += 2 * *dim as usize;
                    write!(f, "layer-norm")?
                }
                Layer::Tanh => write!(f, "tanh")?,
                Layer::Elu => write!(f, "elu")?,
                Layer::Relu => write!(f, "relu")?,
            }
        }
        writeln!(f, " ({params} parameters, scratch {} f32)", self.0.scratch_len())?;
        match m.head {
            GaussianHead::FixedLogStd { .. } => {
                writeln!(f, "head          gaussian, state-independent log-std")?
            }
            GaussianHead::StateDependentScale {
                init_scale,
                min_scale,
            } => writeln!(
                f,
                "head          gaussian, state-dependent scale (init {init_scale}, min {min_scale})"
            )?,
        }
        write!(f, "preference    {:?}, base", m.preference.kind)?;
        for v in m.preference.base.iter() {
            write!(f, " {v}")?;
        }
        writeln!(f)?;
        for d in m.preference.distributions.iter() {
            let name = m
                .objectives
                .get(d.objective as usize)
                .map(|o| o.name)
                .unwrap_or("?");
            write!(f, "  p(eps_{name}) over {} points:", d.support.len())?;
            for (s, pr) in d.support.iter().zip(d.probabilities.iter()) {
                write!(f, " {s}:{pr:.3}")?;
            }
            writeln!(
                f,
                "; percentiles 10% {} 50% {} 90% {}",
                percentile_point(d, 0.1),
                percentile_point(d, 0.5),
                percentile_point(d, 0.9)
            )?;
        }
        write_certification(f, &m.certification)?;
        write!(f, "golden cases  {}", m.golden.count)
    }
}

fn write_certification(f: &mut fmt::Formatter<'_>, c: &Certification) -> fmt::Result {
    let Some(check) = c.check() else {
        return writeln!(f, "certification not checked");
    };
    let verdict = if c.certified() {
        "certified"
    } else {
        "UNCERTIFIED (p(eps) as learned; its percentiles may select violating policies)"
    };
    writeln!(
        f,
        "certification {verdict}: {} of {} support points met their constraints by {} standard errors over {} episodes",
        check.points_held, check.points, check.confidence, check.episodes
    )
}

impl<'a> Policy<'a> {
    /// A [`Display`](core::fmt::Display) description of the policy.
    pub fn summary(&self) -> Summary<'_, 'a> {
        Summary(self)
    }
}
