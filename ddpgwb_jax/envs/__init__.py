"""Task registry and environment factory."""

from ddpgwb_jax.envs import tasks
from ddpgwb_jax.envs.core import ACT_DIM, OBS_DIM, Env, EnvConfig, EnvState, TaskSpec
from ddpgwb_jax.names import TASK_NAMES

__all__ = ["TASKS", "make_env", "Env", "EnvConfig", "EnvState", "TaskSpec", "OBS_DIM", "ACT_DIM"]

TASKS: dict[str, TaskSpec] = {
    "stacking": tasks.STACKING,
    "block_cup": tasks.BLOCK_CUP,
    "cup_cup": tasks.CUP_CUP,
}
assert tuple(TASKS) == TASK_NAMES


def make_env(name: str, config: EnvConfig | None = None) -> Env:
    """Builds the env of a named task.

    Args:
      name: one of `TASKS` (stacking, block_cup, cup_cup).
      config: env settings; defaults to `EnvConfig()`.

    Returns:
      The Env.

    Raises:
      ValueError: for an unknown task name, naming the valid ones.
    """
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(TASKS)}")
    return Env(name, TASKS[name], config)
