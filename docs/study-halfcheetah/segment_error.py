"""An observation beside amendment 12, not a rule: where in a changing episode a regression
latent (`osi`'s) is off its target. Its settled error (escp.report.estimate_errors: each task
segment's mean latent from the encoder's window on, against the segment's target, in % of the
span of the stationary tasks' targets) by the segment's place in the episode, the first segment
being the one before any change; mean over the test episodes, then mean ± standard error over
the seeds.

    python docs/study-halfcheetah/segment_error.py [SETTING]   # changing unless given

From the main checkout, with its .venv; it reads the saved records of both `osi` forms."""

import sys
from pathlib import Path

import numpy as np

from escp.envs import get_suite
from escp.report import estimate_errors, load_run

HERE = Path(__file__).parent
ROWS = {"the paper's form (tier 1b)": "runs-tier1b", "ESCP's window (tier 1)": "runs"}


def by_segment(folder: str, setting: str) -> np.ndarray:
    """One row a seed: its mean error in each segment of the episode."""
    rows = []
    for seed in (0, 1, 2):
        run = load_run(HERE / folder / f"halfcheetah-gravity-osi-{seed}")
        errors = estimate_errors(run, setting)
        if errors is None:
            raise SystemExit(f"{run.path} has no regression latent in {setting}")
        # the points come episode by episode, a segment each: with the suite's change period
        # in an episode that runs its whole length (HalfCheetah's do), every episode has the
        # same segments, each longer than the encoder's window
        suite = get_suite(run.config.suite)
        per_episode = (suite.episode_steps - 1) // suite.period  # changes: 9 in 1,000 steps
        episodes, changes = (run.results[setting][key] for key in ("episodes", "changes"))
        if changes != episodes * per_episode or len(errors) != episodes + changes:
            raise SystemExit(f"{run.path}: not every {setting} episode has every segment")
        rows.append(errors.mean(1).reshape(episodes, -1).mean(0))
    return np.array(rows)


def main() -> None:
    setting = sys.argv[1] if len(sys.argv) > 1 else "changing"
    tables = {name: by_segment(folder, setting) for name, folder in ROWS.items()}
    segments = len(next(iter(tables.values()))[0])
    print(f"| `osi`, {setting} | " + " | ".join(f"{k + 1}" for k in range(segments)) + " |")
    print("| --- " * (segments + 1) + "|")
    for name, table in tables.items():
        mean, se = table.mean(0), table.std(0, ddof=1) / np.sqrt(len(table))
        print(
            f"| {name} | "
            + " | ".join(f"{m:.1f} ± {s:.1f}" for m, s in zip(mean, se, strict=True))
            + " |"
        )


if __name__ == "__main__":
    main()
