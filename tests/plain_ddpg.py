"""An algorithm added from outside the package: plain DDPG (no base controller at all).

`tests/test_registration.py` registers it; README's "Adding an algorithm" shows the same module.
"""

from ddpgwb_jax.agent.core import (
    Agent,
    Algorithm,
    ddpg_explore,
    make_nets,
    make_update,
    stored_action_guides,
)


def make_agent(cfg, spec):
    nets = make_nets(cfg, spec)
    update = make_update(cfg, nets, stored_action_guides, base_targets=False, bc=False)
    return Agent(init=nets.init, explore=ddpg_explore(cfg, nets, spec.act_dim),
                 act=lambda params, obs, frames=None: nets.pi(params, obs, frames),
                 update=update)


ALGORITHM = Algorithm(make_agent=make_agent)
