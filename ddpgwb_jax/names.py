"""Registered names, importable without jax or MuJoCo (CLIs validate arguments before any work)."""

from ddpgwb_jax.tasks import TASKS as _TASKS

TASK_NAMES = tuple(_TASKS)  # the tasks registered in `ddpgwb_jax.tasks` at import
CONTROLLER_VARIANTS = ("default", "base0", "base1", "precise")
# how the image actor computes its convolutions (agent.conv_impl)
CONV_IMPLS = ("xla", "taps", "taps_dk_conv", "pallas", "pallas_dot", "s2d", "s2d4")
# the most the closed finger pads may stand apart (pad_gap, m): a 5 cm object is still squeezed
PAD_GAP_MAX = 0.04


def check_pad_gap(gap: float) -> float:
    """`gap` if it is a valid pad_gap; raises ValueError naming the valid range."""
    if not 0.0 <= gap <= PAD_GAP_MAX:
        raise ValueError(f"pad_gap must be in [0, {PAD_GAP_MAX}] m, got {gap}")
    return gap


def check_ls_iterations(n: int) -> int:
    """`n` if it is a valid ls_iterations (0: the scene's own); raises ValueError otherwise."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError(f"ls_iterations must be a whole number >= 0 (0: the scene's), got {n!r}")
    return n


# The env settings a run keeps in its config.json (the scene's own at these defaults); its
# evaluations take them over. TrainConfig and EvaluateConfig carry each as a field.
RUN_PHYSICS = {"pad_gap": 0.0, "ls_iterations": 0}
_PHYSICS_CHECKS = {"pad_gap": check_pad_gap, "ls_iterations": check_ls_iterations}


def check_run_physics(cfg) -> None:
    """Checks every RUN_PHYSICS field of `cfg`; raises ValueError naming the first bad one."""
    for name in RUN_PHYSICS:
        _PHYSICS_CHECKS[name](getattr(cfg, name))

POLICY_FILE = "policy.msgpack"  # a finished run's best actors, next to its config.json
# Written in a run directory whose env or base controllers were passed to `runner.run` instead of
# built from its config.json: the CLI cannot rebuild them, so it refuses to resume such a run.
CUSTOM_PARTS_FILE = "custom_parts.json"
