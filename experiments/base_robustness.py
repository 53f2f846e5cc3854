"""How a base controller copes when some of its steps are replaced by other actions.

  python experiments/base_robustness.py --task stacking --episodes 128

With probability p per step the executed action is not the controller's but (a) uniform in
(-1, 1)^5, or (b) the controller's with the gripper commanded fully open. This is what Mixed
Q-control does to the base controller whenever the critic prefers an untrained actor's action,
so it bounds how much an early, poor critic can cost the training episodes. (c) A constant
offset r along one action axis (x, y or z) added to every step's action, then clipped: what a
residual policy that has settled on a steady correction does to the controller. (d) Gaussian
noise of standard deviation sigma added to every step's action, then clipped: the executed
action of Mixed Q-control while epsilon is near 1 (the paper's exploration noise is 0.1). Writes
results/probes/base_robustness_<task>[_<controller>].json and prints a table: success rate and mean
steps of the successful episodes and misbehaviour rate (a cup tipped), for the step limit of the
task (100) and a longer one. `--variants` repeats the noise rows for controllers whose template
numbers differ from the task's default ones (e.g. `--variants 'release_tol=0.01;align_tol=0.02'`).
`--controller base0` (or base1) starts from the ensemble's controller instead of the default:
every row and variant then uses its numbers.
"""

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax.controllers import controller_law, controller_params  # noqa: E402
from ddpgwb_jax.envs import make_env  # noqa: E402
from ddpgwb_jax.envs.core import EnvConfig  # noqa: E402
from ddpgwb_jax.evaluation import evaluate, summarize  # noqa: E402
from ddpgwb_jax.names import check_pad_gap  # noqa: E402


def make_rollout(task: str, max_length: int, episodes: int, law, pad_gap: float = 0.0):
    """A jitted rollout of a controller law under one perturbation.

    Returns:
      (key, p, open_only, step_limit, offset, sigma, params) -> EvalMetrics of `episodes`
      episodes of the controller `law` with numbers `params`.
    """
    env = make_env(task, EnvConfig(episode_length=max_length, pad_gap=pad_gap))

    def rollout(key, p, open_only, step_limit, offset, sigma, params):
        def policy(obs):
            return law(obs, params)

        def perturbed(obs, k):
            k_mix, k_action = jax.random.split(k)
            # Its own stream, so the rows without noise draw exactly what they did before.
            noise = sigma * jax.random.normal(jax.random.fold_in(k, 1), (5,))
            action = jnp.clip(policy(obs) + offset + noise, -1.0, 1.0)
            other = jnp.where(open_only, action.at[4].set(1.0),
                              jax.random.uniform(k_action, (5,), minval=-1.0, maxval=1.0))
            return jnp.where(jax.random.uniform(k_mix) < p, other, action)

        key_reset, key_policy = jax.random.split(key)
        return evaluate(perturbed, env, key_reset, episodes, step_limit=step_limit,
                        policy_key=key_policy)

    return jax.jit(rollout)  # every perturbation and controller number is traced: one compile


def parse_variant(text: str, default):
    """'release_tol=0.01,align_tol=0.02' -> (the overrides, the controller's numbers)."""
    overrides = {}
    for item in filter(None, text.split(",")):
        key, sep, value = item.partition("=")
        if not sep or key not in type(default)._fields:
            raise ValueError(f"bad controller override {item!r}; expected key=number with key in "
                             f"{', '.join(type(default)._fields)}")
        try:
            overrides[key] = float(value)
        except ValueError:
            raise ValueError(f"bad value {value!r} for {key}: expected a number") from None
    return overrides, default._replace(**overrides)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="stacking")
    p.add_argument("--episodes", type=int, default=128)
    p.add_argument("--probs", default="0,0.02,0.05,0.1,0.2")
    p.add_argument("--lengths", default="100,200", help="step limits to try")
    p.add_argument("--offsets", default="0.02,0.05,0.1",
                   help="constant offsets r added along x, y and z in turn (step limit: the first)")
    p.add_argument("--noise", default="0.05,0.1,0.2",
                   help="Gaussian noise std added to every action, at every step limit")
    p.add_argument("--variants", default="",
                   help="';'-separated controller variants (key=number,...) for the noise rows")
    p.add_argument("--controller", default="default",
                   help="the controller whose numbers every row starts from")
    p.add_argument("--pad-gap", type=float, default=0.0, metavar="M",
                   help="the closed finger pads' distance (the env's pad_gap; default 0, touching)")
    p.add_argument("--out", default="")
    args = p.parse_args()
    try:
        check_pad_gap(args.pad_gap)
        default = controller_params(args.task, args.controller)
        variants = [parse_variant(v, default) for v in args.variants.split(";") if v]
    except ValueError as e:
        p.error(str(e))
    probs = [float(x) for x in args.probs.split(",")]
    lengths = [int(x) for x in args.lengths.split(",")]
    offsets = [float(x) for x in args.offsets.split(",")] if args.offsets else []
    sigmas = [float(x) for x in args.noise.split(",")] if args.noise else []
    rollout = make_rollout(args.task, max(lengths), args.episodes, controller_law(default),
                           args.pad_gap)
    rows = []
    print("| perturbation | p, r or sigma | step limit | success | mean steps (successes) "
          "| misbehaviour |")
    print("|---|---|---|---|---|---|")

    def row(kind, length, p=0.0, open_only=False, r=0.0, axis=0, sigma=0.0, variant=None):
        """One row: replaced steps (p, open_only), an offset r on one axis, or noise.

        `variant` is (overrides, numbers) of a controller other than the default.
        """
        offset = jnp.zeros(5).at[axis].set(r)
        overrides, params = variant or ({}, default)
        params = type(params)(*(jnp.float32(x) for x in params))
        res = summarize(rollout(jax.random.key(0), p, open_only, length, offset, sigma, params))
        size = ({"r": r} if r else {"sigma": sigma} if sigma or kind == "gaussian noise"
                else {"p": p})
        rows.append({"perturbation": kind, **size, "episode_length": length,
                     **({"controller": overrides} if overrides else {}),
                     "success_rate": res["success_rate"], "mean_steps": res["mean_steps"],
                     "misbehaviour_rate": res["misbehaviour_rate"]})
        name = kind + "".join(f", {k}={v:g}" for k, v in overrides.items())
        print(f"| {name} | {r or sigma or p} | {length} | {100 * res['success_rate']:.1f}% | "
              f"{res['mean_steps']:.1f} | {100 * res['misbehaviour_rate']:.1f}% |", flush=True)

    for length in lengths:
        for open_only in (False, True):
            for prob in probs:
                kind = "gripper opened" if open_only else "uniform random action"
                row(kind, length, p=prob, open_only=open_only)
    for axis, name in enumerate("xyz"):
        for r in offsets:
            row(f"offset along {name}", lengths[0], r=r, axis=axis)
    for length in lengths:
        for sigma in sigmas:
            row("gaussian noise", length, sigma=sigma)
    for variant in variants:  # the variant without noise first, then with each sigma
        for length in lengths:
            for sigma in [0.0, *sigmas]:
                row("gaussian noise", length, sigma=sigma, variant=variant)
    doc = {**provenance.stamp(), "task": args.task, "controller": args.controller,
           "episodes": args.episodes, "pad_gap": args.pad_gap,
           "rows": rows}
    suffix = "" if args.controller == "default" else f"_{args.controller}"
    out = (Path(args.out) if args.out
           else ROOT / "results" / "probes" / f"base_robustness_{args.task}{suffix}.json")
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
