"""ZED2i images of realistic size, so synthetic bags are mostly images like the real ones.

The pixels are a cheap procedural texture that slides with the rover's motion; what matters
for the converter and its benchmarks is the byte volume (1280 x 720 BGRA8 colour and 32-bit
float depth at 5 Hz: about 2.2 GB a minute), not the picture.
"""

from __future__ import annotations

import numpy as np

PIXELS_PER_METRE = 400.0
PIXELS_PER_RADIAN = 800.0


class Camera:
    def __init__(self, width: int, height: int, rng: np.random.Generator) -> None:
        self.width, self.height = width, height
        coarse = rng.integers(60, 200, (height // 8 + 1, width // 8 + 1, 4), dtype=np.uint8)
        texture = np.repeat(np.repeat(coarse, 8, axis=0), 8, axis=1)[:height, :width]
        texture = texture + rng.integers(0, 24, texture.shape, dtype=np.uint8)
        texture[..., 3] = 255
        self._rgb = np.ascontiguousarray(texture)
        rows = np.linspace(12.0, 0.6, height, dtype=np.float32)[:, None]
        self._depth = np.ascontiguousarray(np.broadcast_to(rows, (height, width)))

    def _shift(self, along_track: float, yaw: float) -> int:
        return int(along_track * PIXELS_PER_METRE + yaw * PIXELS_PER_RADIAN) % self.width

    def rgb(self, along_track: float, yaw: float) -> np.ndarray:
        """A BGRA8 frame as a flat uint8 array."""
        return np.roll(self._rgb, self._shift(along_track, yaw), axis=1).ravel()

    def depth(self, along_track: float, yaw: float) -> np.ndarray:
        """A 32FC1 depth frame (metres) as a flat uint8 array of its bytes."""
        shifted = np.roll(self._depth, self._shift(along_track, yaw) // 16, axis=0)
        return shifted.view(np.uint8).ravel()
