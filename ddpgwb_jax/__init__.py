"""ddpgwb_jax: DDPG with base controllers for robot manipulation on MuJoCo MJX.

Public names are imported lazily so that command-line entry points can set XLA flags before
`jax` is first imported.
"""

import importlib

__all__ = ["make_env", "TASKS", "EnvConfig"]

_LAZY = {
    "make_env": "ddpgwb_jax.envs",
    "TASKS": "ddpgwb_jax.envs",
    "EnvConfig": "ddpgwb_jax.envs",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'ddpgwb_jax' has no attribute {name!r}")
