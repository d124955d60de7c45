//! evox: event camera -> Sobel event frames -> 0.5 s scans -> voxels, as a streaming node.
//!
//! The data's way, one module per stage: [`source`] (MCAP, ...) -> [`codec`] (EVT3, mono, dvs)
//! -> [`frame`] (windows, the five modes, Sobel, the object's crop, resize) -> [`scan`] (100
//! frames, one revolution) -> [`model`] (ECA 3D ResNet + E2V decoder -> 32^3 voxels) and
//! [`fusion`] (over revolutions) -> [`publish`] (MCAP, ...), wired by [`pipeline`].
//!
//! ```no_run
//! use evox::{config::Config, pipeline, publish::NullSink, recording::McapSource};
//! use std::sync::atomic::AtomicBool;
//!
//! let cfg = Config::default();
//! let source = McapSource::new(cfg.source.inputs.clone(), None, 0.0);
//! let report = pipeline::run(&cfg, Box::new(source), None, NullSink, &AtomicBool::new(false), &|| {});
//! println!("{report}");
//! ```

pub mod bench;
pub mod cli;
pub mod codec;
pub mod config;
pub mod connect;
pub mod dataset;
pub mod frame;
pub mod framing;
pub mod fusion;
pub mod memory;
pub mod listen;
pub mod model;
pub mod msgs;
pub mod payload;
pub mod pipeline;
pub mod publish;
pub mod recording;
pub mod reconstruct;
pub mod ros2;
pub mod scan;
pub mod shm;
pub mod sim;
pub mod source;
pub mod stage;
pub mod text;
pub mod training;
pub mod transport;
pub mod viz;
pub mod warnings;
pub mod commands;
