"""Actor and critic of the paper (SPEC §3): 2 x 256 ReLU MLPs; tanh actor, sigmoid critic.

The critic ends in a sigmoid because with a 0/1 success reward every return lies in [0, 1].
"""

import functools
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ddpgwb_jax.agent import pallas_conv
from ddpgwb_jax.obs_layout import PROPRIO

_NHWC = ("NHWC", "HWIO", "NHWC")
# agent.conv_impl values that compute the CNN on space-to-depth buffers, and their block size
S2D_BLOCK = {"s2d": 2, "s2d4": 4}


def _conv(x: jax.Array, kernel: jax.Array) -> jax.Array:
    return lax.conv_general_dilated(x, kernel, (1, 1), "VALID", dimension_numbers=_NHWC)


def _conv_grads(input_grad: bool, x: jax.Array, kernel: jax.Array, g: jax.Array):
    _, vjp = jax.vjp(_conv, x, kernel)
    dx, dkernel = vjp(g)
    return (dx if input_grad else jnp.zeros_like(x)), dkernel


def _one_kernel_per_entry(fun, fold):
    """`fun(x, kernel, *rest)` whose vmap loops over the entries when each has its own kernel.

    Vmapping a convolution over its kernel (one per seed) gives a grouped convolution, whose
    gradient XLA:GPU computes ~20x slower than the seeds' convolutions one after another. So:
    a batched kernel runs `lax.map` over the batch; an unbatched one folds the batch into the
    images where `fold` (the forward pass) and maps otherwise (gradients are per entry). A batch
    of one (a single seed) runs `fun` on its entry, with no loop.
    """
    fun = jax.custom_batching.custom_vmap(fun)

    @fun.def_vmap
    def rule(axis_size, in_batched, *args):
        if fold and not any(in_batched[1:]):
            x = args[0]
            out = fun(x.reshape(-1, *x.shape[2:]), *args[1:])
            return out.reshape(axis_size, -1, *out.shape[1:]), True
        if axis_size == 1:  # one entry: no loop
            out = fun(*(a[0] if b else a for a, b in zip(args, in_batched, strict=True)))
            return jax.tree.map(lambda o: o[None], out), jax.tree.map(lambda _: True, out)
        batched = [a for a, b in zip(args, in_batched, strict=True) if b]

        def one(entry):
            it = iter(entry)
            return fun(*(next(it) if b else a for a, b in zip(args, in_batched, strict=True)))

        out = lax.map(one, batched)
        return out, jax.tree.map(lambda _: True, out)

    return fun


_conv_fwd = _one_kernel_per_entry(_conv, fold=True)
_conv_bwd = {flag: _one_kernel_per_entry(functools.partial(_conv_grads, flag), fold=False)
             for flag in (True, False)}


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def conv3x3(x: jax.Array, kernel: jax.Array, input_grad: bool = True) -> jax.Array:
    """A stride-1 VALID convolution, NHWC, whose vmap over kernels stays fast (see above).

    `input_grad=False`: its gradient with respect to x is zero (an image input).
    """
    return _conv_fwd(x, kernel)


def _conv3x3_fwd(x, kernel, input_grad):
    return _conv_fwd(x, kernel), (x, kernel)


def _conv3x3_bwd(input_grad, res, g):
    return _conv_bwd[input_grad](*res, g)


conv3x3.defvjp(_conv3x3_fwd, _conv3x3_bwd)


def conv3x3_taps(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """`conv3x3`'s convolution as shifted slices times kernel rows, added up.

    One slice per tap and input channel (kernel-size x C_in of them), each times a row of the
    kernel: only slices, products and sums, which XLA fuses into one loop over the output (no
    convolution library call, and a vmap over kernels stays elementwise).

    x [N, H, W, C], kernel [kh, kw, C, F] -> [N, H - kh + 1, W - kw + 1, F].
    """
    kh, kw, c_in, _ = kernel.shape
    h, w = x.shape[-3] - kh + 1, x.shape[-2] - kw + 1
    return sum(x[..., dy:dy + h, dx:dx + w, c:c + 1] * kernel[dy, dx, c]
               for dy in range(kh) for dx in range(kw) for c in range(c_in))


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def conv3x3_taps_dk_conv(x: jax.Array, kernel: jax.Array, input_grad: bool = True) -> jax.Array:
    """`conv3x3_taps` whose gradient is not the autodiff of the taps (one reduction per tap).

    Its input gradient is the taps of the zero-padded output gradient with the flipped,
    transposed kernel; its kernel gradient is `conv3x3`'s (XLA's convolution, looped over
    per-seed kernels). `input_grad=False`: zero input gradient (an image).
    """
    return conv3x3_taps(x, kernel)


def _taps_dk_conv_fwd(x, kernel, input_grad):
    return conv3x3_taps(x, kernel), (x, kernel)


def _taps_dk_conv_bwd(input_grad, res, g):
    x, kernel = res
    kh, kw = kernel.shape[:2]
    if input_grad:
        padded = jnp.pad(g, [(0, 0)] * (g.ndim - 3) + [(kh - 1, kh - 1), (kw - 1, kw - 1), (0, 0)])
        dx = conv3x3_taps(padded, jnp.flip(kernel, (0, 1)).transpose(0, 1, 3, 2))
    else:
        dx = jnp.zeros_like(x)
    return dx, _conv_bwd[False](x, kernel, g)[1]


conv3x3_taps_dk_conv.defvjp(_taps_dk_conv_fwd, _taps_dk_conv_bwd)


class Conv(nn.Module):
    """`nn.Conv(features, (3, 3), padding="VALID")`'s parameters, computed by `conv3x3`.

    `impl="taps"`: by `conv3x3_taps` instead (the same function); `"taps_dk_conv"`: by
    `conv3x3_taps_dk_conv`.
    """

    features: int
    dtype: str = "float32"
    input_grad: bool = True
    impl: str = "xla"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """x [N, H, W, C] -> [N, H - 2, W - 2, features]."""
        kernel = self.param("kernel", nn.linear.default_kernel_init,
                            (3, 3, x.shape[-1], self.features), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,), jnp.float32)
        dtype = jnp.dtype(self.dtype)
        if self.impl == "taps":
            y = conv3x3_taps(x.astype(dtype), kernel.astype(dtype))
        elif self.impl == "taps_dk_conv":
            y = conv3x3_taps_dk_conv(x.astype(dtype), kernel.astype(dtype), self.input_grad)
        else:
            y = conv3x3(x.astype(dtype), kernel.astype(dtype), self.input_grad)
        return y + bias.astype(dtype)


def space_to_depth(x: jax.Array, r: int) -> jax.Array:
    """[..., H, W, C] -> [..., H / r, W / r, r * r * C]: each r x r block of pixels as channels.

    Channel (sy * r + sx) * C + c of block (I, J) holds x[r I + sy, r J + sx, c].
    """
    *lead, h, w, c = x.shape
    x = x.reshape(*lead, h // r, r, w // r, r, c)
    return jnp.swapaxes(x, -4, -3).reshape(*lead, h // r, w // r, r * r * c)


def block_kernel(kernel: jax.Array, r: int) -> jax.Array:
    """A 3x3 kernel [3, 3, C, F] as the 2x2 kernel [2, 2, r r C, r r F] of its blocks (r >= 2).

    A stride-1 VALID 3x3 convolution of an image equals the 2x2 VALID convolution of its
    `space_to_depth(., r)` with this kernel, in `space_to_depth` layout: output sub-pixel
    (sy, sx) of block (I, J) reads input pixel r (I + bY) + ty for tap dy = r bY + ty - sy,
    where that tap exists (0 <= dy <= 2; zero elsewhere).
    """
    kh, kw, c_in, c_out = kernel.shape
    assert (kh, kw) == (3, 3) and r >= 2, (kernel.shape, r)
    b, t, s, d = np.meshgrid(range(2), range(r), range(r), range(3), indexing="ij")
    select = jnp.asarray(r * b + t - s == d, kernel.dtype)  # [bY, ty, sy, dy]
    blocks = jnp.einsum("aiyd,bjxe,decf->abijcyxf", select, select, kernel)
    return blocks.reshape(2, 2, r * r * c_in, r * r * c_out)


def s2d_blocks(size: int, r: int, layers: int = 3) -> int:
    """Blocks per side of the space-to-depth buffer of a `size`-pixel side.

    Enough that each of `layers` 2x2 block convolutions (one block fewer each) still holds its
    layer's valid pixels (2 fewer each).
    """
    return max(-(-(size - 2 * k) // r) + k for k in range(layers + 1))


class BlockConv(nn.Module):
    """`Conv`'s parameters (a 3x3 kernel and its bias), computed on `space_to_depth` buffers.

    A 2x2 convolution of `block_kernel`: r r times as many channels (r r C in, r r F out), a
    shape the convolution library maps onto the tensor cores better than C = F = 8.
    """

    features: int
    r: int
    dtype: str = "float32"
    input_grad: bool = True

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """x [N, B, B', r r C] -> [N, B - 1, B' - 1, r r features]."""
        c_in = x.shape[-1] // (self.r * self.r)
        kernel = self.param("kernel", nn.linear.default_kernel_init,
                            (3, 3, c_in, self.features), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,), jnp.float32)
        dtype = jnp.dtype(self.dtype)
        y = conv3x3(x, block_kernel(kernel, self.r).astype(dtype), self.input_grad)
        return y + jnp.tile(bias, self.r * self.r).astype(dtype)


class Actor(nn.Module):
    """mu(s): obs [..., obs_dim] -> action [..., act_dim] in (-1, 1).

    `zero_output`: the output layer starts at zero, so mu(s) = 0 everywhere at initialisation
    (Residual RL: the first policy is the base controller itself).
    """

    act_dim: int = 5
    hidden: Sequence[int] = (256, 256)
    zero_output: bool = False
    dtype: str = "float32"  # compute dtype of the hidden layers (the output layer: float32)

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        """obs [..., obs_dim] -> action [..., act_dim] in [-1, 1]."""
        x = _hidden_layers(obs, self.hidden, self.dtype)
        init = nn.initializers.zeros if self.zero_output else nn.linear.default_kernel_init
        return jnp.tanh(nn.Dense(self.act_dim, kernel_init=init)(x))


def _hidden_layers(x: jax.Array, sizes: Sequence[int], dtype: str) -> jax.Array:
    """ReLU Dense layers computed in `dtype` (float32 parameters), back to float32 at the end."""
    for h in sizes:
        x = nn.relu(nn.Dense(h, dtype=jnp.dtype(dtype))(x))
    return x.astype(jnp.float32)


class Critic(nn.Module):
    """Q(s, a): obs [..., obs_dim], action [..., act_dim] -> [...] in (0, 1)."""

    hidden: Sequence[int] = (256, 256)
    dtype: str = "float32"  # compute dtype of the hidden layers (the output layer: float32)

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        """Q values [...] in (0, 1)."""
        x = _hidden_layers(jnp.concatenate([obs, action], axis=-1), self.hidden, self.dtype)
        return nn.sigmoid(nn.Dense(1)(x))[..., 0]


def _keypoints(flat: jax.Array, rows: np.ndarray, cols: np.ndarray, size: tuple[int, int],
               pixel_axis: int) -> jax.Array:
    """Expected (x, y) of each channel's softmax over the pixels on `pixel_axis` of `flat`.

    rows, cols [P]: each pixel's place in the image (any order); those outside the top-left
    `size` = (h, w) are left out. Coordinates in [-1, 1], x to the right, y down the image.
    """
    h, w = size
    inside = (rows < h) & (cols < w)
    if not inside.all():
        mask = inside if pixel_axis == -1 else inside[:, None]
        flat = jnp.where(mask, flat, -jnp.inf)
    attention = jax.nn.softmax(flat, axis=pixel_axis)  # over pixels, per channel
    xs = np.where(inside, -1.0 + 2.0 * cols / max(w - 1, 1), 0.0).astype(np.float32)
    ys = np.where(inside, -1.0 + 2.0 * rows / max(h - 1, 1), 0.0).astype(np.float32)
    spec = "...pc,p->...c" if pixel_axis == -2 else "...cp,p->...c"
    return jnp.concatenate([jnp.einsum(spec, attention, xs), jnp.einsum(spec, attention, ys)],
                           axis=-1)


def _pixel_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = np.meshgrid(range(h), range(w), indexing="ij")
    return rows.reshape(-1), cols.reshape(-1)


def spatial_softmax(features: jax.Array) -> jax.Array:
    """Expected image coordinates of each channel's softmax over pixels (Levine et al. 2016).

    Args:
      features: [..., H, W, C] activations.

    Returns:
      [..., 2 * C] keypoints: (x, y) per channel, in [-1, 1] (x to the right, y down the image).
    """
    *lead, h, w, c = features.shape
    return _keypoints(features.reshape(*lead, h * w, c), *_pixel_grid(h, w), (h, w), -2)


def spatial_softmax_nchw(features: jax.Array, valid: tuple[int, int]) -> jax.Array:
    """`spatial_softmax` of the valid region `valid` = (h, w) of channels-first activations.

    features [..., C, H', W'] (H' >= h, W' >= w) -> [..., 2 * C], the same keypoints as
    `spatial_softmax` of features[..., :h, :w] moved to channels-last.
    """
    h, w = valid
    *lead, c, _, _ = features.shape
    flat = features[..., :h, :w].reshape(*lead, c, h * w)
    return _keypoints(flat, *_pixel_grid(h, w), valid, -1)


def spatial_softmax_s2d(features: jax.Array, r: int, valid: tuple[int, int]) -> jax.Array:
    """`spatial_softmax` of the valid top-left `valid` = (h, w) pixels of an s2d buffer.

    features [..., B, B', r r C] in `space_to_depth` layout; no transpose back to pixels (the
    softmax and the expected coordinates do not depend on the pixels' order).
    """
    *lead, hb, wb, rrc = features.shape
    flat = features.reshape(*lead, hb * wb * r * r, rrc // (r * r))  # pixels (I, J, sy, sx)
    blk_y, blk_x, sub_y, sub_x = np.meshgrid(range(hb), range(wb), range(r), range(r),
                                             indexing="ij")
    rows, cols = (r * blk_y + sub_y).reshape(-1), (r * blk_x + sub_x).reshape(-1)
    return _keypoints(flat, rows, cols, valid, -2)


class PallasConv(nn.Module):
    """`Conv`'s parameters, computed with its ReLU by the Pallas kernels of `pallas_conv`.

    Works on channels-first buffers with a valid region (see `pallas_conv`).
    """

    features: int
    dtype: str = "float32"
    input_grad: bool = True
    scale: float = 1.0  # the input's scale (1/255 for uint8 frames)
    impl: str = "fma"  # pallas_conv.IMPLS

    @nn.compact
    def __call__(self, x: jax.Array, valid: tuple[int, int]) -> jax.Array:
        """x [N, C, H, W] valid in `valid` -> [N, features, H, W] valid in (h - 2, w - 2)."""
        kernel = self.param("kernel", nn.linear.default_kernel_init,
                            (3, 3, x.shape[1], self.features), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,), jnp.float32)
        return pallas_conv.conv3x3_relu(x, kernel, bias, tuple(valid), self.scale,
                                        self.input_grad, self.dtype, self.impl)


def cnn_keypoints(frames: jax.Array, channels: int, dtype: str, conv_impl: str) -> jax.Array:
    """The image actor's CNN: 3 conv layers (3x3, `channels` filters, ReLU), spatial softmax.

    Called inside a module's compact method, whose submodules `Conv_0`..`Conv_2` (nn.Conv's
    parameters) it makes; `conv_impl` (CONV_IMPLS) picks how they are computed, all the same
    function. frames: uint8 [N, H, W, 3] -> [N, 2 * channels] keypoints.
    """
    if conv_impl in ("pallas", "pallas_dot"):
        impl = "dot" if conv_impl == "pallas_dot" else "fma"
        x, valid = pallas_conv.to_buffer(frames), frames.shape[-3:-1]
        for i in range(3):
            x = PallasConv(channels, dtype, input_grad=i > 0, scale=1 / 255 if i == 0 else 1.0,
                           impl=impl, name=f"Conv_{i}")(x, valid)
            valid = (valid[0] - 2, valid[1] - 2)
        return spatial_softmax_nchw(x.astype(jnp.float32), valid)
    if conv_impl in S2D_BLOCK:
        r, (h, w) = S2D_BLOCK[conv_impl], frames.shape[-3:-1]
        hb, wb = s2d_blocks(h, r), s2d_blocks(w, r)
        x = jnp.pad(frames, [(0, 0), (0, hb * r - h), (0, wb * r - w), (0, 0)])
        x = space_to_depth(x.astype(dtype) / jnp.asarray(255, dtype), r)
        for i in range(3):
            x = nn.relu(BlockConv(channels, r, dtype, input_grad=i > 0, name=f"Conv_{i}")(x))
        return spatial_softmax_s2d(x.astype(jnp.float32), r, (h - 6, w - 6))
    x = frames.astype(dtype) / jnp.asarray(255, dtype)
    for i in range(3):
        x = nn.relu(Conv(channels, dtype, input_grad=i > 0, impl=conv_impl, name=f"Conv_{i}")(x))
    return spatial_softmax(x.astype(jnp.float32))


class ImageActor(nn.Module):
    """mu(images, proprio) (SPEC §3): one CNN shared by all views, spatial-softmax keypoints.

    Each view goes through 3 conv layers (3x3, stride 1, `channels` filters, ReLU), then a
    channel-wise spatial softmax gives 2 * channels keypoint coordinates; the views' keypoints and
    the proprioception feed the same MLP as the state actor.

    `dtype` is the convolutions' compute dtype (their parameters stay float32); bfloat16 halves
    the activations' memory. The keypoints and the MLP are always float32. (On an H100, one
    seed's update ran no faster in bfloat16: see BENCHMARKS.md.)
    """

    act_dim: int = 5
    hidden: Sequence[int] = (256, 256)
    channels: int = 8
    # leading entries of the state observation: hand pose, opening, force
    proprio_dim: int = PROPRIO.stop
    dtype: str = "float32"  # compute dtype of the convolutions: float32 or bfloat16
    conv_impl: str = "xla"  # how the convolutions are computed (CONV_IMPLS; same results)

    @nn.compact
    def __call__(self, frames: jax.Array, obs: jax.Array) -> jax.Array:
        """frames: uint8 [..., V, H, W, 3]; obs: [..., obs_dim] (its proprioception is used)."""
        *lead, v, h, w, _ = frames.shape

        def head(keypoints):
            x = jnp.concatenate([keypoints, obs[..., : self.proprio_dim]], axis=-1)
            for size in self.hidden:
                x = nn.relu(nn.Dense(size)(x))
            return jnp.tanh(nn.Dense(self.act_dim)(x))

        keypoints = cnn_keypoints(frames.reshape(-1, h, w, 3), self.channels, self.dtype,
                                  self.conv_impl)
        return head(keypoints.reshape(*lead, v * 2 * self.channels))
