//! The ways event packets come in and results go out. One set of names serves `source.transport`,
//! `output.sinks`, `--source`, `--sink`, `replay --to` and `listen --from`.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// MCAP files: recordings to replay (`source.inputs`), or the output file (`output.path`).
    #[default]
    Mcap,
    /// ROS 2 over DDS: `ros2.events_topic` in; `ros2.voxels_topic` and `ros2.points_topic` out.
    Ros2,
    /// iceoryx2 shared memory: `shm.events_service` in, `shm.voxels_service` out.
    Shm,
}

impl Transport {
    /// The transports a live peer can be on (`replay --to`, `listen --from`).
    pub fn is_live(self) -> bool {
        self != Self::Mcap
    }
}
