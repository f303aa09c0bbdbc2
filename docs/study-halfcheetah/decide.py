"""The HalfCheetah study's decision rules (docs/study-halfcheetah.md, fixed before its runs),
computed from the runs' records: each rule's numbers and its outcome, as a markdown table.

    python docs/study-halfcheetah/decide.py docs/study-halfcheetah/runs [--seeds 3]

A record is a run folder with config.json and eval.json (save_records.sh). R(m, s) is method
m's mean return over the test tasks in setting s, averaged over its seeds, se(m, s) the standard
error over seeds; "a beats b" means R(a, s) - R(b, s) > se(a, s) + se(b, s). A rule whose
methods do not all have `--seeds` seeds is shown as incomplete, never decided; if rule 0 fails,
rules 1-6 are shown but not decided (the protocol's "not testable at this budget").
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

CHANGING, OOD, OOD_PAPER = "changing", "ood_changing", "ood_paper_changing"
TIER_1 = ("escp", "sac", "oracle", "osi", "dm")


def load(folder: Path) -> dict[str, dict[int, dict]]:
    """{algo: {seed: eval.json's results}} of the records in `folder`."""
    records: dict[str, dict[int, dict]] = {}
    for run in sorted(p for p in folder.iterdir() if (p / "eval.json").is_file()):
        config = json.loads((run / "config.json").read_text(encoding="utf-8"))
        results = json.loads((run / "eval.json").read_text(encoding="utf-8"))["results"]
        records.setdefault(config["algo"], {})[int(config["seed"])] = results
    return records


class Rules:
    def __init__(self, records: dict[str, dict[int, dict]], seeds: int):
        self.records, self.seeds = records, seeds

    def complete(self, *methods: str) -> bool:
        return all(len(self.records.get(m, {})) >= self.seeds for m in methods)

    def returns(self, method: str, setting: str) -> list[float]:
        runs = self.records.get(method, {}).values()
        return [r[setting]["return_mean"] for r in runs if setting in r]

    def mean_se(self, method: str, setting: str) -> tuple[float, float]:
        values = self.returns(method, setting)
        if not values:
            return math.nan, math.nan
        mean = sum(values) / len(values)
        if len(values) < 2:
            return mean, math.nan
        var = sum((v - mean) ** 2 for v in values) / (len(values) - 1)
        return mean, math.sqrt(var / len(values))

    def beats(self, a: str, b: str, setting: str) -> tuple[bool, str]:
        (ra, sa), (rb, sb) = self.mean_se(a, setting), self.mean_se(b, setting)
        text = f"{a} {ra:.1f} ± {sa:.1f} vs {b} {rb:.1f} ± {sb:.1f} ({setting})"
        return ra - rb > sa + sb, text

    def drops(self, method: str) -> dict[int, float]:
        return {
            seed: r["stationary"]["return_mean"] - r[CHANGING]["return_mean"]
            for seed, r in self.records.get(method, {}).items()
        }

    def identification(self, method: str) -> dict[int, int | None]:
        return {
            seed: (r[CHANGING] or {}).get("identification_steps")
            for seed, r in self.records.get(method, {}).items()
        }

    def rows(self) -> list[tuple[str, list[str], bool, str]]:
        """(rule, its methods, holds, the numbers) for rules 0-6."""
        out = []
        holds, text = self.beats("oracle", "sac", CHANGING)
        out.append(("0", ["oracle", "sac"], holds, text))
        holds, text = self.beats("escp", "sac", CHANGING)
        out.append(("1", ["escp", "sac"], holds, text))
        escp, osi = self.drops("escp"), self.drops("osi")
        paired = sorted(set(escp) & set(osi))
        wins = sum(escp[s] < osi[s] for s in paired)
        text = ", ".join(f"seed {s}: {escp[s]:.1f} vs {osi[s]:.1f}" for s in paired)
        out.append(("2", ["escp", "osi"], wins >= 2, f"drop escp vs osi: {text or '-'}"))
        fast = self.identification("escp")
        slow = self.identification("osi")
        quick = sum(v is not None and v <= 10 for v in fast.values())
        not_quick = sum(v is None or v > 10 for v in slow.values())
        steps = f"escp {_steps(fast)}; osi {_steps(slow)}"
        out.append(("3", ["escp", "osi"], quick >= 2 and not_quick >= 2, steps))
        above = [
            text
            for m in TIER_1
            if m != "oracle"
            for holds, text in [self.beats(m, "oracle", CHANGING)]
            if holds
        ]
        out.append(("4", list(TIER_1), not above, "; ".join(above) or "none above"))
        (h1, t1), (h2, t2) = self.beats("escp", "osi", CHANGING), self.beats("escp", "dm", CHANGING)
        out.append(("5", ["escp", "osi", "dm"], h1 and h2, f"{t1}; {t2}"))
        tests = [self.beats("escp", b, s) for s in (OOD, OOD_PAPER) for b in ("sac", "osi")]
        out.append(
            ("6", ["escp", "sac", "osi"], all(h for h, _ in tests), "; ".join(t for _, t in tests))
        )
        return out

    def table(self) -> list[str]:
        lines = ["| rule | outcome | the numbers |", "| --- | --- | --- |"]
        rows = self.rows()
        testable = self.complete("oracle", "sac") and rows[0][2]
        for rule, methods, holds, numbers in rows:
            if not self.complete(*methods):
                have = ", ".join(f"{m} {len(self.records.get(m, {}))}" for m in methods)
                outcome = f"incomplete (seeds: {have} of {self.seeds})"
            elif rule != "0" and not testable:
                outcome = f"not testable at this budget (would {'hold' if holds else 'fail'})"
            else:
                outcome = "holds" if holds else "fails"
            lines.append(f"| {rule} | {outcome} | {numbers} |")
        return lines


def _steps(values: dict[int, int | None]) -> str:
    return ", ".join(f"{'never' if v is None else v}" for _, v in sorted(values.items())) or "-"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("records", type=Path, help="a folder of run records")
    parser.add_argument("--seeds", type=int, default=3, help="seeds a method needs (3)")
    args = parser.parse_args(argv)
    if not args.records.is_dir():
        print(f"decide.py: {args.records} is not a folder of run records", file=sys.stderr)
        return 2
    print("\n".join(Rules(load(args.records), args.seeds).table()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
