"""How well the actor network imitates the base controller, per choice of network input.

  python experiments/bc_probe.py --task stacking --rounds 3 --episodes 64

The behaviour-cloning half of DDPGwB in isolation (no critic): the actor is fitted by squared
error to the base controller's action on states from the base controller's own noisy episodes,
then on states from episodes where the actor itself acts half the time (DAgger rounds, every
state relabelled by the base controller). After each round the noise-free actor is tested. The
three inputs: the raw 20-D state (the paper's), the state scaled by the env's centre and spread
(`agent.obs_norm`), and that plus the env's offset features (`agent.rel_features`). All three
share one network shape (unused inputs are zero) and the same data schedule and keys.
Writes results/probes/bc_probe_<task>.json and prints a table of test success per round.
"""

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from ddpgwb_jax import _xla  # noqa: E402

_xla.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402

from ddpgwb_jax import provenance  # noqa: E402
from ddpgwb_jax.agent.networks import Actor  # noqa: E402
from ddpgwb_jax.controllers import make_controller  # noqa: E402
from ddpgwb_jax.envs import make_env  # noqa: E402
from ddpgwb_jax.evaluation import evaluate  # noqa: E402

N_FEATURES = 8


def input_fns(env) -> dict:
    """Name -> obs [..., 20] -> network input [..., 20 + N_FEATURES] (zeros where unused)."""
    centre, spread = (jnp.asarray(x) for x in env.obs_scale)

    def pad(x):
        return jnp.concatenate([x, jnp.zeros((*x.shape[:-1], N_FEATURES))], -1)

    return {
        "raw state (paper)": pad,
        "scaled state (obs_norm)": lambda o: pad((o - centre) / spread),
        "scaled state + offsets (obs_norm, rel_features)":
            lambda o: jnp.concatenate([(o - centre) / spread, env.obs_features(o)], -1),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="stacking")
    p.add_argument("--rounds", type=int, default=3, help="DAgger rounds after the first fit")
    p.add_argument("--episodes", type=int, default=64, help="episodes per data round and per test")
    p.add_argument("--steps", type=int, default=5000, help="gradient steps per round")
    p.add_argument("--mix", type=float, default=0.5, help="share of actor steps in DAgger rounds")
    p.add_argument("--noise", type=float, default=0.1)
    p.add_argument("--out", default="")
    args = p.parse_args()

    env = make_env(args.task)
    base = make_controller(args.task)
    actor = Actor(act_dim=env.act_dim)
    inputs = input_fns(env)
    fns = list(inputs.values())
    optimiser = optax.adam(1e-3)
    n = args.episodes

    def mu(params, which, obs):
        return jax.lax.switch(which, [lambda o, f=f: actor.apply(params, f(o)) for f in fns], obs)

    @jax.jit
    def collect(params, which, mix, key):
        """States of `n` episodes where the actor acts w.p. mix, else the base; plus noise."""
        k_reset, k_run = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(k_reset, n))

        def body(carry, k):
            state, done = carry
            k_mix, k_noise = jax.random.split(k)
            b = jax.vmap(base)(state.obs)
            a = jnp.where(jax.random.uniform(k_mix, (n, 1)) < mix, mu(params, which, state.obs), b)
            a = jnp.clip(a + args.noise * jax.random.normal(k_noise, a.shape), -1.0, 1.0)
            nxt = jax.vmap(env.step)(state, a)
            return (nxt, done | nxt.terminated | nxt.truncated), (state.obs, ~done)

        horizon = env.config.episode_length
        _, (obs, live) = jax.lax.scan(body, (state, jnp.zeros(n, bool)),
                                      jax.random.split(k_run, horizon))
        return obs, live

    @jax.jit
    def fit(params, opt_state, which, obs, count, key):
        """`--steps` Adam steps of squared error to the base action on obs[:count]."""
        def step(carry, k):
            params, opt_state = carry
            x = obs[jax.random.randint(k, (256,), 0, count)]
            target = jax.vmap(base)(x)

            def loss(p):
                return jnp.mean(jnp.sum((mu(p, which, x) - target) ** 2, -1))

            value, grads = jax.value_and_grad(loss)(params)
            updates, opt_state = optimiser.update(grads, opt_state)
            return (optax.apply_updates(params, updates), opt_state), value

        (params, opt_state), values = jax.lax.scan(step, (params, opt_state),
                                                   jax.random.split(key, args.steps))
        return params, opt_state, jnp.mean(values[-100:])

    @jax.jit
    def test(params, which, key):
        m = evaluate(lambda o: mu(params, which, o), env, key, n)
        return jnp.mean(m.success)

    t0 = time.perf_counter()
    init = actor.init(jax.random.key(0), jnp.zeros(env.obs_dim + N_FEATURES))
    obs, live = collect(init, 0, 0.0, jax.random.key(1))
    first = np.asarray(obs)[np.asarray(live)]
    # one fixed-size state array (count traced), so `fit` compiles once for every round
    capacity = (args.rounds + 1) * n * env.config.episode_length
    rows = []
    for which, name in enumerate(inputs):
        data, params = first, init
        opt_state = optimiser.init(params)
        for r in range(args.rounds + 1):
            padded = np.zeros((capacity, data.shape[1]), data.dtype)
            padded[: len(data)] = data
            params, opt_state, loss = fit(params, opt_state, which, jnp.asarray(padded),
                                          len(data), jax.random.key(10 + r))
            success = float(test(params, which, jax.random.key(99)))
            rows.append({"input": name, "round": r, "states": int(len(data)),
                         "bc_loss": round(float(loss), 5), "test_success": success})
            print(f"{name:48s} round {r}  states {len(data):6d}  loss {float(loss):.4f}  "
                  f"success {success:.3f}  ({time.perf_counter() - t0:.0f} s)", flush=True)
            if r < args.rounds:
                o, lv = collect(params, which, args.mix, jax.random.key(100 + r))
                data = np.concatenate([data, np.asarray(o)[np.asarray(lv)]])

    out = Path(args.out) if args.out else ROOT / "results" / "probes" / f"bc_probe_{args.task}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        **provenance.stamp(), "task": args.task, "episodes": n, "steps_per_round": args.steps,
        "mix": args.mix, "noise": args.noise,
        "rows": rows}, indent=1) + "\n")
    print("\n| input | " + " | ".join(f"round {r}" for r in range(args.rounds + 1)) + " |")
    print("|---|" + "---|" * (args.rounds + 1))
    for name in inputs:
        cells = [f"{x['test_success']:.1%}" for x in rows if x["input"] == name]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
