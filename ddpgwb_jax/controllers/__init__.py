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

from ddpgwb_jax import tasks
from ddpgwb_jax.controllers.core import TemplateParams, template_action, wrap_quarter_turn
from ddpgwb_jax.controllers.reference import ReferenceParams, reference_action
from ddpgwb_jax.envs.iiwa import REF_HAND_XY_OFFSET, ref_height
from ddpgwb_jax.names import CONTROLLER_VARIANTS

__all__ = ["make_controller", "controller_params", "controller_law", "CONTROLLERS", "VARIANTS",
           "TemplateParams", "template_action", "ReferenceParams", "reference_action",
           "wrap_quarter_turn"]

VARIANTS = CONTROLLER_VARIANTS

# Base 0 / Base 1 on cup-cup: hand 0.3 above object 0 to grasp, carry at 0.35, reopen below a
# hand height of 0.45 (SPEC §2).
_ENSEMBLE_Z1, _ENSEMBLE_Z3, _ENSEMBLE_REOPEN = 0.30, 0.35, 0.45


def _reference(task: str, variant: str) -> ReferenceParams:
    # the reference's hand height above object 0 while reaching (z1, a reference hand height,
    # mapped into ours) and object 0's carry height (z3), per task (SPEC §2)
    z1, z3 = tasks.load(task).reference_heights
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


def _variants(task: str) -> dict[str, ReferenceParams | TemplateParams]:
    # precise: the gated template controller this project used before the reference's law,
    # with the task's grasp point, hover, carry and release heights
    return {v: (TemplateParams(**tasks.load(task).precise) if v == "precise"
                else _reference(task, v)) for v in VARIANTS}


# Every registered task's controllers at import (`controller_params` builds later ones too)
CONTROLLERS: dict[str, dict[str, ReferenceParams | TemplateParams]] = {
    task: _variants(task) for task in tasks.names()}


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
    tasks.check(task)
    if variant not in VARIANTS:
        raise ValueError(
            f"unknown controller {variant!r}; valid controllers: {', '.join(VARIANTS)}")
    if task not in CONTROLLERS:
        CONTROLLERS[task] = _variants(task)
    return CONTROLLERS[task][variant]


def make_controller(task: str, variant: str = "default") -> Callable[[jax.Array], jax.Array]:
    """Returns the base controller `obs [20] -> action [5]` of a task.

    Raises:
      ValueError: for an unknown task or variant (see `controller_params`).
    """
    params = controller_params(task, variant)
    law = controller_law(params)
    return lambda obs: law(obs, params)
