# Run at commit 846ecc0 (ImageActor on flax nn.Conv) with PYTHONPATH at the repository root; output.txt.
import time, jax, jax.numpy as jnp
from ddpgwb_jax.agent.networks import ImageActor
def t(f, *a):
    jax.block_until_ready(f(*a)); t0=time.perf_counter()
    for _ in range(5): r=f(*a)
    jax.block_until_ready(r); return (time.perf_counter()-t0)/5*1e3
for dt in ("float32","bfloat16"):
    net=ImageActor(dtype=dt)
    fr=jax.random.randint(jax.random.key(0),(256,2,128,128,3),0,255).astype(jnp.uint8); ob=jnp.ones((256,20))
    p=net.init(jax.random.key(0),fr[:1],ob[:1])
    fwd=jax.jit(lambda p,f,o: net.apply(p,f,o).sum())
    grd=jax.jit(jax.grad(lambda p,f,o: net.apply(p,f,o).sum()))
    P=jax.vmap(lambda k: net.init(k,fr[:1],ob[:1]))(jax.random.split(jax.random.key(1),5))
    F=jnp.stack([fr]*5); O=jnp.stack([ob]*5)
    print(dt,"1 seed fwd %.2f ms grad %.2f ms"%(t(fwd,p,fr,ob),t(grd,p,fr,ob)),
          "| 5 vmapped fwd %.2f grad %.2f"%(t(jax.jit(jax.vmap(fwd)),P,F,O),t(jax.jit(jax.vmap(grd)),P,F,O)),
          "| 5 lax.map grad %.2f"%t(jax.jit(lambda P,F,O: jax.lax.map(lambda a: grd(*a),(P,F,O))),P,F,O), flush=True)
