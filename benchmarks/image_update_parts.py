"""Where an image update's time goes: its parts timed alone, with XLA's FLOP and byte counts.

  python benchmarks/image_update_parts.py --seeds 5 --dtypes float32,bfloat16 --conv-impls xla,taps
  python benchmarks/image_update_parts.py --seeds 1 --size 16 --reps 2 --out /tmp/parts.json  # CPU
  python benchmarks/image_update_parts.py --seeds 1 --reps 1 --dtypes float32 --conv-impls xla \
      --cost-only --out results/benchmarks/image_update_cost_cpu.json  # XLA:CPU's counts

The image agent of a stacking run (CNN + spatial-softmax actor over two views, state critic),
vmapped over `--seeds`, each seed on its own fixed batch of 256 random transitions with random
uint8 frames. Each part runs `--reps` times in one compiled `lax.scan` (compile excluded, best of
two runs):

* `update`: one whole update (critic step, actor step, Polyak), as in training;
* `actor_forward`: mu(frames, proprio) at the batch (the target actor's pass at s' is one);
* `actor_forward_backward`: the gradient of mean mu with respect to the actor's parameters (the
  shape of the actor step's CNN work);
* `cnn_forward`: the three convolutions and the spatial softmax alone;
* `cnn_forward_backward`: their gradient with respect to the convolution kernels;
* `base_actions`: the base controller at s and s' of the batch.

For every part XLA's cost analysis of one repetition's program for one seed gives its FLOPs
and bytes accessed; divided by the measured time they give achieved FLOP/s and bytes/s, printed
beside the card's peaks (`PEAKS`; none on the CPU). `--conv-impls` times each
`agent.conv_impl` (for `taps` XLA counts the operations of its elementwise program, slices and
adds included, so compare times, not FLOPs; for `pallas` it takes the kernels' own estimates,
their arithmetic and each tap's load once). A convolution that fails to compile or run on the
card is recorded as an error row and the others go on. The JSON file (card, date, command,
git revision) is written after each convolution's rows.
"""

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))  # train_speed, beside this script
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import flax.linen as nn  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from train_speed import random_image_batch  # noqa: E402

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax.agent.networks import ImageActor, cnn_keypoints  # noqa: E402
from ddpgwb_jax.config import resolve  # noqa: E402
from ddpgwb_jax.controllers import make_controller  # noqa: E402
from ddpgwb_jax.distributed import card  # noqa: E402
from ddpgwb_jax.envs import make_env  # noqa: E402
from ddpgwb_jax.names import CONV_IMPLS  # noqa: E402
from ddpgwb_jax.training import agent_for, seed_keys  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# Published dense peaks (FLOP/s by dtype, memory bytes/s) of the cards this project runs on
PEAKS = {
    "H100": {"float32": 67e12, "tf32": 495e12, "bfloat16": 989e12, "bytes": 3.35e12},
    "H200": {"float32": 67e12, "tf32": 495e12, "bfloat16": 989e12, "bytes": 4.8e12},
}


def peaks_of(name: str) -> dict | None:
    return next((v for k, v in PEAKS.items() if k in name), None)


def cost(compiled) -> tuple[float, float]:
    """(FLOPs, bytes accessed) of a compiled program by XLA's cost analysis (0 if unknown)."""
    analysis = compiled.cost_analysis()
    if isinstance(analysis, (list, tuple)):
        analysis = analysis[0] if analysis else {}
    analysis = analysis or {}
    return float(analysis.get("flops", 0.0)), float(analysis.get("bytes accessed", 0.0))


def time_compiled(fn, args) -> tuple[float, float]:
    """(best seconds of two runs, compile seconds) of jit(fn)(*args)."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))
    best = float("inf")
    for _ in range(2):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - t0)
    return best, compile_s


class _Convs(nn.Module):
    """ImageActor's convolutions and spatial softmax alone (its parameters' names)."""

    channels: int = 8
    dtype: str = "float32"
    impl: str = "xla"

    @nn.compact
    def __call__(self, frames: jax.Array) -> jax.Array:
        return cnn_keypoints(frames.reshape(-1, *frames.shape[-3:]), self.channels, self.dtype,
                             self.impl)


def _f(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


PARTS = ("update", "actor_forward", "actor_forward_backward", "cnn_forward",
         "cnn_forward_backward", "base_actions")


def parts(num_seeds: int, dtype: str, size: int, reps: int, impl: str = "xla",
          cost_only: bool = False, only: tuple[str, ...] = PARTS) -> list[dict]:
    """The rows of one dtype and convolution: each part's time per seed-repetition, its cost.

    `cost_only`: XLA's counts alone, no timing (the rows' times and rates are None). `only`:
    the parts to measure (PARTS).
    """
    cfg = resolve(["obs=image", f"image_size={size}", f"agent.image_dtype={dtype}",
                   f"agent.conv_impl={impl}"])
    env = make_env("stacking")
    base = make_controller("stacking")
    shape = (2, size, size, 3)
    agent = agent_for(cfg, env, [base], image_shape=shape)
    convs = _Convs(channels=ImageActor.channels, dtype=dtype, impl=impl)
    n = cfg.agent.batch_size

    def setup(key):
        k_agent, k_data = jax.random.split(key)
        batch = random_image_batch(k_data, n, shape)
        agent_state = agent.init(k_agent)
        return agent_state, batch, agent_state.actor_params  # the actor's parameters, moved

    def mu(params, batch):  # the agent's own actor
        return agent.act(params, batch.obs, batch.frames)

    def cnn(params, frames):  # its convolutions and spatial softmax, on its parameters
        conv_params = {k: v for k, v in params["params"].items() if k.startswith("Conv_")}
        return convs.apply({"params": conv_params}, frames)

    def repeat(step):
        # `reps` dependent repetitions of `step(carry) -> carry`, so none is optimised away
        def run(carry):
            return jax.lax.scan(lambda c, _: (step(c), None), carry, None, length=reps)[0]
        return jax.vmap(run)

    def update(state):
        agent_state, batch, params = state
        return agent.update(agent_state, batch)[0], batch, params

    def actor_forward(state):
        agent_state, batch, params = state
        a = mu(params, batch)
        return agent_state, batch._replace(obs=batch.obs + 1e-9 * jnp.mean(a)), params

    def actor_forward_backward(state):
        agent_state, batch, params = state
        g = jax.grad(lambda p: jnp.mean(mu(p, batch)))(params)
        return agent_state, batch, jax.tree.map(lambda p, d: p - 1e-9 * d, params, g)

    def cnn_forward(state):
        agent_state, batch, params = state
        k = cnn(params, batch.frames)
        return agent_state, batch._replace(obs=batch.obs + 1e-9 * jnp.mean(k)), params

    def cnn_forward_backward(state):
        agent_state, batch, params = state
        g = jax.grad(lambda p: jnp.mean(cnn(p, batch.frames)))(params)
        return agent_state, batch, jax.tree.map(lambda p, d: p - 1e-9 * d, params, g)

    def base_actions(state):
        agent_state, batch, params = state
        a = jax.vmap(base)(batch.obs) + jax.vmap(base)(batch.next_obs)
        return agent_state, batch._replace(obs=batch.obs + 1e-9 * jnp.mean(a)), params

    state = jax.jit(jax.vmap(setup))(seed_keys(dataclasses.replace(cfg, seeds=num_seeds)))
    one_seed = jax.tree.map(lambda x: x[0], state)
    check = {}
    if impl != "xla":  # on this card, the same keypoints and kernel gradients as XLA's
        _, batch, params = one_seed
        xla = _Convs(channels=ImageActor.channels, dtype=dtype)
        conv_params = {"params": {k: v for k, v in params["params"].items()
                                  if k.startswith("Conv_")}}

        def both(module):
            f = jax.jit(lambda p: module.apply(p, batch.frames))
            g = jax.jit(jax.grad(lambda p: jnp.sum(module.apply(p, batch.frames) ** 2)))
            return f(conv_params), g(conv_params)

        (k1, g1), (k2, g2) = both(convs), both(xla)
        check = {"max_keypoint_err_vs_xla": float(jnp.abs(k1 - k2).max()),
                 "max_rel_grad_err_vs_xla": max(
                     float(jnp.abs(a - b).max() / (jnp.abs(b).max() + 1e-30))
                     for a, b in zip(jax.tree.leaves(g1), jax.tree.leaves(g2), strict=True))}
        print(f"{impl} {dtype} against xla: {check}", flush=True)
    rows = []
    for name, step in (("update", update), ("actor_forward", actor_forward),
                       ("actor_forward_backward", actor_forward_backward),
                       ("cnn_forward", cnn_forward),
                       ("cnn_forward_backward", cnn_forward_backward),
                       ("base_actions", base_actions)):
        if name not in only:
            continue
        seconds, compile_s = (None, None) if cost_only else time_compiled(repeat(step), (state,))
        # XLA counts a loop's body once (the repetitions' scan, and the loop over seeds that
        # keeps vmapped convolutions fast), so the cost is that of one step of one seed
        flops, nbytes = cost(jax.jit(step).lower(one_seed).compile())
        per = num_seeds * reps
        flops, nbytes = flops * per, nbytes * per  # of the timed program
        timed = seconds is not None
        rows.append({"part": name, "dtype": dtype, "conv_impl": impl, "seeds": num_seeds,
                     "image_size": size, "reps": reps,
                     "ms_per_seed_rep": round(1e3 * seconds / per, 4) if timed else None,
                     "compile_s": round(compile_s, 1) if timed else None,
                     "gflop_per_seed_rep": round(flops / per / 1e9, 4),
                     "mb_per_seed_rep": round(nbytes / per / 1e6, 3),
                     "tflop_per_s": round(flops / seconds / 1e12, 3) if timed else None,
                     "tb_per_s": round(nbytes / seconds / 1e12, 4) if timed else None, **check})
        r = rows[-1]
        print(f"| {name} | {dtype} | {impl} | {_f(r['ms_per_seed_rep'], '.3f')} "
              f"| {r['gflop_per_seed_rep']:.2f} | {r['mb_per_seed_rep']:.1f} "
              f"| {_f(r['tflop_per_s'], '.2f')} | {_f(r['tb_per_s'], '.3f')} |", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--dtypes", default="float32,bfloat16")
    p.add_argument("--conv-impls", default="xla,taps", help="agent.conv_impl values to time")
    p.add_argument("--parts", default=",".join(PARTS), help="the parts to time (default all)")
    p.add_argument("--size", type=int, default=128, help="image height and width")
    p.add_argument("--reps", type=int, default=20, help="repetitions of each part per timing")
    p.add_argument("--cost-only", action="store_true",
                   help="XLA's FLOP and byte counts alone, no timing (e.g. XLA:CPU's, which "
                        "counts the convolutions that XLA:GPU's library calls leave out)")
    p.add_argument("--out",
                   default=str(ROOT / "results" / "benchmarks" / "image_update_parts.json"))
    args = p.parse_args(argv)
    dtypes = args.dtypes.split(",")
    bad = [d for d in dtypes if d not in ("float32", "bfloat16")]
    if bad:
        p.error(f"unknown dtype {bad[0]!r}; valid dtypes: float32, bfloat16")
    impls = args.conv_impls.split(",")
    bad = [i for i in impls if i not in CONV_IMPLS]
    if bad:
        p.error(f"unknown conv impl {bad[0]!r}; valid: {', '.join(CONV_IMPLS)}")
    only = tuple(args.parts.split(","))
    bad = [q for q in only if q not in PARTS]
    if bad:
        p.error(f"unknown part {bad[0]!r}; valid: {', '.join(PARTS)}")
    name = card()
    print(f"{name}: {args.seeds} seeds, batch 256, 2 views of {args.size}x{args.size}")
    print("| part | dtype | conv | ms per seed | GFLOP per seed | MB per seed | TFLOP/s | TB/s |")
    print("|---|---|---|---|---|---|---|---|")
    peaks = peaks_of(name)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows, failed = [], 0
    for i in impls:
        for d in dtypes:
            try:
                rows.extend(parts(args.seeds, d, args.size, args.reps, i, args.cost_only, only))
            except Exception as e:  # noqa: BLE001  (a kernel the card's compiler refuses)
                failed += 1
                message = f"{type(e).__name__}: {e}".splitlines()[0][:300]
                print(f"| {i} | {d} | failed: {message} |", flush=True)
                rows.append({"dtype": d, "conv_impl": i, "error": message})
            doc = {**provenance.stamp(), "card": name, "peaks": peaks,
                   "cost_only": args.cost_only, "rows": rows}
            out.write_text(json.dumps(doc, indent=2) + "\n")
    if peaks:
        print(f"peaks of {name}: {peaks['float32'] / 1e12:.0f} TFLOP/s float32, "
              f"{peaks['bfloat16'] / 1e12:.0f} bfloat16 (dense), {peaks['bytes'] / 1e12:.2f} TB/s")
    print(f"wrote {out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
