"""Videos of evaluation episodes: MuJoCo's off-screen renderer (``MUJOCO_GL``, egl unless set),
frames streamed into an mp4 by imageio and its ffmpeg (the ``video`` extra). The episodes
themselves are :func:`enoto.run.evaluation.evaluate`'s, on the environment :func:`recording_env` wraps."""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym

from enoto.envs import make_env
from enoto.errors import EnotoError

DEFAULT_GL = "egl"
"""MuJoCo's off-screen backend when ``MUJOCO_GL`` is not set (glfw, its own default, needs a display)."""


def require_writer() -> Any:
    """imageio with an ffmpeg to write mp4 files, or a one-line :class:`EnotoError` naming the extra."""
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (imageio's mp4 writer)
    except ImportError as e:
        raise EnotoError(f"--video needs the video extra (missing {e.name}): pip install 'enoto[video]'") from None
    return imageio


def recording_env(env_id: str, path: str | Path, kwargs: dict[str, Any] | None = None) -> gym.Env:
    """``make_env(env_id, kwargs=kwargs)`` rendering off-screen, its first episode written to
    ``path``; a machine where MuJoCo cannot render is a one-line :class:`EnotoError`."""
    imageio = require_writer()
    os.environ.setdefault("MUJOCO_GL", DEFAULT_GL)  # read when the first renderer is made
    env = make_env(env_id, kwargs={**(kwargs or {}), "render_mode": "rgb_array"})
    failure = None
    with _quiet():
        try:
            env.reset(seed=0)
            env.render()
        except Exception as e:  # no display, no EGL or OSMesa library: gymnasium's and MuJoCo's errors vary
            failure = f"{e.__class__.__name__}: {(str(e).strip().splitlines() or [''])[0]}"
            env.close()
            del env
            gc.collect()  # the half-made renderer's finalisers fail too: inside _quiet
    if failure is not None:
        raise EnotoError(
            f"--video: MuJoCo cannot render off-screen here with MUJOCO_GL={os.environ['MUJOCO_GL']} "
            f"({failure}); set MUJOCO_GL=egl or osmesa where its library is installed"
        )
    return FirstEpisodeVideo(env, Path(path), imageio)


@contextlib.contextmanager
def _quiet():
    """Warnings and finaliser errors of a failed renderer (GLFW's, a context never made) unprinted,
    so that a refusal stays one line."""
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        sys.unraisablehook = hook


class FirstEpisodeVideo(gym.Wrapper):
    """Writes the frames of the first episode after the first ``reset`` to an mp4, at the
    environment's ``render_fps``; later episodes run unrecorded. The file is complete when that
    episode ends (or the environment closes)."""

    _writer: Any
    """imageio's writer while the first episode records, else None."""

    def __init__(self, env: gym.Env, path: Path, imageio: Any):
        super().__init__(env)
        self.path, self._imageio, self._writer, self._done = path, imageio, None, False
        self.frames = 0

    def reset(self, **kwargs):
        out = self.env.reset(**kwargs)
        if not self._done and self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fps = self.env.metadata.get("render_fps") or 30
            self._writer = self._imageio.get_writer(self.path, fps=fps, macro_block_size=2)
            with (
                warnings.catch_warnings()
            ):  # the first frame starts ffmpeg: fork + exec, which jax's warning is not about
                warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
                self._frame()
        return out

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._writer is not None:
            self._frame()
            if terminated or truncated:
                self._finish()
        return obs, reward, terminated, truncated, info

    def _frame(self) -> None:
        self._writer.append_data(self.env.render())
        self.frames += 1

    def _finish(self) -> None:
        self._writer.close()
        self._writer, self._done = None, True

    def close(self):
        if self._writer is not None:
            self._finish()
        super().close()
