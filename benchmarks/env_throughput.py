"""Env-steps/s of the MJX task envs against MuJoCo C (and, on CPU, PyBullet's KUKA).

One env step is a full 0.06 s control period: 3 x (target update, IK solve, 2 physics steps).

  python benchmarks/env_throughput.py --part gpu   # MJX at 1..16384 envs + MuJoCo C on all cores
  python benchmarks/env_throughput.py --part cpu   # MuJoCo C on one core + PyBullet KUKA, one core

The GPU part writes results/benchmarks/env_throughput.json, the CPU part
results/benchmarks/env_throughput_cpu.json; both print a markdown table.
"""

import argparse
import datetime
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import rollout as mj_rollout  # noqa: E402

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax.distributed import card  # noqa: E402
from ddpgwb_jax.envs import TASKS, core, make_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NUM_ENVS = (1, 256, 1024, 4096, 16384)


def mjx_steps_per_s(task: str, num_envs: int, horizon: int, repeats: int = 2,
                    observe=None) -> float:
    """Times `horizon` batched env steps with random actions, compile excluded.

    `observe(data) -> array`, when given, runs on every env after every step (vmapped) and its
    result is reduced and kept, so that it cannot be optimised away (e.g. a renderer).
    """
    env = make_env(task)

    def run(key):
        key_reset, key_act = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(key_reset, num_envs))

        def body(carry, _):
            s, k = carry
            k, k_a = jax.random.split(k)
            a = jax.random.uniform(k_a, (num_envs, 5), minval=-1.0, maxval=1.0)
            s = jax.vmap(env.step)(s, a)
            seen = s.obs.sum() if observe is None else jax.vmap(observe)(s.data).mean(
                dtype=jax.numpy.float32)
            return (s, k), seen

        _, seen = jax.lax.scan(body, (state, key_act), None, length=horizon)
        return seen

    fn = jax.jit(run)
    jax.block_until_ready(fn(jax.random.key(0)))  # compile + warm-up
    best = float("inf")
    for i in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(jax.random.key(i + 1)))
        best = min(best, time.perf_counter() - t0)
    return num_envs * horizon / best


def mujoco_c_steps_per_s(task: str, nthread: int, num_envs: int, env_steps: int) -> float:
    """The same scene under MuJoCo C (`mujoco.rollout`), physics only, in env steps/s.

    Controls are the reset posture plus noise; C has no IK in the loop, so this figure is an
    upper bound for a C env.
    """
    env = make_env(task)
    m = env.mj_model
    n_phys = env.config.ctrl_substeps * env.config.physics_steps
    d = mujoco.MjData(m)
    state0 = jax.device_get(env.reset(jax.random.key(0)).data)
    d.qpos[:] = np.asarray(state0.qpos)
    d.ctrl[:] = np.asarray(state0.ctrl)
    mujoco.mj_forward(m, d)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, s, spec)
    nstep = env_steps * n_phys
    init = np.tile(s, (num_envs, 1))
    rng = np.random.default_rng(0)
    ctrl = np.asarray(state0.ctrl)[None, None] + 0.05 * rng.standard_normal((num_envs, nstep, m.nu))
    datas = [mujoco.MjData(m) for _ in range(max(nthread, 1))]
    with mj_rollout.Rollout(nthread=nthread) as r:
        r.rollout(m, datas, init, ctrl[:, :10])  # warm-up
        t0 = time.perf_counter()
        r.rollout(m, datas, init, ctrl)
        dt = time.perf_counter() - t0
    return num_envs * env_steps / dt


def pybullet_kuka_steps_per_s(env_steps: int = 2000) -> float:
    """PyBullet's KUKA + gripper with two cubes, stepped as the reference env: IK, 3 substeps."""
    import pybullet as p
    import pybullet_data

    cid = p.connect(p.DIRECT)
    p.setAdditionalSearchPath(pybullet_data.getDataPath())
    p.setGravity(0, 0, -10)
    p.setTimeStep(0.02)
    p.loadURDF("plane.urdf", [0, 0, -0.65])
    p.loadURDF("table/table.urdf", [0.5, 0, -0.65], [0, 0, 0, 1])
    kuka = p.loadSDF("kuka_iiwa/kuka_with_gripper2.sdf")[0]
    p.resetBasePositionAndOrientation(kuka, [-0.1, 0, 0.07], [0, 0, 0, 1])
    for xy in ((0.55, 0.1), (0.6, -0.1)):
        p.loadURDF("cube_small.urdf", [xy[0], xy[1], 0.0])
    n_j = p.getNumJoints(kuka)
    down = p.getQuaternionFromEuler([0, -np.pi, 0])
    rng = np.random.default_rng(0)
    target = np.array([0.55, 0.0, 0.3])

    def env_step(a):
        nonlocal target
        for _ in range(3):
            target = np.clip(target + 0.008 * a[:3], [0.35, -0.2, 0.25], [0.75, 0.2, 0.65])
            q = p.calculateInverseKinematics(kuka, 6, target.tolist(), down)
            for j in range(7):
                p.setJointMotorControl2(kuka, j, p.POSITION_CONTROL, q[j], force=200, maxVelocity=1)
            for j in (8, 11):
                p.setJointMotorControl2(kuka, j, p.POSITION_CONTROL, 0.2, force=2.5)
            p.stepSimulation()

    for _ in range(20):
        env_step(rng.uniform(-1, 1, 5))
    t0 = time.perf_counter()
    for _ in range(env_steps):
        env_step(rng.uniform(-1, 1, 5))
    dt = time.perf_counter() - t0
    p.disconnect(cid)
    assert n_j > 11
    return env_steps / dt


def meta(command: str) -> dict:
    return {
        "date": datetime.date.today().isoformat(),
        "command": command,
        "host": platform.node(),
        "cpu_count": os.cpu_count(),
        "git_revision": provenance.git_revision(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("gpu", "cpu"), required=True)
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--num-envs", default=",".join(map(str, NUM_ENVS)))
    parser.add_argument("--ls-iterations", type=int, default=0,
                        help="override the scenes' line-search iterations (0: as committed); "
                             "a probe of the solver's cost, written to env_throughput_ls<N>.json")
    parser.add_argument("--skip-c", action="store_true", help="leave out the MuJoCo C column")
    args = parser.parse_args()
    if args.ls_iterations < 0:
        parser.error(f"--ls-iterations must be >= 0, got {args.ls_iterations}")
    if args.ls_iterations:  # the grasp probe's loader, with the line search's count only
        sys.path.insert(0, str(ROOT / "experiments"))
        import grasp_probe
        core.load_model = grasp_probe._patched_loader(0.0, "", 0.0,
                                                      ls_iterations=args.ls_iterations)
    tasks = args.tasks.split(",")
    command = "python benchmarks/env_throughput.py " + " ".join(sys.argv[1:])
    (ROOT / "results").mkdir(exist_ok=True)
    if args.part == "gpu":
        out = {"card": card(), **meta(command), "tasks": {}}
        sizes = [int(n) for n in args.num_envs.split(",")]
        print("| task | " + " | ".join(f"MJX {n}" for n in sizes) + " | MuJoCo C all cores |")
        print("|---" * (len(sizes) + 2) + "|")
        for task in tasks:
            row = {}
            for n in sizes:
                row[n] = mjx_steps_per_s(task, n, horizon=200 if n == 1 else 50)
                print(f"  {task} MJX {n}: {row[n]:,.0f} env-steps/s", flush=True)
            c_all = (None if args.skip_c else
                     mujoco_c_steps_per_s(task, os.cpu_count(), 4 * os.cpu_count(), 200))
            out["tasks"][task] = {"mjx": row, "mujoco_c_all_cores": c_all}
            print(f"| {task} | " + " | ".join(f"{v:,.0f}" for v in row.values())
                  + (" | - |" if c_all is None else f" | {c_all:,.0f} |"), flush=True)
        out["ls_iterations"] = args.ls_iterations or "scene"
        name = f"env_throughput_ls{args.ls_iterations}" if args.ls_iterations else "env_throughput"
        path = ROOT / "results" / "benchmarks" / f"{name}.json"
    else:
        out = {"card": "CPU", "cpu": platform.processor() or platform.machine(),
               **meta(command), "tasks": {}}
        for task in tasks:
            out["tasks"][task] = {"mujoco_c_one_core": mujoco_c_steps_per_s(task, 0, 1, 2000)}
            print(f"| {task} | MuJoCo C, 1 core | {out['tasks'][task]['mujoco_c_one_core']:,.0f} |")
        out["pybullet_kuka_two_cubes_one_core"] = pybullet_kuka_steps_per_s()
        rate = out["pybullet_kuka_two_cubes_one_core"]
        print(f"| PyBullet KUKA + 2 cubes | 1 core | {rate:,.0f} |")
        path = ROOT / "results" / "benchmarks" / "env_throughput_cpu.json"
    if path.exists():  # runs per task accumulate in one file when the card is the same
        old = json.loads(path.read_text())
        if old.get("card") == out["card"]:
            out["tasks"] = {**old["tasks"], **out["tasks"]}
            if old.get("command") != command:
                out["command"] = f"{old['command']} && {command}"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
