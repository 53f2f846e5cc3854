"""Image policies: frame buffer bookkeeping, spatial-softmax keypoints, image actor, train step."""

import dataclasses
import json

import flax.linen
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ddpgwb_jax import config
from ddpgwb_jax.agent.networks import ImageActor, spatial_softmax
from ddpgwb_jax.frame_buffer import last_capacity_for, make_frame_buffer
from ddpgwb_jax.training import make_train, render_in_batches, seed_keys
from ddpgwb_jax.types import Transition

pytestmark = pytest.mark.slow  # MJX physics, rendering or compiles: minutes on a CPU

FRAME = (2, 2, 2, 3)


def _frame(ids):
    """uint8 frames [..., *FRAME] that encode integer ids in two bytes."""
    ids = jnp.asarray(ids, jnp.int32)
    f = jnp.zeros((*ids.shape, *FRAME), jnp.uint8)
    f = f.at[..., 0, 0, 0, 0].set((ids % 256).astype(jnp.uint8))
    return f.at[..., 0, 0, 0, 1].set((ids // 256).astype(jnp.uint8))


def _frame_id(frames):
    f = np.asarray(frames).astype(np.int64)
    return f[..., 0, 0, 0, 0] + 256 * f[..., 0, 0, 0, 1]


def _stream(num_envs, steps, seed=0, episode_length=None):
    """Blocks of transitions of a fake env whose state ids are unique; episode ends at random
    (30% per step) or, with `episode_length`, truncations at that length and random
    terminations (10% per step).

    Returns a list of (items, head) to add: obs / next_obs hold the state ids; the frames of a
    transition show its obs id, its next_frames the id of the true next state (and qpos /
    next_qpos hold those ids too).
    """
    rng = np.random.default_rng(seed)
    next_id = num_envs
    current = np.arange(num_envs)
    t = rng.integers(0, episode_length or 1, num_envs)  # steps into the episode
    blocks = []
    for _ in range(steps):
        nxt = np.arange(next_id, next_id + num_envs)
        next_id += num_envs
        t = t + 1
        if episode_length is None:
            ends = rng.random(num_envs) < 0.3
            terminated = ends & (rng.random(num_envs) < 0.5)
        else:
            terminated = rng.random(num_envs) < 0.1
            ends = terminated | (t >= episode_length)
        truncated = ends & ~terminated
        items = Transition(
            obs=jnp.asarray(current, jnp.float32)[:, None], action=jnp.zeros((num_envs, 1)),
            reward=jnp.zeros(num_envs), terminated=jnp.asarray(terminated),
            truncated=jnp.asarray(truncated), next_obs=jnp.asarray(nxt, jnp.float32)[:, None],
            frames=_frame(current), next_frames=_frame(nxt),
            qpos=jnp.asarray(current, jnp.float32)[:, None],
            next_qpos=jnp.asarray(nxt, jnp.float32)[:, None])
        reset = np.arange(next_id, next_id + num_envs)
        next_id += num_envs
        current = np.where(ends, reset, nxt)
        t = np.where(ends, 0, t)
        blocks.append((items, _frame(current)))
    return blocks


def _check_next_frames(buf, blocks, capacity, draws=5):
    state = buf.init(jax.tree.map(lambda x: x[0], blocks[0][0]))
    add, sample = jax.jit(buf.add), jax.jit(buf.sample)
    for items, head in blocks:
        state = add(state, items, head)
    assert int(state.size) == min(len(blocks) * blocks[0][0].obs.shape[0], capacity)
    # every frame kept sits beside the qpos it shows (what a resumed run renders again)
    data = state.replay.data
    np.testing.assert_array_equal(_frame_id(data.frames), np.asarray(data.qpos[:, 0]))
    np.testing.assert_array_equal(_frame_id(state.last), np.asarray(state.last_qpos[:, 0]))
    truncations = 0
    for i in range(draws):
        b = sample(state, jax.random.key(i))
        assert b.next_slot is None
        np.testing.assert_array_equal(_frame_id(b.frames), np.asarray(b.obs[:, 0]))
        live = ~np.asarray(b.terminated)  # after a termination no bootstrap reads s_{t+1}
        assert live.sum() > 3
        truncations += int(np.sum(np.asarray(b.truncated) & live))
        np.testing.assert_array_equal(_frame_id(b.next_frames)[live],
                                      np.asarray(b.next_obs[live, 0]))
    assert truncations > 0  # the last-frame ring was read


@pytest.mark.parametrize("steps", [3, 11])  # before and after the ring wraps (capacity 8 x 3)
def test_frame_buffer_next_frames_are_true_next_states(steps):
    num_envs, batch = 3, 16
    buf = make_frame_buffer(25, batch, num_envs, last_capacity=24)  # any row may truncate
    assert buf.capacity == 24
    _check_next_frames(buf, _stream(num_envs, steps), 24)


def test_last_frame_ring_sized_by_episode_length_keeps_every_live_one():
    # episodes of 5 steps, both rings wrapped many times; the last-frame ring holds 60 // 5 + 4
    num_envs, capacity, length = 4, 60, 5
    ring = last_capacity_for(capacity, num_envs, length)
    assert ring == 16
    blocks = _stream(num_envs, 80, seed=1, episode_length=length)
    _check_next_frames(make_frame_buffer(capacity, 32, num_envs, ring), blocks, capacity, 10)
    # a ring of half the live truncations: some of them read a newer episode's last frame
    window = [items for items, _ in blocks[-capacity // num_envs:]]
    live = sum(int(np.sum(np.asarray(x.truncated & ~x.terminated))) for x in window)
    assert 4 < live <= ring
    short = make_frame_buffer(capacity, 32, num_envs, live // 2)
    with pytest.raises(AssertionError):
        _check_next_frames(short, blocks, capacity, 10)


def test_frame_buffer_rejects_partial_blocks():
    buf = make_frame_buffer(12, 4, 3, last_capacity=12)
    items, head = _stream(3, 1)[0]
    state = buf.init(jax.tree.map(lambda x: x[0], items))
    with pytest.raises(ValueError, match="whole blocks"):
        buf.add(state, jax.tree.map(lambda x: x[:2], items), head)


def test_spatial_softmax_finds_a_bright_spot():
    h, w = 24, 32
    for row, col in [(3, 5), (12, 28), (20, 16)]:
        img = jnp.zeros((h, w, 2)).at[row, col, 0].set(30.0)
        img = img.at[h - 1 - row, w - 1 - col, 1].set(30.0)
        kp = np.asarray(spatial_softmax(img))
        x_expected = -1 + 2 * col / (w - 1)
        y_expected = -1 + 2 * row / (h - 1)
        np.testing.assert_allclose(kp[[0, 2]], [x_expected, y_expected], atol=1e-3)
        np.testing.assert_allclose(kp[[1, 3]], [-x_expected, -y_expected], atol=1e-3)


def test_image_actor_shapes_and_range():
    net = ImageActor(act_dim=5, hidden=(32, 32))
    frames = jnp.asarray(np.random.default_rng(0).integers(0, 255, (4, 2, 20, 20, 3)), jnp.uint8)
    obs = jnp.ones((4, 20))
    params = net.init(jax.random.key(0), frames[0], obs[0])
    conv = [k for k in params["params"] if k.startswith("Conv")]
    assert len(conv) == 3 and params["params"]["Conv_0"]["kernel"].shape == (3, 3, 3, 8)
    # the first MLP layer sees 2 views x 16 keypoints + 8 proprioception entries
    assert params["params"]["Dense_0"]["kernel"].shape == (2 * 16 + 8, 32)
    out = net.apply(params, frames, obs)
    assert out.shape == (4, 5) and bool(jnp.all(jnp.abs(out) < 1))
    # only the proprioception part of the state reaches the actor
    np.testing.assert_allclose(net.apply(params, frames, obs.at[:, 8:].set(5.0)), out)


def test_the_actor_convolution_is_flax_conv_with_a_vmap_over_kernels_that_loops():
    from ddpgwb_jax.agent.networks import Conv, _conv, conv3x3

    x = jax.random.normal(jax.random.key(0), (4, 10, 10, 3))
    ref, ours = flax.linen.Conv(8, (3, 3), padding="VALID"), Conv(8)
    params = ref.init(jax.random.key(1), x)
    mine = ours.init(jax.random.key(1), x)  # the same parameters from the same key
    assert jax.tree.structure(mine) == jax.tree.structure(params)
    for a, b in zip(jax.tree.leaves(mine), jax.tree.leaves(params), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ours.apply(params, x), ref.apply(params, x))

    kernels = jax.random.normal(jax.random.key(2), (5, 3, 3, 3, 8))  # one per seed
    xs = jax.random.normal(jax.random.key(3), (5, 4, 10, 10, 3))

    def loss(conv):
        return lambda k, x: (jnp.sin(conv(x, k)) ** 2).sum()

    plain = jax.vmap(jax.grad(loss(_conv), (0, 1)))
    for input_grad in (True, False):
        looped = jax.vmap(jax.grad(loss(lambda x, k, g=input_grad: conv3x3(x, k, g)), (0, 1)))
        (dk, dx), (dk_ref, dx_ref) = looped(kernels, xs), plain(kernels, xs)
        # (the sums run in another order: rounding of ~1e-5 of the largest entry)
        np.testing.assert_allclose(dk, dk_ref, atol=1e-4 * float(jnp.abs(dk_ref).max()))
        if input_grad:
            np.testing.assert_allclose(dx, dx_ref, atol=1e-4 * float(jnp.abs(dx_ref).max()))
        else:
            assert not np.any(np.asarray(dx))
        # the seeds' gradient is a loop of ungrouped convolutions, not XLA's grouped one
        text = str(jax.make_jaxpr(looped)(kernels, xs))
        assert "scan" in text and "group_count=5" not in text
    assert "group_count=5" in str(jax.make_jaxpr(plain)(kernels, xs))  # what it avoids
    # one seed: the same gradients, with no loop around them
    looped = jax.vmap(jax.grad(loss(conv3x3), (0, 1)))
    for a, b in zip(looped(kernels[:1], xs[:1]), plain(kernels[:1], xs[:1]), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-4 * float(jnp.abs(b).max()))
    assert "scan" not in str(jax.make_jaxpr(looped)(kernels[:1], xs[:1]))
    # one kernel for a batch of images (e.g. all envs of a seed): same values either way
    np.testing.assert_allclose(jax.vmap(conv3x3, (0, None))(xs, kernels[0]),
                               jax.vmap(_conv, (0, None))(xs, kernels[0]), atol=1e-4)
    g = jax.vmap(jax.grad(loss(conv3x3)), (None, 0))(kernels[0], xs)  # per entry, not summed
    np.testing.assert_allclose(g, jax.vmap(jax.grad(loss(_conv)), (None, 0))(kernels[0], xs),
                               atol=1e-4 * float(jnp.abs(g).max()))


def test_the_taps_convolution_is_the_xla_one_in_values_and_gradients():
    """agent.conv_impl=taps computes the same function, and its gradients, as conv3x3."""
    from ddpgwb_jax.agent.networks import ImageActor, _conv, conv3x3_taps

    kernels = jax.random.normal(jax.random.key(2), (3, 3, 3, 4, 8))  # one per seed
    xs = jax.random.normal(jax.random.key(3), (3, 2, 9, 11, 4))

    def loss(conv):
        return lambda k, x: (jnp.sin(conv(x, k)) ** 2).sum()

    np.testing.assert_allclose(jax.vmap(conv3x3_taps)(xs, kernels), jax.vmap(_conv)(xs, kernels),
                               atol=1e-5 * float(jnp.abs(jax.vmap(_conv)(xs, kernels)).max()))
    ours = jax.vmap(jax.grad(loss(conv3x3_taps), (0, 1)))(kernels, xs)
    ref = jax.vmap(jax.grad(loss(_conv), (0, 1)))(kernels, xs)
    for a, b in zip(ours, ref, strict=True):
        assert float(jnp.abs(b).max()) > 0
        np.testing.assert_allclose(a, b, atol=1e-4 * float(jnp.abs(b).max()))
    # no convolution in its program, forward or backward
    text = str(jax.make_jaxpr(jax.vmap(jax.grad(loss(conv3x3_taps), (0, 1))))(kernels, xs))
    assert "conv_general_dilated" not in text

    # the whole actor: same parameters, same actions (the taps only reorder the sums)
    frames = jax.random.randint(jax.random.key(4), (2, 2, 16, 16, 3), 0, 256).astype(jnp.uint8)
    obs = jax.random.normal(jax.random.key(5), (2, 20))
    xla, taps = ImageActor(hidden=(32, 32)), ImageActor(hidden=(32, 32), conv_impl="taps")
    params = xla.init(jax.random.key(6), frames, obs)
    assert jax.tree.structure(taps.init(jax.random.key(6), frames, obs)) == \
        jax.tree.structure(params)
    np.testing.assert_allclose(taps.apply(params, frames, obs), xla.apply(params, frames, obs),
                               atol=1e-5)
    # taps_dk_conv: the same values, and the gradients of its own vjp equal XLA's
    dk_conv = ImageActor(hidden=(32, 32), conv_impl="taps_dk_conv")
    np.testing.assert_allclose(dk_conv.apply(params, frames, obs),
                               xla.apply(params, frames, obs), atol=1e-5)
    ga = jax.grad(lambda p: (xla.apply(p, frames, obs) ** 2).sum())(params)
    gb = jax.grad(lambda p: (dk_conv.apply(p, frames, obs) ** 2).sum())(params)
    for a, b in zip(jax.tree.leaves(gb), jax.tree.leaves(ga), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-4 * float(jnp.abs(b).max()) + 1e-9)


@pytest.mark.parametrize("conv_impl", ["s2d", "s2d4"])
def test_the_space_to_depth_cnn_is_the_xla_one_in_values_and_gradients(conv_impl):
    """agent.conv_impl=s2d / s2d4: the 2x2 convolution of 2x2 (4x4) pixel blocks, with the
    3x3 kernel spread over the blocks, is the same CNN: same parameters, keypoints, gradients;
    with odd sizes too (the buffer padded, the padding left out of the softmax)."""
    from ddpgwb_jax.agent.networks import (
        S2D_BLOCK,
        ImageActor,
        _conv,
        block_kernel,
        cnn_keypoints,
        space_to_depth,
    )

    r = S2D_BLOCK[conv_impl]
    kernel = jax.random.normal(jax.random.key(0), (3, 3, 3, 4))
    x = jax.random.normal(jax.random.key(1), (2, 4 * r, 4 * r, 3))
    y = _conv(space_to_depth(x, r), block_kernel(kernel, r))  # [2, 3, 3, r r 4]
    back = y.reshape(2, 3, 3, r, r, 4).swapaxes(2, 3).reshape(2, 3 * r, 3 * r, 4)
    ref = _conv(x, kernel)  # [2, 4 r - 2, 4 r - 2, 4]: the blocks' 3 r pixels come first
    np.testing.assert_allclose(back, ref[:, : 3 * r, : 3 * r], atol=1e-5)

    class Keypoints(flax.linen.Module):
        impl: str

        @flax.linen.compact
        def __call__(self, frames):
            return cnn_keypoints(frames, 3, "float32", self.impl)

    for h, w in ((16, 16), (13, 18)):
        frames = jax.random.randint(jax.random.key(h), (3, h, w, 3), 0, 256).astype(jnp.uint8)
        xla, ours = Keypoints("xla"), Keypoints(conv_impl)
        params = xla.init(jax.random.key(7), frames)
        assert jax.tree.structure(ours.init(jax.random.key(7), frames)) == \
            jax.tree.structure(params)
        np.testing.assert_allclose(ours.apply(params, frames), xla.apply(params, frames),
                                   atol=1e-5)
        ga = jax.grad(lambda p, m=xla, f=frames: (jnp.sin(3 * m.apply(p, f)) ** 2).sum())(params)
        gb = jax.grad(lambda p, m=ours, f=frames: (jnp.sin(3 * m.apply(p, f)) ** 2).sum())(params)
        for a, b in zip(jax.tree.leaves(gb), jax.tree.leaves(ga), strict=True):
            assert float(jnp.abs(b).max()) > 0
            np.testing.assert_allclose(a, b, atol=1e-3 * float(jnp.abs(b).max()))  # float32 sums

    # the whole actor, per-seed parameters vmapped (the looped convolution): same actions
    frames = jax.random.randint(jax.random.key(4), (2, 2, 16, 16, 3), 0, 256).astype(jnp.uint8)
    obs = jax.random.normal(jax.random.key(5), (2, 20))
    xla, ours = ImageActor(hidden=(16, 16)), ImageActor(hidden=(16, 16), conv_impl=conv_impl)
    params = jax.vmap(lambda k: xla.init(k, frames, obs))(jax.random.split(jax.random.key(6), 2))
    np.testing.assert_allclose(jax.vmap(lambda p: ours.apply(p, frames, obs))(params),
                               jax.vmap(lambda p: xla.apply(p, frames, obs))(params), atol=1e-5)


def test_a_seed_vmapped_image_training_period_has_no_grouped_convolution():
    from ddpgwb_jax.agent.networks import _conv
    from ddpgwb_jax.training import seed_keys

    cfg = config.resolve(["obs=image", "image_size=16", "num_envs=2", "collect_steps=2",
                          "total_steps=40", "eval_every=20", "eval_episodes=2", "test_episodes=2",
                          "agent.batch_size=8", "agent.hidden=16", "episode_length=6",
                          "warmup_ramp=false", "seeds=2"])
    trainer = make_train(cfg)
    abstract = jax.eval_shape(jax.vmap(trainer.init), seed_keys(cfg))
    text = jax.jit(jax.vmap(trainer.run_period)).lower(abstract).as_text()
    assert "convolution" in text and "feature_group_count = 2" not in text
    # the string a vmap over two kernels' plain convolution does lower to
    plain = jax.jit(jax.vmap(_conv)).lower(jnp.ones((2, 1, 8, 8, 3)), jnp.ones((2, 3, 3, 3, 8)))
    assert "feature_group_count = 2" in plain.as_text()


def test_bfloat16_convolutions_keep_float32_parameters_and_close_outputs():
    frames = jnp.asarray(np.random.default_rng(1).integers(0, 255, (4, 2, 20, 20, 3)), jnp.uint8)
    obs = jnp.ones((4, 20))
    f32, b16 = ImageActor(act_dim=5, hidden=(32, 32)), ImageActor(act_dim=5, hidden=(32, 32),
                                                                  dtype="bfloat16")
    params = f32.init(jax.random.key(0), frames[0], obs[0])
    # the same parameters (float32 in both), so the two differ only by the convolutions' rounding
    assert jax.tree.map(jnp.shape, b16.init(jax.random.key(0), frames[0], obs[0])) == \
        jax.tree.map(jnp.shape, params)
    assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(
        b16.init(jax.random.key(0), frames[0], obs[0])))
    out, out16 = f32.apply(params, frames, obs), b16.apply(params, frames, obs)
    assert out16.dtype == jnp.float32
    assert 0 < float(jnp.abs(out - out16).max()) < 0.02
    grads = jax.grad(lambda p: b16.apply(p, frames, obs).sum())(params)
    assert all(g.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(g)))
               for g in jax.tree.leaves(grads))


def test_one_image_training_period():
    cfg = config.resolve(["obs=image", "image_size=16", "num_envs=2", "collect_steps=2",
                          "total_steps=40", "eval_every=20", "eval_episodes=2", "test_episodes=2",
                          "agent.batch_size=8", "agent.hidden=16", "episode_length=6",
                          "warmup_ramp=false"])
    trainer = make_train(cfg)
    ts = jax.jit(trainer.init)(jax.random.key(0))
    assert ts.frames.shape == (2, 2, 16, 16, 3) and ts.frames.dtype == jnp.uint8
    assert ts.replay.replay.data.frames.dtype == jnp.uint8
    assert ts.replay.replay.data.next_frames is None  # each frame is stored once
    new, rec = jax.jit(trainer.run_period)(ts)
    assert int(new.replay.size) == 20 and int(new.agent.steps) == 16
    assert 0.0 <= float(rec.eval_success) <= 1.0 and np.isfinite(float(rec.critic_loss))
    moved = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), ts.agent.actor_params,
                         new.agent.actor_params)
    assert max(jax.tree.leaves(moved)) > 0
    assert not np.array_equal(np.asarray(ts.frames), np.asarray(new.frames))


def test_image_obs_needs_ddpgwb():
    with pytest.raises(ValueError, match="obs=image runs with algo=ddpgwb only"):
        config.resolve(["obs=image", "algo=her"])
    with pytest.raises(ValueError, match="unknown obs 'pixels'"):
        config.resolve(["obs=pixels"])


def test_the_rerender_fills_the_frames_in_place_with_no_copy_of_them():
    """A resumed run's re-render (vmapped over seeds) equals `lax.map`'s frames, and its
    working memory stays one batch's: it does not grow with the number of frames."""

    def render(q):  # a stand-in renderer in integers (exact): qpos [9] -> two uint8 views
        k = (q * 100).astype(jnp.int32)[:, None, None]
        img = (k * jnp.arange(32)[:, None] + k * k * jnp.arange(32)).sum(0) % 256
        return jnp.broadcast_to(img.astype(jnp.uint8)[None, :, :, None], (2, 32, 32, 3))

    ours = jax.jit(jax.vmap(lambda q: render_in_batches(render, q, 64)))
    qpos = jax.random.normal(jax.random.key(0), (3, 200, 9))  # 3 full batches and 8 rows more
    want = jax.vmap(lambda q: jax.lax.map(render, q, batch_size=64))(qpos)
    np.testing.assert_array_equal(np.asarray(ours(qpos)), np.asarray(want))

    def temp(n):
        x = jax.ShapeDtypeStruct((3, n, 9), jnp.float32)
        return ours.lower(x).compile().memory_analysis().temp_size_in_bytes

    extra_frames = 3 * (4096 - 1024) * 2 * 32 * 32 * 3
    assert temp(4096) - temp(1024) < extra_frames / 8


@pytest.mark.slow  # three short image runs of the stacking env
def test_a_resumed_image_run_renders_its_frames_again_and_equals_the_uninterrupted_one(
        tmp_path):
    """The checkpoint leaves every frame out; the resumed run renders them from the kept qpos."""
    from ddpgwb_jax.runner import CHECKPOINT, run

    cfg, session = config.resolve_run([
        "obs=image", "image_size=8", "num_envs=2", "collect_steps=2", "total_steps=48",
        "eval_every=16", "eval_episodes=2", "test_episodes=2", "agent.batch_size=8",
        "agent.hidden=16", "episode_length=6", "warmup_ramp=false", "checkpoint_every=1",
        "progress=false", "seeds=2"])
    full = run(cfg, tmp_path / "full", session=session)
    assert run(cfg, tmp_path / "part",
               session=dataclasses.replace(session, stop_after=2)) is None
    ts = jax.eval_shape(jax.vmap(make_train(cfg).init), seed_keys(cfg))
    nbytes = lambda tree: sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(tree))  # noqa: E731
    frames = nbytes([ts.frames, ts.replay.head, ts.replay.last, ts.replay.replay.data.frames])
    saved = (tmp_path / "part" / CHECKPOINT).stat().st_size
    assert saved < nbytes(ts) - frames + 32_768  # the state without its frames, and a header
    resumed = run(cfg, tmp_path / "part", resume=True)
    drop = lambda s: {k: v for k, v in s.items() if k != "wall_s"}  # noqa: E731
    assert [drop(s) for s in full["seeds"]] == [drop(s) for s in resumed["seeds"]]
    rows = [[drop(json.loads(ln)) for ln in (tmp_path / d / "metrics.jsonl").read_text()
             .splitlines()] for d in ("full", "part")]
    assert rows[0] == rows[1] and len(rows[0]) == cfg.num_evals * cfg.seeds


@pytest.mark.slow
@pytest.mark.parametrize("conv_impl", ["pallas", "pallas_dot"])
def test_the_pallas_convolution_is_the_xla_one_in_values_and_gradients(conv_impl):
    """agent.conv_impl=pallas and pallas_dot (interpret mode here): conv + bias + ReLU on
    channels-first buffers, zero outside the valid region, with lax.conv's values and
    gradients, per seed."""
    from ddpgwb_jax.agent import pallas_conv
    from ddpgwb_jax.agent.networks import ImageActor, _conv

    n, c_in, c_out, h, w, valid = 2, 3, 2, 9, 8, (9, 7)  # the buffer's last column is padding
    x = jax.random.uniform(jax.random.key(7), (n, c_in, h, w)).at[..., 7:].set(0.0)
    kernels = jax.random.normal(jax.random.key(8), (2, 3, 3, c_in, c_out))  # one per seed
    biases = jax.random.normal(jax.random.key(9), (2, c_out)) * 0.5

    def ours(x, k, b):
        y = pallas_conv.conv3x3_relu(x, k, b, valid,
                                     impl="dot" if conv_impl == "pallas_dot" else "fma")
        return jnp.moveaxis(y, 1, -1), y

    def ref(x, k, b):
        xv = jnp.moveaxis(x[:, :, : valid[0], : valid[1]], 1, -1)
        return jax.nn.relu(_conv(xv, k) + b)

    (got, full), want = jax.vmap(ours, (None, 0, 0))(x, kernels, biases), \
        jax.vmap(ref, (None, 0, 0))(x, kernels, biases)
    np.testing.assert_allclose(got[:, :, : h - 2, : valid[1] - 2], want, atol=1e-5)
    assert float(jnp.abs(full[..., h - 2:, :]).max()) == 0.0  # zero outside the valid region
    assert float(jnp.abs(full[..., valid[1] - 2:]).max()) == 0.0
    assert 0.0 < float((want > 0).mean()) < 1.0  # the ReLU cuts somewhere

    weights = jax.random.normal(jax.random.key(10), want.shape[1:])

    def loss(fn):
        def f(x, k, b):
            y = fn(x, k, b)
            y = y[0][:, : h - 2, : valid[1] - 2] if isinstance(y, tuple) else y
            return (y * weights).sum()
        return jax.grad(f, (0, 1, 2))

    mine = jax.vmap(loss(ours), (None, 0, 0))(x, kernels, biases)
    theirs = jax.vmap(loss(ref), (None, 0, 0))(x, kernels, biases)
    for a, b in zip(mine, theirs, strict=True):
        if a.ndim == 5:  # the input's gradient: in its valid region
            a, b = a[..., : valid[0], : valid[1]], b[..., : valid[0], : valid[1]]
        assert float(jnp.abs(b).max()) > 0
        np.testing.assert_allclose(a, b, atol=1e-5 * float(jnp.abs(b).max()))

    # the whole actor from uint8 frames (width 6, padded to 8): same parameters, same actions,
    # same gradients
    frames = jax.random.randint(jax.random.key(11), (2, 2, 8, 6, 3), 0, 256).astype(jnp.uint8)
    obs = jax.random.normal(jax.random.key(12), (2, 20))
    xla = ImageActor(hidden=(16, 16), channels=2)
    pallas = ImageActor(hidden=(16, 16), channels=2, conv_impl=conv_impl)
    params = xla.init(jax.random.key(13), frames, obs)
    assert jax.tree.structure(pallas.init(jax.random.key(13), frames, obs)) == \
        jax.tree.structure(params)
    np.testing.assert_allclose(pallas.apply(params, frames, obs), xla.apply(params, frames, obs),
                               atol=1e-5)
    ga = jax.grad(lambda p: (xla.apply(p, frames, obs) ** 2).sum())(params)
    gb = jax.grad(lambda p: (pallas.apply(p, frames, obs) ** 2).sum())(params)
    for a, b in zip(jax.tree.leaves(gb), jax.tree.leaves(ga), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-5 * float(jnp.abs(b).max()) + 1e-9)


@pytest.mark.slow
def test_the_pallas_tensor_core_convolution_in_bfloat16_rounds_like_xla_bfloat16():
    """pallas_dot's bfloat16 kernel gradients are as near float32's as XLA's bfloat16 ones."""
    from ddpgwb_jax.agent.networks import ImageActor

    frames = jax.random.randint(jax.random.key(14), (3, 2, 12, 8, 3), 0, 256).astype(jnp.uint8)
    obs = jax.random.normal(jax.random.key(15), (3, 20))

    def grads(**kw):
        actor = ImageActor(hidden=(16, 16), channels=3, **kw)
        return jax.grad(lambda p: (actor.apply(p, frames, obs) ** 2).sum())(params)

    params = ImageActor(hidden=(16, 16), channels=3).init(jax.random.key(16), frames, obs)
    exact = grads()
    xla16, ours16 = grads(dtype="bfloat16"), grads(dtype="bfloat16", conv_impl="pallas_dot")
    for layer in ("Conv_0", "Conv_1", "Conv_2"):
        ref = exact["params"][layer]["kernel"]
        xla_err = float(jnp.abs(xla16["params"][layer]["kernel"] - ref).max())
        ours_err = float(jnp.abs(ours16["params"][layer]["kernel"] - ref).max())
        assert 0 < xla_err and ours_err <= 2 * xla_err + 1e-3 * float(jnp.abs(ref).max())
