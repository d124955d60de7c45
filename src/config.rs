//! The node's configuration: TOML (`config/default.toml` documents every key), overridden by CLI
//! flags, validated once before any thread starts. Unknown keys and bad values are errors that
//! name the key.

use crate::frame::{FrameMode, Representation};
use crate::scan::PartialScan;
pub use crate::publish::OutputConfig;
pub use crate::shm::ShmConfig;
pub use crate::source::{DEFAULT_RECORDING, SourceConfig};
pub use crate::transport::Transport;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// Unreadable, or over the size or nesting limit of a text file.
    #[error(transparent)]
    Read(#[from] crate::text::TextError),
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// A value out of its allowed range; `key` is the dotted TOML key.
    #[error("config key `{key}`: {rule} (got {value})")]
    Invalid { key: &'static str, rule: &'static str, value: String },
}

/// What a full edge between two stages does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum OverloadPolicy {
    /// Wait for room: nothing is lost (files).
    Block,
    /// Drop the oldest queued item and count it: the source never waits (live sensors).
    DropOldest,
}

/// The shipped model `evox run` loads.
pub const DEFAULT_MODEL: &str = "models/evox-tiny";

/// Reconstruction: which trained model directory, on which burn backend.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelSection {
    /// Model directory (model.toml + model.bpk); "" = no reconstruction (frames and scans only).
    pub path: PathBuf,
    pub backend: crate::model::BackendKind,
    /// The model's own worker threads; 0 = one fewer than the CPUs (at least one), so decoding,
    /// publishing and a busy-polling subscriber keep a core while the model runs.
    pub threads: usize,
}

/// The most model threads a config may ask for.
pub const MAX_MODEL_THREADS: usize = 1024;

impl Default for ModelSection {
    fn default() -> Self {
        Self { path: PathBuf::from(DEFAULT_MODEL), backend: crate::model::BackendKind::Flex, threads: 0 }
    }
}

impl ModelSection {
    /// The worker threads the model gets (see [`model_worker_threads`]).
    pub fn worker_threads(&self) -> usize {
        model_worker_threads(self.threads)
    }
}

/// The model's worker threads for a `model.threads` value: itself, or for 0 one fewer than the
/// CPUs (at least 1).
pub fn model_worker_threads(threads: usize) -> usize {
    match threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get().saturating_sub(1).max(1)),
        n => n,
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FrameConfig {
    /// Window length, microseconds (the paper: 5000).
    pub window_us: u64,
    pub mode: FrameMode,
    pub representation: Representation,
    /// Model input [width, height]; [0, 0] keeps the sensor size.
    pub size: [u32; 2],
    /// A sensor of another aspect ratio: "stretch" it, or "crop" its centre (what a model uses).
    pub fit: crate::frame::Fit,
}

impl Default for FrameConfig {
    fn default() -> Self {
        Self { window_us: 5000, mode: FrameMode::Pos, representation: Representation::Sobel, size: [256, 256], fit: crate::frame::Fit::Stretch }
    }
}

impl FrameConfig {
    pub fn out_size(&self) -> Option<(usize, usize)> {
        (self.size != [0, 0]).then_some((self.size[0] as usize, self.size[1] as usize))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScanConfig {
    /// Frames per scan (the paper: 100 x 5 ms = 0.5 s).
    pub frames: usize,
    pub partial: PartialScan,
    /// The turntable's period: given (seconds, or "auto" to find it in the events), a window is
    /// a revolution over `frames`, so a scan is one revolution whatever the period, and
    /// `frame.window_us` is not used.
    pub revolution_s: Option<Revolution>,
}

/// `scan.revolution_s` (`--revolution-s`): the turntable's period in seconds, or `auto`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Revolution {
    Seconds(f64),
    Find(Auto),
}

/// The word `auto`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Auto {
    Auto,
}

impl std::str::FromStr for Revolution {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Self::Find(Auto::Auto)),
            _ => s.parse().map(Self::Seconds).map_err(|_| format!("{s:?}: expected seconds per revolution or \"auto\"")),
        }
    }
}

impl Default for ScanConfig {
    fn default() -> Self {
        Self { frames: 100, partial: PartialScan::Drop, revolution_s: None }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// Items each channel between two stages holds.
    pub capacity: usize,
    /// What a full channel does; `block` for files.
    pub overload: OverloadPolicy,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self { capacity: 64, overload: OverloadPolicy::Block }
    }
}

/// The turntable periods `scan.revolution_s` accepts, seconds.
pub const MIN_REVOLUTION_S: f64 = 0.01;
pub const MAX_REVOLUTION_S: f64 = 100.0;
/// The most scans `fusion.scans` may fuse.
pub const MAX_FUSED_SCANS: usize = 64;

/// The whole node configuration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub source: SourceConfig,
    pub frame: FrameConfig,
    pub scan: ScanConfig,
    pub pipeline: PipelineConfig,
    pub model: ModelSection,
    pub output: OutputConfig,
    pub fusion: crate::fusion::FusionConfig,
    pub ros2: crate::ros2::Ros2Config,
    pub shm: ShmConfig,
    /// Several cameras in one node (`[[cameras]]`, `evox run --camera`); none = one camera, the
    /// settings above as they are.
    pub cameras: Vec<CameraConfig>,
}

/// One camera of a node of several: its own stream through the node's framing, under its own
/// names, one model for all (see [`Config::cameras`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Letters, digits and `_`, starting with a letter: a ROS 2 namespace, an iceoryx2 service
    /// prefix and a file-name suffix.
    pub name: String,
    /// Its recordings (`source.transport = "mcap"`); empty = `source.inputs`.
    #[serde(default)]
    pub inputs: Vec<PathBuf>,
}

/// The most cameras one node takes.
pub const MAX_CAMERAS: usize = 64;

impl std::str::FromStr for CameraConfig {
    type Err = String;
    /// `NAME` or `NAME=INPUT[,INPUT...]` (`evox run --camera`).
    fn from_str(s: &str) -> Result<Self, String> {
        let (name, inputs) = s.split_once('=').map_or((s, None), |(n, i)| (n, Some(i)));
        let inputs = inputs.map_or_else(Vec::new, |i| i.split(',').map(PathBuf::from).collect());
        let c = Self { name: name.to_string(), inputs };
        c.check().map(|()| c)
    }
}

impl CameraConfig {
    fn check(&self) -> Result<(), String> {
        let mut chars = self.name.chars();
        let named = chars.next().is_some_and(|c| c.is_ascii_alphabetic()) && chars.all(|c| c.is_ascii_alphanumeric() || c == '_');
        match named {
            true => Ok(()),
            false => Err(format!("camera name {:?}: letters, digits and _, starting with a letter", self.name)),
        }
    }
}

impl Config {
    /// Reads and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = crate::text::read(path, crate::text::Syntax::Brackets)?;
        let cfg = Self::from_toml(&text).map_err(|e| match e {
            ConfigError::Parse { message, .. } => ConfigError::Parse { path: path.into(), message },
            other => ConfigError::Parse { path: path.into(), message: other.to_string() },
        })?;
        Ok(cfg)
    }

    /// Parses and validates TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| ConfigError::Parse { path: "<config>".into(), message: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value whose type alone does not rule out nonsense.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |key, rule, value: String| Err(ConfigError::Invalid { key, rule, value });
        let r = self.source.rate;
        if !(r == 0.0 || (1e-3..=1e3).contains(&r)) {
            return bad("source.rate", "must be 0 (as fast as possible) or in 0.001..=1000", r.to_string());
        }
        if !(1..=10_000_000).contains(&self.frame.window_us) {
            return bad("frame.window_us", "must be in 1..=10000000 (10 s)", self.frame.window_us.to_string());
        }
        let [w, h] = self.frame.size;
        if (w == 0) != (h == 0) || w > 8192 || h > 8192 {
            return bad("frame.size", "must be [0, 0] (sensor size) or both in 1..=8192", format!("{:?}", self.frame.size));
        }
        if let Some(Revolution::Seconds(r)) = self.scan.revolution_s
            && !(MIN_REVOLUTION_S..=MAX_REVOLUTION_S).contains(&r)
        {
            return bad("scan.revolution_s", "must be in 0.01..=100 seconds", r.to_string());
        }
        if self.scan.frames == 0 || self.scan.frames > 10_000 {
            return bad("scan.frames", "must be in 1..=10000", self.scan.frames.to_string());
        }
        let t = self.source.idle_timeout_s;
        if !(0.0..=86_400.0).contains(&t) {
            return bad("source.idle_timeout_s", "must be in 0..=86400", t.to_string());
        }
        if self.ros2.depth < 1 {
            return bad("ros2.depth", "must be >= 1", self.ros2.depth.to_string());
        }
        if self.ros2.events_depth < 1 {
            return bad("ros2.events_depth", "must be >= 1", self.ros2.events_depth.to_string());
        }
        if self.ros2.domain_id > 232 {
            return bad("ros2.domain_id", "must be -1 (ROS_DOMAIN_ID) or in 0..=232", self.ros2.domain_id.to_string());
        }
        let o = &self.output;
        let norm = o.grid_rotation.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(norm.is_finite() && norm > 1e-6) {
            return bad("output.grid_rotation", "must be a quaternion [x, y, z, w] of finite, nonzero length", format!("{:?}", o.grid_rotation));
        }
        if !o.grid_translation.iter().all(|v| v.is_finite()) {
            return bad("output.grid_translation", "must be finite", format!("{:?}", o.grid_translation));
        }
        if o.frame_id.is_empty() || o.parent_frame == o.frame_id {
            return bad("output.frame_id", "must be set and differ from output.parent_frame", format!("{:?} / {:?}", o.frame_id, o.parent_frame));
        }
        if self.ros2.linger_ms > 60_000 {
            return bad("ros2.linger_ms", "must be in 0..=60000", self.ros2.linger_ms.to_string());
        }
        if self.model.threads > MAX_MODEL_THREADS {
            return bad("model.threads", "must be 0 (one fewer than the CPUs) or in 1..=1024", self.model.threads.to_string());
        }
        if self.fusion.scans > MAX_FUSED_SCANS {
            return bad("fusion.scans", "must be in 0..=64", self.fusion.scans.to_string());
        }
        if !(0.0..=1.0).contains(&self.fusion.min_agreement) {
            return bad("fusion.min_agreement", "must be in 0..=1", self.fusion.min_agreement.to_string());
        }
        if self.pipeline.capacity == 0 {
            return bad("pipeline.capacity", "must be > 0", "0".into());
        }
        if self.cameras.len() > MAX_CAMERAS {
            return bad("cameras", "at most 64 cameras per node", self.cameras.len().to_string());
        }
        for (i, c) in self.cameras.iter().enumerate() {
            if c.check().is_err() {
                return bad("cameras.name", "letters, digits and _, starting with a letter", c.name.clone());
            }
            if self.cameras[..i].iter().any(|o| o.name == c.name) {
                return bad("cameras.name", "must differ from camera to camera", c.name.clone());
            }
        }
        Ok(())
    }

    /// Each camera's own configuration: the node's settings with the camera's names. Camera
    /// `NAME` reads and publishes in ROS 2 namespace `ros2.namespace/NAME` (its node is
    /// `/NAME/evox`, its grids `/NAME/evox/voxels`), uses iceoryx2 services `NAME/evox/events`
    /// and `NAME/evox/voxels`, writes `OUT_NAME.mcap` for `output.path` `OUT.mcap`, and stamps
    /// its grids in frame `NAME/evox`; its inputs are its own or `source.inputs`. With no
    /// `[[cameras]]`, the one camera is the configuration itself, named "".
    pub fn cameras(&self) -> Vec<(String, Config)> {
        if self.cameras.is_empty() {
            return vec![(String::new(), self.clone())];
        }
        self.cameras
            .iter()
            .map(|c| {
                let mut cfg = Config { cameras: Vec::new(), ..self.clone() };
                let name = &c.name;
                if !c.inputs.is_empty() {
                    cfg.source.inputs = c.inputs.clone();
                }
                cfg.ros2.namespace = format!("{}/{name}", self.ros2.namespace.trim_end_matches('/'));
                let prefixed = |service: &str| if service.is_empty() { String::new() } else { format!("{name}/{service}") };
                cfg.shm.events_service = prefixed(&self.shm.events_service);
                cfg.shm.voxels_service = prefixed(&self.shm.voxels_service);
                cfg.shm.fused_service = prefixed(&self.shm.fused_service);
                if !self.output.path.as_os_str().is_empty() {
                    let p = &self.output.path;
                    let stem = p.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
                    let ext = p.extension().map_or_else(String::new, |e| format!(".{}", e.to_string_lossy()));
                    cfg.output.path = p.with_file_name(format!("{stem}_{name}{ext}"));
                }
                cfg.output.frame_id = format!("{name}/{}", self.output.frame_id);
                (name.clone(), cfg)
            })
            .collect()
    }

    /// `frame.window_us`, or the revolution over the scan's frames when the period is given.
    pub fn window_ns(&self) -> u64 {
        match self.scan.revolution_s {
            Some(Revolution::Seconds(r)) => (r * 1e9) as u64 / self.scan.frames.max(1) as u64,
            Some(Revolution::Find(_)) | None => self.frame.window_us * 1000,
        }
    }

    /// The framing chain's settings.
    pub fn framing(&self) -> crate::framing::FramingConfig {
        crate::framing::FramingConfig {
            window_ns: self.window_ns(),
            mode: self.frame.mode,
            representation: self.frame.representation,
            out_size: self.frame.out_size(),
            fit: self.frame.fit,
            scan_frames: self.scan.frames,
            partial: self.scan.partial,
            find_revolution: matches!(self.scan.revolution_s, Some(Revolution::Find(_))),
        }
    }

    /// Makes the frame and scan settings those a model reads (`framing`, from
    /// `InputSpec::framing`), then validates the whole config again. What happens to a partial
    /// scan at the end of a stream stays the node's setting.
    pub fn adopt_framing(&mut self, framing: &crate::framing::FramingConfig) -> Result<(), ConfigError> {
        self.frame.window_us = framing.window_ns / 1000;
        self.frame.mode = framing.mode;
        self.frame.representation = framing.representation;
        self.frame.size = framing.out_size.map_or([0, 0], |(w, h)| [w as u32, h as u32]);
        self.frame.fit = framing.fit;
        self.scan.frames = framing.scan_frames;
        self.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_default_file_equals_built_in_defaults() {
        let text = include_str!("../config/default.toml");
        assert_eq!(Config::from_toml(text).unwrap(), Config::default());
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_key() {
        let e = Config::from_toml("[frame]\nwindow_ms = 5\n").unwrap_err().to_string();
        assert!(e.contains("window_ms"), "{e}");
        let e = Config::from_toml("[frame]\nmode = \"both\"\n").unwrap_err().to_string();
        assert!(e.contains("both"), "{e}");
        let e = Config::from_toml("[scan]\nframes = 0\n").unwrap_err().to_string();
        assert!(e.contains("scan.frames"), "{e}");
        let e = Config::from_toml("[frame]\nsize = [256, 0]\n").unwrap_err().to_string();
        assert!(e.contains("frame.size"), "{e}");
        let e = Config::from_toml("[source]\nrate = -1.0\n").unwrap_err().to_string();
        assert!(e.contains("source.rate"), "{e}");
        assert!(Config::from_toml("[source]\nrate = 1e-300\n").is_err());
        let e = Config::from_toml("[frame]\nwindow_us = 2305843009213693952\n").unwrap_err().to_string();
        assert!(e.contains("frame.window_us"), "{e}");
        for (toml, key) in [("[scan]\nrevolution_s = 0.0\n", "scan.revolution_s"), ("[ros2]\ndepth = 0\n", "ros2.depth"), ("[ros2]\nevents_depth = 0\n", "ros2.events_depth"), ("[ros2]\ndomain_id = 233\n", "ros2.domain_id"), ("[source]\nidle_timeout_s = -1.0\n", "source.idle_timeout_s"), ("[model]\nthreads = 1025\n", "model.threads")] {
            let e = Config::from_toml(toml).unwrap_err().to_string();
            assert!(e.contains(key), "{toml}: {e}");
        }
    }

    #[test]
    fn each_camera_gets_the_nodes_settings_under_its_own_names() {
        let cfg = Config::from_toml("[ros2]\nnamespace = \"/lab\"\n[output]\npath = \"out/run.mcap\"\n[frame]\nmode = \"neg\"\n[[cameras]]\nname = \"left\"\ninputs = [\"l.mcap\"]\n[[cameras]]\nname = \"right\"\n").unwrap();
        let cams = cfg.cameras();
        assert_eq!(cams.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), ["left", "right"]);
        let (left, right) = (&cams[0].1, &cams[1].1);
        assert_eq!(left.source.inputs, [PathBuf::from("l.mcap")]);
        assert_eq!(right.source.inputs, cfg.source.inputs, "no inputs of its own: the node's");
        assert_eq!((left.ros2.namespace.as_str(), left.ros2.resolve(&left.ros2.voxels_topic).as_str()), ("/lab/left", "/lab/left/evox/voxels"));
        assert_eq!((left.shm.events_service.as_str(), left.shm.voxels_service.as_str(), left.shm.fused_service().as_str()), ("left/evox/events", "left/evox/voxels", "left/evox/voxels/fused"));
        assert_eq!((left.output.path.as_path(), left.output.frame_id.as_str()), (Path::new("out/run_left.mcap"), "left/evox"));
        assert_eq!((right.frame.mode, right.cameras.len()), (FrameMode::Neg, 0), "the node's settings, no cameras of its own");
        // A node of one camera is the configuration itself.
        let one = Config::default().cameras();
        assert_eq!((one.len(), one[0].0.as_str()), (1, ""));
        assert_eq!(one[0].1, Config::default());
        for (toml, key) in [("[[cameras]]\nname = \"a b\"\n", "cameras.name"), ("[[cameras]]\nname = \"a\"\n[[cameras]]\nname = \"a\"\n", "cameras.name"), ("[[cameras]]\nname = \"a\"\ntopic = \"x\"\n", "topic")] {
            let e = Config::from_toml(toml).unwrap_err().to_string();
            assert!(e.contains(key), "{toml}: {e}");
        }
        assert!("cam1=a.mcap,b.mcap".parse::<CameraConfig>().is_ok_and(|c| c.name == "cam1" && c.inputs.len() == 2));
        assert!("1cam".parse::<CameraConfig>().is_err() && "".parse::<CameraConfig>().is_err());
    }

    #[test]
    fn the_model_leaves_a_core_to_the_node_unless_told_otherwise() {
        let cpus = std::thread::available_parallelism().unwrap().get();
        let auto = Config::from_toml("[model]\nthreads = 0\n").unwrap().model.worker_threads();
        assert_eq!(auto, (cpus - 1).max(1));
        assert_eq!(Config::from_toml("[model]\nthreads = 3\n").unwrap().model.worker_threads(), 3);
    }
}
