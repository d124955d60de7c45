//! `evox listen` in a child process: the independent subscriber that the hop and the soak measure
//! delivery with. Both ends read one config, written here from typed values.

use super::BenchError;
use crate::config::Config;
use crate::transport::Transport;
use crossbeam_channel::Receiver;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// The settings the node's sinks and the listener share: a DDS domain of their own on loopback,
/// and a ROS 2 namespace and an iceoryx2 service named by `bench` and this process, so that
/// another benchmark beside this one (or a node on the same domain) is never heard.
pub fn peer_config(domain: u32, bench: &str) -> Config {
    let mut cfg = Config::default();
    let pid = std::process::id();
    cfg.ros2.domain_id = domain as i32;
    cfg.ros2.localhost_only = true;
    cfg.ros2.namespace = format!("/evox_{bench}_{pid}");
    cfg.shm.voxels_service = format!("evox-{bench}/{pid}/voxels");
    cfg
}

/// Writes `cfg` into `dir` as the TOML file `evox listen --config` reads.
pub fn write_config(cfg: &Config, dir: &Path) -> Result<PathBuf, BenchError> {
    let path = dir.join("peers.toml");
    let text = toml::to_string(cfg).map_err(|e| BenchError::Failed(format!("the peers' config: {e}")))?;
    std::fs::write(&path, text).map_err(|source| BenchError::Io { what: path.display().to_string(), source })?;
    Ok(path)
}

/// A running `evox listen --from <transport>`, each line it prints parsed as JSON onto
/// [`Listener::lines`]. Killed when dropped.
pub struct Listener {
    child: Child,
    pub lines: Receiver<serde_json::Value>,
}

impl Listener {
    /// Starts `evox listen --log warn --from <from> --config <cfg> <extra...>` (this process's own
    /// binary).
    pub fn spawn(from: Transport, cfg: &Path, extra: &[&str]) -> Result<Self, BenchError> {
        let from = match from {
            Transport::Ros2 => "ros2",
            Transport::Shm => "shm",
            Transport::Mcap => return Err(BenchError::Failed("evox listen takes a live transport, not mcap".into())),
        };
        let exe = std::env::current_exe().map_err(|source| BenchError::Io { what: "this program's path".into(), source })?;
        let mut child = Command::new(exe)
            .args(["listen", "--log", "warn", "--from", from])
            .args(extra)
            .arg("--config")
            .arg(cfg)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|source| BenchError::Io { what: format!("spawning evox listen --from {from}"), source })?;
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, lines) = crossbeam_channel::unbounded();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(serde_json::from_str(&line).unwrap_or_default()).is_err() {
                    break;
                }
            }
        });
        Ok(Self { child, lines })
    }

    /// Counts the grids it receives into `count`, on a thread of its own, until it ends.
    pub fn count_grids(&self, count: std::sync::Arc<std::sync::atomic::AtomicU64>) {
        let lines = self.lines.clone();
        std::thread::spawn(move || {
            for v in lines {
                if v.get("seq").is_some() {
                    count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            }
        });
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
