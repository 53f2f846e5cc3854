"""Episode videos with the ray caster: both camera views side by side, one episode after another.

GIFs need only imageio (and Pillow, which it brings); MP4 also needs the imageio-ffmpeg plugin
(`pip install -e ".[video]"`).
"""

from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ddpgwb_jax.episode import run_episode

FORMATS = (".gif", ".mp4")


def check_path(path: str) -> None:
    """Raises ValueError (one line) for an unsupported extension or a missing folder."""
    p = Path(path)
    if p.suffix.lower() not in FORMATS:
        raise ValueError(f"video file must end in {' or '.join(FORMATS)}, got {path!r}")
    if not p.parent.is_dir():
        raise ValueError(f"video folder does not exist: {p.parent}")
    if p.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ValueError("writing .mp4 needs imageio-ffmpeg (pip install -e \".[video]\"); "
                             "or write a .gif") from None


def record(policy: Callable, env, key: jax.Array, episodes: int, render: Callable,
           image_policy: bool = False) -> tuple[jax.Array, jax.Array]:
    """Runs `episodes` episodes at once and renders every step; pure and jit-able.

    Args:
      policy: `obs -> action`, or `(obs, frames) -> action` with image_policy.
      env: the task's env.
      key: PRNG key of the initial states.
      episodes: episodes to run (static).
      render: `mjx.Data -> uint8 [views, H, W, 3]`.
      image_policy: the policy also takes the frames.

    Returns:
      (frames uint8 [T + 1, episodes, views, H, W, 3], length [episodes]: steps until each ended).
    """
    horizon = env.config.episode_length

    def one(reset_key):
        state, tally, frames = run_episode(env, policy, reset_key, horizon, render=render,
                                           image_policy=image_policy, freeze=True,
                                           emit=lambda s: s.frames)
        return jnp.concatenate([frames, render(state.data)[None]]), tally.steps

    frames, length = jax.vmap(one)(jax.random.split(key, episodes))
    return jnp.moveaxis(frames, 0, 1), length


def to_clip(frames: np.ndarray, length: np.ndarray, hold: int = 8) -> np.ndarray:
    """[T + 1, E, V, H, W, 3] -> [N, H, V * W, 3]: each episode to its end, held `hold` frames."""
    parts = []
    for e in range(frames.shape[1]):
        n = int(length[e]) + 1
        ep = frames[:n, e]
        ep = np.concatenate([ep, np.repeat(ep[-1:], hold, axis=0)])
        # the views side by side
        parts.append(np.concatenate(list(ep.transpose(1, 0, 2, 3, 4)), axis=2))
    return np.concatenate(parts)


def write(path: str, clip: np.ndarray, fps: int = 16) -> None:
    """Writes a clip [N, H, W, 3] as GIF or MP4 (by extension); atomically."""
    import imageio.v2 as imageio

    p = Path(path)
    tmp = p.with_name(p.stem + ".tmp" + p.suffix)
    if p.suffix.lower() == ".gif":
        imageio.mimwrite(tmp, list(clip), duration=1000 / fps, loop=0)
    else:  # ffmpeg via imageio-ffmpeg; H.264 wants even sizes, which 2 x 128 x 128 views are
        imageio.mimwrite(tmp, list(clip), fps=fps, macro_block_size=1)
    tmp.replace(p)
