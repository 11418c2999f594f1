//! Distributed runs: the learner's end of the broker ([`remote_feed`]: transitions from actor
//! processes into the replay, policy snapshots out) and what it counts ([`feed_report`]). The
//! actor process itself (`lp3 actor`) is [`crate::run::remote_actor`].

pub mod feed_report;
pub mod remote_feed;
