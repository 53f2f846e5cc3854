"""A short batched rollout of a task, printed as a table.

  python -m ddpgwb_jax.rollout task=stacking policy=default num_envs=4 steps=100 seed=0

`policy` is a base controller (default, base0, base1) or `random`. Shows that a task's env
builds, compiles and steps, and what happened to the hand and the objects.
"""

from ddpgwb_jax import _xla

_xla.configure()

import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from ddpgwb_jax import tasks  # noqa: E402
from ddpgwb_jax.cli import HELP_WORDS, guarded, parse_overrides  # noqa: E402
from ddpgwb_jax.names import CONTROLLER_VARIANTS  # noqa: E402
from ddpgwb_jax.obs_layout import OBJ0_POS, OBJ1_POS  # noqa: E402


@dataclasses.dataclass(frozen=True)
class RolloutConfig:
    """Settings of the demo rollout."""

    task: str = "stacking"  # one of the registered tasks
    policy: str = "default"  # a base controller (default, base0, base1, precise) or "random"
    num_envs: int = 4  # envs stepped in parallel (vmap)
    steps: int = 100  # control steps (0.06 s each)
    seed: int = 0  # PRNG seed for resets and actions


def parse_args(argv: list[str]) -> RolloutConfig:
    """Parses `key=value` arguments against RolloutConfig; raises ValueError naming valid ones."""
    cfg = parse_overrides(RolloutConfig, argv)
    tasks.check(cfg.task)
    if cfg.policy not in (*CONTROLLER_VARIANTS, "random"):
        valid = ", ".join((*CONTROLLER_VARIANTS, "random"))
        raise ValueError(f"unknown policy {cfg.policy!r}; valid policies: {valid}")
    if cfg.num_envs < 1 or cfg.steps < 1:
        raise ValueError("num_envs and steps must be positive integers")
    return cfg


def run(cfg: RolloutConfig) -> dict:
    """Runs the rollout on device; returns host arrays of the first and last observations."""
    import jax

    from ddpgwb_jax.controllers import make_controller
    from ddpgwb_jax.envs import make_env
    from ddpgwb_jax.episode import run_episode

    env = make_env(cfg.task)
    controller = None if cfg.policy == "random" else make_controller(cfg.task, cfg.policy)

    def policy(obs, random_action):
        return random_action if controller is None else controller(obs)

    def one(reset_key, acts):
        # the tally's step limit is never reached: an episode ends only when the env ends it
        state, tally, _ = run_episode(env, policy, reset_key, cfg.steps, xs=acts,
                                      step_limit=cfg.steps + 1)
        return state.obs, tally.success, tally.steps, tally.done

    def rollout(key):
        key_reset, key_act = jax.random.split(key)
        reset_keys = jax.random.split(key_reset, cfg.num_envs)
        acts = jax.random.uniform(key_act, (cfg.steps, cfg.num_envs, 5), minval=-1, maxval=1)
        last, success, steps, done = jax.vmap(one, in_axes=(0, 1))(reset_keys, acts)
        return jax.vmap(env.reset)(reset_keys).obs, last, success, steps, done

    fn = jax.jit(rollout)
    t0 = time.perf_counter()
    compiled = fn.lower(jax.random.key(cfg.seed)).compile()
    t1 = time.perf_counter()
    out = jax.block_until_ready(compiled(jax.random.key(cfg.seed)))
    t2 = time.perf_counter()
    first, last, success, steps, ended = map(np.asarray, out)
    return dict(first=first, last=last, success=success, steps=steps, ended=ended,
                compile_s=t1 - t0, run_s=t2 - t1)


def _main(argv: list[str]) -> int:
    if any(a in HELP_WORDS for a in argv):
        print((__doc__ or "").strip())
        return 0
    cfg = parse_args(argv)
    r = run(cfg)
    import jax

    n = cfg.num_envs * cfg.steps
    print(f"{cfg.task}: {cfg.num_envs} envs x {cfg.steps} steps of policy {cfg.policy} on "
          f"{jax.devices()[0].platform}; compile {r['compile_s']:.1f} s, "
          f"{n / r['run_s']:,.0f} env-steps/s")
    print("env | hand xyz start -> end | object0 moved (m) | object1 moved (m) | success | steps")
    for i in range(cfg.num_envs):
        first, last = r["first"][i], r["last"][i]
        moved = [np.linalg.norm(last[s] - first[s]) for s in (OBJ0_POS, OBJ1_POS)]
        print(f"{i:3d} | {np.round(first[:3], 3)} -> {np.round(last[:3], 3)} | {moved[0]:.3f} | "
              f"{moved[1]:.3f} | {bool(r['success'][i])} | {int(r['steps'][i])}")
    print(f"success {r['success'].mean():.0%} of {cfg.num_envs} episodes "
          "(the last state is where each env stood after all steps; episodes are not reset)")
    return 0


main = guarded(_main, "rollout")


if __name__ == "__main__":
    sys.exit(main())
