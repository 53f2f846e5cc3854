"""Figures and markdown tables from the result files alone (it never trains).

  python experiments/plot.py            # reads results/<experiment>/..., writes the outputs below

Writes results/<experiment>/table.md for table1, ensemble, no_target_actor, images and pad_gap
(ours, mean ± std over the seeds found, next to the paper's numbers; cells without results show
"—"),
results/controllers/table.md (the default controllers' rows of results/base_controllers*.json)
and results/controllers/all.md (every row), and docs/figures/learning_curves.png and
docs/figures/ensemble.png.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from common import ROOT, TASKS  # noqa: E402

FIGURES = ROOT / "docs" / "figures"
TASK_TITLES = {"stacking": "stacking", "block_cup": "block-cup", "cup_cup": "cup-cup"}
METHOD_COLORS = {"her": "tab:blue", "ddpgfd": "tab:orange", "residual": "tab:green",
                 "ddpgwb": "tab:red"}
METHOD_TITLES = {"her": "HER", "ddpgfd": "DDPG w/BC + Demo", "residual": "Residual RL",
                 "base": "Base controller", "ddpgwb": "DDPGwB"}
# SPEC §6 (their PyBullet tasks): test and training success, %
PAPER_TABLE1 = {
    "her": ((0, 0, 0), (0, 0, 0)),
    "ddpgfd": ((63.40, 56.90, 14.16), (15.79, 7.69, 1.67)),
    "residual": ((93.82, 70.62, 40.94), (82.82, 57.07, 21.03)),
    "base": ((89.04, 57.66, 28.14), (89.04, 57.66, 28.14)),
    "ddpgwb": ((95.58, 84.94, 65.40), (87.13, 74.34, 45.02)),
}
PAPER_ENSEMBLE = {  # steps, success %, misbehaviour %
    "base_base0": ("Base 0", 93.4, 63.8, 25.9), "base_base1": ("Base 1", 120.2, 83.1, 13.2),
    "ddpgwb_base0": ("DDPGwB (Base 0)", 70.7, 75.6, 18.0),
    "ddpgwb_base1": ("DDPGwB (Base 1)", 96.7, 82.0, 14.0),
    "ddpgwb_base01": ("DDPGwB (Base 0 & 1)", 88.3, 86.5, 9.6),
}
PAPER_IMAGES = {"stacking": 87.28, "block_cup": 68.74, "cup_cup": 49.18}


def load(experiment: str, task: str, method: str) -> list[dict]:
    folder = common.RESULTS / experiment / task / method
    return [json.loads(p.read_text()) for p in sorted(folder.glob("seed*.json"))]


def stat(docs: list[dict], key: str, scale: float = 100.0) -> str:
    """'mean ± std (n)' of test[key] over seeds, or '—' when there is none.

    A base controller's cell is one evaluation (no training run) and shows its one value; a
    trained cell with a single seed so far shows 'value (1)', so that it reads as partial.
    """
    vals = [d["test"][key] * scale for d in docs if key in d["test"]]
    if not vals:
        return "—"
    if len(vals) == 1:
        return f"{vals[0]:.2f}" + (" (1)" if "run_dir" in docs[0] else "")
    return f"{np.mean(vals):.2f} ± {np.std(vals):.2f} ({len(vals)})"


def cards(docs: list[dict]) -> set[str]:
    return {f"{d['card']}, {d['date']}" for d in docs}


def table1_md(experiment: str = "table1", titles: dict[str, str] = METHOD_TITLES) -> str:
    """Table 1 of `experiment`'s cells (a row per method of `titles`), ours / the paper's."""
    head = ("| method | " + " | ".join(f"{TASK_TITLES[t]} test (ours / paper)" for t in TASKS)
            + " | " + " | ".join(f"{TASK_TITLES[t]} train (ours / paper)" for t in TASKS) + " |")
    lines = [head, "|" + "---|" * 7]
    seen, cells = set(), {}
    for m, title in titles.items():
        docs = {t: load(experiment, t, m) for t in TASKS}
        cells.update({(t, m): d for t, d in docs.items()})
        seen |= set().union(*(cards(d) for d in docs.values()))
        paper = PAPER_TABLE1.get(m)  # the ablation has no paper figures
        test = [f"{stat(docs[t], 'test_success')} / "
                + (f"{paper[0][i]:.2f}" if paper else "—") for i, t in enumerate(TASKS)]
        train = [f"{stat(docs[t], 'train_success')} / "
                 + (f"{paper[1][i]:.2f}" if paper else "—") for i, t in enumerate(TASKS)]
        lines.append(f"| {title} | " + " | ".join(test + train) + " |")
    return _with_cards(lines, seen) + "\n" + device_time(cells) + "\n"


def device_time(cells: dict[tuple[str, str], list[dict]]) -> str:
    """A line with the wall-clock seconds of a table's cells so far, per card.

    cells: (task, method) -> its seed documents (`load`), measured or not. A trained cell's seeds
    share one run (its `wall_s`, compiling and the final test included, counted once per run
    directory); a base controller's cell is its evaluation's `wall_s`. Runs made at the same time
    on one card carry the same `shared_card` name and count once, at the longest of their walls.
    """
    runs = {(cell, doc.get("run_dir") or i): doc
            for cell, docs in cells.items() for i, doc in enumerate(docs)}
    if not runs:
        return "Device time: no cells yet."
    spans: dict[object, tuple[str, float]] = {}
    for key, doc in runs.items():
        span = doc.get("shared_card") or key
        wall = float(doc["wall_s"])
        if span not in spans or wall > spans[span][1]:
            spans[span] = (doc["card"], wall)
    per_card: dict[str, float] = {}
    for card, wall in spans.values():
        per_card[card] = per_card.get(card, 0.0) + wall
    total = sum(per_card.values())
    measured = sum(1 for docs in cells.values() if docs)
    shared = len(runs) - len(spans)
    return (f"Device time of the {measured} cells measured (of {len(cells)}): "
            f"{total:,.0f} s ({total / 60:.1f} min) of wall-clock in {len(runs)} runs"
            + (f" ({len(runs)} runs in {len(spans)} spans of one card each)" if shared else "")
            + ", compiling and the final tests included (" + "; ".join(
                f"{c}: {w:,.0f} s" for c, w in sorted(per_card.items())) + ").")


def ensemble_md() -> str:
    lines = ["| controller | avg steps (ours / paper) | success % (ours / paper) | "
             "misbehaviour % (ours / paper) |", "|---|---|---|---|"]
    seen = set()
    for m, (title, steps, succ, mis) in PAPER_ENSEMBLE.items():
        docs = load("ensemble", "cup_cup", m)
        seen |= cards(docs)
        # steps of the successful episodes: a seed without any has none to average
        succeeded = [d for d in docs if d["test"]["test_success"] > 0]
        ours = stat(succeeded, "test_mean_steps", 1.0) if succeeded or not docs else "-"
        lines.append(f"| {title} | {ours} / {steps} | "
                     f"{stat(docs, 'test_success')} / {succ} | "
                     f"{stat(docs, 'test_misbehaviour')} / {mis} |")
    return _with_cards(lines, seen,
                       "Avg steps: of the successful episodes (- where none succeeded).")


def _task_table(header: str, columns) -> str:
    """One row per task; columns: [(load(task) -> docs, cell(task, docs) -> str)]."""
    lines = [header, "|---" * (header.count("|") - 1) + "|"]
    seen = set()
    for t in TASKS:
        cells = []
        for load_fn, cell_fn in columns:
            docs = load_fn(t)
            seen |= cards(docs)
            cells.append(cell_fn(t, docs))
        lines.append(f"| {TASK_TITLES[t]} | " + " | ".join(cells) + " |")
    return _with_cards(lines, seen)


def no_target_md() -> str:
    return _task_table("| task | DDPGwB test % | without target actor test % |", [
        (lambda t: load("table1", t, "ddpgwb"), lambda t, d: stat(d, "test_success")),
        (lambda t: load("no_target_actor", t, "without_target"),
         lambda t, d: stat(d, "test_success"))])


def pad_gap_md() -> str:
    """DDPGwB's margin with and without the gap, then Table 1 with the gap."""
    gap = f"pads {common.PAD_GAP * 100:g} cm apart"
    margin = _task_table(
        "| task | base, pads touching | DDPGwB, pads touching (train) | "
        f"base, {gap} | DDPGwB, {gap} (train) |", [
            (lambda t: load("table1", t, "base"), lambda t, d: stat(d, "test_success")),
            (lambda t: load("table1", t, "ddpgwb"), _test_and_train),
            (lambda t: load("pad_gap", t, "base"), lambda t, d: stat(d, "test_success")),
            (lambda t: load("pad_gap", t, "ddpgwb"), _test_and_train)])
    return (margin + f"\nTable 1 with the {gap} (a \"—\" is a cell not yet run):\n\n"
            + table1_md("pad_gap", {**METHOD_TITLES,
                                    "without_target": "DDPGwB without target actor"}))


def _test_and_train(task: str, docs: list[dict]) -> str:
    del task
    return f"{stat(docs, 'test_success')} ({stat(docs, 'train_success')})"


def images_md() -> str:
    return _task_table("| task | image DDPGwB test % (ours) | paper |", [
        (lambda t: load("images", t, "ddpgwb_image"), lambda t, d: stat(d, "test_success")),
        (lambda t: [], lambda t, d: f"{PAPER_IMAGES[t]}")])


def controllers_md(only_default: bool) -> str:
    """The base-controller profiles (results/base_controllers*.json) as one markdown table.

    A profile file may hold some tasks or controllers only (a partial re-measure); each file's
    rows replace the rows of the files before it (in name order) with the same task,
    controller, step limit and noise, and the note under the table names every file's source.
    """
    paths = sorted(common.RESULTS.glob("base_controllers*.json"))
    if not paths:
        return "No results yet.\n"
    rows, notes = {}, []
    for path in paths:
        doc = json.loads(path.read_text())
        for r in doc["rows"]:
            rows[(r["task"], r["controller"], r["episode_length"], r["sigma"])] = (r, path.name)
        notes.append(f"`{path.name}`: {doc['episodes']} episodes per row; {doc['card']}, "
                     f"{doc['date']}, commit {doc['git_revision'][:7]}: `{doc['command']}`"
                     + (f" ({doc['note']})" if doc.get("note") else "") + ".")
    order = {t: i for i, t in enumerate(TASK_TITLES)}
    ordered = sorted(rows.values(), key=lambda rp: order.get(rp[0]["task"], len(order)))
    reasons = list(ordered[0][0]["failures"])  # in the profile's own order
    head = ("| task | controller | steps | σ | success | misbehaviour | mean steps | "
            + " | ".join(r.replace("_", " ") for r in reasons) + " | file |")
    lines = [head, "|---" * (head.count("|") - 1) + "|"]
    for r, name in ordered:
        if only_default and r["controller"] != "default":
            continue
        steps = "-" if r["mean_steps"] is None else f"{r['mean_steps']:.1f}"
        lines.append(f"| {TASK_TITLES[r['task']]} | {r['controller']} | {r['episode_length']} | "
                     f"{r['sigma']:g} | {100 * r['success_rate']:.1f}% | "
                     f"{100 * r['misbehaviour_rate']:.1f}% | {steps} | "
                     + " | ".join(f"{100 * r['failures'][k]:.1f}%" for k in reasons)
                     + f" | {name.removesuffix('.json')} |")
    return "\n".join(lines) + "\n\n" + "\n".join(notes) + "\n"


def _with_cards(lines: list[str], seen: set[str], extra: str = "") -> str:
    note = ("Runs: " + "; ".join(sorted(seen)) + ".") if seen else "No results yet."
    return ("\n".join(lines) + "\n\n" + note + (f" {extra}" if extra else "")
            + " Mean ± std over seeds (count in brackets).\n")


def curves(docs: list[dict], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Mean and std over seeds of curve[key] against env steps (seeds cut to the shortest)."""
    rows = [d["curve"] for d in docs if d.get("curve")]
    if not rows:
        return None
    n = min(len(r) for r in rows)
    x = np.array([r["env_steps"] for r in rows[0][:n]])
    y = np.array([[r[key] for r in c[:n]] for c in rows]) * 100
    return x, y.mean(0), y.std(0)


def _band(ax, docs, key, label, **kw):
    c = curves(docs, key)
    if c is not None:
        x, m, s = c
        line, = ax.plot(x, m, label=label, **kw)
        ax.fill_between(x, m - s, m + s, alpha=0.2, color=line.get_color())


def learning_curves_png(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True, sharey=True)
    for j, t in enumerate(TASKS):
        base = load("table1", t, "base")
        for i, key in enumerate(("eval_success", "train_success")):
            ax = axes[i, j]
            for m in ("her", "ddpgfd", "residual", "ddpgwb"):
                _band(ax, load("table1", t, m), key, METHOD_TITLES[m], color=METHOD_COLORS[m])
            if base:
                ax.axhline(base[0]["test"]["test_success"] * 100, ls="--", c="k",
                           label="Base controller")
            ax.set_title(f"{TASK_TITLES[t]}: {'evaluation' if i == 0 else 'training'} success")
            ax.set_xlabel("env steps")
            ax.set_ylabel("success %")
            ax.set_ylim(0, 100)
    # one legend for the figure: a method keeps its colour in every panel, and a panel may lack
    # methods whose cells are not run yet
    legend = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(label, handle)
    if legend:
        axes[0, 0].legend(legend.values(), legend.keys(), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def ensemble_png(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for m in ("ddpgwb_base0", "ddpgwb_base1", "ddpgwb_base01"):
        _band(ax, load("ensemble", "cup_cup", m), "eval_success", PAPER_ENSEMBLE[m][0])
    for m, ls in (("base_base0", "--"), ("base_base1", ":")):
        docs = load("ensemble", "cup_cup", m)
        if docs:
            ax.axhline(docs[0]["test"]["test_success"] * 100, ls=ls, c="k",
                       label=PAPER_ENSEMBLE[m][0])
    ax.set(title="cup-cup, 140-step episodes", xlabel="env steps", ylabel="evaluation success %",
           ylim=(0, 100))
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", default=str(common.RESULTS), help="the results tree to read")
    p.add_argument("--figures", default=str(FIGURES), help="where the PNG figures go")
    args = p.parse_args(argv)
    common.RESULTS = Path(args.results)
    if not common.RESULTS.is_dir():
        print(f"error: results folder not found: {common.RESULTS}", file=sys.stderr)
        return 2
    for name, fn in (("table1", table1_md), ("ensemble", ensemble_md),
                     ("no_target_actor", no_target_md), ("images", images_md),
                     ("pad_gap", pad_gap_md)):
        out = common.RESULTS / name / "table.md"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(fn())
        print("wrote", out)
    for name, only_default in (("table.md", True), ("all.md", False)):
        out = common.RESULTS / "controllers" / name
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(controllers_md(only_default))
        print("wrote", out)
    figures = Path(args.figures)
    figures.mkdir(parents=True, exist_ok=True)
    for name, fn in (("learning_curves.png", learning_curves_png), ("ensemble.png", ensemble_png)):
        fn(figures / name)
        print("wrote", figures / name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
