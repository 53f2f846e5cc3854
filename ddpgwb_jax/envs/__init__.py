"""Environment factory over the registered tasks (`ddpgwb_jax.tasks`)."""

from ddpgwb_jax import tasks
from ddpgwb_jax.envs.core import ACT_DIM, OBS_DIM, Env, EnvConfig, EnvState, TaskSpec

__all__ = ["TASKS", "make_env", "Env", "EnvConfig", "EnvState", "TaskSpec", "OBS_DIM", "ACT_DIM"]


def __getattr__(name: str):
    # `TASKS`: the env part of every registered task, built when first read, so that importing
    # this package from a task module (for `TaskSpec`) does not load the tasks half-initialised
    if name == "TASKS":
        return {task: tasks.load(task).env for task in tasks.names()}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
