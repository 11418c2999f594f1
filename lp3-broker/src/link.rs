//! A connection to the broker that survives the broker: an operation that fails on the
//! network is retried on a new connection with exponential backoff (100 ms doubling to 2 s),
//! with one line when the broker goes away and one when it is back.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Why the broker could not be used.
#[derive(Debug, thiserror::Error)]
pub enum BrokerError {
    /// The URL is not a Redis URL.
    #[error("broker URL {url:?}: {reason}")]
    Url {
        /// The URL, password hidden.
        url: String,
        /// What is wrong.
        reason: String,
    },
    /// The run id would not make plain key names.
    #[error("run id {0:?}: use 1 to 64 ASCII letters, digits, '.', '_' or '-'")]
    RunId(String),
    /// The broker answered with an error that retrying will not fix (authentication, a
    /// wrong database, a command the server refuses).
    #[error("broker {url}: {source}")]
    Redis {
        /// The broker, password hidden.
        url: String,
        /// What Redis said.
        source: redis::RedisError,
    },
    /// The first connection failed (a learner refuses to start without its broker).
    #[error("broker {url} unreachable: {source}")]
    Unreachable {
        /// The broker, password hidden.
        url: String,
        /// Why.
        source: redis::RedisError,
    },
    /// Stopped while waiting for the broker.
    #[error("stopped while waiting for the broker")]
    Stopped,
}

/// A checked `redis://` or `rediss://` URL (password, database and TLS as Redis URLs write
/// them), and the CA certificate a `rediss://` broker's certificate is checked against (the
/// system's roots without one).
#[derive(Clone)]
pub struct BrokerUrl {
    url: String,
    shown: String,
    ca_pem: Option<Vec<u8>>,
}

impl std::fmt::Debug for BrokerUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.shown)
    }
}

impl std::fmt::Display for BrokerUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.shown)
    }
}

impl BrokerUrl {
    /// Checks `url` (scheme, host, database number); `ca_pem` is a PEM CA certificate for
    /// `rediss://`.
    pub fn parse(url: &str, ca_pem: Option<Vec<u8>>) -> Result<Self, BrokerError> {
        let parsed = url::Url::parse(url);
        let shown = match &parsed {
            Ok(u) if u.password().is_some() => {
                let mut hidden = u.clone();
                let _ = hidden.set_password(Some("***"));
                hidden.to_string()
            }
            Ok(u) => u.to_string(),
            Err(_) => "(unparsable URL)".to_owned(),
        };
        let fail = |reason: String| BrokerError::Url {
            url: shown.clone(),
            reason,
        };
        let u = parsed.map_err(|e| fail(e.to_string()))?;
        if !matches!(u.scheme(), "redis" | "rediss") {
            return Err(fail(format!(
                "scheme {:?}: use redis:// or rediss:// (TLS)",
                u.scheme()
            )));
        }
        if u.host_str().is_none_or(str::is_empty) {
            return Err(fail("no host".into()));
        }
        let db = u.path().trim_start_matches('/');
        if !db.is_empty() && db.parse::<u16>().is_err() {
            return Err(fail(format!("database {db:?} is not a number")));
        }
        if ca_pem.is_some() && u.scheme() != "rediss" {
            return Err(fail("a CA certificate needs a rediss:// (TLS) URL".into()));
        }
        Ok(BrokerUrl {
            url: url.to_owned(),
            shown,
            ca_pem,
        })
    }

    fn client(&self) -> Result<redis::Client, redis::RedisError> {
        match &self.ca_pem {
            None => redis::Client::open(self.url.as_str()),
            Some(ca) => redis::Client::build_with_tls(
                self.url.as_str(),
                redis::TlsCertificates {
                    client_tls: None,
                    root_cert: Some(ca.clone()),
                },
            ),
        }
    }
}

/// Failures worth a new connection: the network, a timeout, a server still loading.
fn transient(e: &redis::RedisError) -> bool {
    e.is_io_error()
        || e.is_connection_dropped()
        || e.is_connection_refusal()
        || e.is_timeout()
        || matches!(
            e.kind(),
            redis::ErrorKind::Server(redis::ServerErrorKind::BusyLoading)
                | redis::ErrorKind::Server(redis::ServerErrorKind::TryAgain)
        )
}

/// One connection, replaced when it fails.
pub struct Link {
    url: BrokerUrl,
    client: redis::Client,
    con: Option<redis::Connection>,
    who: String,
    quiet: bool,
    stop: Option<Arc<AtomicBool>>,
    down_since: Option<Instant>,
    connected_once: bool,
    /// New connections made after a failure.
    pub reconnects: u64,
    /// Set when a connection was replaced; the owner clears it after restoring its state.
    pub fresh: bool,
}

const OP_TIMEOUT: Duration = Duration::from_secs(5);

impl Link {
    /// A link for `who` (named in its messages). With `wait`, a broker that cannot be reached
    /// is waited for; without, the first connection must succeed.
    pub fn open(url: &BrokerUrl, who: &str, wait: bool, quiet: bool) -> Result<Link, BrokerError> {
        let client = url.client().map_err(|source| BrokerError::Redis {
            url: url.to_string(),
            source,
        })?;
        let mut link = Link {
            url: url.clone(),
            client,
            con: None,
            who: who.to_owned(),
            quiet,
            stop: None,
            down_since: None,
            connected_once: false,
            reconnects: 0,
            fresh: false,
        };
        if !wait {
            let con = link.connect().map_err(|source| {
                if transient(&source) {
                    BrokerError::Unreachable {
                        url: url.to_string(),
                        source,
                    }
                } else {
                    BrokerError::Redis {
                        url: url.to_string(),
                        source,
                    }
                }
            })?;
            link.con = Some(con);
            link.connected_once = true;
        }
        Ok(link)
    }

    /// Gives up waiting for the broker when `flag` is raised.
    pub fn stop_on(&mut self, flag: Arc<AtomicBool>) {
        self.stop = Some(flag);
    }

    /// The broker, password hidden.
    pub fn url(&self) -> &BrokerUrl {
        &self.url
    }

    fn connect(&self) -> Result<redis::Connection, redis::RedisError> {
        let mut con = self.client.get_connection_with_timeout(OP_TIMEOUT)?;
        con.set_read_timeout(Some(OP_TIMEOUT))?;
        con.set_write_timeout(Some(OP_TIMEOUT))?;
        redis::cmd("PING").query::<String>(&mut con)?;
        Ok(con)
    }

    /// Runs `op`, on a new connection and after a backoff each time the network fails;
    /// errors that a retry will not fix are returned.
    pub fn call<T>(
        &mut self,
        mut op: impl FnMut(&mut redis::Connection) -> redis::RedisResult<T>,
    ) -> Result<T, BrokerError> {
        let mut delay = Duration::from_millis(100);
        loop {
            if self.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed)) {
                return Err(BrokerError::Stopped);
            }
            let result = match self.con.as_mut() {
                Some(con) => op(con),
                None => match self.connect() {
                    Ok(con) => {
                        if self.connected_once {
                            self.reconnects += 1;
                            self.fresh = true;
                        }
                        self.connected_once = true;
                        op(self.con.insert(con))
                    }
                    Err(e) => Err(e),
                },
            };
            match result {
                Ok(v) => {
                    if let Some(since) = self.down_since.take() {
                        self.say(format!(
                            "broker {} is back after {:.1} s",
                            self.url,
                            since.elapsed().as_secs_f64()
                        ));
                    }
                    return Ok(v);
                }
                Err(e) if transient(&e) => {
                    self.con = None;
                    if self.down_since.is_none() {
                        self.down_since = Some(Instant::now());
                        self.say(format!(
                            "broker {} unreachable ({e}); retrying with backoff",
                            self.url
                        ));
                    }
                    std::thread::sleep(delay);
                    delay = (delay * 2).min(Duration::from_secs(2));
                }
                Err(source) => {
                    return Err(BrokerError::Redis {
                        url: self.url.to_string(),
                        source,
                    })
                }
            }
        }
    }

    fn say(&self, line: String) {
        if !self.quiet {
            eprintln!("{}: {line}", self.who);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_are_checked_and_passwords_hidden() {
        let u = BrokerUrl::parse("redis://:s3cret@host:6380/2", None).unwrap();
        assert_eq!(u.to_string(), "redis://:***@host:6380/2");
        for bad in ["http://host", "redis://", "redis://host/db", "not a url"] {
            let e = BrokerUrl::parse(bad, None).unwrap_err();
            assert!(matches!(e, BrokerError::Url { .. }), "{bad}: {e}");
        }
        let e = BrokerUrl::parse("redis://:pw@host/x", None).unwrap_err();
        assert!(!e.to_string().contains("pw@"), "{e}");
        assert!(BrokerUrl::parse("redis://h", Some(b"pem".to_vec())).is_err());
        assert!(BrokerUrl::parse("rediss://h", Some(b"pem".to_vec())).is_ok());
    }
}
