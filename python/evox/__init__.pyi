from os import PathLike
from typing import Optional, Tuple, TypedDict, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike]

EVENT_DTYPE: np.dtype

class InputSpec(TypedDict):
    mode: str
    representation: str
    window_us: int
    size: Tuple[int, int]
    fit: str
    scan_frames: int

class Voxels(TypedDict):
    seq: npt.NDArray[np.int64]
    start_ns: npt.NDArray[np.int64]
    end_ns: npt.NDArray[np.int64]
    stamp_ns: npt.NDArray[np.int64]
    threshold: npt.NDArray[np.float32]
    occupancy: npt.NDArray[np.bool_]
    probability: npt.NDArray[np.float32]
    crop: npt.NDArray[np.int32]
    model: list[str]

def read_events(path: _Path, topic: Optional[str] = None, sensor_size: Optional[Tuple[int, int]] = None) -> Tuple[npt.NDArray[np.void], Tuple[int, int]]: ...
def frames(
    events: npt.NDArray[np.void],
    sensor_size: Tuple[int, int],
    mode: str = "pos",
    representation: str = "sobel",
    window_us: int = 5000,
    size: Optional[Tuple[int, int]] = (64, 64),
    fit: str = "crop",
    scan_frames: int = 100,
) -> npt.NDArray[np.float32]: ...
def read_voxels(path: _Path, topic: str = "/evox/voxels") -> Voxels: ...

class Model:
    """A trained model directory (model.toml + model.bpk), loaded once."""

    def __init__(self, path: _Path = "models/evox-tiny", backend: str = "flex") -> None: ...
    def probabilities(self, frames: npt.NDArray[np.float32], quarter_turns: int = 0) -> npt.NDArray[np.float32]:
        """Sigmoid probabilities of one scan's frames ([T, H, W] or [T, C, H, W]): float32 [32, 32, 32].
        quarter_turns: the network's look from that many quarter turns on, turned back (the node's
        n-th scan of an unbroken run is seen with n mod 4, `fusion.turn_views`)."""
    def reconstruct(self, frames: npt.NDArray[np.float32], quarter_turns: int = 0) -> npt.NDArray[np.bool_]:
        """The occupancy of one scan's frames at the model's p*: bool [32, 32, 32]; quarter_turns as for probabilities."""
    @property
    def threshold(self) -> float: ...
    @property
    def input_spec(self) -> InputSpec: ...
