"""The benchmark scripts' own checks (the timings themselves run on the GPU, never here)."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

pytestmark = pytest.mark.slow  # MJX physics, rendering or compiles: minutes on a CPU

ROOT = Path(__file__).resolve().parents[1]


def _train_speed():
    path = ROOT / "benchmarks" / "train_speed.py"
    spec = importlib.util.spec_from_file_location("train_speed", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_each_matmul_precision_is_its_own_program():
    x = jnp.ones((4, 4))
    texts = []
    for p in _train_speed().PRECISIONS:
        with jax.default_matmul_precision(None if p == "default" else p):
            texts.append(jax.jit(lambda a: a @ a).lower(x).as_text())
    assert len(set(texts)) == len(texts)


def test_unknown_precision_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "speed.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "train_speed.py"),
                           "--precision", "default,bfloat16", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert "unknown precision 'bfloat16'" in proc.stderr and "float32" in proc.stderr
    assert not out.exists()


def test_split_with_a_bad_override_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "speed.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "train_speed.py"),
                           "--split", "--seeds", "1", "--set", "obs=imag", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "obs" in proc.stderr.splitlines()[-1]
    assert "Traceback" not in proc.stderr and not out.exists()


def test_update_rate_with_a_bad_override_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "speed.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "train_speed.py"),
                           "--seeds", "1", "--set", "agent.flat_opt=maybe", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "agent.flat_opt" in proc.stderr.splitlines()[-1]
    assert "Traceback" not in proc.stderr and not out.exists()


def test_the_cnn_benchmark_compares_equal_gradients():
    path = ROOT / "benchmarks" / "cnn_vmap.py"
    spec = importlib.util.spec_from_file_location("cnn_vmap", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    keys = jax.random.split(jax.random.key(0), 4)
    images = jax.random.randint(keys[0], (2, 4, 12, 12, 3), 0, 256).astype(jnp.uint8)
    kernels = [0.2 * jax.random.normal(k, (2, 3, 3, c, 8))
               for k, c in zip(keys[1:], (3, 8, 8), strict=True)]
    grads = {impl: jax.vmap(jax.grad(lambda ks, im, i=impl: module.cnn(i, ks, im, jnp.float32)))(
        kernels, images) for impl in module.IMPLS}
    assert set(grads) == {"grouped", "looped", "patches", "shifted", "taps", "taps_dk_conv",
                          "nchw"}
    for impl, g in grads.items():
        for a, b in zip(g, grads["grouped"], strict=True):
            scale = float(jnp.abs(b).max())
            assert scale > 0 and float(jnp.abs(a - b).max()) <= 1e-4 * scale, impl


def test_the_image_update_split_counts_every_seed_and_repetition(tmp_path):
    """The parts benchmark's FLOP count of the CNN is the convolutions' arithmetic for every
    seed (XLA's cost analysis counts a loop's body once, which the script must undo)."""
    import json

    path = ROOT / "benchmarks" / "image_update_parts.py"
    spec = importlib.util.spec_from_file_location("image_update_parts", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "parts.json"
    assert module.main(["--seeds", "2", "--size", "16", "--reps", "2", "--dtypes", "float32",
                        "--conv-impls", "xla",
                        "--out", str(out)]) == 0
    rows = {r["part"]: r for r in json.loads(out.read_text())["rows"]}
    assert set(rows) == {"update", "actor_forward", "actor_forward_backward", "cnn_forward",
                         "cnn_forward_backward", "base_actions"}
    # 3x3 VALID convolutions of 8 filters over 2 views x 256 images of 16 x 16: 2 FLOPs per MAC
    macs = sum(s * s * 8 * 9 * c for s, c in ((14, 3), (12, 8), (10, 8)))
    expected = 2 * macs * 2 * 256 / 1e9
    assert abs(rows["cnn_forward"]["gflop_per_seed_rep"] - expected) <= 0.1 * expected
    assert rows["cnn_forward"]["gflop_per_seed_rep"] < rows["actor_forward"]["gflop_per_seed_rep"]
    assert rows["actor_forward_backward"]["gflop_per_seed_rep"] > \
        2 * rows["actor_forward"]["gflop_per_seed_rep"]
    assert all(r["ms_per_seed_rep"] > 0 for r in rows.values())


def test_the_stress_run_names_what_holds_its_lowest_object():
    """A closed hand driven down onto the green cube (`press`) sinks it into the table; the
    snapshot of the lowest step is that step's: the cube's height as counted, and the table's
    contact with the cube the deepest one."""
    path = ROOT / "benchmarks" / "stress.py"
    spec = importlib.util.spec_from_file_location("stress", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    fn, env = module.make_stress("stacking", 4, 30, "press")
    raw = fn(jax.random.key(0))
    lowest = module.describe(env, raw.pop("lowest"))
    assert int(raw["through_table"]) > 0 and float(raw["lowest_object_z"]) < 0.0
    z = min(lowest["objects"][2], lowest["objects"][8])  # the two objects' centre heights
    assert abs(z - float(raw["lowest_object_z"])) < 1e-4
    deepest = lowest["contacts_mm"][0]
    assert set(deepest[:2]) == {"table", "green_cube"} and deepest[2] > 10.0
    assert all(c[2] > 1.0 for c in lowest["contacts_mm"])
    # the table pushes back with more than the cube's weight (the arm presses it), and the
    # arm's joints work against it
    table = sum(c[3] for c in lowest["contacts_mm"] if set(c[:2]) == {"table", "green_cube"})
    assert table > 5.0 and len(lowest["arm_torques"]) == 7
    assert max(abs(t) for t in lowest["arm_torques"]) > 1.0


def test_the_rerender_benchmark_refuses_bad_sizes_before_any_work(tmp_path, capsys):
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "rerender.py"
    spec = importlib.util.spec_from_file_location("rerender", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "rerender.json"
    for argv in (["--seeds", "0"], ["--buffer", "-1"], ["--reps", "0"]):
        with pytest.raises(SystemExit) as exit_info:
            module.main([*argv, "--out", str(out)])
        assert exit_info.value.code == 2 and "must be positive" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        module.main(["--out", str(tmp_path / "missing" / "rerender.json")])
    assert exit_info.value.code == 2 and "does not exist" in capsys.readouterr().err
    assert not out.exists()
