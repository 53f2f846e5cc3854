"""Compiled-once rollout helpers shared by the env tests (one compile per task and shape)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ddpgwb_jax.envs import Env, make_env

BATCH = 4
HORIZON = 40


@functools.cache
def env_and_fns(task: str):
    """Returns (env, reset[B keys], rollout[B states, B x T actions]) jitted for one task."""
    env = make_env(task)

    def rollout(state, actions):
        def body(s, a):
            s = env.step(s, a)
            return s, (s.obs, s.data.site_xpos[env.ids.grasp_site])

        return jax.lax.scan(body, state, actions)

    reset = jax.jit(jax.vmap(env.reset))
    batched = jax.jit(jax.vmap(rollout))
    return env, reset, batched


def place_object0(env: Env, state, xyz) -> object:
    """Moves object 0 (batched state) to `xyz` [B, 3] upright and object 1 out of the way."""
    ids = env.ids
    a0, a1 = int(ids.object_qpos[0]), int(ids.object_qpos[1])
    n = state.obs.shape[0]
    pose0 = jnp.concatenate([jnp.asarray(xyz), jnp.tile(jnp.array([1.0, 0, 0, 0]), (n, 1))], 1)
    far = jnp.tile(jnp.array([0.42, 0.15, env.spec.object_z[1]]), (n, 1))
    qpos = state.data.qpos.at[:, a0 : a0 + 7].set(pose0).at[:, a1 : a1 + 3].set(far)
    # No forward pass needed: the next env step recomputes kinematics and contacts from qpos
    # before it integrates (the arm's own pose, which IK reads first, is unchanged).
    return state.replace(data=state.data.replace(qpos=qpos))


def actions(*segments) -> np.ndarray:
    """[HORIZON, 5] actions from (count, action) segments, padded with the last action."""
    rows = [np.asarray(a, np.float32) for n, a in segments for _ in range(n)]
    rows += [rows[-1]] * (HORIZON - len(rows))
    return np.stack(rows[:HORIZON])
