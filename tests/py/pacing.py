"""Recorded-time pacing shared by the publisher peers (plain Python, importable from either venv)."""
import time


class Pacer:
    """Sleeps until each message's log time, scaled by 1 / rate, has passed since the first
    (rate 0: no waiting), as `ros2 bag play --rate` does."""

    def __init__(self, rate: float) -> None:
        self.rate, self.t0, self.first = rate, time.monotonic(), None

    def wait(self, log_time_ns: int) -> None:
        if self.rate <= 0:
            return
        if self.first is None:
            self.first = log_time_ns
        delay = self.t0 + (log_time_ns - self.first) / 1e9 / self.rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
