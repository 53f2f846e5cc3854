"""Time of the image actor's CNN gradient with seeds vmapped: XLA's grouped convolution vs a loop.

  python benchmarks/cnn_vmap.py --seeds 1,5 --out results/benchmarks/cnn_vmap.json

The CNN of SPEC §3 (3 conv layers 3x3, 8 channels, ReLU, spatial softmax) on a batch of 256
transitions x 2 views of 128 x 128, with one set of kernels per seed. `grouped`: the plain
convolution vmapped over seeds, which XLA turns into a grouped convolution; `looped`: the actor's
`conv3x3`, whose vmap over kernels runs the seeds' convolutions one after another; `patches`:
im2col and a matmul (more memory, a batched matmul under vmap); `shifted`: nine shifted slices
times the kernel's taps, summed over channels (elementwise, which XLA can fuse); `taps`: the
actor's `conv3x3_taps` (`agent.conv_impl=taps`: every tap of every channel a slice times a
kernel row, no reduction); `taps_dk_conv`: the taps forward and input gradient with the kernel
gradient of `looped`; `nchw`: the plain convolution on channels-first activations
(vmapped over kernels: grouped). Milliseconds per forward pass and per gradient (with respect
to the kernels), best of 5 after a compile.
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from jax import lax  # noqa: E402

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax.agent.networks import (  # noqa: E402
    _conv,
    conv3x3,
    conv3x3_taps,
    conv3x3_taps_dk_conv,
    spatial_softmax,
)


def _patches(x, k, first):
    """The convolution as im2col and a matmul (vmapped over kernels: a batched matmul)."""
    p = lax.conv_general_dilated_patches(x, (3, 3), (1, 1), "VALID",
                                         dimension_numbers=("NHWC", "HWIO", "NHWC"))
    return jnp.einsum("nhwp,pd->nhwd", p, k.transpose(2, 0, 1, 3).reshape(-1, k.shape[-1]))


def _shifted(x, k, first):
    """The convolution as nine shifted multiply-adds over channels (elementwise; XLA can fuse)."""
    h, w = x.shape[1] - 2, x.shape[2] - 2
    return sum((x[:, dy:dy + h, dx:dx + w, :, None] * k[dy, dx]).sum(-2)
               for dy in range(3) for dx in range(3))




def _nchw(x, k, first):
    """The convolution with channels-first activations (XLA may drop the paired transposes)."""
    y = lax.conv_general_dilated(x.transpose(0, 3, 1, 2), k, (1, 1), "VALID",
                                 dimension_numbers=("NCHW", "HWIO", "NCHW"))
    return y.transpose(0, 2, 3, 1)


IMPLS = {"grouped": lambda x, k, first: _conv(x, k),
         "looped": lambda x, k, first: conv3x3(x, k, not first),
         "patches": _patches,
         "shifted": _shifted,
         "taps": lambda x, k, first: conv3x3_taps(x, k),
         "taps_dk_conv": lambda x, k, first: conv3x3_taps_dk_conv(x, k, not first),
         "nchw": _nchw}


def cnn(impl, kernels, images, dtype):
    x = images.astype(dtype) / jnp.asarray(255, dtype)
    for i, k in enumerate(kernels):
        x = jax.nn.relu(IMPLS[impl](x, k.astype(dtype), i == 0))
    return spatial_softmax(x.astype(jnp.float32)).sum()


def best_ms(fn, *args, repeats: int = 5) -> float:
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return round(best * 1e3, 2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1,5")
    parser.add_argument("--dtypes", default="float32,bfloat16")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--impls", default=",".join(IMPLS))
    parser.add_argument("--out", default="")
    args = parser.parse_args()
    for impl in args.impls.split(","):
        if impl not in IMPLS:
            parser.error(f"unknown impl {impl!r}; valid: {', '.join(IMPLS)}")
    rows = []
    print("| seeds | dtype | impl | forward ms | gradient ms |\n|---|---|---|---|---|")
    for seeds in (int(s) for s in args.seeds.split(",")):
        keys = jax.random.split(jax.random.key(0), 4)
        images = jax.random.randint(keys[0], (seeds, 2 * args.batch, args.size, args.size, 3), 0,
                                    256).astype(jnp.uint8)
        kernels = [0.2 * jax.random.normal(k, (seeds, 3, 3, c, 8))
                   for k, c in zip(keys[1:], (3, 8, 8), strict=True)]
        for dtype in args.dtypes.split(","):
            for impl in args.impls.split(","):
                def f(ks, im, impl=impl, dtype=dtype):
                    return cnn(impl, ks, im, jnp.dtype(dtype))

                row = {"seeds": seeds, "dtype": dtype, "impl": impl, "batch": args.batch,
                       "views": 2, "size": args.size,
                       "forward_ms": best_ms(jax.jit(jax.vmap(f)), kernels, images),
                       "gradient_ms": best_ms(jax.jit(jax.vmap(jax.grad(f))), kernels, images)}
                rows.append(row)
                print(f"| {seeds} | {dtype} | {impl} | {row['forward_ms']} | "
                      f"{row['gradient_ms']} |", flush=True)
    if args.out:
        doc = {**provenance.stamp(), "rows": rows}
        Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
