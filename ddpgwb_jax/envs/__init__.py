"""Environment factory over the registered tasks (`ddpgwb_jax.tasks`)."""

from ddpgwb_jax import tasks
from ddpgwb_jax.envs.core import ACT_DIM, OBS_DIM, Env, EnvConfig, EnvState, TaskSpec

__all__ = ["TASKS", "make_env", "Env", "EnvConfig", "EnvState", "TaskSpec", "OBS_DIM", "ACT_DIM"]


# The env part of each task registered at import (`make_env` also builds those registered later)
TASKS: dict[str, TaskSpec] = {name: tasks.load(name).env for name in tasks.names()}


def make_env(name: str, config: EnvConfig | None = None) -> Env:
    """Builds the env of a named task.

    Args:
      name: a registered task (stacking, block_cup, cup_cup).
      config: env settings; defaults to `EnvConfig()`.

    Returns:
      The Env.

    Raises:
      ValueError: for an unknown task name, naming the valid ones.
    """
    return Env(name, tasks.load(name).env, config)
