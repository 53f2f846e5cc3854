"""Object masks of our ray caster against MuJoCo's own OpenGL renderer, per object and view.

States come from base-controller episodes (so the hand approaches, grasps and carries the
objects). An object's mask is the set of pixels whose nearest geom belongs to the object's body;
MuJoCo's mask comes from its segmentation rendering at the same resolution. Needs an OpenGL
context (EGL; set MUJOCO_GL=egl, the default here).

  python benchmarks/render_parity.py --tasks stacking,block_cup,cup_cup --episodes 2 \
      --out results/benchmarks/render_parity.json
"""

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()  # fast XLA:CPU flags, before jax is imported

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ddpgwb_jax import names, render  # noqa: E402
from ddpgwb_jax._mjx import mjx  # noqa: E402
from ddpgwb_jax.controllers import make_controller  # noqa: E402
from ddpgwb_jax.envs import make_env  # noqa: E402

MIN_PIXELS = 20  # an object smaller than this in MuJoCo's view is not compared


def episode_qpos(env, controller, key, length):
    """qpos [length + 1, nq] of one base-controller episode (step 0 is the reset state)."""

    def body(state, _):
        state = env.step(state, controller(state.obs))
        return state, state.data.qpos

    state = env.reset(key)
    _, qpos = jax.lax.scan(body, state, None, length=length)
    return jnp.concatenate([state.data.qpos[None], qpos])


def compare(task: str, episodes: int, size: int, steps=(0, 25, 50)) -> list[dict]:
    env = make_env(task)
    m = env.mj_model
    ours = render.make_renderer(m, height=size, width=size)
    segment = jax.jit(ours.segment)
    gl = mujoco.Renderer(m, size, size)
    gl.enable_segmentation_rendering()
    body_of = np.asarray(m.geom_bodyid)
    run = jax.jit(lambda k: episode_qpos(env, make_controller(task), k, max(steps)))
    rows = []
    for ep in range(episodes):
        qpos = np.asarray(run(jax.random.key(ep)))
        for t in steps:
            # Both renderers draw the same kinematics: MuJoCo's forward pass at this qpos.
            d = mujoco.MjData(m)
            d.qpos[:] = qpos[t]
            mujoco.mj_forward(m, d)
            seg = np.asarray(segment(mjx.put_data(m, d)))
            for v, cam in enumerate(ours.cameras):
                gl.update_scene(d, cam)
                ref = gl.render()
                ref_geom = np.where(ref[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), ref[..., 0], -1)
                for i, body in enumerate(env.ids.object_body):
                    a = (seg[v] >= 0) & (body_of[np.maximum(seg[v], 0)] == body)
                    b = (ref_geom >= 0) & (body_of[np.maximum(ref_geom, 0)] == body)
                    rows.append({"task": task, "episode": ep, "step": t, "view": cam, "object": i,
                                 "pixels_ours": int(a.sum()), "pixels_mujoco": int(b.sum()),
                                 "iou": float((a & b).sum() / max((a | b).sum(), 1))})
    gl.close()
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default=",".join(names.TASK_NAMES))
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--out", default="")
    args = p.parse_args()
    rows = [r for t in args.tasks.split(",") for r in compare(t, args.episodes, args.size)]
    compared = [r for r in rows if r["pixels_mujoco"] >= MIN_PIXELS]
    print(f"{'task':10s} {'view':6s} obj  min IoU  mean IoU  compared")
    for task in dict.fromkeys(r["task"] for r in rows):
        for view in dict.fromkeys(r["view"] for r in rows):
            for i in (0, 1):
                sel = [r["iou"] for r in compared
                       if (r["task"], r["view"], r["object"]) == (task, view, i)]
                if sel:
                    print(f"{task:10s} {view:6s} {i:3d}  {min(sel):7.3f}  {np.mean(sel):8.3f}  "
                          f"{len(sel):8d}")
    summary = {"min_iou": min(r["iou"] for r in compared), "compared": len(compared),
               "min_pixels": MIN_PIXELS, "size": args.size, "rows": rows}
    print(f"min IoU over {len(compared)} object masks: {summary['min_iou']:.3f}")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
