"""Profile of every base controller, with and without the exploration noise, and why it fails.

  python experiments/base_controllers.py --episodes 1000

For each task and controller (default, base0, base1, precise) and each noise level (sigma 0 and
0.1: Gaussian noise added to every action, then clipped, as the reference training loop does to
base actions): success rate, misbehaviour rate (a cup tipped or an object left the table), mean
steps of the successful episodes, and the reason each failed episode failed, read off its last
state:

* tipped: a cup tipped over (or an object left the table);
* never grasped: object 0 never rose 2 cm above its resting height;
* time-out: still held (finger force >= 1) when the step limit came;
* misplaced: let go within 3 cm (xy) of object 1, but not in or on it;
* dropped: let go farther than 3 cm from object 1.

Writes results/base_controllers.json (card, date, command, git revision) and prints a table.
`--policy RUN_DIR` profiles a finished training run's actors instead (one row per seed, on the
run's task, noise-free unless `--noise` says otherwise): where a learned policy still fails.
"""

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax.controllers import controller_law, controller_params  # noqa: E402
from ddpgwb_jax.envs import make_env  # noqa: E402
from ddpgwb_jax.envs.core import EnvConfig  # noqa: E402
from ddpgwb_jax.evaluation import chunk_size  # noqa: E402
from ddpgwb_jax.names import CONTROLLER_VARIANTS, TASK_NAMES, check_pad_gap  # noqa: E402
from ddpgwb_jax.obs_layout import FORCE, OBJ0_POS, OBJ1_POS  # noqa: E402

REASONS = ("tipped", "never_grasped", "time_out", "misplaced", "dropped")
LIFTED_DZ = 0.02  # object 0 this far above its resting height counts as picked up
NEAR_TARGET = 0.03  # a release within this xy distance of object 1 is "misplaced", not "dropped"


class Outcome(NamedTuple):
    """One episode's record at its end."""

    success: jax.Array
    failed: jax.Array  # a cup tipped or an object left the table
    lifted: jax.Array  # object 0 was picked up at some step
    held: jax.Array  # finger force >= 1 at the end
    dist: jax.Array  # object 0 to object 1, xy, at the end
    steps: jax.Array


def make_profile(task: str, horizon: int, episodes: int, law):
    """Jitted `(key, params, sigma, step_limit) -> Outcome [episodes]` for one law.

    The law is `(obs, params) -> action`: a controller's, or a trained actor's.
    """
    env = make_env(task, EnvConfig(episode_length=horizon))
    rest = env.spec.object_z[0]
    chunk = chunk_size(episodes, None)

    def episode(reset_key, noise_key, params, sigma, step_limit):
        def body(carry, key):
            state, done, lifted, out = carry
            action = law(state.obs, params)
            action = jnp.clip(action + sigma * jax.random.normal(key, action.shape), -1.0, 1.0)
            nxt = env.step(state, action)
            live = ~done
            lifted = lifted | (live & (nxt.obs[OBJ0_POS][2] > rest + LIFTED_DZ))
            end = live & (nxt.terminated | nxt.truncated | (nxt.t >= step_limit))
            now = Outcome(success=nxt.success, failed=nxt.failure | nxt.off_table, lifted=lifted,
                          held=nxt.obs[FORCE] >= 1.0,
                          dist=jnp.linalg.norm(nxt.obs[OBJ0_POS][:2] - nxt.obs[OBJ1_POS][:2]),
                          steps=nxt.t)
            out = jax.tree.map(lambda n, o: jnp.where(end, n, o), now, out)
            return (nxt, done | end, lifted, out), None

        no = jnp.bool_(False)
        blank = Outcome(no, no, no, no, jnp.float32(0.0), jnp.int32(0))
        start = (env.reset(reset_key), no, no, blank)
        (_, _, _, out), _ = jax.lax.scan(body, start, jax.random.split(noise_key, horizon))
        return out

    def run(key, params, sigma, step_limit):
        k_reset, k_noise = jax.random.split(key)
        keys = (jax.random.split(k_reset, episodes), jax.random.split(k_noise, episodes))
        return jax.lax.map(lambda k: episode(*k, params, sigma, step_limit), keys,
                           batch_size=chunk)

    return jax.jit(run)


def classify(out: Outcome) -> dict:
    """Success, misbehaviour, mean steps of successes and failure reasons of a batch."""
    o = jax.tree.map(np.asarray, out)
    ok, failed = o.success, ~o.success & o.failed
    rest = ~ok & ~failed
    never = rest & ~o.lifted
    rest &= o.lifted
    time_out = rest & o.held
    rest &= ~o.held
    misplaced = rest & (o.dist < NEAR_TARGET)
    dropped = rest & ~(o.dist < NEAR_TARGET)
    n = len(ok)
    reasons = dict(zip(REASONS, (failed, never, time_out, misplaced, dropped), strict=True))
    return {"episodes": n, "success_rate": float(ok.mean()),
            "misbehaviour_rate": float(o.failed.mean()),
            "mean_steps": float(o.steps[ok].mean()) if ok.any() else None,
            "failures": {k: round(float(v.mean()), 4) for k, v in reasons.items()}}


def _provenance(args_list: list[str]) -> dict:
    return provenance.stamp(shlex.join(["python", "experiments/base_controllers.py",
                                        *args_list]))


def profile_run(args, parser) -> int:
    """Rows of a finished run's actors, one per seed (`--policy`)."""
    from ddpgwb_jax.policies import load_policy

    try:
        sigmas = [float(x) for x in args.noise.split(",")]
        first = load_policy(args.policy, 0)
    except (ValueError, FileNotFoundError) as e:
        parser.error(str(e))
    cfg = first.cfg
    if first.image:
        parser.error("--policy takes a state-policy run")
    rows = []
    # the actor's parameters are traced: every seed shares one compile
    fn = make_profile(cfg.task, cfg.episode_length, args.episodes,
                      lambda obs, params: first.apply(params, obs))
    for k in range(cfg.seeds):
        params = load_policy(args.policy, k).params
        for sigma in sigmas:
            res = classify(fn(jax.random.key(args.seed), params, jnp.float32(sigma),
                              cfg.episode_length))
            rows.append({"task": cfg.task, "policy": f"seed {cfg.seed + k}", "sigma": sigma, **res})
            print(f"{cfg.task} seed {cfg.seed + k} sigma {sigma:g}: "
                  f"{100 * res['success_rate']:.1f}% success; failures "
                  + ", ".join(f"{r} {100 * v:.1f}%" for r, v in res["failures"].items()),
                  flush=True)
    out = Path(args.out)
    doc = {**_provenance(sys.argv[1:]), "run": args.policy, "episodes": args.episodes,
           "rows": rows}
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--tasks", default=",".join(TASK_NAMES))
    p.add_argument("--controllers", default=",".join(CONTROLLER_VARIANTS))
    p.add_argument("--noise", default="0,0.1", help="noise std levels, comma-separated")
    p.add_argument("--length", type=int, default=100, help="step limit of every row")
    p.add_argument("--ensemble-length", type=int, default=140,
                   help="extra rows of base0/base1 on cup_cup at this limit (0: none)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", default="", metavar="RUN_DIR",
                   help="profile this finished run's actors (every seed) instead of controllers")
    p.add_argument("--ls-iterations", type=int, default=0,
                   help="a probe: the constraint solver's line-search iterations (0: the "
                        "scenes'); needs an --out other than the profile's own file")
    p.add_argument("--iterations", type=int, default=0,
                   help="a probe: the solver's iterations (and its line search's, unless "
                        "--ls-iterations; 0: the scenes'); likewise")
    p.add_argument("--rigid-table", action="store_true",
                   help="a probe: stiff contacts with the table (grasp_probe.rigid_table)")
    p.add_argument("--pad-gap", type=float, default=0.0,
                   help="a probe: the finger pads this far apart (m) when closed "
                        "(iiwa.widen_pads, as pad_gap=)")
    p.add_argument("--out", default=str(ROOT / "results" / "base_controllers.json"))
    args = p.parse_args(argv)
    if min(args.ls_iterations, args.iterations) < 0:
        p.error("--ls-iterations and --iterations must be >= 0")
    try:
        check_pad_gap(args.pad_gap)
    except ValueError as e:
        p.error(f"--pad-gap: {e}")
    probe = bool(args.ls_iterations or args.iterations or args.rigid_table or args.pad_gap)
    if probe and Path(args.out).resolve().parent == ROOT / "results":
        # plot.py reads every results/base_controllers*.json as a profile of the scenes
        p.error("--ls-iterations, --iterations, --rigid-table and --pad-gap profile another "
                "scene: write "
                "it outside results/ itself, e.g. --out results/probes/<folder>/<name>.json")
    if probe:  # the grasp probe's loader, with the solver, table and pad settings only
        import grasp_probe

        from ddpgwb_jax.envs import core
        core.load_model = grasp_probe._patched_loader(
            0.0, "", 0.0, iterations=args.iterations, ls_iterations=args.ls_iterations,
            stiff_table=args.rigid_table, pad_gap=args.pad_gap)
    tasks = args.tasks.split(",")
    controllers = args.controllers.split(",")
    if args.policy:
        return profile_run(args, p)
    try:
        sigmas = [float(x) for x in args.noise.split(",")]
        for t in tasks:
            for c in controllers:
                controller_params(t, c)
    except ValueError as e:
        p.error(str(e))
    if args.episodes < 1 or args.length < 1:
        p.error("--episodes and --length must be positive")
    out_path = Path(args.out)
    if not out_path.parent.is_dir():
        p.error(f"output folder {out_path.parent} does not exist")
    rows = []
    print("| task | controller | step limit | noise | success | misbehaviour | mean steps | "
          + " | ".join(REASONS) + " |")
    print("|---" * (7 + len(REASONS)) + "|")
    for task in tasks:
        horizon = max(args.length, args.ensemble_length if task == "cup_cup" else 0)
        profiles = {}
        for c in controllers:
            params = controller_params(task, c)
            law = controller_law(params)
            if law not in profiles:  # one compile per law and task; numbers are traced
                profiles[law] = make_profile(task, horizon, args.episodes, law)
            limits = [args.length]
            if task == "cup_cup" and c in ("base0", "base1") and args.ensemble_length:
                limits.append(args.ensemble_length)
            traced = type(params)(*(jnp.float32(x) for x in params))
            for limit in limits:
                for sigma in sigmas:
                    res = classify(profiles[law](jax.random.key(args.seed), traced,
                                                 jnp.float32(sigma), limit))
                    rows.append({"task": task, "controller": c, "episode_length": limit,
                                 "sigma": sigma, **res})
                    steps = "-" if res["mean_steps"] is None else f"{res['mean_steps']:.1f}"
                    print(f"| {task} | {c} | {limit} | {sigma:g} | "
                          f"{100 * res['success_rate']:.1f}% | "
                          f"{100 * res['misbehaviour_rate']:.1f}% | {steps} | "
                          + " | ".join(f"{100 * res['failures'][r]:.1f}%" for r in REASONS)
                          + " |", flush=True)
    doc = {**_provenance(sys.argv[1:] if argv is None else argv), "episodes": args.episodes,
           "ls_iterations": args.ls_iterations or "scene", "iterations": args.iterations or "scene",
           "rigid_table": args.rigid_table, "pad_gap_m": args.pad_gap, "rows": rows}
    out_path.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
