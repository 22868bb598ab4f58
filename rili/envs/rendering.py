"""Saving interactions as GIFs: the way to *see* what an ego agent does with a partner."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np
from PIL import Image

from rili.envs.core import PartnerEnv

Policy = Callable[[np.ndarray, dict], np.ndarray]


def record_frames(env: PartnerEnv, interactions: int = 3, policy: Policy | None = None,
                  seed: int | None = 0) -> list[np.ndarray]:
    """Run ``interactions`` interactions in ``env`` (``render_mode="rgb_array"``) and return every frame.

    ``policy(obs, info) -> action``; random actions when ``None``.
    """
    if env.unwrapped.render_mode != "rgb_array":
        raise ValueError("record_frames needs an environment made with render_mode='rgb_array'")
    frames = []
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    for _ in range(interactions):
        frames.append(env.render())
        truncated = False
        while not truncated:
            action = env.action_space.sample() if policy is None else policy(obs, info)
            obs, _, _, truncated, info = env.step(action)
            frames.append(env.render())
        obs, info = env.reset()
    return frames


def save_gif(frames: list[np.ndarray], path: str | os.PathLike, fps: float = 4.0) -> Path:
    """Write ``frames`` to ``path`` as a looping GIF, atomically."""
    if not frames:
        raise ValueError("no frames to save")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    tmp = path.with_name(path.name + ".tmp")
    images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    os.replace(tmp, path)
    return path
