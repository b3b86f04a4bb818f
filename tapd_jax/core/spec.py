"""What the networks know of a task: the shape and dtype of one observation, and the number of
actions."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """What the networks need to know about a task's observations and actions."""

    obs_shape: tuple[int, ...]  # one observation, without the env axis
    obs_dtype: np.dtype
    num_actions: int

    @property
    def is_image(self) -> bool:
        return len(self.obs_shape) == 3
