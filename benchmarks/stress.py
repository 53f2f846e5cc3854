"""Physics stress test: many envs, random and noisy base-controller actions, with resets.

  python benchmarks/stress.py --envs 4096 --steps 250     # ~1e6 env steps per task and mode
  python benchmarks/stress.py --envs 16 --steps 200       # a small CPU run
  python benchmarks/stress.py --envs 8 --steps 90 --modes press --tasks stacking


For every task and each action source (uniform random in [-1, 1]; the default base controller
with N(0, 0.1) noise, as DDPGwB explores; and, only when asked for, `press`: the hand steered
over object 0 with its fingers closing and, once within 1 cm of it in xy, driven straight down
onto it, the worst case of a policy pressing an object into the table), `--envs` envs run
`--steps` steps, each env reset when its episode ends. Reported per task and mode: env steps,
NaN/Inf in the physics state or the observation, steps the env flagged unstable, objects through
the table (centre below the table top) or farther than 2 m from the robot base, the lowest
object centre, and the worst penetration of any contact. `lowest` says what held the lowest
object there: that step's observation (hand, fingers, both objects) and every contact deeper
than 1 mm, by geom name. Writes results/benchmarks/stress.json (card, date, command, git
revision).
"""

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments"))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax.controllers import make_controller  # noqa: E402
from ddpgwb_jax.envs import make_env  # noqa: E402
from ddpgwb_jax.names import TASK_NAMES  # noqa: E402
from ddpgwb_jax.obs_layout import EE_POS, FORCE, OBJ0_POS, OPENING  # noqa: E402

MODES = ("random", "base_noise")  # the default action sources
ALL_MODES = (*MODES, "press")
FAR = 2.0  # m from the robot base


def make_stress(task: str, num_envs: int, steps: int, mode: str):
    """Jitted `key -> dict of counts` for one task and action source."""
    env = make_env(task)
    base = make_controller(task, "default")

    def act(obs, key):
        if mode == "random":
            return jax.random.uniform(key, (5,), minval=-1.0, maxval=1.0)
        if mode == "press":
            err = obs[OBJ0_POS][:2] - obs[EE_POS][:2]
            down = jnp.where(jnp.linalg.norm(err) < 0.01, -1.0, 0.0)
            return jnp.concatenate([jnp.tanh(5.0 * err), down[None], jnp.array([0.0, -1.0])])
        a = base(obs) + 0.1 * jax.random.normal(key, (5,))
        return jnp.clip(a, -1.0, 1.0)

    def one_env(key):
        k_reset, k_run = jax.random.split(key)

        def body(carry, key):
            state, stats = carry
            k_act, k_reset = jax.random.split(key)
            nxt = env.step(state, act(state.obs, k_act))
            d = nxt.data
            bad = ~(jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
                    & jnp.all(jnp.isfinite(nxt.obs)))
            obj = d.xpos[env.ids.object_body]
            z = obj[:, 2]
            dist = d._impl.contact.dist
            depth = jnp.max(jnp.where(jnp.isfinite(dist), -dist, 0.0), initial=0.0)
            lower = jnp.min(z) < stats["lowest_object_z"]
            snap = snapshot(nxt)
            stats = {
                "nonfinite": stats["nonfinite"] + bad,
                "unstable": stats["unstable"] + nxt.unstable,
                "through_table": stats["through_table"] + jnp.any(z < 0.0),
                "beyond_2m": stats["beyond_2m"] + jnp.any(jnp.linalg.norm(obj, axis=-1) > FAR),
                "lowest_object_z": jnp.minimum(stats["lowest_object_z"], jnp.min(z)),
                "worst_penetration": jnp.maximum(stats["worst_penetration"], depth),
                "episodes": stats["episodes"] + (nxt.terminated | nxt.truncated),
                "lowest": jax.tree.map(lambda new, old: jnp.where(lower, new, old), snap,
                                       stats["lowest"]),
            }
            done = nxt.terminated | nxt.truncated
            fresh = env.reset(k_reset)
            state = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, nxt)
            return (state, stats), None

        zero = jnp.int32(0)
        # the snapshot's shapes, from a step that is traced but never run
        blank = jax.eval_shape(lambda k: env.step(env.reset(k), jnp.zeros(5)), k_reset)
        snap = jax.eval_shape(snapshot, blank)
        stats = {"lowest": jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), snap),
                 "nonfinite": zero, "unstable": zero, "through_table": zero, "beyond_2m": zero,
                 "lowest_object_z": jnp.float32(1.0), "worst_penetration": jnp.float32(0.0),
                 "episodes": zero}
        (_, stats), _ = jax.lax.scan(body, (env.reset(k_reset), stats),
                                     jax.random.split(k_run, steps))
        return stats

    def run(key):
        s = jax.vmap(one_env)(jax.random.split(key, num_envs))
        out = {k: jnp.sum(v) for k, v in s.items()
               if k not in ("lowest_object_z", "worst_penetration", "lowest")}
        out["lowest"] = jax.tree.map(lambda v: v[jnp.argmin(s["lowest_object_z"])], s["lowest"])
        out["lowest_object_z"] = jnp.min(s["lowest_object_z"])
        out["worst_penetration"] = jnp.max(s["worst_penetration"])
        return out

    return jax.jit(run), env


def normal_forces(d) -> jax.Array:
    """Each contact's normal force (N), 0 for an inactive one.

    The sum of its pyramid's rows of the constraint force: 2 (condim - 1) rows (1 for a
    frictionless contact).
    """
    c = d._impl.contact
    rows = jnp.where(c.dim > 1, 2 * (c.dim - 1), 1)
    i = jnp.arange(6)
    at = jnp.clip(c.efc_address[:, None] + i, 0, d._impl.efc_force.shape[0] - 1)
    take = (i < rows[:, None]) & (c.efc_address[:, None] >= 0)
    return jnp.sum(jnp.where(take, d._impl.efc_force[at], 0.0), axis=1)


def snapshot(state) -> dict:
    """What `describe` reads of a stepped env state."""
    d = state.data
    return {"obs": state.obs, "geom": d._impl.contact.geom, "dist": d._impl.contact.dist,
            "normal_force": normal_forces(d), "arm_force": d.actuator_force[:7]}


def describe(env, snap) -> dict:
    """The lowest step's snapshot in words.

    Observation entries, the arm's joint torques (N m) and the contacts deeper than 1 mm as
    [geom, geom, depth (mm), normal force (N)].
    """
    names = [env.mj_model.geom(i).name or f"geom{i}" for i in range(env.mj_model.ngeom)]
    obs = np.asarray(snap["obs"])
    contacts = [[names[int(g[0])], names[int(g[1])], round(-1000 * float(d), 1), round(float(f), 1)]
                for g, d, f in zip(np.asarray(snap["geom"]), np.asarray(snap["dist"]),
                                   np.asarray(snap["normal_force"]), strict=True)
                if np.isfinite(d) and d < -0.001]
    return {"hand_pos": obs[EE_POS].round(4).tolist(), "opening": round(float(obs[OPENING]), 4),
            "finger_force": round(float(obs[FORCE]), 3),
            "objects": obs[OBJ0_POS.start:].round(4).tolist(),
            "arm_torques": np.asarray(snap["arm_force"]).round(1).tolist(),
            "contacts_mm": sorted(contacts, key=lambda c: -c[2])}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, default=4096)
    p.add_argument("--steps", type=int, default=250)
    p.add_argument("--repeats", type=int, default=1, help="runs of --envs x --steps per cell")
    p.add_argument("--tasks", default=",".join(TASK_NAMES))
    p.add_argument("--modes", default=",".join(MODES), help="action sources, comma-separated")
    p.add_argument("--rigid-table", action="store_true",
                   help="a probe: stiff contacts with the table (experiments/grasp_probe.py's)")
    p.add_argument("--iterations", type=int, default=0,
                   help="a probe: the constraint solver's (and line search's) iterations "
                        "(0: the scenes')")
    p.add_argument("--out", default=str(ROOT / "results" / "benchmarks" / "stress.json"))
    args = p.parse_args()
    if args.iterations < 0:
        p.error(f"--iterations must be >= 0, got {args.iterations}")
    if args.rigid_table or args.iterations:
        import grasp_probe

        from ddpgwb_jax.envs import core
        core.load_model = grasp_probe._patched_loader(0.0, "", 0.0, iterations=args.iterations,
                                                      stiff_table=args.rigid_table)
    tasks = args.tasks.split(",")
    bad = [t for t in tasks if t not in TASK_NAMES]
    if bad:
        p.error(f"unknown task {bad[0]!r}; valid tasks: {', '.join(TASK_NAMES)}")
    modes = args.modes.split(",")
    if any(m not in ALL_MODES for m in modes):
        p.error(f"unknown action source in {args.modes!r}; valid: {', '.join(ALL_MODES)}")
    if jax.default_backend() == "cpu" and args.envs > 64:
        p.error("on the CPU keep --envs at most 64 (XLA:CPU stalls on larger MJX batches)")
    rows = []
    print("| task | actions | env steps | episodes | NaN/Inf | unstable | through table "
          "| beyond 2 m | lowest object z (m) | worst penetration (mm) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for task in tasks:
        for mode in modes:
            fn, env = make_stress(task, args.envs, args.steps, mode)
            total = None
            for r in range(args.repeats):
                raw = fn(jax.random.key(r))
                snap = raw.pop("lowest")
                out = {k: v.item() for k, v in raw.items()}
                if total is None or out["lowest_object_z"] < total["lowest_object_z"]:
                    lowest = describe(env, snap)  # the lowest step of all repeats so far
                if total is None:
                    total = out
                    continue
                for k, v in out.items():
                    total[k] = (min(total[k], v) if k == "lowest_object_z" else
                                max(total[k], v) if k == "worst_penetration" else total[k] + v)
            row = {"task": task, "actions": mode,
                   "env_steps": args.envs * args.steps * args.repeats, **total,
                   "lowest": lowest}
            rows.append(row)
            print(f"| {task} | {mode} | {row['env_steps']:,} | {row['episodes']:,} | "
                  f"{row['nonfinite']} | {row['unstable']} | {row['through_table']} | "
                  f"{row['beyond_2m']} | {row['lowest_object_z']:.4f} | "
                  f"{1000 * row['worst_penetration']:.1f} |", flush=True)
            # after every row, so that a run stopped early keeps the rows it finished
            done = len(rows) == len(tasks) * len(modes)
            doc = {**provenance.stamp(), "complete": done, "rigid_table": args.rigid_table,
                   "iterations": args.iterations or "scene", "rows": rows}
            Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
