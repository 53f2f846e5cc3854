"""How a base controller's episodes go wrong: the grasp, the release and the rim, step by step.

  python experiments/grasp_probe.py --task cup_cup --episodes 48             # noise-free
  python experiments/grasp_probe.py --task stacking --episodes 48 --noise 0.1
  python experiments/grasp_probe.py --task cup_cup --grip-force 3             # a weaker grip

Runs the task's controller (`--controller`, default `default`) for `--episodes` episodes of 100
steps, with N(0, noise) added to every action, records every step and reads off:

* outcome: success, failure (a cup tipped or an object left the table) or neither, whichever
  came first;
* of the failures, those where the first lean beyond 0.2 rad came while object 0 was held, and
  object 0's height and its xy distance from object 1's axis at that step;
* of the episodes that ended neither, those with object 0 still above 0.12 m (on a rim) and
  the peak finger force seen in them;
* the release delay: env steps from the first step the law starts opening while holding object
  0 raised 2 cm above its start (the gate) to the step the fingers let go;
* the release point: object 0's xy distance from object 1's axis and its height at that step
  (a cup that falls from there must be within the clearance, 4 mm a side, to drop in);
* the grasp: object 0's xy offset from the grasp point two steps after it first rose held, for
  the successes and the other episodes apart;
* throws: episodes in which object 0 moved more than `THROW` in one env step before the end;
* launches: episodes in which object 0 flew faster than `LAUNCH` at the end of an env step
  before the end (faster than a fall from any height the task lets go at), with their outcomes;
* lost holds: the first step of each episode at which a raised object 0 stops being held
  (finger force below 1) while the law was not opening and object 0 was more than `NEAR` (xy)
  from object 1: how often, whether the object then fell (`FELL` within 3 steps) or the force
  came back within 3 steps (a flicker), and the state just before (opening, finger target, the
  executed grip action, the force's last steps, object 0's offset from the grasp point, the
  grasp point's vertical speed), with the outcomes of those episodes;
* let-gos: from the first step at which the law opens while holding (the gate) to the first
  step after it not held for 3 steps in a row (the let-go): the steps between, how often the
  opening was broken off by a closing command (the hold flickering below 1 N, or object 0
  leaving the 2 cm gate), and object 0's height, xy distance from object 1 and tilt at the last
  held step, for the successes and the other episodes apart.

`--grip-force N` (the finger servo's force limit; also its gain, scaled from 20 N),
`--cone elliptic --impratio R`, `--sim-dt S` (the physics timestep), `--wall-mm T` (the blue
cup's collision walls T mm thick, grown outward from their inner faces), `--arm-force F` (the
arm servos' torque limits times F), `--iterations N`, `--ls-iterations L` and `--tolerance T`
(the constraint solver's; `--iterations` alone raises the line search's to N too) and
`--rigid-table` (stiff contacts with the table, `rigid_table`) and `--pad-gap G` (the pads G m
apart at opening 0, `iiwa.widen_pads`, as `pad_gap=` does) change the loaded scene for
the run, to show what a different grip or contact model
does; the defaults leave the scene as committed. `--open-to O` makes the controller's open law
steer to opening O instead of its 0.2 (a faster release, and for `base0` / `base1` a wider
reopening while reaching): a probe of how much the opening matters, not a controller of the
project. Writes `--out` (JSON with card, date,
command and git revision) and prints a summary.
"""

import argparse
import functools
import json
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax.controllers import controller_law, controller_params  # noqa: E402
from ddpgwb_jax.envs import core, iiwa, make_env  # noqa: E402
from ddpgwb_jax.envs.core import EnvConfig  # noqa: E402
from ddpgwb_jax.episode import run_episode  # noqa: E402
from ddpgwb_jax.names import CONTROLLER_VARIANTS, TASK_NAMES, check_pad_gap  # noqa: E402
from ddpgwb_jax.obs_layout import EE_POS, FORCE, OBJ0_POS, OBJ1_POS, OPENING  # noqa: E402

HORIZON = 100
LEAN = 0.2  # rad: a lean counted as the start of tipping
ON_RIM = 0.12  # m: object 0's centre above this at the step limit (not in a cup, not down)
RAISED = 0.02  # m: object 0 held this far above its start counts as raised (grasped, lifted)
GRIP_FORCE = 20.0  # N: the committed finger servo's squeeze
THROW = 0.05  # m in one env step (0.06 s): faster than any commanded motion (0.024 m a step)
OBJECT_WIDTH = iiwa.GRASPED_WIDTH  # m: every object the tasks grasp
LAUNCH = 2.5  # m/s: faster than a free fall of 0.3 m (2.4 m/s), higher than any release
NEAR = 0.03  # m: a loss of hold within this xy distance of object 1 is a placing, not a drop
FELL = 0.01  # m: object 0 this much lower 3 steps after the hold was lost: it fell


def _thick_walls(scene: str, config, wall: float) -> mujoco.MjModel:
    """The scene with the blue cup's collision walls `wall` m thick, grown outward.

    Their inner faces stay where the scene has them; compiled with the config's timestep and
    pad gap.
    """
    spec = mujoco.MjSpec.from_file(str(iiwa.SCENES_DIR / scene))
    h = wall / 2
    for side, sign in (("x", 1), ("x", -1), ("y", 1), ("y", -1)):
        g = spec.geom(f"blue_cup_{'p' if sign > 0 else 'n'}{side}")
        axis = 0 if side == "x" else 1
        size, pos = list(g.size), list(g.pos)
        inner = abs(pos[axis]) - size[axis]  # the wall's inner face, kept
        size[axis] = h
        pos[axis] = sign * (inner + h)
        if side == "x":  # the x walls also close the corners
            size[1] = inner + wall
        g.size, g.pos = size, pos
    m = spec.compile()
    m.opt.timestep = config.sim_dt
    return iiwa.widen_pads(m, config.pad_gap)


# A stiffer table for `--rigid-table`: its contacts' softness, made to dominate the mix with the
# object's (solmix) where MuJoCo combines two geoms' settings, and set on the explicit pairs of
# the cup scenes. A probe of how far an object pressed by the arm sinks into the table.
RIGID_SOLREF = (0.01, 1.0)
RIGID_SOLIMP = (0.99, 0.999, 0.001)


def rigid_table(m: mujoco.MjModel) -> mujoco.MjModel:
    """Makes every contact with the table geom stiff (in place); returns `m`."""
    t = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table")
    m.geom_solref[t] = RIGID_SOLREF
    m.geom_solimp[t, :3] = RIGID_SOLIMP
    m.geom_solmix[t] = 1000.0
    for i in range(m.npair):
        if t in (m.pair_geom1[i], m.pair_geom2[i]):
            m.pair_solref[i] = RIGID_SOLREF
            m.pair_solimp[i, :3] = RIGID_SOLIMP
    return m


def _patched_loader(grip_force: float, cone: str, impratio: float, wall: float = 0.0,
                    arm_force: float = 0.0, iterations: int = 0, tolerance: float = 0.0,
                    ls_iterations: int = 0, stiff_table: bool = False, pad_gap: float = 0.0):
    """`core.load_model` with the gripper, arm, friction and wall settings of this probe."""
    load = core.load_model

    def loader(scene, config):
        m = _thick_walls(scene, config, wall) if wall else load(scene, config)
        if iterations:  # the constraint solver's iterations (and its line search's)
            m.opt.iterations = iterations
            m.opt.ls_iterations = max(m.opt.ls_iterations, iterations)
        if ls_iterations:  # the line search's own, set after (and over) the rule above
            m.opt.ls_iterations = ls_iterations
        if stiff_table:
            rigid_table(m)
        if pad_gap:
            iiwa.widen_pads(m, pad_gap)
        if tolerance:  # the solver stops early once its improvement or gradient is below this
            m.opt.tolerance = tolerance
        if arm_force:  # the arm's joint servos' torque limits, scaled
            for name in iiwa.ARM_JOINTS:
                a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
                m.actuator_forcerange[a] *= arm_force
        if grip_force:
            a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "gripper")
            ratio = grip_force / GRIP_FORCE
            m.actuator_gainprm[a, 0] *= ratio
            m.actuator_biasprm[a, 1:3] *= ratio
            m.actuator_forcerange[a] *= ratio
        if cone == "elliptic":
            m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        if impratio:
            m.opt.impratio = impratio
        return m

    return loader


def record(task: str, controller: str, episodes: int, noise: float, seed: int,
           sim_dt: float = 0.0, open_to: float = 0.0) -> tuple[dict, float | None, dict]:
    """Runs `episodes` episodes; returns (their steps, env steps/s, the solver as loaded).

    The rate counts the batches after the first, compiling one; the solver settings are the
    loaded scene's constraint solver's.

    The steps hold the observation, leans, flags, actions and object 0's speed; the rate is
    None for a single batch. `sim_dt` > 0 replaces the env's physics timestep.
    """
    timestep = {"sim_dt": sim_dt} if sim_dt else {}
    env = make_env(task, EnvConfig(episode_length=HORIZON, **timestep))
    dof0 = int(env.ids.object_dof[0])
    params = controller_params(task, controller)
    if open_to:  # a probe of the opening the law steers to (not a controller of the project)
        params = params._replace(open_to=open_to)
    law = functools.partial(controller_law(params), params=params)

    def policy(obs, k):
        base = law(obs)
        return jnp.clip(base + noise * jax.random.normal(k, base.shape), -1.0, 1.0)

    grip_act = mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_ACTUATOR, "gripper")

    def emit(step):
        nxt = step.next
        lean = jax.vmap(iiwa.tilt)(nxt.data.xmat[env.ids.object_body].reshape(2, 9))
        return {"obs": nxt.obs, "lean": lean, "success": nxt.success,
                "failure": nxt.failure | nxt.off_table, "base": law(step.state.obs),
                "speed": jnp.linalg.norm(nxt.data.qvel[dof0:dof0 + 3]),
                "act": step.action, "grip_target": nxt.data.ctrl[grip_act]}

    def episode(key):
        k_reset, k_noise = jax.random.split(key)
        return run_episode(env, policy, k_reset, HORIZON,
                           xs=jax.random.split(k_noise, HORIZON), emit=emit)[2]

    run = jax.jit(jax.vmap(episode))
    keys = jax.random.split(jax.random.key(seed), episodes)
    chunk = 16
    parts, stepped, t0 = [], 0, 0.0
    for i in range(0, episodes, chunk):
        parts.append(jax.device_get(run(keys[i:i + chunk])))
        if i == 0:  # the first batch compiles; the rate counts the others
            t0 = time.perf_counter()
        else:
            stepped += len(keys[i:i + chunk]) * HORIZON
    rate = stepped / (time.perf_counter() - t0) if stepped else None
    opt = env.mj_model.opt
    solver = {"iterations": int(opt.iterations), "ls_iterations": int(opt.ls_iterations),
              "tolerance": float(opt.tolerance)}
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}, rate, solver


def _first(mask: np.ndarray) -> int:
    hits = np.flatnonzero(mask)
    return int(hits[0]) if len(hits) else -1


def _ending(tr: dict, i: int) -> tuple[int, str]:
    """Episode i's last step and how it ended: success, failure or neither, whichever first."""
    s, f = _first(tr["success"][i]), _first(tr["failure"][i])
    end = min(t for t in (s, f, HORIZON - 1) if t >= 0)
    kind = "success" if s == end and s >= 0 else "failure" if f == end and f >= 0 \
        else "neither"
    return end, kind


def analyse(tr: dict) -> dict:
    """The summary statistics of the module docstring."""
    obs, lean = tr["obs"], tr["lean"]
    held = obs[..., FORCE] >= 1.0
    obj0, obj1, ee = obs[..., OBJ0_POS], obs[..., OBJ1_POS], obs[..., EE_POS]
    axis_dist = np.linalg.norm(obj0[..., :2] - obj1[..., :2], axis=-1)
    out = {"episodes": len(obs), "success": 0, "failure": 0, "neither": 0}
    tip_held, tip_z, tip_dist = 0, [], []
    rim, rim_force, delays, thrown = 0, [], [], 0
    release_dist, release_z = [], []
    launched = {"success": 0, "failure": 0, "neither": 0}
    grasp = {"success": [], "other": []}
    for i in range(len(obs)):
        end, kind = _ending(tr, i)
        out[kind] += 1
        if kind == "failure":
            t = _first((lean[i, :end + 1] > LEAN).any(-1))
            t = end if t < 0 else t
            if held[i, t]:
                tip_held += 1
                tip_z.append(obj0[i, t, 2])
                tip_dist.append(axis_dist[i, t])
        if kind == "neither" and obj0[i, end, 2] > ON_RIM:
            rim += 1
            rim_force.append(obs[i, :end + 1, FORCE].max())
        jumps = np.linalg.norm(np.diff(obj0[i, :end + 1], axis=0), axis=-1)
        thrown += bool(np.any(jumps > THROW))
        if np.any(tr["speed"][i, :end + 1] > LAUNCH):
            launched[kind] += 1
        raised = held[i] & (obj0[i, :, 2] > obj0[i, 0, 2] + RAISED)
        # the gate: the law opens while holding object 0 raised above where it started
        gate = _first(raised & (tr["base"][i, :, 4] > 0))
        if gate >= 0:
            let_go = _first(~held[i, gate:])
            if let_go >= 0:
                delays.append(let_go)
                release_dist.append(axis_dist[i, gate + let_go])
                release_z.append(obj0[i, gate + let_go, 2])
        up = _first(raised)
        if up >= 0:
            t = min(up + 2, end)
            grasp["success" if kind == "success" else "other"].append(
                np.linalg.norm(ee[i, t, :2] - obj0[i, t, :2]))

    def med(x):
        return round(float(np.median(x)), 4) if len(x) else None

    out.update({
        "failures_tipping_while_held": tip_held,
        "object0_z_at_lean_median_m": med(tip_z),
        "object0_axis_distance_at_lean_m": [round(float(q), 4) for q in
                                            np.percentile(tip_dist, [10, 50, 90])]
        if tip_dist else None,
        "neither_on_rim": rim,
        "neither_on_rim_peak_force_median_n": med(rim_force),
        "release_delay_steps": {"median": med(delays), "min": int(min(delays)),
                                "max": int(max(delays)), "n": len(delays)} if delays else None,
        "release_axis_distance_m": [round(float(q), 4) for q in
                                    np.percentile(release_dist, [10, 50, 90])]
        if release_dist else None,
        "release_within_4mm": int(np.sum(np.array(release_dist) < 0.004)),
        "release_height_median_m": med(release_z),
        "thrown": thrown,
        "launched": {"episodes": sum(launched.values()), "by_outcome": launched},
        "grasp_offset_m": {k: {"median": med(v), "above_1cm": int(np.sum(np.array(v) > 0.01)),
                               "n": len(v)} for k, v in grasp.items()},
    })
    out["lost_holds"] = lost_holds(tr)
    out["let_gos"] = let_gos(tr)
    return out


def let_gos(tr: dict) -> dict:
    """The let-gos of the module docstring."""
    obs = tr["obs"]
    held = obs[..., FORCE] >= 1.0
    obj0, obj1 = obs[..., OBJ0_POS], obs[..., OBJ1_POS]
    axis_dist = np.linalg.norm(obj0[..., :2] - obj1[..., :2], axis=-1)
    # the law's grip command for the state reached at step t (tr["base"][t] is the command
    # for the state acted from, that is for obs[t - 1])
    grip = np.concatenate([tr["base"][:, 1:, 4], np.zeros_like(tr["base"][:, :1, 4])], axis=1)
    groups: dict[str, list] = {"success": [], "other": []}
    never = {"success": 0, "other": 0}
    for i in range(len(obs)):
        end, outcome = _ending(tr, i)
        kind = "success" if outcome == "success" else "other"
        opening = held[i] & (grip[i] > 0)
        gate = _first(opening[:end + 1])
        if gate < 0:
            continue
        free = ~held[i]
        let_go = next((t for t in range(gate + 1, end + 1) if free[t:t + 3].all()), -1)
        if let_go < 0:
            never[kind] += 1
            continue
        cmd = grip[i, gate:let_go] > 0  # opening commands, held or not
        broken = int(np.sum(cmd[:-1] & ~cmd[1:]))
        t = let_go - 1
        groups[kind].append((let_go - gate, broken, obj0[i, t, 2], axis_dist[i, t],
                             tr["lean"][i, t, 0]))

    def summary(rows, n_never):
        if not rows:
            return {"n": 0, "never_let_go": n_never}
        a = np.array(rows, dtype=np.float64)

        def pct(col):
            return [round(float(q), 4) for q in np.percentile(a[:, col], [10, 50, 90])]

        return {"n": len(rows), "never_let_go": n_never, "steps_p10_50_90": pct(0),
                "broken_off_mean": round(float(a[:, 1].mean()), 2),
                "object0_z_p10_50_90": pct(2), "axis_distance_p10_50_90": pct(3),
                "tilt_p10_50_90": pct(4)}

    return {k: summary(v, never[k]) for k, v in groups.items()}


def lost_holds(tr: dict) -> dict:
    """The lost holds of the module docstring (the first of each episode)."""
    obs = tr["obs"]
    held = obs[..., FORCE] >= 1.0
    obj0, obj1, ee = obs[..., OBJ0_POS], obs[..., OBJ1_POS], obs[..., EE_POS]
    axis_dist = np.linalg.norm(obj0[..., :2] - obj1[..., :2], axis=-1)
    rows = []
    for i in range(len(obs)):
        end, kind = _ending(tr, i)
        raised = held[i] & (obj0[i, :, 2] > obj0[i, 0, 2] + RAISED)
        lost = raised[:-1] & ~held[i, 1:] & (tr["base"][i, 1:, 4] <= 0) \
            & (axis_dist[i, :-1] > NEAR)
        t = _first(lost[:end])
        if t < 0:
            continue
        t += 1  # the first step not held; t - 1 the last held
        later = obj0[i, min(t + 3, HORIZON - 1), 2]
        rows.append({
            "outcome": kind, "step": t,
            "fell": bool(obj0[i, t - 1, 2] - later > FELL),
            "regained": bool(held[i, t:t + 3].any()),
            "opening": float(obs[i, t - 1, OPENING]),
            "grip_target": float(tr["grip_target"][i, t - 1]),
            "grip_action": float(tr["act"][i, t - 1, 4]),
            "force_last3": [round(float(x), 2) for x in obs[i, max(t - 3, 0):t, FORCE]],
            "offset_xy": float(np.linalg.norm(obj0[i, t - 1, :2] - ee[i, t - 1, :2])),
            "offset_z": float(obj0[i, t - 1, 2] - ee[i, t - 1, 2]),
            "ee_vz": float((ee[i, t - 1, 2] - ee[i, t - 2, 2]) / 0.06) if t >= 2 else 0.0,
            "object_z": float(obj0[i, t - 1, 2]),
        })

    def med(key, sub=None):
        v = [r[key] for r in (sub if sub is not None else rows)]
        return round(float(np.median(v)), 4) if v else None

    fell = [r for r in rows if r["fell"]]
    return {
        "episodes": len(rows),
        "by_outcome": {k: sum(r["outcome"] == k for r in rows)
                       for k in ("success", "failure", "neither")},
        "fell": len(fell), "regained_within_3": sum(r["regained"] for r in rows),
        "median": {k: med(k) for k in ("step", "opening", "grip_target", "grip_action",
                                       "offset_xy", "offset_z", "ee_vz", "object_z")},
        "median_of_falls": {k: med(k, fell) for k in ("opening", "grip_target", "offset_xy",
                                                      "offset_z", "ee_vz", "object_z")},
        "rows": rows,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="cup_cup", choices=TASK_NAMES)
    p.add_argument("--controller", default="default", choices=CONTROLLER_VARIANTS)
    p.add_argument("--episodes", type=int, default=48)
    p.add_argument("--noise", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--grip-force", type=float, default=0.0,
                   help=f"finger force limit in N (0: the scene's {GRIP_FORCE:g} N)")
    p.add_argument("--cone", default="", choices=["", "pyramidal", "elliptic"])
    p.add_argument("--impratio", type=float, default=0.0)
    p.add_argument("--sim-dt", type=float, default=0.0,
                   help="physics timestep in s (0: the env's 0.01)")
    p.add_argument("--iterations", type=int, default=0,
                   help="constraint solver iterations (0: the scene's)")
    p.add_argument("--ls-iterations", type=int, default=0,
                   help="the solver's line-search iterations (0: the scene's)")
    p.add_argument("--rigid-table", action="store_true",
                   help="stiff contacts with the table (RIGID_SOLREF, RIGID_SOLIMP)")
    p.add_argument("--arm-force", type=float, default=0.0,
                   help="scale of the arm servos' torque limits (0: the scene's)")
    p.add_argument("--wall-mm", type=float, default=0.0,
                   help="blue cup collision walls this thick, grown outward (0: the scene's 3)")
    p.add_argument("--tolerance", type=float, default=0.0,
                   help="constraint solver tolerance (0: the scene's, MuJoCo's 1e-8)")
    p.add_argument("--pad-gap", type=float, default=0.0,
                   help="pads this far apart (m) at opening 0, moved outward (0: the scene's, "
                        "touching); a probe of the finger geometry")
    p.add_argument("--open-to", type=float, default=0.0,
                   help="the opening the controller's open law steers to (0: its own, 0.2); "
                        "a probe of how much the release's speed matters")
    p.add_argument("--out", default="")
    args = p.parse_args(argv)
    if args.episodes < 1 or min(args.noise, args.grip_force, args.impratio, args.sim_dt,
                                args.wall_mm, args.arm_force, args.iterations,
                                args.tolerance, args.ls_iterations) < 0 \
            or not 0 <= args.open_to <= 0.4:
        p.error("--episodes must be positive; --noise, --grip-force, --impratio, --sim-dt, "
                "--wall-mm, --arm-force, --iterations, --ls-iterations, --tolerance >= 0; "
                "--open-to in [0, 0.4]")
    try:
        check_pad_gap(args.pad_gap)
    except ValueError as e:
        p.error(f"--pad-gap: {e}")
    if args.open_to and args.controller == "precise":
        p.error("--open-to changes the reference law's opening: default, base0 or base1")
    if args.wall_mm and args.task == "stacking":
        p.error("--wall-mm changes the blue cup: a cup task only (block_cup, cup_cup)")
    out = Path(args.out) if args.out else None
    if out is not None and not out.parent.is_dir():
        p.error(f"output folder {out.parent} does not exist")
    core.load_model = _patched_loader(args.grip_force, args.cone, args.impratio,
                                      args.wall_mm / 1000, args.arm_force, args.iterations,
                                      args.tolerance, args.ls_iterations, args.rigid_table,
                                      args.pad_gap)
    try:
        tr, rate, solver = record(args.task, args.controller, args.episodes, args.noise, args.seed,
                          args.sim_dt, args.open_to)
        res = analyse(tr)
        # env steps per second after the first batch of 16 episodes (which compiles), every
        # episode stepped to the horizon: this machine's cost of the scene as loaded
        res["env_steps_per_s"] = None if rate is None else round(rate, 1)
    except ValueError as e:  # a timestep that does not divide the control substep
        p.error(str(e))
    doc = {**provenance.stamp(shlex.join(["python", "experiments/grasp_probe.py",
                                          *(argv if argv is not None else sys.argv[1:])])),
           "task": args.task, "controller": args.controller, "noise": args.noise,
           "grip_force_n": args.grip_force or GRIP_FORCE, "cone": args.cone or "scene",
           "impratio": args.impratio or "scene", "sim_dt": args.sim_dt or "env",
           "wall_mm": args.wall_mm or "scene", "arm_force_scale": args.arm_force or 1.0,
           # the solver as loaded (the scene's own, or this probe's --iterations / --tolerance)
           "iterations": solver["iterations"], "ls_iterations": solver["ls_iterations"],
           "tolerance": solver["tolerance"], "rigid_table": args.rigid_table,
           "open_to": args.open_to or "controller", "pad_gap_m": args.pad_gap,
           **res}
    print(json.dumps(res, indent=1))
    if out is not None:
        out.write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
