"""A batched ray caster for our primitive-only scenes, in pure JAX.

Every pixel of every camera casts one primary ray against every visible geom (planes, boxes,
cylinders, capsules, spheres: all our scenes are made of these), keeps the nearest hit and shades it
with the scene's own lights (Lambert: ambient + headlight + directional lights, no shadows or
specular). It runs from an `mjx.Data` (geom and camera poses), inside `jit` and `vmap`, on GPU and
CPU, and needs no OpenGL.

Cost per image is pixels x geoms ray tests of a few dozen flops each, all elementwise and fused by
XLA; only the winning geom's normal and colour are computed per pixel.
"""

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ddpgwb_jax._mjx import mjx

PLANE, SPHERE, CAPSULE, CYLINDER, BOX = (
    int(mujoco.mjtGeom.mjGEOM_PLANE),
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER),
    int(mujoco.mjtGeom.mjGEOM_BOX),
)
SUPPORTED = (PLANE, SPHERE, CAPSULE, CYLINDER, BOX)
VISIBLE_GROUPS = (0, 1, 2)  # what MuJoCo's viewer and Renderer draw by default
BACKGROUND = (0.0, 0.0, 0.0)  # colour where a ray hits nothing (MuJoCo's default skybox-free look)
_BIG = 1e6


class Camera(NamedTuple):
    """A camera fixed in the world: its position and its rays' world directions."""

    pos: np.ndarray  # [3]
    rays: np.ndarray  # [H*W, 3] unit world directions through the pixel centres, row-major


class Renderer(NamedTuple):
    """Pure rendering functions bound to one model, camera set and resolution.

    render(data) -> uint8 [num_cameras, height, width, 3]
    segment(data) -> int32 [num_cameras, height, width]: geom id per pixel, -1 for background
    """

    render: object
    segment: object
    cameras: tuple[str, ...]
    height: int
    width: int


def camera_rays(fovy_deg: float, height: int, width: int) -> np.ndarray:
    """Unit ray directions through pixel centres of a pinhole camera (MuJoCo's convention)."""
    half = np.tan(np.deg2rad(fovy_deg) / 2.0)
    u = ((np.arange(width) + 0.5) / width * 2.0 - 1.0) * half * width / height
    v = (1.0 - (np.arange(height) + 0.5) / height * 2.0) * half
    uu, vv = np.meshgrid(u, v)
    rays = np.stack([uu, vv, -np.ones_like(uu)], axis=-1).reshape(-1, 3)
    return (rays / np.linalg.norm(rays, axis=-1, keepdims=True)).astype(np.float32)


# ------------------------------------------------------------------ intersections (local frames)
# Each takes ray origins / directions in the geoms' local frames, [..., G, 3], and sizes [G, 3],
# and returns the distance to the first hit in front of the origin, or _BIG where there is none.


def _first_positive(*ts: jax.Array) -> jax.Array:
    t = jnp.full_like(ts[0], _BIG)
    for ti in ts:
        t = jnp.where((ti > 1e-6) & (ti < t), ti, t)
    return t


def _hit_plane(o, d, size):
    t = -o[..., 2] / jnp.where(jnp.abs(d[..., 2]) > 1e-9, d[..., 2], 1e-9)
    x, y = o[..., 0] + t * d[..., 0], o[..., 1] + t * d[..., 1]
    inside = ((size[:, 0] <= 0) | (jnp.abs(x) <= size[:, 0])) & (
        (size[:, 1] <= 0) | (jnp.abs(y) <= size[:, 1]))
    return jnp.where(inside & (d[..., 2] < 0) & (t > 1e-6), t, _BIG)  # drawn from above only


def _hit_box(o, d, size):
    inv = 1.0 / jnp.where(jnp.abs(d) > 1e-9, d, 1e-9)
    t1, t2 = (-size - o) * inv, (size - o) * inv
    t_near = jnp.max(jnp.minimum(t1, t2), axis=-1)
    t_far = jnp.min(jnp.maximum(t1, t2), axis=-1)
    hit = (t_far >= t_near) & (t_far > 1e-6)
    return jnp.where(hit, jnp.where(t_near > 1e-6, t_near, t_far), _BIG)


def _hit_sphere_at(o, d, r, cz):
    oz = o[..., 2] - cz
    b = o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1] + oz * d[..., 2]
    c = o[..., 0] ** 2 + o[..., 1] ** 2 + oz ** 2 - r ** 2
    disc = b * b - c
    s = jnp.sqrt(jnp.maximum(disc, 0.0))
    return jnp.where(disc >= 0, _first_positive(-b - s, -b + s), _BIG)


def _hit_tube(o, d, r, h):
    """The side of a z-aligned cylinder of radius r between z = -h and z = h."""
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1]
    c = o[..., 0] ** 2 + o[..., 1] ** 2 - r ** 2
    a_safe = jnp.maximum(a, 1e-12)
    disc = b * b - a * c
    s = jnp.sqrt(jnp.maximum(disc, 0.0))
    t_a, t_b = (-b - s) / a_safe, (-b + s) / a_safe
    ok_a = jnp.abs(o[..., 2] + t_a * d[..., 2]) <= h
    ok_b = jnp.abs(o[..., 2] + t_b * d[..., 2]) <= h
    t = _first_positive(jnp.where(ok_a, t_a, -1.0), jnp.where(ok_b, t_b, -1.0))
    return jnp.where((disc >= 0) & (a > 1e-12), t, _BIG)


def _hit_cylinder(o, d, size):
    r, h = size[:, 0], size[:, 1]
    dz = jnp.where(jnp.abs(d[..., 2]) > 1e-9, d[..., 2], 1e-9)
    caps = []
    for zc in (-h, h):
        t = (zc - o[..., 2]) / dz
        x, y = o[..., 0] + t * d[..., 0], o[..., 1] + t * d[..., 1]
        caps.append(jnp.where(x * x + y * y <= r * r, t, -1.0))
    return _first_positive(_hit_tube(o, d, r, h), *caps)


def _hit_capsule(o, d, size):
    r, h = size[:, 0], size[:, 1]
    return _first_positive(_hit_tube(o, d, r, h), _hit_sphere_at(o, d, r, -h),
                           _hit_sphere_at(o, d, r, h))


def _hit_sphere(o, d, size):
    return _hit_sphere_at(o, d, size[:, 0], 0.0)


_HIT = {PLANE: _hit_plane, SPHERE: _hit_sphere, CAPSULE: _hit_capsule, CYLINDER: _hit_cylinder,
        BOX: _hit_box}


def _local_normal(p: jax.Array, gtype: jax.Array, size: jax.Array) -> jax.Array:
    """Outward normal at local hit points p [N, 3] of geoms of type gtype [N], size [N, 3]."""
    z = jnp.zeros_like(p[:, 0])
    plane = jnp.stack([z, z, jnp.ones_like(z)], -1)
    sphere = p
    zc = jnp.clip(p[:, 2], -size[:, 1], size[:, 1])
    capsule = p - jnp.stack([z, z, zc], -1)
    on_cap = jnp.abs(p[:, 2]) >= size[:, 1] - 1e-5
    cylinder = jnp.where(on_cap[:, None], jnp.stack([z, z, jnp.sign(p[:, 2])], -1),
                         jnp.stack([p[:, 0], p[:, 1], z], -1))
    scaled = jnp.abs(p) / jnp.maximum(size, 1e-9)
    axis = jnp.argmax(scaled, axis=-1)
    box = jax.nn.one_hot(axis, 3) * jnp.sign(jnp.take_along_axis(p, axis[:, None], -1))
    g = gtype[:, None]
    n = jnp.select([g == PLANE, g == SPHERE, g == CAPSULE, g == CYLINDER],
                   [plane, sphere, capsule, cylinder], box)
    return n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-9)


# ------------------------------------------------------------------------------------ renderer


class _Scene(NamedTuple):
    """What a renderer needs of a model, read once on the host (numpy arrays and numbers)."""

    cams: list  # Camera per rendered view
    groups: dict  # geom type -> ids of the visible geoms of that type
    order: np.ndarray  # geom ids in the concatenated hit order
    gtype: np.ndarray  # per entry of `order`: type, size, colour
    gsize: np.ndarray
    grgb: np.ndarray
    ambient: float
    head_diffuse: float
    lights: list  # (light id, diffuse, directional) of the active lights
    light_dir: np.ndarray  # [nlight, 3] fixed directions and positions
    light_pos: np.ndarray


def _check_fixed(model: mujoco.MjModel, cameras: tuple[str, ...], names: list[str]) -> None:
    """Raises ValueError for an unknown camera, or a camera or light that moves with a body."""
    unknown = [c for c in cameras if c not in names]
    if unknown:
        raise ValueError(f"unknown camera {unknown[0]!r}; the model has {names}")

    def fixed(body_id, mode) -> bool:
        """In the world body and in fixed mode: a camera or light that never moves."""
        return body_id == 0 and int(mode) == int(mujoco.mjtCamLight.mjCAMLIGHT_FIXED)

    moving = [c for c in cameras
              if not fixed(model.cam_bodyid[names.index(c)], model.cam_mode[names.index(c)])]
    if moving:
        raise ValueError(f"camera {moving[0]!r} is not fixed in the world body")
    # MJX data holds no light poses, so every light must be fixed too
    moving = [i for i in range(model.nlight) if model.light_active[i]
              and not fixed(model.light_bodyid[i], model.light_mode[i])]
    if moving:
        raise ValueError(f"light {model.light(moving[0]).name!r} is not fixed in the world "
                         "body; the renderer supports fixed lights only")


def _static_scene(model: mujoco.MjModel, cameras: tuple[str, ...], height: int,
                  width: int) -> _Scene:
    """The cameras' rays, the visible geoms by type and the fixed lights of a model."""
    names = [model.camera(i).name for i in range(model.ncam)]
    _check_fixed(model, cameras, names)
    pose = mujoco.MjData(model)
    mujoco.mj_kinematics(model, pose)
    mujoco.mj_camlight(model, pose)
    cams = []
    for c in cameras:
        i = names.index(c)
        rot = pose.cam_xmat[i].reshape(3, 3)
        rays = camera_rays(float(model.cam_fovy[i]), height, width) @ rot.T
        cams.append(Camera(pose.cam_xpos[i].astype(np.float32), rays.astype(np.float32)))
    visible = [g for g in range(model.ngeom)
               if model.geom_rgba[g, 3] > 0 and model.geom_group[g] in VISIBLE_GROUPS
               and int(model.geom_type[g]) in SUPPORTED]
    groups = {t: np.array([g for g in visible if int(model.geom_type[g]) == t], np.int32)
              for t in SUPPORTED}
    groups = {t: ids for t, ids in groups.items() if ids.size}
    order = np.concatenate(list(groups.values()))
    head = model.vis.headlight
    ambient = float(np.asarray(head.ambient).mean()) * float(bool(head.active)) + float(
        model.light_ambient.mean(axis=-1).sum() if model.nlight else 0.0)
    head_diffuse = float(np.asarray(head.diffuse).mean()) * float(bool(head.active))
    # directional lights shine along their (fixed) direction, the others from their position
    lights = [(i, float(model.light_diffuse[i].mean()),
               int(model.light_type[i]) == int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL))
              for i in range(model.nlight) if model.light_active[i]]
    return _Scene(cams, groups, order, model.geom_type[order].astype(np.int32),
                  model.geom_size[order].astype(np.float32),
                  model.geom_rgba[order, :3].astype(np.float32), ambient, head_diffuse, lights,
                  np.asarray(pose.light_xdir, np.float32),
                  np.asarray(pose.light_xpos, np.float32))


def make_renderer(model: mujoco.MjModel, cameras: tuple[str, ...] = ("left", "right"),
                  height: int = 128, width: int = 128) -> Renderer:
    """Builds the pure render / segment functions for a model's named cameras.

    Args:
      model: the MuJoCo model (static data: geom types, sizes, colours, cameras, lights).
      cameras: camera names, in the order of the output's first axis.
      height: image height in pixels.
      width: image width in pixels.

    Returns:
      A Renderer whose functions take one `mjx.Data` (vmap them for a batch).

    Raises:
      ValueError: unknown camera name, a non-positive resolution, or a camera or light that
        moves with a body.
    """
    if height < 1 or width < 1:
        raise ValueError(f"image size must be positive, got {height}x{width}")
    sc = _static_scene(model, cameras, height, width)
    groups, order, cams = sc.groups, sc.order, sc.cams
    gtype, gsize, grgb = (jnp.asarray(x) for x in (sc.gtype, sc.gsize, sc.grgb))

    def cast(data: mjx.Data, cam: Camera) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Nearest hit distance [P], its index into `order` [P], and world ray directions [P,3]."""
        origin, dirs = jnp.asarray(cam.pos), jnp.asarray(cam.rays)
        ts = []
        for t, ids in groups.items():
            pos, rot = data.geom_xpos[ids], data.geom_xmat[ids].reshape(-1, 3, 3)
            o_local = jnp.einsum("gi,gij->gj", origin - pos, rot)  # [G, 3]
            d_local = jnp.einsum("pi,gij->pgj", dirs, rot)  # [P, G, 3]
            ts.append(_HIT[t](o_local[None], d_local, jnp.asarray(model.geom_size[ids])))
        t_all = jnp.concatenate(ts, axis=-1)
        return jnp.min(t_all, axis=-1), jnp.argmin(t_all, axis=-1), dirs

    def shade(data: mjx.Data, cam: Camera) -> jax.Array:
        t, k, dirs = cast(data, cam)
        origin = jnp.asarray(cam.pos)
        geom = jnp.asarray(order)[k]
        rot = data.geom_xmat[geom].reshape(-1, 3, 3)
        p_world = origin + t[:, None] * dirs
        p_local = jnp.einsum("pi,pij->pj", p_world - data.geom_xpos[geom], rot)
        normal = jnp.einsum("pij,pj->pi", rot, _local_normal(p_local, gtype[k], gsize[k]))
        normal = jnp.where(jnp.sum(normal * dirs, -1, keepdims=True) > 0, -normal, normal)
        light = sc.ambient + sc.head_diffuse * jnp.maximum(-jnp.sum(normal * dirs, -1), 0.0)
        for i, diffuse, is_dir in sc.lights:
            to_light = (-jnp.asarray(sc.light_dir[i]) if is_dir
                        else jnp.asarray(sc.light_pos[i]) - p_world)
            to_light = to_light / jnp.linalg.norm(to_light, axis=-1, keepdims=True)
            light = light + diffuse * jnp.maximum(jnp.sum(normal * to_light, -1), 0.0)
        rgb = jnp.clip(grgb[k] * light[:, None], 0.0, 1.0)
        rgb = jnp.where((t < _BIG)[:, None], rgb, jnp.asarray(BACKGROUND))
        return (rgb * 255.0 + 0.5).astype(jnp.uint8).reshape(height, width, 3)

    def render(data: mjx.Data) -> jax.Array:
        return jnp.stack([shade(data, cam) for cam in cams])

    def segment(data: mjx.Data) -> jax.Array:
        out = []
        for cam in cams:
            t, k, _ = cast(data, cam)
            out.append(jnp.where(t < _BIG, jnp.asarray(order)[k], -1).reshape(height, width))
        return jnp.stack(out)

    return Renderer(render=render, segment=segment, cameras=tuple(cameras), height=height,
                    width=width)


def pose_renderers(renderer: Renderer, mjx_model) -> tuple[Callable, Callable]:
    """Frames as a pure function of the joint positions: `(render_state, render_qpos)`.

    `render_state(data)` recomputes the poses from `data.qpos` (`mjx.kinematics`) before it
    renders, so a state's frames are exactly `render_qpos(data.qpos)`: a replay buffer can keep
    the qpos of its frames and render them again (a checkpoint without frames). After
    `mjx.step` a state's stored poses are those of the qpos before the step's integration; the
    recomputed ones are those of its qpos, what the observation reports.
    """
    template = mjx.make_data(mjx_model)

    def render_state(data: mjx.Data) -> jax.Array:
        return renderer.render(mjx.kinematics(mjx_model, data))

    def render_qpos(qpos: jax.Array) -> jax.Array:
        return render_state(template.replace(qpos=qpos))

    return render_state, render_qpos
