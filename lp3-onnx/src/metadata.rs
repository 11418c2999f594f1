//! The file's meaning beside the graph: objectives, constraints, preferences, action bounds and
//! provenance, as JSON values of `metadata_props`.

use crate::proto::StringStringEntryProto;
use lp3_model_format::{Model, ReturnUnit, Role};
use serde_json::{json, Value};

/// The metadata entries of `model`.
pub fn props(model: &Model<'_>) -> Vec<StringStringEntryProto> {
    let provenance = &model.provenance;
    let entries = [
        ("lp3.objectives", objectives(model)),
        ("lp3.preference", preference(model)),
        ("lp3.action", action(model)),
        ("lp3.certification", certification(model)),
        (
            "lp3.observation_names",
            json!(model.observation.names.lines().collect::<Vec<_>>()),
        ),
        (
            "lp3.provenance",
            json!({
                "task": provenance.task,
                "algorithm": provenance.algorithm,
                "seed": provenance.seed,
                "training_steps": provenance.training_steps,
                "trainer_version": provenance.trainer_version,
            }),
        ),
    ];
    entries
        .into_iter()
        .map(|(key, value)| StringStringEntryProto {
            key: key.to_owned(),
            value: value.to_string(),
        })
        .collect()
}

/// The certification record: `status` `held` (the dial's mass sits on points that met their
/// constraints by the margin), `failed` (p(ε) as learned, uncertified) or `not_checked`.
fn certification(model: &Model<'_>) -> Value {
    let c = &model.certification;
    let mut v = json!({ "status": c.name(), "certified": c.certified() });
    if let Some(check) = c.check() {
        v["episodes"] = check.episodes.into();
        v["confidence"] = check.confidence.into();
        v["points_held"] = check.points_held.into();
        v["points"] = check.points.into();
    }
    v
}

fn objectives(model: &Model<'_>) -> Value {
    let list: Vec<Value> = model
        .objectives
        .iter()
        .map(|o| match &o.role {
            Role::Task => json!({ "name": o.name, "role": "task" }),
            Role::Constrained(c) => json!({
                "name": o.name,
                "role": "constrained",
                "constraint": format!("{}{}", o.name, c.kind),
                "unit": match c.unit {
                    ReturnUnit::EpisodeReturn => json!("episode_return"),
                    ReturnUnit::DiscountedReturn { gamma } => json!({ "discounted_return": gamma }),
                },
            }),
        })
        .collect();
    Value::Array(list)
}

fn preference(model: &Model<'_>) -> Value {
    let p = &model.preference;
    let name = |k: u8| model.objectives.get(k as usize).map(|o| o.name).unwrap_or("");
    json!({
        "kind": p.kind.name(),
        "base": p.base.iter().collect::<Vec<f32>>(),
        "distributions": p.distributions.iter().map(|d| json!({
            "objective": name(d.objective),
            "support": d.support.iter().collect::<Vec<f32>>(),
            "probabilities": d.probabilities.iter().collect::<Vec<f32>>(),
        })).collect::<Vec<_>>(),
        "inputs": p.inputs.iter().map(|i| json!({
            "objective": name(i.objective),
            "encoding": i.encoding.name(),
            "offset": i.offset,
            "scale": i.scale,
        })).collect::<Vec<_>>(),
    })
}

fn action(model: &Model<'_>) -> Value {
    let a = &model.action;
    json!({
        "low": a.low.iter().collect::<Vec<f32>>(),
        "high": a.high.iter().collect::<Vec<f32>>(),
        "clip": a.clip.name(),
    })
}
