"""The HalfCheetah study's decision rules (docs/study-halfcheetah.md, fixed before its runs),
computed from the runs' records: each rule's numbers and its outcome, as a markdown table.

    python docs/study-halfcheetah/decide.py docs/study-halfcheetah/runs [--seeds 3]

A record is a run folder with config.json and eval.json (save_records.sh) of the suite
halfcheetah-gravity. R(m, s) is method m's mean return over the test tasks in setting s,
averaged over its seeds, se(m, s) the standard error over seeds; "a beats b" means
R(a, s) - R(b, s) > se(a, s) + se(b, s). A rule is decided only when each of its methods has
seeds 0 .. `--seeds`-1 with every figure it reads (else: incomplete); while rule 0 is incomplete
the others are pending, and if it fails they are shown but not decided (the protocol's "not
testable at this budget").
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

CHANGING, OOD, OOD_PAPER = "changing", "ood_changing", "ood_paper_changing"
TIER_1 = ("escp", "sac", "oracle", "osi", "dm")


SUITE = "halfcheetah-gravity"


def load(folder: Path) -> dict[str, dict[int, dict]]:
    """{algo: {seed: eval.json's results}} of the study suite's records in `folder`; two
    records of one (algo, seed) are refused (point it at one tier's records)."""
    records: dict[str, dict[int, dict]] = {}
    for run in sorted(p for p in folder.iterdir() if (p / "eval.json").is_file()):
        config = json.loads((run / "config.json").read_text(encoding="utf-8"))
        if config.get("suite") != SUITE:
            continue
        algo, seed = config["algo"], int(config["seed"])
        if seed in records.get(algo, {}):
            raise ValueError(f"two records of {algo} seed {seed} in {folder} (one is {run})")
        results = json.loads((run / "eval.json").read_text(encoding="utf-8"))["results"]
        records.setdefault(algo, {})[seed] = results
    return records


def _finite(value: object) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)


class Rules:
    def __init__(self, records: dict[str, dict[int, dict]], seeds: int):
        self.records, self.seeds = records, tuple(range(seeds))

    def complete(self, methods: list[str], settings: tuple[str, ...], key: str = "") -> bool:
        """Whether every method has every pre-registered seed with each setting's return (and
        with `key` in its changing result): what deciding the rule needs, nothing less."""
        for method in methods:
            for seed in self.seeds:
                results = self.records.get(method, {}).get(seed)
                if results is None:
                    return False
                for setting in settings:
                    if not _finite((results.get(setting) or {}).get("return_mean")):
                        return False
                if key and key not in (results.get(CHANGING) or {}):
                    return False
        return True

    def returns(self, method: str, setting: str) -> list[float]:
        runs = self.records.get(method, {}).values()
        return [
            r[setting]["return_mean"]
            for r in runs
            if _finite((r.get(setting) or {}).get("return_mean"))
        ]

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
            if _finite((r.get("stationary") or {}).get("return_mean"))
            and _finite((r.get(CHANGING) or {}).get("return_mean"))
        }

    def identification(self, method: str) -> dict[int, int | None]:
        return {
            seed: r[CHANGING]["identification_steps"]
            for seed, r in self.records.get(method, {}).items()
            if "identification_steps" in (r.get(CHANGING) or {})
        }

    def rows(self) -> list[tuple[str, bool, bool, str]]:
        """(rule, complete, holds, the numbers) for rules 0-6."""
        out = []
        complete = self.complete
        holds, text = self.beats("oracle", "sac", CHANGING)
        out.append(("0", complete(["oracle", "sac"], (CHANGING,)), holds, text))
        holds, text = self.beats("escp", "sac", CHANGING)
        out.append(("1", complete(["escp", "sac"], (CHANGING,)), holds, text))
        escp, osi = self.drops("escp"), self.drops("osi")
        paired = sorted(set(escp) & set(osi) & set(self.seeds))
        wins = sum(escp[s] < osi[s] for s in paired)
        text = ", ".join(f"seed {s}: {escp[s]:.1f} vs {osi[s]:.1f}" for s in paired)
        both = complete(["escp", "osi"], ("stationary", CHANGING))
        out.append(("2", both, wins >= 2, f"drop escp vs osi: {text or '-'}"))
        fast, slow = self.identification("escp"), self.identification("osi")
        quick = sum(v is not None and v <= 10 for v in fast.values())
        not_quick = sum(v is None or v > 10 for v in slow.values())
        steps = f"escp {_steps(fast)}; osi {_steps(slow)}"
        known = complete(["escp", "osi"], (CHANGING,), key="identification_steps")
        out.append(("3", known, quick >= 2 and not_quick >= 2, steps))
        above = [
            text
            for m in TIER_1
            if m != "oracle"
            for holds, text in [self.beats(m, "oracle", CHANGING)]
            if holds
        ]
        all_in = complete(list(TIER_1), (CHANGING,))
        out.append(("4", all_in, not above, "; ".join(above) or "none above"))
        (h1, t1), (h2, t2) = self.beats("escp", "osi", CHANGING), self.beats("escp", "dm", CHANGING)
        out.append(("5", complete(["escp", "osi", "dm"], (CHANGING,)), h1 and h2, f"{t1}; {t2}"))
        tests = [self.beats("escp", b, s) for s in (OOD, OOD_PAPER) for b in ("sac", "osi")]
        ood = complete(["escp", "sac", "osi"], (OOD, OOD_PAPER))
        out.append(("6", ood, all(h for h, _ in tests), "; ".join(t for _, t in tests)))
        return out

    def table(self) -> list[str]:
        lines = ["| rule | outcome | the numbers |", "| --- | --- | --- |"]
        rows = self.rows()
        _, rule0_complete, rule0_holds, _ = rows[0]
        for rule, complete, holds, numbers in rows:
            would = "hold" if holds else "fail"
            if not complete:
                outcome = f"incomplete: not every seed {list(self.seeds)} has what it needs"
            elif rule != "0" and not rule0_complete:
                outcome = f"pending rule 0 (would {would})"
            elif rule != "0" and not rule0_holds:
                outcome = f"not testable at this budget (would {would})"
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
    try:
        records = load(args.records)
    except ValueError as error:
        print(f"decide.py: {error}", file=sys.stderr)
        return 2
    print("\n".join(Rules(records, args.seeds).table()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
