"""Base controllers: per task the reference's controller and its ensemble pair, plus `precise`.

`make_controller(task, variant)` returns a pure `obs [20] -> action [5]` function.
Variants (SPEC §2):

* `default`: the reference implementation's controller of the task (`reference.py`).
* `base0`: the ensemble's fast, less accurate controller: it grasps off-centre, without the
  reference's fixed hand offset, and drops object 0 from the carry height once over object 1.
* `base1`: the ensemble's accurate, slow controller: it aligns in xy before descending, lifts
  straight up before moving across, and lowers object 0 before letting go.
* `precise`: the gated template controller this project used before (`core.py`): it hovers until
  aligned within 1 cm, reopens when alignment is lost and releases only within a few mm. Precise
  without noise, brittle with it; kept so that earlier results stay reproducible.

SPEC gives Base 0 / Base 1 for cup-cup. On stacking and block-cup they are the same law with the
task's grasp and carry heights (and Base 1 lifting until 0.1 m below the carry height, as on
cup-cup).
"""

from typing import Callable

import jax

from ddpgwb_jax.controllers.core import TemplateParams, template_action, wrap_quarter_turn
from ddpgwb_jax.controllers.reference import ReferenceParams, reference_action
from ddpgwb_jax.envs.iiwa import REF_HAND_XY_OFFSET, ref_height
from ddpgwb_jax.names import CONTROLLER_VARIANTS

__all__ = ["make_controller", "controller_params", "controller_law", "CONTROLLERS", "VARIANTS",
           "TemplateParams", "template_action", "ReferenceParams", "reference_action",
           "wrap_quarter_turn"]

VARIANTS = CONTROLLER_VARIANTS

# The reference's hand heights above object 0 while reaching (z1) and object 0's carry height
# (z3), per task (SPEC §2). z1 is a hand height, mapped into ours; z3 is an object height.
_REF_Z1_Z3 = {"stacking": (0.24, 0.10), "block_cup": (0.24, 0.25), "cup_cup": (0.28, 0.35)}
# Base 0 / Base 1 on cup-cup: hand 0.3 above object 0 to grasp, carry at 0.35, reopen below a
# hand height of 0.45 (SPEC §2).
_ENSEMBLE_Z1, _ENSEMBLE_Z3, _ENSEMBLE_REOPEN = 0.30, 0.35, 0.45


def _reference(task: str, variant: str) -> ReferenceParams:
    z1, z3 = _REF_Z1_Z3[task]
    default = ReferenceParams(reach_dz=ref_height(z1), carry_z=z3)
    if variant == "default":
        return default
    if task == "cup_cup":
        z1, z3 = _ENSEMBLE_Z1, _ENSEMBLE_Z3
    pair = default._replace(
        reach_dz=ref_height(z1), carry_z=z3,
        reach_dx=-REF_HAND_XY_OFFSET[0], reach_dy=-REF_HAND_XY_OFFSET[1],
        reopen_below=ref_height(_ENSEMBLE_REOPEN), lift_below=round(z3 - 0.1, 6))
    if variant == "base0":
        return pair._replace(drop_at_gate=1.0)
    return pair._replace(align_first=1.0, lift_first=1.0)  # base1


# The gated template controllers this project used before the reference's law: per task the
# grasp point above the object centre, hover, carry height and release height.
_PRECISE = {
    "stacking": TemplateParams(grasp_dz=0.0, hover_dz=0.10, carry_z=0.10, release_dz=0.055),
    "block_cup": TemplateParams(grasp_dz=0.0, hover_dz=0.10, carry_z=0.25, release_dz=0.115,
                                place_tol=0.01, release_tol=0.005),
    "cup_cup": TemplateParams(grasp_dz=0.0, hover_dz=0.08, carry_z=0.33, release_dz=0.16,
                              rest_z=0.075, place_tol=0.01, release_tol=0.003),
}

CONTROLLERS: dict[str, dict[str, ReferenceParams | TemplateParams]] = {
    task: {v: (_PRECISE[task] if v == "precise" else _reference(task, v)) for v in VARIANTS}
    for task in _REF_Z1_Z3
}


def controller_law(params: ReferenceParams | TemplateParams) -> Callable:
    """The law `(obs [20], params) -> action [5]` that a controller's numbers belong to."""
    return template_action if isinstance(params, TemplateParams) else reference_action


def controller_params(task: str, variant: str = "default") -> ReferenceParams | TemplateParams:
    """The numbers of a task's base controller.

    Args:
      task: stacking, block_cup or cup_cup.
      variant: default, base0, base1 or precise.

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
    law = controller_law(params)
    return lambda obs: law(obs, params)
