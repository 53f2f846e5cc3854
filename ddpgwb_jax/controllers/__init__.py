"""Base controllers: one per task from the paper's template, plus Base 0 / Base 1 variants.

`make_controller(task, variant)` returns a pure `obs [20] -> action [5]` function.
Variants: `default` (the paper's template numbers), `base0` (fast, less accurate: high gain,
loose alignment, straight moves), `base1` (accurate, slow: low gain, tight alignment, lifts clear
before moving across).
"""

from typing import Callable

import jax

from ddpgwb_jax.controllers.core import TemplateParams, template_action, wrap_quarter_turn
from ddpgwb_jax.names import CONTROLLER_VARIANTS

__all__ = ["make_controller", "controller_params", "CONTROLLERS", "VARIANTS", "TemplateParams",
           "template_action", "wrap_quarter_turn"]

# Per task: grasp point above the object centre, hover, carry height and release height.
_DEFAULT = {
    # cube centre to 0.10 while carrying; let go with the green cube just above the purple one
    "stacking": TemplateParams(grasp_dz=0.0, hover_dz=0.10, carry_z=0.10, release_dz=0.055),
    # cube carried at 0.25 (bottom clear of the 15 cm rim), released with its bottom above it
    "block_cup": TemplateParams(grasp_dz=0.0, hover_dz=0.10, carry_z=0.25, release_dz=0.115,
                                place_tol=0.01, release_tol=0.005),
    # green cup held at mid height (no pivoting about the pads), carried at 0.33, released just
    # above the blue cup's rim
    "cup_cup": TemplateParams(grasp_dz=0.0, hover_dz=0.08, carry_z=0.33, release_dz=0.16,
                              rest_z=0.075, place_tol=0.01, release_tol=0.003),
}

VARIANTS = CONTROLLER_VARIANTS


def _variant(params: TemplateParams, variant: str) -> TemplateParams:
    if variant == "base0":  # fast but less accurate
        return params._replace(kp_pos=10.0, kp_yaw=4.0, align_tol=2 * params.align_tol,
                               place_tol=1.5 * params.place_tol,
                               release_tol=2 * params.release_tol, lift_first=0.0)
    if variant == "base1":  # accurate but slow
        return params._replace(align_tol=0.5 * params.align_tol, place_tol=0.5 * params.place_tol,
                               release_tol=0.5 * params.release_tol, lift_first=1.0)
    return params


CONTROLLERS: dict[str, dict[str, TemplateParams]] = {
    task: {v: _variant(p, v) for v in VARIANTS} for task, p in _DEFAULT.items()
}


def controller_params(task: str, variant: str = "default") -> TemplateParams:
    """The template numbers of a task's base controller.

    Args:
      task: stacking, block_cup or cup_cup.
      variant: default, base0 or base1.

    Raises:
      ValueError: for an unknown task or variant, naming the valid ones.
    """
    if task not in CONTROLLERS:
        raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(CONTROLLERS)}")
    if variant not in VARIANTS:
        raise ValueError(
            f"unknown controller {variant!r}; valid controllers: {', '.join(VARIANTS)}")
    return CONTROLLERS[task][variant]


def make_controller(task: str, variant: str = "default") -> Callable[[jax.Array], jax.Array]:
    """Returns the base controller `obs [20] -> action [5]` of a task.

    Raises:
      ValueError: for an unknown task or variant (see `controller_params`).
    """
    params = controller_params(task, variant)
    return lambda obs: template_action(obs, params)
