"""The image CNN's 3x3 convolutions as Pallas kernels: conv + bias + ReLU, and its gradient.

`agent.conv_impl=pallas`. Each layer is one kernel launch that reads its input once per tap
from cache and writes its activation once, and whose backward pass is two kernels (the input
gradient, a transposed convolution; the kernel and bias gradients, per image, summed after).
One program handles one image; vmapping (images, seeds) adds grid axes, so per-seed kernels
stay one launch (no grouped convolution).

Layout: activations are channels-first buffers of one fixed size per image, `[N, C, H, W]`,
W a power of two (the kernels' loads are rows of W lanes). A layer's output keeps its input's
buffer size: its valid region is `(hv - 2, wv - 2)` of the input's `(hv, wv)` and everything
outside it is stored as 0, so the next layer reads zeros there and no slicing happens between
layers. `to_buffer` makes the first buffer from the frames.

On a GPU the kernels are compiled by Triton; elsewhere they run in Pallas' interpret mode (the
same program evaluated by XLA), which is how the CPU tests check them against `lax.conv`.
"""

import functools

import jax
import jax.numpy as jnp
from jax import lax
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plgpu

ROWS = 8  # output rows per step of the forward and input-gradient loops
NUM_WARPS = 4


def _interpret() -> bool:
    return jax.default_backend() != "gpu"


def _call(kernel, out_shape, flops, nbytes, grid=(), name=None):
    """One image's kernel (vmapped over images by the caller).

    `flops` and `nbytes` are its cost as it runs (each tap's load counted once: the re-reads
    hit the cache), for XLA's cost analysis, which cannot see inside a kernel.
    """
    params = None if _interpret() else plgpu.CompilerParams(num_warps=NUM_WARPS)
    return pl.pallas_call(kernel, out_shape=out_shape, grid=grid, interpret=_interpret(),
                          compiler_params=params, name=name,
                          cost_estimate=pl.CostEstimate(flops=int(flops), transcendentals=0,
                                                        bytes_accessed=int(nbytes)))


def _kernel_scalars(k_ref, c_in, c_out):
    """k[dy][dx][ci][co] as scalars loaded once per program (kernel flat, HWIO order)."""
    return [[[[k_ref[((dy * 3 + dx) * c_in + ci) * c_out + co] for co in range(c_out)]
              for ci in range(c_in)] for dx in range(3)] for dy in range(3)]


def _tap_sums(src_ref, relu_ref, weight, rows, c, n_src, n_dst, h, w, sign, scale):
    """One block's sums over taps and source channels (the forward and input-gradient kernels).

    acc[d] = the sum over taps and s of src[s] shifted by sign * tap, times weight(dy, dx, s,
    d); 0 outside the buffer, and (with `relu_ref`) where relu_ref is not positive (the ReLU's
    gradient). rows and c: the block's [ROWS, W] row and column indices.
    """
    acc = [jnp.zeros(rows.shape, jnp.float32) for _ in range(n_dst)]
    for dy in range(3):
        for dx in range(3):
            rr, cc = rows + sign * dy, c + sign * dx
            mask = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
            at = rr * w + cc
            for src in range(n_src):
                t = plgpu.load(src_ref.at[src * h * w + at], mask=mask, other=0)
                t = t.astype(jnp.float32) * scale
                if relu_ref is not None:
                    t = jnp.where(plgpu.load(relu_ref.at[src * h * w + at], mask=mask, other=0)
                                  > 0, t, 0.0)
                for dst in range(n_dst):
                    acc[dst] = acc[dst] + t * weight(dy, dx, src, dst)
    return acc


def _fwd_kernel(x_ref, k_ref, b_ref, o_ref, *, c_in, c_out, h, w, valid, scale):
    hv, wv = valid  # the output's valid rows and columns
    kv = _kernel_scalars(k_ref, c_in, c_out)
    bias = [b_ref[co] for co in range(c_out)]
    r = lax.broadcasted_iota(jnp.int32, (ROWS, w), 0)
    c = lax.broadcasted_iota(jnp.int32, (ROWS, w), 1)

    def block(i, carry):
        rows = i * ROWS + r
        acc = _tap_sums(x_ref, None, lambda dy, dx, ci, co: kv[dy][dx][ci][co], rows, c,
                        c_in, c_out, h, w, 1, scale)
        keep = (rows < hv) & (c < wv)
        for co in range(c_out):
            y = jnp.where(keep, jnp.maximum(acc[co] + bias[co], 0.0), 0.0)
            plgpu.store(o_ref.at[co * h * w + rows * w + c], y.astype(o_ref.dtype),
                        mask=rows < h)
        return carry

    lax.fori_loop(0, pl.cdiv(h, ROWS), block, 0)


def _dx_kernel(g_ref, y_ref, k_ref, o_ref, *, c_in, c_out, h, w):
    """dx[ci, y, x] = sum over taps and co of gz[co, y - dy, x - dx] k[dy, dx, ci, co]."""
    kv = _kernel_scalars(k_ref, c_in, c_out)
    r = lax.broadcasted_iota(jnp.int32, (ROWS, w), 0)
    c = lax.broadcasted_iota(jnp.int32, (ROWS, w), 1)

    def block(i, carry):
        rows = i * ROWS + r
        acc = _tap_sums(g_ref, y_ref, lambda dy, dx, co, ci: kv[dy][dx][ci][co], rows, c,
                        c_out, c_in, h, w, -1, 1.0)
        for ci in range(c_in):
            plgpu.store(o_ref.at[ci * h * w + rows * w + c], acc[ci].astype(o_ref.dtype),
                        mask=rows < h)
        return carry

    lax.fori_loop(0, pl.cdiv(h, ROWS), block, 0)


def _dk_kernel(x_ref, g_ref, y_ref, o_ref, *, c_in, c_out, h, w, scale):
    """Program t < 9: one image's dk[t, ci, co]; program 9: its db[co] (sums over pixels)."""
    t = pl.program_id(0)
    c = lax.broadcasted_iota(jnp.int32, (1, w), 1)

    def gz_row(row, co):
        at = co * h * w + row * w + c
        g = plgpu.load(g_ref.at[at]).astype(jnp.float32)
        y = plgpu.load(y_ref.at[at])
        return jnp.where(y > 0, g, 0.0)

    @pl.when(t < 9)
    def _():
        dy, dx = t // 3, t % 3

        def row_step(row, acc):
            gz = [gz_row(row, co) for co in range(c_out)]
            rr, cc = row + dy, c + dx
            mask = (rr < h) & (cc < w)
            new = []
            for ci in range(c_in):
                xs = plgpu.load(x_ref.at[ci * h * w + rr * w + cc], mask=mask, other=0)
                xs = xs.astype(jnp.float32) * scale
                new.extend(acc[ci * c_out + co] + xs * gz[co] for co in range(c_out))
            return tuple(new)

        acc = lax.fori_loop(0, h, row_step,
                            tuple(jnp.zeros((1, w), jnp.float32) for _ in range(c_in * c_out)))
        for i in range(c_in * c_out):
            o_ref[t * c_in * c_out + i] = jnp.sum(acc[i])

    @pl.when(t == 9)
    def _():
        def row_step(row, acc):
            return tuple(a + gz_row(row, co) for co, a in enumerate(acc))

        acc = lax.fori_loop(0, h, row_step,
                            tuple(jnp.zeros((1, w), jnp.float32) for _ in range(c_out)))
        for co in range(c_out):
            o_ref[9 * c_in * c_out + co] = jnp.sum(acc[co])


# --- the same three kernels on the tensor cores (`agent.conv_impl=pallas_dot`) ---------------
#
# A convolution is a matrix product over its taps: out[p, co] = sum_j X[p, j] K[j, co], with
# j = (tap, ci) and X[p, j] the input at pixel p shifted by the tap. The kernels below gather
# X in chunks of 16 columns (the smallest dot the tensor cores take), so that 9 x 8 taps and
# channels are 5 products of [P, 16] x [16, 16] per block of P pixels (3-channel frames: 2),
# the output channels padded from 8 to 16. The kernel gradient is the same gather's product
# over pixels: dk[j, co] = sum_p X[p, j] gz[p, co]. Stores index every lane by its own
# (channel, pixel), masked lanes too: they stay distinct, which interpret mode needs (a masked
# store there writes back what it read, so two lanes on one address could undo each other).

DOT_ROWS = 1  # image rows per block of pixels in the tensor-core kernels
CHUNK = 16


def _chunk_columns(chunk, c):
    """(dy, dx, channel, real) of the columns of chunk `chunk` of j = tap * c + channel."""
    j = chunk * CHUNK + lax.broadcasted_iota(jnp.int32, (1, CHUNK), 1)
    tap = j // c
    return tap // 3, tap % 3, j % c, j < 9 * c


def _pixels(block, w):
    p = lax.broadcasted_iota(jnp.int32, (DOT_ROWS * w, 1), 0)
    return block * DOT_ROWS + p // w, p % w


def _kernel_chunks(k_ref, c_in, c_out, transposed):
    """The kernel's [16, 16] chunks, zero-padded.

    Rows j = (tap, c_in) (transposed: (tap, c_out)), columns the other channel.
    """
    c_rows, c_cols = (c_out, c_in) if transposed else (c_in, c_out)
    col = lax.broadcasted_iota(jnp.int32, (CHUNK, CHUNK), 1)
    row = lax.broadcasted_iota(jnp.int32, (CHUNK, CHUNK), 0)
    chunks = []
    for chunk in range(pl.cdiv(9 * c_rows, CHUNK)):
        j = chunk * CHUNK + row
        tap, a = j // c_rows, j % c_rows
        ci, co = (col, a) if transposed else (a, col)
        mask = (j < 9 * c_rows) & (col < c_cols)
        at = jnp.where(mask, (tap * c_in + ci) * c_out + co, 0)
        chunks.append(plgpu.load(k_ref.at[at], mask=mask, other=0.0))
    return chunks


def _gather(ref, chunk, c, h, w, y, x, sign, relu_ref=None):
    """X[p, j] of a chunk: ref's channel j % c at pixel (y, x) + sign * tap offset.

    0 outside the buffer; with `relu_ref`, also 0 where relu_ref is not positive (the ReLU's
    gradient).
    """
    dy, dx, ch, real = _chunk_columns(chunk, c)
    rr, cc = y + sign * dy, x + sign * dx
    mask = real & (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    at = jnp.where(mask, ch * h * w + rr * w + cc, 0)
    v = plgpu.load(ref.at[at], mask=mask, other=0).astype(jnp.float32)
    if relu_ref is not None:
        v = jnp.where(plgpu.load(relu_ref.at[at], mask=mask, other=0) > 0, v, 0.0)
    return v


def _dot(a, b, dtype):
    return plgpu.dot(a.astype(dtype), b.astype(dtype))


def _fwd_dot_kernel(x_ref, k_ref, b_ref, o_ref, *, c_in, c_out, h, w, valid, scale, dtype):
    hv, wv = valid
    chunks = _kernel_chunks(k_ref, c_in, c_out, transposed=False)
    co = lax.broadcasted_iota(jnp.int32, (1, CHUNK), 1)
    bias = plgpu.load(b_ref.at[jnp.where(co < c_out, co, 0)], mask=co < c_out, other=0.0)

    def block(i, carry):
        y, x = _pixels(i, w)
        acc = jnp.zeros((DOT_ROWS * w, CHUNK), jnp.float32)
        for chunk, k in enumerate(chunks):
            acc = acc + _dot(_gather(x_ref, chunk, c_in, h, w, y, x, 1) * scale, k, dtype)
        keep = (y < hv) & (x < wv)
        out = jnp.where(keep, jnp.maximum(acc + bias, 0.0), 0.0)
        mask = (co < c_out) & (y < h)
        plgpu.store(o_ref.at[co * h * w + y * w + x],
                    out.astype(o_ref.dtype), mask=mask)
        return carry

    lax.fori_loop(0, pl.cdiv(h, DOT_ROWS), block, 0)


def _dx_dot_kernel(g_ref, y_ref, k_ref, o_ref, *, c_in, c_out, h, w, dtype):
    chunks = _kernel_chunks(k_ref, c_in, c_out, transposed=True)
    ci = lax.broadcasted_iota(jnp.int32, (1, CHUNK), 1)

    def block(i, carry):
        y, x = _pixels(i, w)
        acc = jnp.zeros((DOT_ROWS * w, CHUNK), jnp.float32)
        for chunk, k in enumerate(chunks):
            acc = acc + _dot(_gather(g_ref, chunk, c_out, h, w, y, x, -1, relu_ref=y_ref), k,
                             dtype)
        mask = (ci < c_in) & (y < h)
        plgpu.store(o_ref.at[ci * h * w + y * w + x],
                    acc.astype(o_ref.dtype), mask=mask)
        return carry

    lax.fori_loop(0, pl.cdiv(h, DOT_ROWS), block, 0)


def _dk_dot_kernel(x_ref, g_ref, y_ref, o_ref, *, c_in, c_out, h, w, scale, dtype):
    """One image's dk (rows j = (tap, ci), flat) and, after it, db."""
    n_chunks = pl.cdiv(9 * c_in, CHUNK)
    co = lax.broadcasted_iota(jnp.int32, (1, CHUNK), 1)

    def block(i, acc):
        y, x = _pixels(i, w)
        mask = (co < c_out) & (y < h)
        at = jnp.where(mask, co * h * w + y * w + x, 0)
        g = plgpu.load(g_ref.at[at], mask=mask, other=0).astype(jnp.float32)
        gz = jnp.where(plgpu.load(y_ref.at[at], mask=mask, other=0) > 0, g, 0.0)
        new = [a + plgpu.dot(_gather(x_ref, chunk, c_in, h, w, y, x, 1).astype(dtype) * scale,
                             gz.astype(dtype), trans_a=True)
               for chunk, a in enumerate(acc[:-1])]
        return (*new, acc[-1] + jnp.sum(gz, axis=0, keepdims=True))

    init = tuple(jnp.zeros((CHUNK, CHUNK), jnp.float32) for _ in range(n_chunks)) + \
        (jnp.zeros((1, CHUNK), jnp.float32),)
    acc = lax.fori_loop(0, pl.cdiv(h, DOT_ROWS), block, init)
    row = lax.broadcasted_iota(jnp.int32, (CHUNK, CHUNK), 0)
    col = lax.broadcasted_iota(jnp.int32, (CHUNK, CHUNK), 1)
    for chunk, a in enumerate(acc[:-1]):
        j = chunk * CHUNK + row
        mask = (j < 9 * c_in) & (col < c_out)
        plgpu.store(o_ref.at[j * c_out + col], a, mask=mask)
    mask = co < c_out
    plgpu.store(o_ref.at[9 * c_in * c_out + co], acc[-1], mask=mask)


def _check(x, kernel):
    n, c_in, h, w = x.shape
    if kernel.shape[:3] != (3, 3, c_in):
        raise ValueError(f"kernel {kernel.shape} does not fit input channels {c_in}")
    if w & (w - 1):
        raise ValueError(f"the buffer's width must be a power of two, got {w}")
    return n, c_in, kernel.shape[3], h, w


def _forward(x, kernel, bias, valid, scale, dtype, impl):
    n, c_in, c_out, h, w = _check(x, kernel)
    out_valid = (valid[0] - 2, valid[1] - 2)
    px = h * w
    kernel_fn = (functools.partial(_fwd_dot_kernel, dtype=dtype) if impl == "dot"
                 else _fwd_kernel)
    run = _call(functools.partial(kernel_fn, c_in=c_in, c_out=c_out, h=h, w=w,
                                  valid=out_valid, scale=scale),
                jax.ShapeDtypeStruct((c_out * px,), dtype), 18 * c_in * c_out * px,
                px * (c_in * x.dtype.itemsize + c_out * dtype.itemsize), name="conv3x3_relu")
    y = jax.vmap(run, in_axes=(0, None, None))(
        x.reshape(n, -1), kernel.astype(jnp.float32).reshape(-1), bias.astype(jnp.float32))
    return y.reshape(n, c_out, h, w)


IMPLS = ("fma", "dot")


@functools.partial(jax.custom_vjp, nondiff_argnums=(3, 4, 5, 6, 7))
def conv3x3_relu(x, kernel, bias, valid, scale=1.0, input_grad=True, dtype="float32",
                 impl="fma"):
    """relu(conv(x * scale, kernel) + bias) on channels-first buffers (see the module's doc).

    x [N, C_in, H, W] (any real dtype: uint8 frames with scale 1/255), valid region `valid` =
    (hv, wv); kernel [3, 3, C_in, C_out] (HWIO, as flax's), bias [C_out]. Returns [N, C_out, H,
    W] in `dtype`, valid in (hv - 2, wv - 2) and 0 elsewhere. `input_grad=False`: no gradient
    with respect to x (an image). `impl`: "fma", the products one tap and channel at a time
    on the CUDA cores; "dot", taps and channels gathered into matrix products on the tensor
    cores (TF32 for float32, which rounds the products' inputs to 10 mantissa bits).
    """
    return _forward(x, kernel, bias, valid, scale, jnp.dtype(dtype), impl)


def _vjp_fwd(x, kernel, bias, valid, scale, input_grad, dtype, impl):
    y = _forward(x, kernel, bias, valid, scale, jnp.dtype(dtype), impl)
    return y, (x, kernel, bias, y)


def _vjp_bwd(valid, scale, input_grad, dtype, impl, res, g):
    x, kernel, bias, y = res
    n, c_in, c_out, h, w = _check(x, kernel)
    flat_k = kernel.astype(jnp.float32).reshape(-1)
    g, yf = g.reshape(n, -1), y.reshape(n, -1)
    px, gy_bytes = h * w, c_out * h * w * (g.dtype.itemsize + y.dtype.itemsize)
    dot, dtype = impl == "dot", jnp.dtype(dtype)
    dk_fn = functools.partial(_dk_dot_kernel, dtype=dtype) if dot else _dk_kernel
    dk_run = _call(functools.partial(dk_fn, c_in=c_in, c_out=c_out, h=h, w=w, scale=scale),
                   jax.ShapeDtypeStruct((9 * c_in * c_out + c_out,), jnp.float32),
                   18 * c_in * c_out * px + c_out * px,
                   (1 if dot else 10) * gy_bytes + (1 if dot else 9) * c_in * px
                   * x.dtype.itemsize, grid=() if dot else (10,), name="conv3x3_relu_dk")
    parts = jax.vmap(dk_run)(x.reshape(n, -1), g, yf).sum(0)
    dk = parts[: 9 * c_in * c_out].reshape(kernel.shape).astype(kernel.dtype)
    db = parts[9 * c_in * c_out:].astype(bias.dtype)
    if not jnp.issubdtype(x.dtype, jnp.inexact):
        dx = None  # integer frames have no cotangent
    elif input_grad:
        dx_fn = functools.partial(_dx_dot_kernel, dtype=dtype) if dot else _dx_kernel
        dx_run = _call(functools.partial(dx_fn, c_in=c_in, c_out=c_out, h=h, w=w),
                       jax.ShapeDtypeStruct((c_in * px,), x.dtype), 18 * c_in * c_out * px,
                       gy_bytes + c_in * px * x.dtype.itemsize, name="conv3x3_relu_dx")
        dx = jax.vmap(dx_run, in_axes=(0, 0, None))(g, yf, flat_k).reshape(x.shape) * scale
    else:
        dx = jnp.zeros_like(x)
    return dx, dk, db


conv3x3_relu.defvjp(_vjp_fwd, _vjp_bwd)


def to_buffer(frames: jax.Array) -> jax.Array:
    """uint8 frames [N, H, W, 3] -> a channels-first buffer [N, 3, H, W'].

    W' is W padded to a power of two with zeros (which the valid regions leave out).
    """
    w = frames.shape[-2]
    x = jnp.moveaxis(frames, -1, 1)
    width = pl.next_power_of_2(w)
    return x if width == w else jnp.pad(x, ((0, 0), (0, 0), (0, 0), (0, width - w)))
