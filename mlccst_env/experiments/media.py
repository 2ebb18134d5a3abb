"""Animation and snapshots of a rollout in the style of the paper's Fig. 1.

Uses :class:`mlccst_env.rendering.Renderer` (figure built once) and imageio (extra ``viz``).
Frames are kept every ``frame_stride`` steps plus t = 0 and t = T; ``rollout.gif`` is always
written when animation is on, ``rollout.mp4`` too when an ffmpeg encoder (``imageio-ffmpeg``)
is importable.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from ..errors import require

__all__ = ["MediaWriter", "ffmpeg_available"]


def ffmpeg_available() -> bool:
    """True when imageio can encode MP4 (the ``imageio-ffmpeg`` package is installed)."""
    return importlib.util.find_spec("imageio_ffmpeg") is not None


class MediaWriter:
    """Collects frames and snapshots during a rollout (see the module docstring)."""

    def __init__(self, scenario, config, out_dir: Path):
        from ..envs.rendering import Renderer

        ws = scenario.workspace
        aspect = float((ws[1, 1] - ws[0, 1]) / (ws[1, 0] - ws[0, 0]))
        width = config.frame_width
        height = max(32, int(round(width * aspect / 2)) * 2)  # even sizes for video codecs
        self.imageio = require("imageio.v3", "viz") if config.animation else None
        self.renderer = Renderer(scenario, width, height)
        self.config = config
        self.out = Path(out_dir)
        self.frames: list[np.ndarray] = []
        self.paths: dict[str, Path] = {}

    def observe(self, world, edges, t: int) -> None:
        cfg = self.config
        keep = cfg.animation and (t % cfg.frame_stride == 0 or t == cfg.steps)
        snap = t in cfg.snapshots
        if not (keep or snap):
            return
        img = self.renderer.frame(world, edges, t)
        if keep:
            self.frames.append(img)
        if snap:
            p = self.out / f"snapshot_t{t:04d}.png"
            self.renderer.fig.savefig(p, dpi=self.renderer.fig.dpi)
            self.paths[f"snapshot_t{t:04d}"] = p

    def close_figure(self) -> None:
        self.renderer.close()

    def finish(self) -> dict[str, Path]:
        iio = self.imageio  # set iff config.animation (the config is frozen)
        if iio is not None and self.frames:
            stack = np.stack(self.frames)
            gif = self.out / "rollout.gif"
            iio.imwrite(gif, stack, duration=int(round(1000 / self.config.fps)),
                                 loop=0)
            self.paths["gif"] = gif
            if ffmpeg_available():  # pragma: no cover - imageio-ffmpeg is not a dependency
                mp4 = self.out / "rollout.mp4"
                iio.imwrite(mp4, stack, fps=self.config.fps, plugin="pyav"
                            if importlib.util.find_spec("av") else None)
                self.paths["mp4"] = mp4
        self.frames = []
        return self.paths
