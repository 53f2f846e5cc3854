"""The resumable experiment runner and the plots, on the toy env (real training, tiny budget)."""

import json
import sys
from pathlib import Path

import jax.numpy as jnp
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))
import common  # noqa: E402
import plot  # noqa: E402

from tests.toy_env import ToyEnv  # noqa: E402

CONTROLLERS = [lambda obs: jnp.array([0.3])]
TINY = ("total_steps=160", "num_envs=4", "collect_steps=5", "eval_every=80", "eval_episodes=10",
        "test_episodes=20", "agent.batch_size=16", "agent.hidden=8", "checkpoint_every=1")


def test_cells_cover_the_paper():
    cells = common.cells_of(["table1"], common.TASKS)
    assert {(c.task, c.method) for c in cells} == {
        (t, m) for t in common.TASKS for m in ("her", "ddpgfd", "residual", "ddpgwb", "base")}
    everything = common.cells_of(["all"], common.TASKS)
    assert len(everything) == len(set(everything))  # shared cells appear once
    ens = [c for c in everything if c.experiment == "ensemble"]
    assert {c.method for c in ens} == {"base_base0", "base_base1", "ddpgwb_base0", "ddpgwb_base1",
                                       "ddpgwb_base01"}
    assert all(c.task == "cup_cup" and c.episode_length == 140 for c in ens)
    from ddpgwb_jax.config import resolve
    trained = resolve([o for o in ens[-1].overrides])  # every 30 episodes of 140 steps
    assert (trained.steps_per_eval, trained.num_envs, trained.episode_length) == (4200, 200, 140)
    assert trained.agent.controllers == ("base0", "base1")
    with pytest.raises(ValueError, match="unknown experiment 'tabel1'"):
        common.cells_of(["tabel1"], common.TASKS)
    assert common._groups([0, 1, 3, 4, 6]) == [(0, 2), (3, 2), (6, 1)]
    assert common._groups([0, 1, 2, 3, 4, 6], 2) == [(0, 2), (2, 2), (4, 1), (6, 1)]
    assert common._groups([0, 1, 2], 1) == [(0, 1), (1, 1), (2, 1)]


@pytest.mark.slow
def test_runner_work_dir_keeps_the_run_outside_the_results(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(common, "RESULTS", tmp_path / "results")
    work = tmp_path / "scratch"
    cell = common.Cell("table1", "stacking", "ddpgwb", ("algo=ddpgwb",))  # as the real cell
    kw = dict(progress=False, env=ToyEnv(), controllers=CONTROLLERS, work_dir=work)
    assert common.run_cells([cell], extra=(*TINY, "stop_after=1"), **kw) == 1
    live = work / "table1" / "stacking" / "ddpgwb" / "s0x5"
    assert (live / "checkpoint.msgpack").is_file() and not (cell.folder / "runs").exists()
    assert common.resumable_from(live) == 1
    assert common.resumable_from(common.live_run_dir(cell, 0, 5)) == 0  # not in the results
    assert common.main("table1", ["--tasks", "stacking", "--methods", "ddpgwb", "--missing",
                                  "--work-dir", str(work)]) == 0
    assert ("table1/stacking/ddpgwb: seeds [0, 1, 2, 3, 4] (seeds 0..4 resumable after "
            "evaluation 1)") in capsys.readouterr().out.splitlines()
    assert common.run_cells([cell], extra=TINY, **kw) == 1  # resumed from the work dir
    assert cell.missing() == []
    kept = cell.folder / "runs" / "s0x5"
    assert sorted(p.name for p in kept.iterdir()) == sorted(
        p.name for p in live.iterdir())  # the finished run, copied
    assert not (kept / "checkpoint.msgpack").exists() and (kept / "policy.msgpack").is_file()
    assert common.resumable_from(live) == 0  # finished: its checkpoint is gone
    doc = json.loads(cell.result(4).read_text())
    assert [r["eval"] for r in doc["curve"]] == [1, 2]
    assert doc["run_dir"] == str(kept)  # the copy in the results tree, not the work dir


def test_runner_time_limit_stops_runs_checkpointed(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(common, "RESULTS", tmp_path / "results")
    cell = common.Cell("table1", "stacking", "ddpgwb", ("algo=ddpgwb",), seeds=2)
    kw = dict(progress=False, env=ToyEnv(), controllers=CONTROLLERS)
    # less time than a run needs: none starts
    assert common.run_cells([cell], extra=TINY, time_limit=common.MIN_RUN_S - 1, **kw) == 0
    assert "no further runs started" in capsys.readouterr().out
    assert not cell.folder.exists()
    # a run whose time is up after its first period stops there, checkpointed, and resumes
    monkeypatch.setattr(common, "MIN_RUN_S", 0.0)
    assert common.run_cells([cell], extra=TINY, time_limit=1e-3, **kw) == 1
    assert cell.missing() == [0, 1]
    assert common.resumable_from(common.live_run_dir(cell, 0, 2)) == 1
    assert common.run_cells([cell], extra=TINY, time_limit=1e6, **kw) == 1
    assert cell.missing() == []
    assert common.main("table1", ["--time-limit", "-5", "--tasks", "stacking"]) == 2
    assert "--time-limit must be >= 0" in capsys.readouterr().err


def test_runner_seeds_per_run_accumulates_a_cell_a_few_seeds_at_a_time(tmp_path, monkeypatch,
                                                                        capsys):
    monkeypatch.setattr(common, "RESULTS", tmp_path / "results")
    cell = common.Cell("table1", "stacking", "ddpgwb", ("algo=ddpgwb",), seeds=3)
    kw = dict(progress=False, env=ToyEnv(), controllers=CONTROLLERS)
    assert common.run_cells([cell], max_runs=1, extra=TINY, seeds_per_run=1, **kw) == 1
    assert cell.missing() == [1, 2]
    assert json.loads(cell.result(0).read_text())["seeds_in_run"] == 1
    assert common.run_cells([cell], extra=TINY, seeds_per_run=2, **kw) == 1  # seeds 1 and 2
    assert cell.missing() == []
    assert json.loads(cell.result(2).read_text())["seeds_in_run"] == 2
    assert common.main("table1", ["--seeds-per-run", "-1", "--tasks", "stacking"]) == 2
    assert "--seeds-per-run must be >= 0" in capsys.readouterr().err


def test_runner_seeds_option_leaves_the_other_seeds_to_other_calls(tmp_path, monkeypatch,
                                                                  capsys):
    monkeypatch.setattr(common, "RESULTS", tmp_path / "results")
    cell = common.Cell("table1", "stacking", "ddpgwb", ("algo=ddpgwb",), seeds=3)
    kw = dict(progress=False, env=ToyEnv(), controllers=CONTROLLERS)
    assert common.run_cells([cell], extra=TINY, only=(2,), **kw) == 1
    assert cell.missing() == [0, 1]
    doc = json.loads(cell.result(2).read_text())
    assert doc["seeds_in_run"] == 1 and doc["config"]["seed"] == 2
    assert common.run_cells([cell], extra=TINY, only=(2,), **kw) == 0  # nothing left of it
    for bad in ("5", "1,x", "-1"):
        assert common.main("table1", ["--seeds", bad, "--tasks", "stacking"]) == 2
        assert f"--seeds takes comma-separated seeds in 0..4, got {bad!r}" in \
            capsys.readouterr().err


def test_a_run_stopped_without_checkpoints_is_no_result(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(common, "RESULTS", tmp_path / "results")
    # every run starts however little time is left, and gets the 1 ms floor as its limit
    monkeypatch.setattr(common, "MIN_RUN_S", -1e9)
    cell = common.Cell("table1", "stacking", "ddpgwb", ("algo=ddpgwb",), seeds=2)
    kw = dict(progress=False, env=ToyEnv(), controllers=CONTROLLERS)
    no_ckpt = (*TINY, "checkpoint_every=0")
    assert common.run_cells([cell], extra=no_ckpt, time_limit=1e-3, **kw) == 1
    assert "stopped after 1 of 2 evaluations without checkpoints; no result written" in \
        capsys.readouterr().out
    assert cell.missing() == [0, 1]
    run_dir = common.live_run_dir(cell, 0, 2)  # its summary says stopped_early
    assert json.loads((run_dir / "summary.json").read_text())["stopped_early"]["evaluations"] == 1
    with pytest.raises(ValueError, match="stopped after 1 of 2 evaluations: not a finished run"):
        common.import_run(cell, run_dir)
    # the next call starts the run again and finishes it
    assert common.run_cells([cell], extra=no_ckpt, **kw) == 1
    assert cell.missing() == []


@pytest.mark.slow
def test_runner_skips_done_seeds_and_resumes(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(common, "RESULTS", tmp_path / "results")
    cell = common.Cell("table1", "stacking", "ddpgwb", ("algo=ddpgwb",), seeds=3)
    kw = dict(progress=False, env=ToyEnv(), controllers=CONTROLLERS)
    # stopped after one evaluation: no result yet, a checkpoint to resume from
    assert common.run_cells([cell], extra=(*TINY, "stop_after=1"), **kw) == 1
    assert cell.missing() == [0, 1, 2]
    assert (cell.folder / "runs" / "s0x3" / "checkpoint.msgpack").is_file()
    assert common.run_cells([cell], extra=TINY, **kw) == 1  # resumed to the end
    assert cell.missing() == []
    doc = json.loads(cell.result(1).read_text())
    assert doc["seed"] == 1 and doc["config"]["seed"] == 0 and doc["seeds_in_run"] == 3
    assert [r["eval"] for r in doc["curve"]] == [1, 2]  # both evaluations, this seed's rows
    assert 0.0 <= doc["test"]["test_success"] <= 1.0 and doc["git_revision"]
    assert not (cell.folder / "runs" / "s0x3" / "checkpoint.msgpack").exists()
    assert (cell.folder / "runs" / "s0x3" / "policy.msgpack").is_file()
    assert common.run_cells([cell], extra=TINY, **kw) == 0  # nothing left to do
    cell.result(2).unlink()
    assert common.run_cells([cell], extra=TINY, **kw) == 1  # only seed 2 again
    assert json.loads(cell.result(2).read_text())["seeds_in_run"] == 1
    assert json.loads(cell.result(1).read_text()) == doc  # untouched

    # a finished run adopted into another cell of the same config; refused for another config
    same = common.Cell("copy", "stacking", "ddpgwb", ("algo=ddpgwb", *TINY))
    assert common.import_run(same, cell.folder / "runs" / "s0x3") == [0, 1, 2]
    assert json.loads(same.result(1).read_text())["test"] == doc["test"]
    # the runner's --set overrides count as the cell's; the run's own revision is kept
    bare = common.Cell("copy2", "stacking", "ddpgwb", ("algo=ddpgwb",))
    with pytest.raises(ValueError, match="differs from copy2/stacking/ddpgwb"):
        common.import_run(bare, cell.folder / "runs" / "s0x3")
    assert common.import_run(bare, cell.folder / "runs" / "s0x3", TINY) == [0, 1, 2]
    adopted = json.loads(bare.result(0).read_text())
    assert adopted["git_revision"] == json.loads(
        (cell.folder / "runs" / "s0x3" / "summary.json").read_text())["git_revision"]
    assert (bare.folder / "runs" / "s0x3" / "policy.msgpack").is_file()
    other = common.Cell("copy", "stacking", "her", ("algo=her", *TINY))
    with pytest.raises(ValueError, match="differs from copy/stacking/her in algo"):
        common.import_run(other, cell.folder / "runs" / "s0x3")

    # the plots read only these files
    figures = tmp_path / "figures"
    assert plot.main(["--results", str(common.RESULTS), "--figures", str(figures)]) == 0
    table = (common.RESULTS / "table1" / "table.md").read_text()
    row = next(ln for ln in table.splitlines() if ln.startswith("| DDPGwB"))
    assert "(3)" in row and row.count("—") == 4  # stacking test and train filled, 4 cells empty
    assert (figures / "learning_curves.png").stat().st_size > 10_000
    assert common.main("table1", ["--tasks", "stacking", "--missing"]) == 0
    listed = capsys.readouterr().out.splitlines()
    # the real cell has 5 seeds; the 3 run here are done
    assert "table1/stacking/ddpgwb: seeds [3, 4]" in listed
    assert "table1/stacking/her: seeds [0, 1, 2, 3, 4]" in listed


def test_table_cells_mark_a_trained_cell_with_one_seed_as_partial():
    base = {"test": {"test_success": 0.937}}  # one evaluation, no training run
    seed = {"test": {"test_success": 0.694}, "run_dir": "runs/s0x1"}
    assert plot.stat([base], "test_success") == "93.70"
    assert plot.stat([seed], "test_success") == "69.40 (1)"
    two = [seed, {"test": {"test_success": 0.706}, "run_dir": "runs/s1x1"}]
    assert plot.stat(two, "test_success") == "70.00 ± 0.60 (2)"
    assert plot.stat([], "test_success") == "—"


def test_ensemble_table_averages_steps_over_successes_only(tmp_path, monkeypatch):
    monkeypatch.setattr(common, "RESULTS", tmp_path)
    cells = {"base_base0": [0.0], "base_base1": [0.002], "ddpgwb_base01": [0.5, 0.0, 0.7]}
    for method, successes in cells.items():
        for seed, success in enumerate(successes):
            path = tmp_path / "ensemble" / "cup_cup" / method / f"seed{seed}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            steps = 100.0 + 10 * seed if success else 0.0  # the runner's 0 where none succeeded
            path.write_text(json.dumps({"card": "cpu", "date": "2026-12-24", "test": {
                "test_success": success, "test_mean_steps": steps, "test_misbehaviour": 0.5}}))
    rows = {ln.split(" | ")[0][2:]: ln.split(" | ")[1] for ln in
            plot.ensemble_md().splitlines() if ln.startswith("| ") and "/" in ln}
    assert rows["Base 0"] == "- / 93.4"  # no success: no steps to average, not 0
    assert rows["Base 1"] == "100.00 / 120.2"
    assert rows["DDPGwB (Base 0 & 1)"] == "110.00 ± 10.00 (2) / 88.3"  # seed 1 left out
    assert rows["DDPGwB (Base 0)"] == "— / 70.7"  # not run


def test_device_time_counts_each_run_once_per_card(tmp_path, monkeypatch):
    monkeypatch.setattr(common, "RESULTS", tmp_path)
    docs = {"stacking/ddpgwb/seed0.json": ("H200", 250.0, "runs/s0x2"),
            "stacking/ddpgwb/seed1.json": ("H200", 250.0, "runs/s0x2"),  # the same run
            "stacking/base/seed0.json": ("H100", 40.0, None),
            "cup_cup/her/seed0.json": ("H100", 300.0, "runs/s0x1")}
    for name, (card, wall, run_dir) in docs.items():
        path = tmp_path / "table1" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        doc = {"card": card, "wall_s": wall, **({"run_dir": run_dir} if run_dir else {})}
        path.write_text(json.dumps(doc))
    def cells(experiment):
        return {(t, m): plot.load(experiment, t, m) for t in plot.TASKS for m in plot.METHOD_TITLES}

    line = plot.device_time(cells("table1"))
    assert line.startswith("Device time of the 3 cells measured (of 15): 590 s (9.8 min)")
    assert "in 3 runs" in line and "H100: 340 s; H200: 250 s" in line
    assert plot.device_time(cells("ensemble")) == "Device time: no cells yet."

    # two runs side by side on one card: the longer one's wall, once
    side_by_side = (("cup_cup/ddpgfd/seed0.json", 500.0), ("block_cup/ddpgfd/seed0.json", 520.0))
    for name, wall in side_by_side:
        path = tmp_path / "table1" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"card": "H100", "wall_s": wall, "run_dir": "runs/s0x1",
                                    "shared_card": "queue 1"}))
    line = plot.device_time(cells("table1"))
    assert line.startswith("Device time of the 5 cells measured (of 15): 1,110 s (18.5 min)")
    assert "in 5 runs (5 runs in 4 spans of one card each)" in line
    assert "H100: 860 s; H200: 250 s" in line


def test_controller_table_takes_each_row_from_the_latest_profile(tmp_path, monkeypatch):
    def row(task, sigma, success):
        return {"task": task, "controller": "default", "episode_length": 100, "sigma": sigma,
                "episodes": 10, "success_rate": success, "misbehaviour_rate": 0.0,
                "mean_steps": 70.0, "failures": {"tipped": 0.0, "time_out": 1.0 - success}}

    def profile(name, rows, **extra):
        doc = {"card": "cpu", "date": "2026-12-21", "command": f"make {name}",
               "git_revision": "abcdef0123", "episodes": 10, "rows": rows, **extra}
        (tmp_path / name).write_text(json.dumps(doc))

    profile("base_controllers.json", [row("stacking", 0.0, 0.9), row("cup_cup", 0.0, 0.3)],
            note="stale cups")
    profile("base_controllers_cups.json", [row("cup_cup", 0.0, 0.5)])
    monkeypatch.setattr(common, "RESULTS", tmp_path)
    lines = plot.controllers_md(only_default=True).splitlines()
    rows = [ln for ln in lines if ln.startswith("| stacking") or ln.startswith("| cup-cup")]
    assert rows == [
        "| stacking | default | 100 | 0 | 90.0% | 0.0% | 70.0 | 0.0% | 10.0% | base_controllers |",
        "| cup-cup | default | 100 | 0 | 50.0% | 0.0% | 70.0 | 0.0% | 50.0% "
        "| base_controllers_cups |",
    ]
    assert "`base_controllers.json`: 10 episodes per row; cpu, 2026-12-21, commit abcdef0: " \
           "`make base_controllers.json` (stale cups)." in lines
    assert any(ln.startswith("`base_controllers_cups.json`") for ln in lines)
    monkeypatch.setattr(common, "RESULTS", tmp_path / "none")
    assert plot.controllers_md(only_default=True) == "No results yet.\n"


def test_cli_errors(capsys):
    assert common.main("table1", ["--tasks", "stackin"]) == 2
    assert "unknown task 'stackin'" in capsys.readouterr().err
    assert common.main("table1", ["--set", "agent.hiden=3"]) == 2
    assert "unknown key 'agent.hiden'" in capsys.readouterr().err


def test_import_evaluation(tmp_path, monkeypatch):
    monkeypatch.setattr(common, "RESULTS", tmp_path / "results")
    cell = common.Cell("table1", "stacking", "base", controller="default", seeds=1)
    res = {"episodes": 1000, "success_rate": 0.9, "mean_steps": 70.0, "misbehaviour_rate": 0.01,
           "mean_return": 0.9, "episode_length": 100, "wall_s": 3.0}
    doc = {"card": "X", "date": "2026-12-14", "command": "python -m ddpgwb_jax.evaluate ...",
           "tasks": {"stacking": {"default": res}}}
    path = tmp_path / "eval.json"
    path.write_text(json.dumps(doc))
    common.import_evaluation(cell, path)
    assert cell.missing() == []
    assert json.loads(cell.result(0).read_text())["test"]["test_success"] == 0.9
    fewer = {"stacking": {"default": {**res, "episodes": 100}}}
    path.write_text(json.dumps({**doc, "tasks": fewer}))
    with pytest.raises(ValueError, match="100 episodes of 100 steps, the cell needs 1000"):
        common.import_evaluation(cell, path)
    with pytest.raises(ValueError, match="holds no stacking / base0 result"):
        common.import_evaluation(common.Cell("e", "stacking", "b0", controller="base0"), path)
    # the finger geometry must be the cell's: a pad-gap cell takes only an evaluation made with it
    gap = common.Cell("pad_gap", "stacking", "base", controller="default", seeds=1,
                      pad_gap=common.PAD_GAP)
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="pad_gap 0.0, the cell needs 0.02"):
        common.import_evaluation(gap, path)
    path.write_text(json.dumps({**doc, "pad_gap": common.PAD_GAP}))
    common.import_evaluation(gap, path)
    assert json.loads(gap.result(0).read_text())["pad_gap"] == common.PAD_GAP
    with pytest.raises(ValueError, match="pad_gap 0.02, the cell needs 0.0"):
        common.import_evaluation(cell, path)
    # and the solver: an evaluation with another line search is no cell's
    path.write_text(json.dumps({**doc, "ls_iterations": 6}))
    with pytest.raises(ValueError, match=r"ls_iterations 6, the cells use the scene's \(0\)"):
        common.import_evaluation(cell, path)


def test_pad_gap_cells_are_table1s_with_the_gap():
    from ddpgwb_jax.config import resolve_run

    cells = {c.method: c for c in common.cells_of(["pad_gap"], ["block_cup"])}
    assert set(cells) == {*common.TABLE1_METHODS, "base", "without_target"}
    assert cells["base"].pad_gap == common.PAD_GAP and cells["base"].controller == "default"
    plain_cells = {c.method: c for c in common.cells_of(["table1", "no_target_actor"],
                                                        ["block_cup"])}
    for method, cell in cells.items():
        if method == "base":
            continue
        cfg, _ = resolve_run(["task=block_cup", *cell.overrides])
        plain, _ = resolve_run(["task=block_cup", *plain_cells[method].overrides])
        assert cfg.pad_gap == common.PAD_GAP, method
        assert cfg.__class__(**{**vars(cfg), "pad_gap": 0.0}) == plain, method


def test_git_revision_of_a_tree_without_git_comes_from_the_environment(monkeypatch):
    def no_git(*args, **kwargs):
        raise OSError("no git here")

    from ddpgwb_jax import provenance

    monkeypatch.setattr(provenance.subprocess, "run", no_git)
    monkeypatch.delenv("DDPGWB_GIT_REVISION", raising=False)
    assert common.git_revision() == "unknown"
    monkeypatch.setenv("DDPGWB_GIT_REVISION", "abc123")
    assert common.git_revision() == "abc123"


def test_controller_variants_parse_and_trace_like_the_fixed_controller():
    import base_robustness
    import jax

    from ddpgwb_jax.controllers import CONTROLLERS, make_controller, reference_action

    default = CONTROLLERS["block_cup"]["default"]
    overrides, params = base_robustness.parse_variant("align_tol=0.02,kp_pos=10", default)
    assert overrides == {"align_tol": 0.02, "kp_pos": 10.0}
    assert params == default._replace(align_tol=0.02, kp_pos=10.0)
    with pytest.raises(ValueError, match="bad controller override 'algn_tol=1'.*align_tol"):
        base_robustness.parse_variant("algn_tol=1", default)
    with pytest.raises(ValueError, match="bad value 'fast' for kp_pos"):
        base_robustness.parse_variant("kp_pos=fast", default)
    # numbers passed traced give the actions of the controller that has them as constants
    obs = jax.random.uniform(jax.random.key(0), (64, 20), minval=-0.2, maxval=0.6)
    traced = jax.jit(jax.vmap(reference_action, in_axes=(0, None)))(
        obs, type(default)(*(jnp.float32(x) for x in default)))
    fixed = jax.jit(jax.vmap(make_controller("block_cup")))(obs)
    assert jnp.array_equal(traced, fixed)


@pytest.mark.parametrize("args, message", [
    (["--controller", "base7"],
     "unknown controller 'base7'; valid controllers: default, base0, base1"),
    (["--pad-gap", "0.05"], "pad_gap must be in [0, 0.04] m, got 0.05"),
])
def test_robustness_probe_refuses_bad_input(tmp_path, monkeypatch, capsys, args, message):
    import base_robustness

    out = tmp_path / "rows.json"
    monkeypatch.setattr(sys, "argv", ["base_robustness.py", "--task", "cup_cup", *args,
                                      "--out", str(out)])
    with pytest.raises(SystemExit) as exit_info:
        base_robustness.main()
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("actor_delay, moved", [(10**6, False), (0, True)])
def test_residual_probe_reads_the_correction_from_a_checkpoint(tmp_path, actor_delay, moved):
    import residual_probe

    from ddpgwb_jax import runner
    from ddpgwb_jax.config import resolve_run

    cfg, session = resolve_run([*TINY, "algo=residual", "stop_after=1", "progress=false",
                                f"agent.actor_delay={actor_delay}"])
    runner.run(cfg, tmp_path, env=ToyEnv(), controllers=CONTROLLERS, session=session)
    custom = json.loads((tmp_path / "custom_parts.json").read_text())  # the CLI won't resume it
    assert custom["passed_to_runner_run"] == ["env", "controllers"]
    _, stats = residual_probe.corrections(tmp_path, last=50, env=ToyEnv(),
                                          controllers=CONTROLLERS)
    assert stats["states"] == 50 and stats["evals_done"] == 1 and list(stats["axes"]) == ["0"]
    # the residual starts at zero: with its actor held still it adds nothing to the controller
    assert (stats["axes"]["0"]["mean_abs"] > 0) == moved


def test_profile_names_one_reason_per_failed_episode():
    import base_controllers as bc
    import numpy as np

    t, f = True, False
    # success, tipped, never lifted, held at the end, let go near, let go far
    out = bc.Outcome(success=np.array([t, f, f, f, f, f]), failed=np.array([f, t, f, f, f, f]),
                     lifted=np.array([t, t, f, t, t, t]), held=np.array([f, f, f, t, f, f]),
                     dist=np.array([0.0, 0.1, 0.1, 0.1, 0.02, 0.2]),
                     steps=np.array([40, 10, 100, 100, 100, 100]))
    res = bc.classify(out)
    assert res["success_rate"] == pytest.approx(1 / 6) and res["mean_steps"] == 40.0
    assert res["misbehaviour_rate"] == pytest.approx(1 / 6)
    assert res["failures"] == {r: round(1 / 6, 4) for r in bc.REASONS}


def test_profile_refuses_an_unknown_controller_before_any_work(tmp_path):
    import base_controllers as bc

    out = tmp_path / "profile.json"
    with pytest.raises(SystemExit) as exit_info:
        bc.main(["--controllers", "base7", "--out", str(out)])
    assert exit_info.value.code == 2 and not out.exists()


@pytest.mark.parametrize("argv", [["--ls-iterations", "6"], ["--pad-gap", "0.02"]])
def test_profile_of_another_scene_is_kept_out_of_the_profiles_plot_reads(argv, capsys):
    import base_controllers as bc

    with pytest.raises(SystemExit) as exit_info:
        bc.main(argv)  # its default --out is results/base_controllers.json
    assert exit_info.value.code == 2 and "--out" in capsys.readouterr().err


def test_profile_refuses_a_pad_gap_out_of_range(tmp_path, capsys):
    import base_controllers as bc

    out = tmp_path / "profile.json"
    with pytest.raises(SystemExit) as exit_info:
        bc.main(["--pad-gap", "0.06", "--out", str(out)])
    assert exit_info.value.code == 2 and "--pad-gap" in capsys.readouterr().err
    assert not out.exists()


def test_grasp_probe_reads_tipping_rims_release_and_grasp_off_a_trajectory():
    import grasp_probe as gp
    import numpy as np

    from ddpgwb_jax.obs_layout import EE_POS, FORCE, OBJ0_POS, OBJ1_POS

    n, T = 3, gp.HORIZON
    obs = np.zeros((n, T, 20), np.float32)
    obs[..., OBJ0_POS] = [0.5, 0.0, 0.075]
    obs[..., OBJ1_POS] = [0.5, 0.006, 0.075]
    obs[..., EE_POS] = [0.5, 0.0, 0.1]
    lean = np.zeros((n, T, 2), np.float32)
    success, failure = np.zeros((n, T), bool), np.zeros((n, T), bool)
    base = np.zeros((n, T, 5), np.float32)
    # episode 0: grasped 2 cm off the grasp point at step 10, lifted, let go 4 steps after its
    # gate opens at step 20, then succeeds at step 30
    obs[0, 10:24, FORCE] = 20.0
    rise = np.linspace(0.08, 0.2, 10)  # lifted at 1.3 cm a step
    obs[0, 11:21, OBJ0_POS.start + 2], obs[0, 21:, OBJ0_POS.start + 2] = rise, 0.2
    obs[0, :, EE_POS.start] = 0.52
    base[0, 20:, 4] = 0.1
    success[0, 30:] = True
    # episode 1: held from step 10 on, leans past 0.2 rad at step 40 at 0.21 m, fails at 45
    obs[1, 10:, FORCE] = 20.0
    obs[1, 11:21, OBJ0_POS.start + 2], obs[1, 21:, OBJ0_POS.start + 2] = rise, 0.21
    lean[1, 40:, 1] = 0.5
    failure[1, 45:] = True
    # episode 2: neither; object 0 left on a rim (0.17 m) after a 150 N push, thrown 10 cm
    # sideways in one step at step 60 (and back at 61)
    obs[2, 11:21, OBJ0_POS.start + 2], obs[2, 21:, OBJ0_POS.start + 2] = rise, 0.17
    obs[2, 60, OBJ0_POS.start] += 0.1
    obs[2, 50, FORCE] = 150.0
    speed = np.zeros((n, T), np.float32)
    speed[1, 30] = 3.0  # episode 1 launches its object before it fails
    speed[2, 99] = 3.0  # episode 2 at its last step (99): counted
    speed[0, 50] = 3.0  # episode 0 after its success at step 30: not counted
    res = gp.analyse({"obs": obs, "lean": lean, "success": success, "failure": failure,
                      "base": base, "speed": speed})
    assert (res["success"], res["failure"], res["neither"]) == (1, 1, 1)
    assert res["failures_tipping_while_held"] == 1
    assert res["object0_z_at_lean_median_m"] == pytest.approx(0.21)
    assert res["object0_axis_distance_at_lean_m"][1] == pytest.approx(0.006, abs=1e-4)
    assert res["neither_on_rim"] == 1 and res["neither_on_rim_peak_force_median_n"] == 150.0
    assert res["release_delay_steps"] == {"median": 4.0, "min": 4, "max": 4, "n": 1}
    # let go at step 24, at 0.2 m and 6 mm off object 1's axis
    assert res["release_axis_distance_m"][1] == pytest.approx(0.006, abs=1e-4)
    assert res["release_within_4mm"] == 0
    assert res["release_height_median_m"] == pytest.approx(0.2)
    assert res["thrown"] == 1
    assert res["launched"] == {"episodes": 2,
                               "by_outcome": {"success": 0, "failure": 1, "neither": 1}}
    assert res["grasp_offset_m"]["success"] == {"median": pytest.approx(0.02, abs=1e-4),
                                                "above_1cm": 1, "n": 1}
    # episodes 1 and 2 (the push reads as holding, raised): neither off the grasp point
    assert res["grasp_offset_m"]["other"] == {"median": 0.0, "above_1cm": 0, "n": 2}


def test_grasp_probe_finds_the_holds_lost_away_from_the_target():
    import grasp_probe as gp
    import numpy as np

    from ddpgwb_jax.obs_layout import EE_POS, FORCE, OBJ0_POS, OBJ1_POS, OPENING

    n, T = 3, gp.HORIZON
    obs = np.zeros((n, T, 20), np.float32)
    obs[..., OBJ0_POS] = [0.5, 0.0, 0.025]
    obs[..., OBJ1_POS] = [0.6, 0.0, 0.025]  # 10 cm away: every loss here is away from it
    obs[..., EE_POS] = [0.5, 0.0, 0.03]
    obs[..., OPENING] = 0.25
    z = OBJ0_POS.start + 2
    for i in range(n):  # each raised to 0.1 m and held from step 10
        obs[i, 10:, FORCE] = 15.0
        obs[i, 10:, z] = 0.1
        obs[i, 10:, EE_POS.start + 2] = 0.105
    # episode 0: the hold ends at step 30 and the cube falls back to the table
    obs[0, 30:, FORCE] = 0.0
    obs[0, 31:, z] = 0.025
    # episode 1: the force flickers to 0.5 N at step 40 for one step, the cube stays up
    obs[1, 40, FORCE] = 0.5
    # episode 2: the law itself opens at step 50 (a release, not a lost hold)
    obs[2, 50:, FORCE] = 0.0
    base = np.zeros((n, T, 5), np.float32)
    base[2, 50:, 4] = 0.5
    act = np.zeros((n, T, 5), np.float32)
    act[0, 29, 4] = -0.3
    tr = {"obs": obs, "lean": np.zeros((n, T, 2), np.float32),
          "success": np.zeros((n, T), bool), "failure": np.zeros((n, T), bool),
          "base": base, "speed": np.zeros((n, T), np.float32), "act": act,
          "grip_target": np.full((n, T), 0.05, np.float32)}
    res = gp.lost_holds(tr)
    assert res["episodes"] == 2 and res["by_outcome"]["neither"] == 2
    assert res["fell"] == 1 and res["regained_within_3"] == 1
    first, second = res["rows"]
    assert first["step"] == 30 and first["fell"] and not first["regained"]
    assert first["grip_action"] == pytest.approx(-0.3)
    assert first["opening"] == pytest.approx(0.25) and first["grip_target"] == pytest.approx(0.05)
    assert first["force_last3"] == [15.0, 15.0, 15.0]
    assert first["offset_z"] == pytest.approx(-0.005)
    assert second["step"] == 40 and second["regained"] and not second["fell"]
    assert gp.analyse(tr)["lost_holds"]["episodes"] == 2


def test_grasp_probe_times_the_let_go_from_the_gate():
    import grasp_probe as gp
    import numpy as np

    from ddpgwb_jax.obs_layout import FORCE, OBJ0_POS, OBJ1_POS

    n, T = 2, gp.HORIZON
    obs = np.zeros((n, T, 20), np.float32)
    obs[..., OBJ0_POS] = [0.5, 0.0, 0.12]
    obs[..., OBJ1_POS] = [0.5, 0.008, 0.025]
    obs[:, 10:, FORCE] = 15.0
    base = np.zeros((n, T, 5), np.float32)
    base[:, :, 4] = -0.3  # closing
    lean = np.zeros((n, T, 2), np.float32)
    # episode 0: the law opens for the states of steps 40.. (commands base[41..]); the force
    # dips below 1 N at step 43 (the law closes for it) and the hold ends at step 48
    base[0, 41:, 4] = 0.1
    base[0, 44, 4] = -0.3
    obs[0, 43, FORCE] = 0.5
    obs[0, 48:, FORCE] = 0.0
    lean[0, 47, 0] = 0.05
    success = np.zeros((n, T), bool)
    success[0, 55:] = True
    # episode 1: the gate opens at step 60 and the fingers never let go
    base[1, 61:, 4] = 0.1
    tr = {"obs": obs, "lean": lean, "success": success, "failure": np.zeros((n, T), bool),
          "base": base}
    res = gp.let_gos(tr)
    assert res["other"] == {"n": 0, "never_let_go": 1}
    ok = res["success"]
    assert ok["n"] == 1 and ok["never_let_go"] == 0
    assert ok["steps_p10_50_90"] == [8.0, 8.0, 8.0]  # gate at 40, let-go at 48
    assert ok["broken_off_mean"] == 1.0  # the closing command for the state of step 43
    assert ok["object0_z_p10_50_90"][1] == pytest.approx(0.12)
    assert ok["axis_distance_p10_50_90"][1] == pytest.approx(0.008, abs=1e-6)
    assert ok["tilt_p10_50_90"][1] == pytest.approx(0.05)


def test_grasp_probe_reads_no_let_go_after_the_episode_failed():
    import grasp_probe as gp
    import numpy as np

    from ddpgwb_jax.obs_layout import FORCE, OBJ0_POS

    T = gp.HORIZON
    obs = np.zeros((1, T, 20), np.float32)
    obs[..., OBJ0_POS] = [0.5, 0.0, 0.12]
    obs[:, 10:70, FORCE] = 15.0  # held until step 70
    base = np.full((1, T, 5), -0.3, np.float32)
    base[0, 41:, 4] = 0.1  # the gate opens at step 40
    failure = np.zeros((1, T), bool)
    tr = {"obs": obs, "lean": np.zeros((1, T, 2), np.float32),
          "success": np.zeros((1, T), bool), "failure": failure, "base": base}
    assert gp.let_gos(tr)["other"]["n"] == 1  # let go at step 70
    failure[0, 60:] = True  # the cup tipped at step 60: the episode ended there
    assert gp.let_gos(tr)["other"] == {"n": 0, "never_let_go": 1}


def test_q_probe_ranks_episodes_by_their_critic_values():
    import numpy as np
    import q_probe

    # two successes with high Q, one failure and one time-out with low Q; episodes end at
    # steps 30, 50, 25 and 59
    q_mu = np.array([[0.9] * 60, [0.8] * 60, [0.2] * 60, [0.5] * 60])
    q_base = q_mu - 0.1
    outcome = np.array(["success", "success", "failure", "time_out"])
    out = q_probe.summarise(q_mu, q_base, outcome, np.array([30, 50, 25, 59]))
    assert out["episodes"] == {"success": 2, "failure": 1, "time_out": 1}
    assert out["success"]["q_mu_first"] == 0.85 and out["failure"]["q_base_mean"] == 0.1
    # at step 40 only the second success and the time-out are still running
    assert out["auc_success_vs_rest"] == {"0": 1.0, "20": 1.0, "40": 1.0}
    swapped = q_probe.summarise(q_mu[::-1], q_base, outcome, np.array([30, 50, 25, 59]))
    assert swapped["auc_success_vs_rest"]["0"] == 0.0
    assert q_probe.auc(np.array([0.5]), np.array([0.5])) == 0.5
    assert q_probe.auc(np.array([]), np.array([0.5])) is None


def test_q_probe_reads_the_critic_of_a_checkpoint(tmp_path):
    import q_probe

    from ddpgwb_jax import runner
    from ddpgwb_jax.config import resolve_run

    cfg, session = resolve_run([*TINY, "stop_after=1", "progress=false"])
    runner.run(cfg, tmp_path, env=ToyEnv(), controllers=CONTROLLERS, session=session)
    doc = q_probe.probe(tmp_path, episodes=6, env=ToyEnv(), controllers=CONTROLLERS)
    row = doc["seeds"]["0"]
    assert doc["algo"] == "ddpgwb" and doc["evals_done"] == 1
    assert sum(row["episodes"].values()) == 6
    for kind in ("success", "failure", "time_out"):
        if kind in row:
            assert 0.0 < row[kind]["q_mu_first"] < 1.0  # a sigmoid critic's value


def test_grasp_probe_thickens_the_blue_cup_walls_outward_only():
    import grasp_probe as gp
    import numpy as np

    from ddpgwb_jax.envs.core import EnvConfig, load_model

    cfg = EnvConfig()
    scene = load_model("block_cup.xml", cfg)
    same, thick = (gp._thick_walls("block_cup.xml", cfg, w) for w in (0.003, 0.008))
    for name in ("blue_cup_px", "blue_cup_nx", "blue_cup_py", "blue_cup_ny"):
        # at the scene's own 3 mm the walls are the scene's
        assert np.allclose(same.geom(name).size, scene.geom(name).size)
        assert np.allclose(same.geom(name).pos, scene.geom(name).pos)
        axis = 0 if name[-1] == "x" else 1
        g = thick.geom(name)
        inner = abs(g.pos[axis]) - g.size[axis]
        assert inner == pytest.approx(0.029) and 2 * g.size[axis] == pytest.approx(0.008)
        # the blue cup's inner half-width: its 5.8 cm interior (SPEC §1)
        s = scene.geom(name)
        assert abs(s.pos[axis]) - s.size[axis] == pytest.approx(0.029)
    assert np.allclose(thick.body_mass, scene.body_mass)
    assert np.allclose(thick.body_inertia, scene.body_inertia)
    assert thick.opt.timestep == cfg.sim_dt


def test_grasp_probe_scales_the_arm_torque_limits_and_sets_the_solver_iterations():
    import grasp_probe as gp
    import numpy as np

    from ddpgwb_jax.envs import iiwa
    from ddpgwb_jax.envs.core import EnvConfig, load_model

    scene = load_model("block_cup.xml", EnvConfig())
    weak = gp._patched_loader(0.0, "", 0.0, 0.0, 0.5, 45, 1e-5)("block_cup.xml", EnvConfig())
    assert weak.opt.iterations == 45 and weak.opt.ls_iterations == 45
    assert weak.opt.tolerance == 1e-5 and scene.opt.tolerance == 1e-8
    assert scene.opt.iterations == 30  # the cup scenes' own override of common.xml's 6
    arm = [scene.actuator(n).id for n in iiwa.ARM_JOINTS]
    assert np.allclose(weak.actuator_forcerange[arm], 0.5 * scene.actuator_forcerange[arm])
    grip = scene.actuator("gripper").id
    assert np.allclose(weak.actuator_forcerange[grip], scene.actuator_forcerange[grip])
    # the line search's own count, over the rule that --iterations raises it too
    short = gp._patched_loader(0.0, "", 0.0, iterations=45, ls_iterations=6)("block_cup.xml",
                                                                             EnvConfig())
    assert (short.opt.iterations, short.opt.ls_iterations) == (45, 6)
    assert scene.opt.ls_iterations == 30


def test_grasp_probe_rigid_table_stiffens_every_contact_with_the_table_and_no_other():
    import grasp_probe as gp
    import numpy as np

    from ddpgwb_jax.envs.core import EnvConfig, load_model

    for name in ("stacking.xml", "cup_cup.xml"):
        scene = load_model(name, EnvConfig())
        stiff = gp._patched_loader(0.0, "", 0.0, stiff_table=True)(name, EnvConfig())
        table = scene.geom("table").id
        assert np.allclose(stiff.geom_solimp[table, :3], gp.RIGID_SOLIMP)
        assert stiff.geom_solmix[table] > 100 * scene.geom_solmix.max()
        others = np.arange(scene.ngeom) != table
        assert np.array_equal(stiff.geom_solimp[others], scene.geom_solimp[others])
        on_table = (scene.pair_geom1 == table) | (scene.pair_geom2 == table)
        assert (name == "stacking.xml") == (not on_table.any())  # the cup scenes list pairs
        assert np.allclose(stiff.pair_solimp[on_table, :3], gp.RIGID_SOLIMP)
        assert np.array_equal(stiff.pair_solimp[~on_table], scene.pair_solimp[~on_table])


def test_grasp_probe_pad_gap_moves_only_the_pads_outward():
    import grasp_probe as gp
    import mujoco
    import numpy as np

    from ddpgwb_jax.envs.core import EnvConfig, load_model

    scene = load_model("stacking.xml", EnvConfig())
    wide = gp._patched_loader(0.0, "", 0.0, pad_gap=0.02)("stacking.xml", EnvConfig())
    left, right = scene.geom("pad_left").id, scene.geom("pad_right").id
    assert wide.geom_pos[left, 1] - scene.geom_pos[left, 1] == pytest.approx(0.01)
    assert wide.geom_pos[right, 1] - scene.geom_pos[right, 1] == pytest.approx(-0.01)
    others = np.setdiff1d(np.arange(scene.ngeom), [left, right])
    assert np.array_equal(wide.geom_pos[others], scene.geom_pos[others])
    for side in ("left", "right"):  # the touch sensors move with their pads
        site = scene.site(f"pad_{side}").id
        pad = scene.geom(f"pad_{side}").id
        assert wide.site_pos[site, 1] - scene.site_pos[site, 1] == pytest.approx(
            wide.geom_pos[pad, 1] - scene.geom_pos[pad, 1])
    # the servo's pull at a 5 cm object (its target 0) stays the scene's
    grip = scene.actuator("gripper").id
    for model, gap in ((scene, 0.0), (wide, 0.02)):
        q = (gp.OBJECT_WIDTH - gap) / 2
        pull = model.actuator_gainprm[grip, 0] * 0.0 + model.actuator_biasprm[grip, 1] * q
        assert pull == pytest.approx(scene.actuator_biasprm[grip, 1] * gp.OBJECT_WIDTH / 2)
    # fingers closed (qpos0): the pads' inner faces touch in the scene, stand the gap apart here
    for model, gap in ((scene, 0.0), (wide, 0.02)):
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        axis = data.xmat[model.body("hand").id].reshape(3, 3)[:, 1]
        y = data.geom_xpos[[left, right]] @ axis
        assert abs(y[0] - y[1]) - 2 * model.geom_size[left, 1] == pytest.approx(gap, abs=1e-6)


@pytest.mark.parametrize("argv", [["--open-to", "0.5"], ["--open-to", "0.3", "--controller",
                                                          "precise"]])
def test_grasp_probe_refuses_an_opening_out_of_range_or_for_the_template_law(argv, capsys):
    import grasp_probe as gp

    with pytest.raises(SystemExit) as exit_:
        gp.main(argv)
    assert exit_.value.code == 2 and "--open-to" in capsys.readouterr().err
