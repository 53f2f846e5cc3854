"""The files of a run directory: config, metrics rows, summary; progress notices and bar.

Written by `ddpgwb_jax.runner` on process 0 only; nothing here runs inside jit.
"""

import json
import os
import sys
from pathlib import Path

import numpy as np

from ddpgwb_jax import distributed, provenance
from ddpgwb_jax.config import TrainConfig
from ddpgwb_jax.training import PeriodRecord


def write_json(path: Path, doc: dict) -> None:
    """Writes `doc` as JSON through a temporary file, so a reader never sees half of it."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    os.replace(tmp, path)


def metric_rows(cfg: TrainConfig, rec: PeriodRecord, evals_done: int, wall: float) -> list[dict]:
    """The metrics.jsonl rows of one period, one per seed."""
    host = distributed.to_host(rec._asdict())
    rows = []
    for i in range(cfg.seeds):
        row = {"eval": evals_done, "seed": cfg.seed + i, "wall_s": round(wall, 2)}
        for k, v in host.items():
            v = np.asarray(v)[i]
            row[k] = int(v) if np.issubdtype(v.dtype, np.integer) else round(float(v), 6)
        rows.append(row)
    return rows


def truncate_metrics(path: Path, evals_done: int) -> None:
    """Drops rows written after the checkpoint (a run stopped between the two)."""
    if not path.exists():
        return
    keep = [ln for ln in path.read_text().splitlines()
            if ln and json.loads(ln)["eval"] <= evals_done]
    path.write_text("".join(ln + "\n" for ln in keep))


def notice(on: bool):
    """A printer of one-line progress notices to stderr (or a no-op)."""

    def say(text: str) -> None:
        if on:
            print(text, file=sys.stderr, flush=True)

    return say


def progress_bar(cfg: TrainConfig, evals_done: int):
    """The tqdm bar of env steps (rate and ETA)."""
    from tqdm import tqdm

    return tqdm(total=cfg.num_evals * cfg.steps_per_eval, initial=evals_done * cfg.steps_per_eval,
                unit="step", unit_scale=True, dynamic_ncols=True, mininterval=1.0,
                desc=f"{cfg.task} x{cfg.seeds} seeds")


def summary(cfg: TrainConfig, test: dict, timings: dict, wall: float, command: str,
             devices: int, evals_done: int) -> dict:
    """The summary.json of a finished run: its final test per seed, card, date, command."""
    seeds = []
    for i in range(cfg.seeds):
        seeds.append({
            "seed": cfg.seed + i,
            "best_eval_success": round(float(test["best_eval_success"][i]), 4),
            "test_success": round(float(test["success"][i]), 4),
            "test_mean_steps": round(float(test["mean_steps"][i]), 2),
            "test_misbehaviour": round(float(test["misbehaviour"][i]), 4),
            "train_success": round(float(test["train_success"][i]), 4),
            "wall_s": round(wall, 1),  # seeds run together in one program
        })
    doc = {
        **provenance.stamp(command),
        "task": cfg.task,
        "algo": cfg.algo,
        "env_steps_per_seed": evals_done * cfg.steps_per_eval,
        "test_episodes": cfg.test_episodes,
        "test_success_mean": round(float(np.mean(test["success"])), 4),
        "train_success_mean": round(float(np.mean(test["train_success"])), 4),
        "wall_s": round(wall, 1),
        "devices": devices,
        "timings_s": {k: round(v, 1) for k, v in timings.items()},
        "seeds": seeds,
    }
    if evals_done < cfg.num_evals:  # stopped early without checkpoints (checkpoint_every=0)
        doc["stopped_early"] = {"evaluations": evals_done, "of": cfg.num_evals,
                                "planned_env_steps_per_seed": cfg.num_evals * cfg.steps_per_eval}
    return doc
