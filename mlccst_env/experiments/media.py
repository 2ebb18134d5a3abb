"""Animation and snapshots of a rollout in the style of the paper's Fig. 1.

Uses :class:`mlccst_env.envs.rendering.Renderer` (figure built once) and imageio (extra ``viz``).
Frames are kept every ``frame_stride`` steps plus t = 0 and t = T; ``rollout.gif`` is always
written when animation is on, ``rollout.mp4`` too when an ffmpeg encoder (``imageio-ffmpeg``)
is importable.

Optional extras (:func:`plan_media`): the animation is on by default, so without the ``viz``
extra it is *skipped* (a :class:`Skipped` note, printed by the CLI as one line naming the
extra); snapshots are only ever an explicit request, so without ``viz`` they are an error.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MissingDependencyError, require
from .records import atomic_path

__all__ = ["MediaWriter", "Skipped", "ffmpeg_available", "optional", "plan_media",
           "skipped_lines"]


@dataclass(frozen=True)
class Skipped:
    """An output left out because an optional extra is not installed."""

    file: str
    extra: str
    reason: str


def optional(file: str, extra: str, fn, *args, **kwargs):
    """``(fn(*args, **kwargs), None)``, or ``(None, Skipped)`` when ``fn`` needs a missing
    extra (:class:`~mlccst_env.errors.MissingDependencyError`)."""
    try:
        return fn(*args, **kwargs), None
    except MissingDependencyError as exc:
        return None, Skipped(file, extra, str(exc))


def skipped_lines(skipped: Iterable[Skipped]) -> list[str]:
    """One line per missing extra: ``skipped rollout.gif, compare.png (needs ...)``."""
    by_extra: dict[str, dict[str, None]] = {}
    for s in skipped:
        by_extra.setdefault(s.extra, {})[Path(s.file).name] = None
    return [f"skipped {', '.join(files)}: needs the '{extra}' extra "
            f"(pip install 'mlccst_env[{extra}]')" for extra, files in by_extra.items()]


def plan_media(config) -> tuple[bool, list[Skipped]]:
    """``(animation, skipped)``: whether the animation can be written, and what is skipped.

    :raises ~mlccst_env.errors.MissingDependencyError: snapshots were asked for and
        matplotlib (extra ``viz``) is missing.
    """
    if config.snapshots:
        require("matplotlib", "viz")
    if not config.animation:
        return False, []
    for mod in ("matplotlib", "imageio.v3"):
        _, skip = optional("rollout.gif", "viz", require, mod, "viz")
        if skip is not None:
            return False, [skip]
    return True, []


def ffmpeg_available() -> bool:
    """True when imageio can encode MP4 (the ``imageio-ffmpeg`` package is installed)."""
    return importlib.util.find_spec("imageio_ffmpeg") is not None


class MediaWriter:
    """Collects frames and snapshots during a rollout (see the module docstring).

    :param animation: keep frames for ``rollout.gif`` (default ``config.animation``; the
        caller passes ``False`` when :func:`plan_media` skipped it).
    """

    def __init__(self, scenario, config, out_dir: Path, animation: bool | None = None):
        from ..envs.rendering import Renderer

        ws = scenario.workspace
        aspect = float((ws[1, 1] - ws[0, 1]) / (ws[1, 0] - ws[0, 0]))
        width = config.frame_width
        height = max(32, int(round(width * aspect / 2)) * 2)  # even sizes for video codecs
        self.animation = config.animation if animation is None else animation
        self.imageio = require("imageio.v3", "viz") if self.animation else None
        self.renderer = Renderer(scenario, width, height)
        self.config = config
        self.out = Path(out_dir)
        self.frames: list[np.ndarray] = []
        self.paths: dict[str, Path] = {}

    def observe(self, world, edges, t: int) -> None:
        cfg = self.config
        keep = self.animation and (t % cfg.frame_stride == 0 or t == cfg.steps)
        snap = t in cfg.snapshots
        if not (keep or snap):
            return
        img = self.renderer.frame(world, edges, t)
        if keep:
            self.frames.append(img)
        if snap:
            p = self.out / f"snapshot_t{t:04d}.png"
            with atomic_path(p) as tmp:
                self.renderer.fig.savefig(tmp, dpi=self.renderer.fig.dpi)
            self.paths[f"snapshot_t{t:04d}"] = p

    def close_figure(self) -> None:
        self.renderer.close()

    def finish(self) -> dict[str, Path]:
        iio = self.imageio  # set iff the animation is written
        if self.animation and iio is not None and self.frames:
            stack = np.stack(self.frames)
            gif = self.out / "rollout.gif"
            with atomic_path(gif) as tmp:
                iio.imwrite(tmp, stack, duration=int(round(1000 / self.config.fps)), loop=0)
            self.paths["gif"] = gif
            if ffmpeg_available():  # pragma: no cover - imageio-ffmpeg is not a dependency
                mp4 = self.out / "rollout.mp4"
                with atomic_path(mp4) as tmp:
                    iio.imwrite(tmp, stack, fps=self.config.fps, plugin="pyav"
                                if importlib.util.find_spec("av") else None)
                self.paths["mp4"] = mp4
        self.frames = []
        return self.paths
