//! A real `redis-server` for tests: started on a free localhost port in a temporary directory,
//! without persistence (a restart loses everything, as a broker that crashed would), stopped
//! and restarted on the same port, killed when dropped.

use std::net::TcpListener;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A running (or stopped) server.
pub struct RedisServer {
    /// Port it listens on (127.0.0.1).
    pub port: u16,
    dir: PathBuf,
    extra: Vec<String>,
    child: Option<Child>,
}

impl RedisServer {
    /// Starts a server on a free port with extra `redis-server` arguments (`--requirepass x`,
    /// TLS options). Panics with a clear message when `redis-server` is not installed
    /// (`cargo xtask setup` installs it).
    pub fn start(extra: &[&str]) -> RedisServer {
        Self::start_with(|_| extra.iter().map(|s| s.to_string()).collect())
    }

    /// Starts a server that speaks only TLS on its port, with the certificate and key given
    /// (PEM files) and `extra` arguments; clients are not asked for certificates.
    pub fn start_tls(cert: &std::path::Path, key: &std::path::Path, extra: &[&str]) -> RedisServer {
        Self::start_with(|port| {
            let mut args: Vec<String> =
                vec!["--port".into(), "0".into(), "--tls-port".into(), port.to_string()];
            for (flag, file) in [
                ("--tls-cert-file", cert),
                ("--tls-key-file", key),
                ("--tls-ca-cert-file", cert),
            ] {
                args.push(flag.into());
                args.push(file.display().to_string());
            }
            args.extend(["--tls-auth-clients".to_owned(), "no".to_owned()]);
            args.extend(extra.iter().map(|s| s.to_string()));
            args
        })
    }

    fn start_with(extra: impl FnOnce(u16) -> Vec<String>) -> RedisServer {
        let port = TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port();
        let dir = std::env::temp_dir().join(format!("lp3-redis-{}-{port}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temporary directory");
        let mut server = RedisServer {
            port,
            dir,
            extra: extra(port),
            child: None,
        };
        server.restart();
        server
    }

    /// `redis://127.0.0.1:PORT/0`.
    pub fn url(&self) -> String {
        format!("redis://127.0.0.1:{}/0", self.port)
    }

    /// The server's working directory (certificates for TLS tests can go here).
    pub fn dir(&self) -> &std::path::Path {
        &self.dir
    }

    /// Starts the server again (after [`RedisServer::stop`]), empty, on the same port; returns
    /// once it accepts connections.
    pub fn restart(&mut self) {
        assert!(self.child.is_none(), "the server is running");
        let child = Command::new("redis-server")
            .args(["--bind", "127.0.0.1", "--save", "", "--appendonly", "no"])
            .args(["--port", &self.port.to_string()])
            .arg("--dir")
            .arg(&self.dir)
            .args(&self.extra)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("redis-server is not installed: run `cargo xtask setup`");
        self.child = Some(child);
        let deadline = Instant::now() + Duration::from_secs(10);
        while std::net::TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(Instant::now() < deadline, "redis-server did not start in 10 s");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Kills the server (its data goes with it).
    pub fn stop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for RedisServer {
    fn drop(&mut self) {
        self.stop();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
