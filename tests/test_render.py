"""The ray caster: shapes, determinism, batching, pixels that follow the objects, MuJoCo parity."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from ddpgwb_jax import render
from ddpgwb_jax.envs import make_env

pytestmark = pytest.mark.slow  # MJX physics, rendering or compiles: minutes on a CPU

ROOT = Path(__file__).resolve().parents[1]
SIZE = 48


@pytest.fixture(scope="module")
def scene():
    env = make_env("stacking")
    r = render.make_renderer(env.mj_model, height=SIZE, width=SIZE)
    state = env.reset_to(jnp.array([[0.5, 0.05], [0.62, -0.08]]), jnp.array([0.3, -0.2]))
    return env, r, state, jax.jit(r.render), jax.jit(r.segment)


def _mask(env, seg, obj):
    body_of = np.asarray(env.mj_model.geom_bodyid)
    return (seg >= 0) & (body_of[np.maximum(seg, 0)] == env.ids.object_body[obj])


def test_shapes_dtypes_and_determinism(scene):
    _, r, state, render_fn, segment_fn = scene
    img, seg = render_fn(state.data), segment_fn(state.data)
    assert img.shape == (2, SIZE, SIZE, 3) and img.dtype == jnp.uint8
    assert seg.shape == (2, SIZE, SIZE) and seg.dtype == jnp.int32
    np.testing.assert_array_equal(np.asarray(img), np.asarray(render_fn(state.data)))
    assert r.cameras == ("left", "right")
    assert int(np.asarray(img).std()) > 5  # not a blank image


def test_both_objects_visible_in_both_views(scene):
    env, _, state, _, segment_fn = scene
    seg = np.asarray(segment_fn(state.data))
    for v in range(2):
        for obj in range(2):
            assert _mask(env, seg[v], obj).sum() >= 10


def test_moving_a_cube_moves_its_pixels(scene):
    env, _, state, _, segment_fn = scene
    moved = env.reset_to(jnp.array([[0.5, 0.15], [0.62, -0.08]]), jnp.array([0.3, -0.2]))
    before, after = np.asarray(segment_fn(state.data)), np.asarray(segment_fn(moved.data))
    cols = np.arange(SIZE)[None, :]
    # the left camera looks along +y with x to the right of the image: +y moves the cube up the
    # image (away from the camera); the right camera looks along -y, so it moves down.
    rows = np.arange(SIZE)[:, None]
    for v, sign in ((0, -1), (1, 1)):
        m0, m1 = _mask(env, before[v], 0), _mask(env, after[v], 0)
        dr = (rows * m1).sum() / m1.sum() - (rows * m0).sum() / m0.sum()
        dc = (cols * m1).sum() / m1.sum() - (cols * m0).sum() / m0.sum()
        assert sign * dr > 2 and abs(dc) < abs(dr)
        # the other cube did not move
        np.testing.assert_array_equal(_mask(env, before[v], 1), _mask(env, after[v], 1))


def test_vmap_matches_single(scene):
    env, r, state, render_fn, _ = scene
    other = env.reset_to(jnp.array([[0.45, -0.1], [0.66, 0.1]]), jnp.array([0.0, 0.5]))
    batch = jax.tree.map(lambda a, b: jnp.stack([a, b]), state.data, other.data)
    imgs = jax.jit(jax.vmap(r.render))(batch)
    np.testing.assert_array_equal(np.asarray(imgs[0]), np.asarray(render_fn(state.data)))
    np.testing.assert_array_equal(np.asarray(imgs[1]), np.asarray(render_fn(other.data)))


def test_bad_arguments():
    env = make_env("stacking")
    with pytest.raises(ValueError, match="unknown camera 'top'"):
        render.make_renderer(env.mj_model, cameras=("top",))
    with pytest.raises(ValueError, match="image size"):
        render.make_renderer(env.mj_model, height=0)


def test_object_masks_match_mujoco_renderer(tmp_path):
    """Per object and view, IoU >= 0.9 against MuJoCo's OpenGL segmentation (EGL)."""
    out = tmp_path / "parity.json"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "render_parity.py"),
                           "--tasks", "stacking,cup_cup", "--episodes", "1", "--size", "64",
                           "--out", str(out)], env=env, capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(out.read_text())
    assert result["compared"] >= 8
    assert result["min_iou"] >= 0.9


def _lit_scene(light_in_body: bool, mode: str = "fixed"):
    target = 'target="box"' if mode == "targetbody" else ""
    light = (f'<light name="lamp" pos="0 0 0.5" directional="false" diffuse="0.8 0.8 0.8" '
             f'mode="{mode}" {target}/>')
    return mujoco.MjModel.from_xml_string(f"""
<mujoco>
  <visual><headlight active="0"/></visual>
  <worldbody>
    <camera name="top" pos="0 0 1" xyaxes="1 0 0 0 1 0"/>
    <geom type="plane" size="1 1 0.01" rgba="0.8 0.8 0.8 1"/>
    {'' if light_in_body else light}
    <body name="box" pos="0.3 0 0.05">
      <freejoint/>
      <geom type="box" size="0.05 0.05 0.05" rgba="1 0 0 1"/>
      {light if light_in_body else ''}
    </body>
  </worldbody>
</mujoco>""")


def test_point_light_in_the_world_shades_by_distance_and_moving_lights_are_refused():
    model = _lit_scene(light_in_body=False)
    r = render.make_renderer(model, height=16, width=16, cameras=("top",))
    data = mjx.kinematics(mjx.put_model(model), mjx.make_data(model))
    img = np.asarray(jax.jit(r.render)(data))[0].astype(int)
    floor = img[:, :, 1]  # the green channel: the floor only (the red box has none)
    assert floor[8, 8] > floor[0, 0] > 0  # brighter right under the lamp than in the corner
    with pytest.raises(ValueError, match="not fixed in the world body"):
        render.make_renderer(_lit_scene(light_in_body=True), height=16, width=16, cameras=("top",))
    # in the world, aimed at the box
    with pytest.raises(ValueError, match="not fixed in the world body"):
        render.make_renderer(_lit_scene(light_in_body=False, mode="targetbody"), height=16,
                             width=16, cameras=("top",))
