"""dm's HalfCheetah collapse (issue 35): the critic's loss and mean Q of dm runs against the
env step, from their metrics.csv, as a figure and a table (the largest critic loss, the first
step it passes 100, the lowest mean Q, the last training-episode return).

    python docs/algorithms/dm_collapse.py LABEL=RUN ... --out docs/algorithms/dm-collapse.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from escp.records.files import metric_rows

KEYS = ("train/critic_loss", "train/q_mean", "train/episode_return")


def curves(run: Path, until: int) -> dict[str, list[tuple[int, float]]]:
    out: dict[str, list[tuple[int, float]]] = {key: [] for key in KEYS}
    for step, _, key, value in metric_rows(run / "metrics.csv"):
        if key in out and step <= until:
            out[key].append((step, value))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="LABEL=RUN_FOLDER")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--until", type=int, default=150_000)
    args = parser.parse_args(argv)
    fig, (loss_ax, q_ax) = plt.subplots(1, 2, figsize=(11, 3.8), layout="constrained")
    print(
        "| run | largest critic loss | first step above 100 | lowest mean Q | last episode return |"
    )
    print("| --- | --- | --- | --- | --- |")
    for item in args.runs:
        label, _, path = item.partition("=")
        data = curves(Path(path), args.until)
        loss, q, ret = (data[key] for key in KEYS)
        loss_ax.plot(*zip(*loss, strict=True), label=label, linewidth=1)
        q_ax.plot(*zip(*q, strict=True), label=label, linewidth=1)
        above = next((s for s, v in loss if v > 100), None)
        print(
            f"| {label} | {max(v for _, v in loss):.4g} | {above or 'never'} | "
            f"{min(v for _, v in q):.4g} | {ret[-1][1]:.0f} at {ret[-1][0]} |"
        )
    loss_ax.set(yscale="log", xlabel="env steps", ylabel="train/critic_loss", title="critic loss")
    q_ax.set(xlabel="env steps", ylabel="train/q_mean", title="mean Q")
    q_ax.legend(fontsize=7, loc="best")
    fig.savefig(args.out, dpi=130)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
