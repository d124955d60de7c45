//! Sinks: where the node's results go (MCAP now; ROS 2 and iceoryx2 implement the same trait).

pub mod mcap;

pub use self::mcap::{McapSink, McapWriter};

use crate::frame::EventFrame;
use crate::scan::Scan;

/// Why a sink could not take a result.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SinkError {
    #[error("{path}: {source}")]
    Mcap { path: std::path::PathBuf, source: ::mcap::McapError },
    #[error("{path}: {source}")]
    Io { path: std::path::PathBuf, source: std::io::Error },
    #[error("{0}")]
    Other(String),
}

/// Something that takes the node's results, in stream order.
pub trait Sink: Send {
    /// Every frame, if the sink wants them (`wants_frames`).
    fn frame(&mut self, _frame: &EventFrame) -> Result<(), SinkError> {
        Ok(())
    }
    fn wants_frames(&self) -> bool {
        false
    }
    /// Every complete (or padded) scan.
    fn scan(&mut self, scan: &Scan) -> Result<(), SinkError>;
    /// End of stream: flush and close. Errors surface here, never in Drop.
    fn finish(&mut self) -> Result<(), SinkError>;
}

/// A sink that only counts; what `evox run` uses when no output is configured.
#[derive(Debug, Default)]
pub struct NullSink;

impl Sink for NullSink {
    fn scan(&mut self, _scan: &Scan) -> Result<(), SinkError> {
        Ok(())
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}
