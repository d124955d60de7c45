//! Command-line flags. Parsing only: every command's logic lives in the `commands` module.

use crate::config::OverloadPolicy;
use crate::frame::FrameMode;
use crate::model::BackendKind;
use crate::transport::Transport;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(name = "evox", version, about = "Event camera -> Sobel event frames -> 0.5 s scans -> voxels")]
pub struct Cli {
    /// Log filter (tracing EnvFilter syntax), e.g. `info`, `evox=debug`. Also RUST_LOG.
    #[arg(long, global = true, default_value = "info")]
    pub log: String,
    /// Where stderr is not a terminal (a log file, a pipe), log each progress bar's position,
    /// rate and ETA every this many seconds instead of drawing it (default 30); 0: never.
    #[arg(long, global = true, value_name = "SECONDS", value_parser = parse_seconds)]
    pub progress_every: Option<std::time::Duration>,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the node: event packets (an MCAP recording, ROS 2 or shared memory) -> Sobel event
    /// frames -> 0.5 s scans -> voxel grids from the model, published to the configured sinks.
    Run(RunArgs),
    /// Write one scan's event frames as .npy (and optionally a PNG contact sheet).
    Frames(FramesArgs),
    /// Summarise an MCAP file: topics, types, counts, duration, event rate.
    Info(InfoArgs),
    /// Convert a Prophesee RAW (EVT 2.0 / 2.1 / 3.0) or AEDAT4 file into an MCAP of EventPackets.
    Convert(ConvertArgs),
    /// Finish an MCAP that was cut off (the `.partial` a killed node leaves) into a readable copy.
    Recover(RecoverArgs),
    /// Simulate a turntable event-camera scan of a procedural object into an MCAP recording.
    Simulate(SimulateArgs),
    /// Publish a recording's event packets live over ROS 2 or shared memory, like `ros2 bag play`.
    Replay(ReplayArgs),
    /// Train a model (focal loss, Adam; a checkpoint every epoch) from a TOML config.
    Train(TrainArgs),
    /// Evaluate a model: p* on the validation split, mIoU and F-Score on the test split.
    Eval(EvalArgs),
    /// Render predicted vs ground-truth voxels of dataset samples or a recording as PNG.
    Render(RenderArgs),
    /// Subscribe to the node's voxels (ROS 2 or shared memory) and print one JSON line per grid.
    Listen(ListenArgs),
    /// Measure reconstruction latency (p50/p99), scan-complete -> VoxelGrid written, the transport
    /// hop to another process, and peak RSS.
    Bench(BenchArgs),
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Training config (see config/train/*.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// Dataset root (overrides `data` of the config).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Model directory written (overrides `out`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Epochs (overrides `epochs`).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Continue from the checkpoint in the model directory.
    #[arg(long)]
    pub resume: bool,
    /// Commit the checkpoint's weights, progress and metrics to the git repository that holds
    /// `out` (never the optimiser state: a clone re-warms it) so that a stop loses at most
    /// `--commit-every` minutes of training; commits nothing else.
    #[arg(long)]
    pub commit_checkpoints: bool,
    /// Minutes of training a stop may lose at most, with --commit-checkpoints.
    #[arg(long, default_value_t = 30.0, requires = "commit_checkpoints")]
    pub commit_every: f64,
    /// Start from the weights of this model directory, with a fresh optimiser and schedule
    /// (overrides `init`).
    #[arg(long, value_name = "MODEL_DIR")]
    pub init: Option<PathBuf>,
    /// Copies of the network sharing each batch, one thread each (overrides `replicas`).
    #[arg(long)]
    pub replicas: Option<usize>,
    /// burn backend (default: the config's, flex).
    #[arg(long, value_enum)]
    pub backend: Option<BackendKind>,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Model directory.
    #[arg(long, default_value = crate::config::DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Dataset root (SynthEVox3D layout), or a folder of recordings with ground truth.
    #[arg(long)]
    pub data: PathBuf,
    /// Split reported (p* is chosen on val unless this is val or there is none).
    #[arg(long, value_enum, default_value = "test")]
    pub split: crate::dataset::Split,
    /// JSON report; a Markdown table (.md) and a threshold plot (.png) are written beside it.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Store the p* chosen here in the model's model.toml (what the node binarises with).
    #[arg(long)]
    pub store_threshold: bool,
    /// At most this many samples per split.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Score the mirror images of the scans (made as training's `augment_mirror` makes them, labels
    /// mirrored), val and test alike: near the plain scores when the augmentation is faithful.
    #[arg(long)]
    pub mirror: bool,
    /// Looks per sample: the mean log-odds of the scan and of it started 1, 2, 3 quarter turns
    /// later (each grid turned back), val and test alike; N times the inference.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=4))]
    pub looks: u8,
    /// Threads that load and frame samples.
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// burn backend: flex (fast pure-Rust CPU) or ndarray.
    #[arg(long, value_enum, default_value = "flex")]
    pub backend: BackendKind,
}

#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Trained model directory (model.toml + model.bpk).
    #[arg(long, default_value = crate::config::DEFAULT_MODEL)]
    pub model: PathBuf,
    /// A dataset root (renders `--count` samples of `--split`) or an MCAP recording with ground truth.
    #[arg(long, default_value = crate::config::DEFAULT_RECORDING)]
    pub input: PathBuf,
    /// Split drawn from when --input is a dataset folder.
    #[arg(long, value_enum, default_value = "test")]
    pub split: crate::dataset::Split,
    /// Samples (or scans of a recording) to render.
    #[arg(long, default_value_t = 13)]
    pub count: usize,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// burn backend: flex (fast pure-Rust CPU) or ndarray.
    #[arg(long, value_enum, default_value = "flex")]
    pub backend: BackendKind,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Trained model directory (model.toml + model.bpk).
    #[arg(long, default_value = crate::config::DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Recording replayed through the whole node for the end-to-end figures.
    #[arg(long, default_value = crate::config::DEFAULT_RECORDING)]
    pub input: PathBuf,
    /// Scans timed through the model alone.
    #[arg(long, default_value_t = 30)]
    pub scans: usize,
    /// burn backend: flex (fast pure-Rust CPU) or ndarray.
    #[arg(long, value_enum, default_value = "flex")]
    pub backend: BackendKind,
    /// The model's worker threads in the node figures (0 = one fewer than the CPUs, as
    /// model.threads; the model-only row always uses every CPU).
    #[arg(long, default_value_t = 0)]
    pub model_threads: usize,
    /// Grids timed per live transport (iceoryx2, ROS 2) into `evox listen` in another process;
    /// 0 skips the transport figures.
    #[arg(long, default_value_t = 200)]
    pub transport_grids: usize,
    /// Instead: run the node this many minutes on every recording beside --input, in a loop at
    /// recorded speed, through all three sinks into two subscriber processes, printing RSS, fds,
    /// threads, latency and deliveries every minute, then the RSS slope.
    #[arg(long, value_name = "MINUTES")]
    pub soak: Option<f64>,
    /// Instead: N cameras replaying --input in a loop at recorded speed through one node (one
    /// model, each camera its own framing and MCAP sink) for the time of --scans scans, printing
    /// per camera its drops and scan complete -> written p50/p99, then the peak RSS of `evox run`
    /// with N cameras.
    #[arg(long, value_name = "N", conflicts_with = "soak")]
    pub cameras: Option<usize>,
    /// Instead: make N objects of the training ranges both as network inputs only and as
    /// recordings read back into inputs, printing objects/s and bytes per sample of each.
    #[arg(long, value_name = "N", conflicts_with_all = ["soak", "cameras"])]
    pub data: Option<usize>,
}

/// Dataset sizes `evox simulate --preset` knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// SynthEVox3D-Tiny: 80 objects per category, 1,040 in all, split 80/10/10.
    Tiny,
}

/// Sensor noise presets (v2e's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Noise {
    Clean,
    Noisy,
}

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Output: an .mcap file (one recording), or a directory (with --preset).
    #[arg(long)]
    pub out: PathBuf,
    /// Write a whole dataset in the SynthEVox3D layout.
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// Objects per category (default: the preset's, 80 for tiny).
    #[arg(long)]
    pub per_category: Option<usize>,
    /// Objects of no category besides (random compositions of primitives, split 80/10/10 too).
    #[arg(long, default_value_t = 0)]
    pub composites: usize,
    /// Only this split of the dataset.
    #[arg(long, value_enum)]
    pub split: Option<crate::dataset::Split>,
    /// With --preset: keep the objects a stopped run of the same command finished and write the
    /// rest (a sample's files appear under their names only once whole).
    #[arg(long, requires = "preset")]
    pub resume: bool,
    /// Per-sample files of a dataset. `mcap` (EVT3, ~3 bytes an event) is the default because a
    /// 512x512 scan has millions of events: as SynthEVox3D's float64 events.npz that is ~30 bytes each.
    #[arg(long, value_enum, default_value = "mcap")]
    pub format: crate::dataset::generate::DataFormat,
    /// With `--format inputs`: store the inputs this training config reads (its model's input,
    /// and the mirror partner's with `augment_mirror`). Default: the rig model's (the `cpu`
    /// preset, Pos and Neg).
    #[arg(long)]
    pub inputs_for: Option<PathBuf>,
    /// Category of a single recording (with --mesh: the category it is filed under).
    #[arg(long, value_enum, default_value = "chair")]
    pub category: crate::sim::Category,
    /// Scan this mesh file (OBJ, STL, PLY, OFF) instead of a procedural object: normalised like
    /// ShapeNet (centred, largest extent 1, y up), faces drawn two-sided.
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// Which axis of the mesh file points up.
    #[arg(long, value_enum, default_value = "y")]
    pub up: crate::sim::mesh::UpAxis,
    /// Seed: fixes every object, pose jitter and the sensor's mismatch and noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Sensor width and height, pixels (default: drawn per sample with random appearance, else
    /// 512). Given, it fixes the sensor in either mode.
    #[arg(long)]
    pub size: Option<u32>,
    /// Full revolutions per recording.
    #[arg(long, default_value_t = 1)]
    pub revolutions: u32,
    /// The turntable's period, seconds, of a recording with fixed appearance (random appearance
    /// draws it per sample).
    #[arg(long, default_value_t = 0.5)]
    pub revolution_s: f64,
    /// Sensor noise preset (with fixed appearance): v2e's noisy rates, or none.
    #[arg(long, value_enum, default_value = "noisy")]
    pub noise: Noise,
    /// Surface checker texture contrast (0 = plain surfaces); with `--appearance fixed`.
    #[arg(long, default_value_t = 0.0)]
    pub texture: f64,
    /// A textured (checker) background instead of a constant one; with `--appearance fixed`.
    #[arg(long)]
    pub textured_background: bool,
    /// Per-sample appearance and sensor: `random` (the training ranges, README "Simulator"),
    /// `fixed` (--size, --noise, --texture as given, default lights), or a TOML file of ranges
    /// (e.g. a held-out test condition). Default: random for --preset, fixed for one recording.
    #[arg(long)]
    pub appearance: Option<String>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Also write PNGs of the (first) sample: rendered view, Sobel event frames, ground-truth voxels.
    #[arg(long)]
    pub preview: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// TOML config (see config/default.toml); flags below override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Input MCAP files or rosbag2 directories (metadata.yaml + .mcap or .db3) of one recording,
    /// replayed as one stream (default:
    /// source.inputs of the config, recordings/default.mcap).
    #[arg(long = "input", num_args = 1..)]
    pub inputs: Vec<PathBuf>,
    /// Output MCAP.
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// Event topic to read (default: the first channel with an event schema).
    #[arg(long)]
    pub topic: Option<String>,
    /// Replay at R x recorded time (0 = as fast as possible).
    #[arg(long)]
    pub rate: Option<f64>,
    /// Event frame mode.
    #[arg(long, value_enum)]
    pub mode: Option<FrameMode>,
    /// Plain event frames instead of Sobel Event Frames.
    #[arg(long)]
    pub plain: bool,
    /// Write every frame to the output MCAP as sensor_msgs/msg/Image on /evox/frames.
    #[arg(long)]
    pub frames: bool,
    /// A new output file every N scans: OUTPUT_0.mcap, OUTPUT_1.mcap, ... (0 = one file).
    #[arg(long, value_name = "N")]
    pub split_scans: Option<u64>,
    /// Overload policy of every channel between stages.
    #[arg(long, value_enum)]
    pub overload: Option<OverloadPolicy>,
    /// Model directory (default: model.path of the config, models/evox-tiny).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Run without reconstruction (frames and scans only).
    #[arg(long, conflicts_with = "model")]
    pub no_model: bool,
    /// burn backend for the model.
    #[arg(long, value_enum)]
    pub backend: Option<BackendKind>,
    /// The model's worker threads (default: model.threads; 0 = one fewer than the CPUs).
    #[arg(long, value_name = "N")]
    pub model_threads: Option<usize>,
    /// Where event packets come from (default: source.transport, mcap).
    #[arg(long, value_enum)]
    pub source: Option<Transport>,
    /// Where voxels go, comma-separated: mcap,ros2,shm (default: output.sinks, mcap).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub sink: Vec<Transport>,
    /// Live sources: end after this many seconds without a packet (0 = run until Ctrl-C).
    #[arg(long)]
    pub idle_timeout: Option<f64>,
    /// The turntable's period, seconds: one scan is one revolution, in windows of S / frames
    /// (default: scan.revolution_s, else the model's 100 x 5 ms = 0.5 s).
    /// `auto` finds it in the events (0.1 to 4 s) and locks on it.
    #[arg(long, value_name = "S|auto")]
    pub revolution_s: Option<crate::config::Revolution>,
    /// A camera of a node of several, `NAME` or `NAME=INPUT[,INPUT...]` (repeat for each): its
    /// own stream under its own names (ROS 2 namespace /NAME, iceoryx2 services NAME/evox/...,
    /// OUT_NAME.mcap), one model for all ([[cameras]] in the config).
    #[arg(long = "camera", value_name = "NAME[=INPUT,...]")]
    pub cameras: Vec<crate::config::CameraConfig>,
}

/// A live transport (`ros2`: the topics of `[ros2]`; `shm`: the services of `[shm]`), for `--to`
/// and `--from`.
fn live_transport() -> impl clap::builder::TypedValueParser<Value = Transport> {
    use clap::ValueEnum;
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(["ros2", "shm"]).map(|s: String| Transport::from_str(&s, false).expect("a possible value"))
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Recording to publish.
    #[arg(default_value = crate::config::DEFAULT_RECORDING)]
    pub input: PathBuf,
    /// Transport to publish the recording's event packets on.
    #[arg(long, value_parser = live_transport())]
    pub to: Transport,
    /// Multiple of recorded time (0 = as fast as possible).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Event topic to read from the recording (default: the first event channel).
    #[arg(long)]
    pub topic: Option<String>,
    /// Node config for the [ros2] / [shm] settings.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seconds to wait before the first packet, so subscribers are discovered.
    #[arg(long, default_value_t = 1.0)]
    pub start_delay: f64,
}

#[derive(Debug, Args)]
pub struct ListenArgs {
    /// Transport to subscribe to.
    #[arg(long, value_parser = live_transport())]
    pub from: Transport,
    /// Node config for the [ros2] / [shm] settings.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Stop after this many grids (0 = until stopped or idle).
    #[arg(long, default_value_t = 0)]
    pub count: u64,
    /// Stop after this many seconds without a grid (0 = never).
    #[arg(long, default_value_t = 0.0)]
    pub timeout: f64,
    /// Shared memory: poll without sleeping (lowest latency; one core spins).
    #[arg(long)]
    pub busy_poll: bool,
}

#[derive(Debug, Args)]
pub struct FramesArgs {
    /// Input MCAP recording.
    pub input: PathBuf,
    /// Event frame mode: pos, neg, last, any or sep.
    #[arg(long, value_enum, default_value = "pos")]
    pub mode: FrameMode,
    /// Plain event frames instead of Sobel Event Frames.
    #[arg(long)]
    pub plain: bool,
    /// Which scan (0-based).
    #[arg(long, default_value_t = 0)]
    pub scan: u64,
    /// Frame size: `native` (sensor) or WxH, e.g. 256x256.
    #[arg(long, default_value = "native", value_parser = parse_frame_size)]
    pub size: [u32; 2],
    /// Window length, microseconds.
    #[arg(long, default_value_t = 5000)]
    pub window_us: u64,
    /// Frames per scan.
    #[arg(long, default_value_t = 100)]
    pub frames: usize,
    /// Event topic (default: the first event channel).
    #[arg(long)]
    pub topic: Option<String>,
    /// Output .npy: float32 (T, H, W), or (T, 2, H, W) for sep.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write a contact sheet of the scan's frames into this directory.
    #[arg(long)]
    pub png: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    pub input: PathBuf,
}

#[derive(Debug, Args)]
pub struct RecoverArgs {
    /// The unfinished MCAP (e.g. out.mcap.partial); it is not changed.
    pub input: PathBuf,
    /// Where the recovered copy goes (default: the input's name without `.partial`).
    pub output: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct ConvertArgs {
    /// Prophesee RAW (EVT 2.0, 2.1 or 3.0) or iniVation AEDAT4 file; told apart by its header.
    pub input: PathBuf,
    /// Output MCAP.
    pub output: PathBuf,
    /// Topic of the EventPackets.
    #[arg(long, default_value = "/event_camera/events")]
    pub topic: String,
    /// Longest sensor time in one packet, microseconds.
    #[arg(long, default_value_t = 1000)]
    pub period_us: u64,
    /// frame_id of the packets' headers.
    #[arg(long, default_value = "event_camera")]
    pub frame_id: String,
    /// Sensor size WxH, for RAW files whose header does not give it (early EVT 2.0 cameras).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
}

/// `native` (the sensor's size, `[0, 0]` in `frame.size`) or `WxH`.
fn parse_frame_size(s: &str) -> Result<[u32; 2], String> {
    if s == "native" {
        return Ok([0, 0]);
    }
    parse_size(s).map(|(w, h)| [w, h]).map_err(|e| format!("{e} (or `native`)"))
}

/// Non-negative seconds, fractions allowed.
fn parse_seconds(s: &str) -> Result<std::time::Duration, String> {
    let secs: f64 = s.parse().map_err(|_| format!("{s:?} is not a number of seconds"))?;
    std::time::Duration::try_from_secs_f64(secs).map_err(|e| format!("{s:?}: {e}"))
}

/// `WxH`, both in 1..=32767: every WxH on the command line.
fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once('x').ok_or_else(|| format!("{s:?} is not WxH"))?;
    let dim = |v: &str| v.parse::<u32>().ok().filter(|v| (1..=32767).contains(v)).ok_or_else(|| format!("{v:?} in {s:?} is not a size in 1..=32767"));
    Ok((dim(w)?, dim(h)?))
}
