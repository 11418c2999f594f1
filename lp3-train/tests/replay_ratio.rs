//! With actor threads (`actors > 0`, the Control Suite default) the samples-per-insert limiter
//! holds the replay ratio end to end, whatever the threads' speeds: after S learner steps of
//! `batch` samples, the replay has taken `replay_min + S × env_steps_per_update` transitions,
//! give or take the limiter's tolerance (2 × `batch` samples, that is 2 × `env_steps_per_update`
//! transitions) and the transitions one actor inserts at once.

use lp3_train::config::{Algorithm, TrainConfig};

#[test]
fn actor_threads_train_at_the_configured_replay_ratio() {
    let root = std::env::temp_dir().join(format!("lp3-replay-ratio-{}", std::process::id()));
    for actors in [1, 2] {
        let mut cfg = TrainConfig::for_task("cartpole-swingup", Algorithm::MoMpoD);
        assert!(
            cfg.actors > 0,
            "the Control Suite default steps its envs on actor threads"
        );
        cfg.actors = actors;
        cfg.constraints = vec!["balance_velocity>=-100".into()];
        cfg.steps = 300;
        cfg.batch = 32;
        cfg.env_steps_per_update = 4;
        cfg.replay_min = 200;
        cfg.policy_hidden = vec![16];
        cfg.critic_hidden = vec![16];
        cfg.action_samples = 4;
        cfg.eval_episodes = 1;
        cfg.certify_episodes = 0;
        let dir = root.join(format!("actors-{actors}"));
        let summary = lp3_train::run::train(&cfg, &dir, true).unwrap();
        assert_eq!(summary.learner_steps, cfg.steps);
        let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
        let json: serde_json::Value = serde_json::from_str(&text).unwrap();
        let counts = &json["timing"]["limiter_inserts_samples"];
        let (inserts, samples) = (counts[0].as_u64().unwrap(), counts[1].as_u64().unwrap());
        assert_eq!(
            samples,
            (cfg.steps * cfg.batch) as u64,
            "{actors} actors: {counts}"
        );
        let per_update = cfg.env_steps_per_update as u64;
        let at_once = per_update.div_ceil(actors as u64) * actors as u64;
        let expected = cfg.replay_min as u64 + cfg.steps as u64 * per_update;
        let (low, high) = (expected - 2 * per_update, expected + 2 * per_update + at_once);
        assert!(
            (low..=high).contains(&inserts),
            "{actors} actors: {inserts} transitions inserted for {samples} samples, not in [{low}, {high}]"
        );
        // Every inserted transition came from an environment step.
        assert!(
            summary.env_steps >= inserts,
            "{actors} actors: {} env steps",
            summary.env_steps
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}
