"""The tasks by name (importable without jax: the CLIs check names before any work).

Each name maps to the module that defines its `TASK` (a `ddpgwb_jax.tasks.common.Task`: the
scene, start spacing, success and failure predicates, the base controllers' numbers and HER's
goal); the module is imported when the task is first built. Adding a task is one module (and its
scene under `assets/scenes/`) plus one `register` call or one line below.
"""

import importlib

TASKS: dict[str, str] = {
    "stacking": "ddpgwb_jax.tasks.stacking",
    "block_cup": "ddpgwb_jax.tasks.block_cup",
    "cup_cup": "ddpgwb_jax.tasks.cup_cup",
}


def register(name: str, module: str) -> None:
    """Makes `task=<name>` build the TASK of `module`."""
    TASKS[name] = module


def names() -> tuple[str, ...]:
    """The registered tasks' names."""
    return tuple(TASKS)


def check(name: str) -> str:
    """`name` if registered; a one-line ValueError naming the valid tasks otherwise."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(TASKS)}")
    return name


def load(name: str):
    """The `Task` registered as `name`."""
    return importlib.import_module(TASKS[check(name)]).TASK
