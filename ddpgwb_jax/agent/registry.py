"""The algorithms by name (importable without jax: the CLIs check names before any work).

Each name maps to the module that defines its `ALGORITHM` (see `ddpgwb_jax.agent.core`); the
module is imported when the algorithm is first built. Adding an algorithm is one module plus one
`register` call (or one line below).
"""

import importlib
from typing import Callable, NamedTuple


class Entry(NamedTuple):
    """A registered algorithm."""

    module: str  # the importable module that defines ALGORITHM
    summary: str  # one line for help texts
    images: bool = False  # whether its actor may see images (obs=image)
    # `config -> overrides` ("key=value", as on the command line) this algorithm starts from:
    # given the config as the user asked for it, applied after the preset and before the user's
    # own overrides, which win; None: none
    defaults: Callable | None = None


ALGORITHMS: dict[str, Entry] = {
    "ddpgwb": Entry("ddpgwb_jax.agent.ddpgwb", "DDPG with base controllers (paper §III)",
                    images=True),
    "ddpgfd": Entry("ddpgwb_jax.agent.ddpgfd", "DDPG w/ BC + Demo (Nair et al. 2018)"),
    # critic burn-in (Silver et al. 2018): the executed policy stays the base controller (plus
    # noise) for the first 5% of the run's env steps (10,000 of the paper's 2e5), while the
    # critic learns its value; only then does the residual move
    "residual": Entry("ddpgwb_jax.agent.residual", "Residual RL (Johannink et al. 2019)",
                      defaults=lambda cfg: (f"agent.actor_delay={cfg.total_steps // 20}",)),
    "her": Entry("ddpgwb_jax.agent.her", "DDPG with HER (Andrychowicz et al. 2017)"),
}


def register(name: str, module: str, summary: str = "", images: bool = False,
             defaults: Callable | None = None) -> None:
    """Makes `algo=<name>` build the ALGORITHM of `module` (see `Entry` for the rest)."""
    ALGORITHMS[name] = Entry(module, summary, images, defaults)


def names() -> tuple[str, ...]:
    """The registered algorithms' names."""
    return tuple(ALGORITHMS)


def check_images(name: str) -> None:
    """A one-line ValueError unless algorithm `name` may train image policies."""
    if not check(name).images:
        images = ", ".join(n for n, e in ALGORITHMS.items() if e.images)
        raise ValueError(f"obs=image runs with algo={images} only, not {name}")


def check(name: str) -> Entry:
    """The entry of `name`; a one-line ValueError naming the valid algorithms otherwise."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algo {name!r}; valid algos: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


def load(name: str):
    """The `Algorithm` registered as `name`."""
    return importlib.import_module(check(name).module).ALGORITHM


def make_agent(cfg, obs_dim: int, act_dim: int, controllers, algo: str = "ddpgwb", *,
               task: str | None = None, image_shape=None, obs_scale=None, obs_features=None):
    """The agent of `algo` over an observation of `obs_dim` and K >= 1 base controllers.

    See `ddpgwb_jax.agent.core.AgentSpec` for the arguments after `algo`.
    """
    from ddpgwb_jax.agent.core import AgentSpec

    if not controllers:
        raise ValueError("an agent needs at least one base controller")
    if image_shape is not None:
        check_images(algo)
    spec = AgentSpec(obs_dim, act_dim, tuple(controllers), task, image_shape, obs_scale,
                     obs_features)
    return load(algo).make_agent(cfg, spec)
