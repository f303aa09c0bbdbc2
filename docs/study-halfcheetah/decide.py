"""The HalfCheetah study's decision rules (docs/study-halfcheetah.md, fixed before its runs),
computed from the runs' records: each rule's numbers and its outcome, as a markdown table.

    python docs/study-halfcheetah/decide.py docs/study-halfcheetah/runs [--seeds 3]
    python docs/study-halfcheetah/decide.py docs/study-halfcheetah/runs \
        --rows docs/study-halfcheetah/runs-tier1b       # tier 1b (amendment 8)

A record is a run folder with config.json and eval.json (save_records.sh) of the suite
halfcheetah-gravity, trained as tier 1 (300,000 steps, fp32; another is refused). R(m, s) is
method m's mean return over the test tasks in setting s, averaged over its seeds, se(m, s) the
standard error over seeds; "a beats b" means R(a, s) - R(b, s) > se(a, s) + se(b, s). A rule
is decided only when each of its methods has seeds 0 .. `--seeds`-1 with every figure it reads
(else: incomplete; a further seed is not averaged in); while rule 0 is incomplete the others
are pending, and if it fails they are shown but not decided (the protocol's "not
testable at this budget").

For a rule that fails (or would, where rule 0 fails), the last column extrapolates from the
learning curves, the evaluations every 50,000 steps before the budget in each record's
metrics.csv (amendment 7: not the final evaluation, over other tasks), the budget
at which it might hold (the protocol's amendment 4, fixed before tier 1 was complete): the
rule's margin at each evaluation, fitted by least squares against log10(steps) over the
evaluations from FIT_FROM steps on, and solved for the margin's zero. A guide to the next
budget, not a result.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

CHANGING, OOD, OOD_PAPER = "changing", "ood_changing", "ood_paper_changing"
TIER_1 = ("escp", "sac", "oracle", "osi", "dm")
ROWS = ("escp", "osi", "dm")  # what tier 1b measures again (amendment 8); sac, oracle stay


SUITE = "halfcheetah-gravity"
BUDGET = 300_000
STUDY_SETTINGS = {"total_steps": BUDGET, "precision": "fp32"}  # how every tier-1 run trained
FIT_FROM = 100_000  # the first evaluation (50,000: 30,000 updates in) is left out of the fits
HORIZON = 10  # a zero beyond 10 x the budget is reported as such, not as a number
CURVE_SETTINGS = ("stationary", CHANGING, OOD)  # the paper's OOD split is evaluated at the end only


def _records(folder: Path) -> Iterator[tuple[Path, str, int]]:
    """(run folder, algo, seed) of each record of the study's suite in `folder`; a
    record trained otherwise than tier 1 (STUDY_SETTINGS) or a second record of one (algo,
    seed) is refused: point decide.py at one tier's records."""
    seen: set[tuple[str, int]] = set()
    for run in sorted(p for p in folder.iterdir() if (p / "eval.json").is_file()):
        config = json.loads((run / "config.json").read_text(encoding="utf-8"))
        if config.get("suite") != SUITE:
            continue
        for key, value in STUDY_SETTINGS.items():
            if key == "precision" and key not in config:
                continue  # a config of today's form without an encoder: it has no precision
            if config.get(key) != value:
                raise ValueError(
                    f"{run.name} is not a tier-1 record: its {key} is {config.get(key)!r}, "
                    f"tier 1's is {value!r}"
                )
        algo, seed = config["algo"], int(config["seed"])
        if (algo, seed) in seen:
            raise ValueError(f"two records of {algo} seed {seed} in {folder} (one is {run})")
        seen.add((algo, seed))
        yield run, algo, seed


def load(folder: Path) -> dict[str, dict[int, dict]]:
    """{algo: {seed: eval.json's results}} of the study's records in `folder` (`_records`)."""
    records: dict[str, dict[int, dict]] = {}
    for run, algo, seed in _records(folder):
        results = json.loads((run / "eval.json").read_text(encoding="utf-8"))["results"]
        records.setdefault(algo, {})[seed] = results
    return records


def load_curves(folder: Path) -> dict[str, dict[int, dict[str, dict[int, float]]]]:
    """{algo: {seed: {setting: {step: return}}}}: the learning curves of the records `load`
    reads, the evaluations during training over `eval_envs` envs (`eval/<setting>/return_mean`
    in metrics.csv; a step logged twice keeps its last value; a row that does not parse, as a
    cut-off last line, is skipped). The final evaluation, logged at the budget, is not a point
    of the curve: it covers every test task, the curve's points the first `eval_envs` of them
    (amendment 7). A record without metrics.csv has no curve."""
    curves: dict[str, dict[int, dict[str, dict[int, float]]]] = {}
    for run, algo, seed in _records(folder):
        if not (run / "metrics.csv").is_file():
            continue
        settings: dict[str, dict[int, float]] = {}
        with open(run / "metrics.csv", encoding="utf-8", newline="") as handle:
            for row in csv.reader(handle):
                if len(row) != 4 or not row[2].startswith("eval/"):
                    continue
                setting = row[2][len("eval/") :].removesuffix("/return_mean")
                if setting not in CURVE_SETTINGS or not row[2].endswith("/return_mean"):
                    continue
                try:
                    step, value = int(row[0]), float(row[3])
                except ValueError:
                    continue
                if step < BUDGET:
                    settings.setdefault(setting, {})[step] = value
        curves.setdefault(algo, {})[seed] = settings
    return curves


@dataclass(frozen=True)
class Extrapolation:
    """Where a margin is extrapolated to reach zero, and the sentence that says it. `steps`: 0
    where it holds already, the budget where the fit is at zero by then (noise), inf where no
    budget is predicted (not closing, or beyond the horizon), NaN where it cannot be told (no
    curve, no fit, a margin that is not finite)."""

    steps: float
    text: str

    @property
    def when(self) -> str:
        """The budget in words."""
        if math.isnan(self.steps):
            return "unknown"
        if math.isinf(self.steps):
            return "never, on these fits"
        if self.steps == 0:
            return "holds already"
        return f"by about {_round_steps(self.steps):,}"


HOLDS = Extrapolation(0, "holds at the end")


def _order(e: Extrapolation) -> tuple[bool, float]:
    """Sooner first; unknown last (a rule is no sooner than its least known part)."""
    return math.isnan(e.steps), e.steps


def _second_earliest(seeds: list[Extrapolation]) -> Extrapolation:
    """When 2 seeds hold (rule 2): the second earliest, or unknown where any seed cannot be
    fitted (amendment 4: an unknown part makes its rule's budget unknown)."""
    if any(math.isnan(e.steps) for e in seeds):
        return Extrapolation(math.nan, "a seed cannot be fitted")
    return sorted(seeds, key=_order)[1]


def fit_zero(steps: list[int], margins: list[float]) -> Extrapolation:
    """Where the least-squares line margin = a + b log10(steps), over the evaluations from
    FIT_FROM on (`steps` ascending, all before the BUDGET), crosses zero."""
    points = [(math.log10(t), m) for t, m in zip(steps, margins, strict=True) if t >= FIT_FROM]
    if not all(math.isfinite(m) for _, m in points):
        return Extrapolation(math.nan, "a margin is not finite (too few seeds?): no fit")
    if len(points) < 3:
        return Extrapolation(math.nan, f"{len(points)} evaluations from {FIT_FROM:,} on: no fit")
    mean_x = sum(x for x, _ in points) / len(points)
    mean_y = sum(y for _, y in points) / len(points)
    sxx = sum((x - mean_x) ** 2 for x, _ in points)
    slope = sum((x - mean_x) * (y - mean_y) for x, y in points) / sxx
    fit = f"margin {points[-1][1]:+.1f} at {steps[-1]:,}, {slope:+.1f} a decade"
    if points[-1][1] > 0:
        return Extrapolation(0, f"{fit}: holds on the curve (not on the final evaluation)")
    if slope <= 0:
        return Extrapolation(math.inf, f"{fit}: not closing")
    log_zero = mean_x - mean_y / slope  # compared in logs: 10 ** it overflows for a flat fit
    if log_zero <= math.log10(BUDGET):
        return Extrapolation(BUDGET, f"{fit}: the fit is at zero by {BUDGET:,} (noise)")
    if log_zero > math.log10(HORIZON * BUDGET):
        return Extrapolation(math.inf, f"{fit}: zero beyond {HORIZON * BUDGET:,}")
    zero = 10**log_zero
    return Extrapolation(zero, f"{fit}: zero near {_round_steps(zero):,}")


def _round_steps(steps: float) -> int:
    """Two significant figures: the fit is no finer than that."""
    digits = max(math.floor(math.log10(steps)) - 1, 0)
    return int(round(steps, -digits))


def _finite(value: object) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)


def _mean_se(values: list[float]) -> tuple[float, float]:
    """The mean and its standard error (NaN where there are too few values)."""
    if not values:
        return math.nan, math.nan
    mean = sum(values) / len(values)
    if len(values) < 2:
        return mean, math.nan
    var = sum((v - mean) ** 2 for v in values) / (len(values) - 1)
    return mean, math.sqrt(var / len(values))


class Rules:
    def __init__(
        self,
        records: dict[str, dict[int, dict]],
        seeds: int,
        curves: dict[str, dict[int, dict[str, dict[int, float]]]] | None = None,
    ):
        self.records, self.seeds, self.curves = records, tuple(range(seeds)), curves or {}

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

    def runs(self, method: str) -> dict[int, dict]:
        """{seed: results} of the pre-registered seeds only: a further seed on disk is not
        averaged into a rule that `complete` checked over these."""
        return {s: r for s, r in self.records.get(method, {}).items() if s in self.seeds}

    def returns(self, method: str, setting: str) -> list[float]:
        runs = self.runs(method).values()
        return [
            r[setting]["return_mean"]
            for r in runs
            if _finite((r.get(setting) or {}).get("return_mean"))
        ]

    def mean_se(self, method: str, setting: str) -> tuple[float, float]:
        return _mean_se(self.returns(method, setting))

    def beats(self, a: str, b: str, setting: str) -> tuple[bool, str]:
        (ra, sa), (rb, sb) = self.mean_se(a, setting), self.mean_se(b, setting)
        text = f"{a} {ra:.1f} ± {sa:.1f} vs {b} {rb:.1f} ± {sb:.1f} ({setting})"
        return ra - rb > sa + sb, text

    def drops(self, method: str) -> dict[int, float]:
        return {
            seed: r["stationary"]["return_mean"] - r[CHANGING]["return_mean"]
            for seed, r in self.runs(method).items()
            if _finite((r.get("stationary") or {}).get("return_mean"))
            and _finite((r.get(CHANGING) or {}).get("return_mean"))
        }

    def identification(self, method: str) -> dict[int, int | None]:
        return {
            seed: r[CHANGING]["identification_steps"]
            for seed, r in self.runs(method).items()
            if "identification_steps" in (r.get(CHANGING) or {})
        }

    # The extrapolations: each rule's margin over the learning curves (module docstring).

    def curve(self, method: str, setting: str) -> dict[int, dict[int, float]] | None:
        """{seed: {step: return}} over the steps that every pre-registered seed evaluated, or
        None where a seed has no curve of `setting`."""
        runs = self.curves.get(method, {})
        if any(setting not in runs.get(seed, {}) for seed in self.seeds):
            return None
        common = set.intersection(*(set(runs[seed][setting]) for seed in self.seeds))
        return {seed: {t: runs[seed][setting][t] for t in common} for seed in self.seeds}

    def margin_curve(self, a: str, b: str, setting: str, sign: float = 1.0) -> Extrapolation:
        """`a beats b` extrapolated: sign x (R_a - R_b - se_a - se_b) at each evaluation
        (sign -1: the margin of `a does not beat b`)."""
        ca, cb = self.curve(a, setting), self.curve(b, setting)
        if ca is None or cb is None:
            return Extrapolation(math.nan, "no learning curve for every seed")
        steps = sorted(set(ca[self.seeds[0]]) & set(cb[self.seeds[0]]))
        margins = []
        for t in steps:
            (ra, sa), (rb, sb) = (_mean_se([c[s][t] for s in self.seeds]) for c in (ca, cb))
            margins.append(sign * (ra - rb - sa - sb))
        return fit_zero(steps, margins)

    def comparison(self, a: str, b: str, setting: str, sign: float = 1.0) -> Extrapolation:
        """`a beats b` (sign -1: `a does not beat b`): HOLDS where the final evaluation says
        so, else extrapolated from the curves."""
        beats = self.beats(a, b, setting)[0]
        return HOLDS if beats == (sign > 0) else self.margin_curve(a, b, setting, sign)

    def drop_curves(self) -> dict[int, Extrapolation]:
        """Rule 2 per seed: HOLDS where escp drops less than osi at the end, else drop(osi) -
        drop(escp) at each evaluation, extrapolated."""
        final = {m: self.drops(m) for m in ("escp", "osi")}
        settings = ("stationary", CHANGING)
        curves = {m: {x: self.curve(m, x) for x in settings} for m in ("escp", "osi")}
        known = all(c is not None for by_setting in curves.values() for c in by_setting.values())
        out = {}
        for seed in self.seeds:
            if final["escp"].get(seed, math.nan) < final["osi"].get(seed, math.nan):
                out[seed] = HOLDS
                continue
            if not known:
                out[seed] = Extrapolation(math.nan, "no learning curve for every seed")
                continue
            drop = {}
            for m, c in curves.items():
                stationary, changing = c["stationary"][seed], c[CHANGING][seed]
                drop[m] = {t: stationary[t] - changing[t] for t in set(stationary) & set(changing)}
            steps = sorted(set(drop["escp"]) & set(drop["osi"]))
            out[seed] = fit_zero(steps, [drop["osi"][t] - drop["escp"][t] for t in steps])
        return out

    def extrapolation(self, rule: str) -> str:
        """The extrapolated budget of a rule that fails, in words (the protocol's amendment 4;
        rule 3 and the paper's OOD split have no curves to extrapolate)."""

        def every(parts: dict[str, Extrapolation]) -> str:
            latest = max(parts.values(), key=_order)
            listed = "; ".join(f"{name}: {e.text}" for name, e in parts.items())
            return f"{listed} (all: {latest.when})"

        if rule == "0":
            return self.comparison("oracle", "sac", CHANGING).text
        if rule == "1":
            return self.comparison("escp", "sac", CHANGING).text
        if rule == "2":
            seeds = self.drop_curves()
            if len(seeds) < 2:
                return "the rule needs 2 seeds: not extrapolated"
            second = _second_earliest(list(seeds.values()))
            listed = "; ".join(f"seed {s}: {e.text}" for s, e in seeds.items())
            return f"{listed} (2 seeds: {second.when})"
        if rule == "3":
            return "not extrapolated: identification steps are a count or never, no curve to fit"
        if rule == "4":
            above = [m for m in TIER_1 if m != "oracle" and self.beats(m, "oracle", CHANGING)[0]]
            return every(
                {f"{m} under oracle": self.comparison(m, "oracle", CHANGING, -1.0) for m in above}
            )
        if rule == "5":
            return every({f"over {b}": self.comparison("escp", b, CHANGING) for b in ("osi", "dm")})
        parts = {f"over {b}, true OOD": self.comparison("escp", b, OOD) for b in ("sac", "osi")}
        for b in ("sac", "osi"):  # the paper's split is evaluated at the end only: no curve
            at_end = self.beats("escp", b, OOD_PAPER)[0]
            no_curve = Extrapolation(math.nan, "no curve (evaluated at the end only)")
            parts[f"over {b}, paper's OOD"] = HOLDS if at_end else no_curve
        return every(parts)

    def rows(self) -> list[tuple[str, bool, bool, str, str]]:
        """(rule, complete, holds, the numbers, the parts decided so far) for rules 0-6. A rule
        of several parts (3: each method's half; 4: each method against the oracle; 5 and 6:
        each comparison) that is incomplete names the parts whose seeds are all in, and how
        they came out (amendment 8: tier 1b decides `escp`'s parts before osi's and dm's)."""
        out = []
        complete = self.complete
        holds, text = self.beats("oracle", "sac", CHANGING)
        out.append(("0", complete(["oracle", "sac"], (CHANGING,)), holds, text, ""))
        holds, text = self.beats("escp", "sac", CHANGING)
        out.append(("1", complete(["escp", "sac"], (CHANGING,)), holds, text, ""))
        escp, osi = self.drops("escp"), self.drops("osi")
        paired = sorted(set(escp) & set(osi) & set(self.seeds))
        wins = sum(escp[s] < osi[s] for s in paired)
        text = ", ".join(f"seed {s}: {escp[s]:.1f} vs {osi[s]:.1f}" for s in paired)
        both = complete(["escp", "osi"], ("stationary", CHANGING))
        out.append(("2", both, wins >= 2, f"drop escp vs osi: {text or '-'}", ""))
        fast, slow = self.identification("escp"), self.identification("osi")
        quick = sum(v is not None and v <= 10 for v in fast.values())
        not_quick = sum(v is None or v > 10 for v in slow.values())
        steps = f"escp {_steps(fast)}; osi {_steps(slow)}"
        ident = (CHANGING,)
        halves = [
            ("escp's half", complete(["escp"], ident, key="identification_steps"), quick >= 2),
            ("osi's half", complete(["osi"], ident, key="identification_steps"), not_quick >= 2),
        ]
        out.append(("3", *_parts(halves), steps, _decided(halves)))
        against = [(m, *self.beats(m, "oracle", CHANGING)) for m in TIER_1 if m != "oracle"]
        above = [text for _, holds, text in against if holds]
        below = [
            (f"{m} not above", complete([m, "oracle"], (CHANGING,)), not holds)
            for m, holds, _ in against
        ]
        out.append(("4", *_parts(below), "; ".join(above) or "none above", _decided(below)))
        beats = [(b, *self.beats("escp", b, CHANGING)) for b in ("osi", "dm")]
        over = [(f"over {b}", complete(["escp", b], (CHANGING,)), h) for b, h, _ in beats]
        out.append(("5", *_parts(over), "; ".join(t for *_, t in beats), _decided(over)))
        tests = [
            (b, s, *self.beats("escp", b, s)) for s in (OOD, OOD_PAPER) for b in ("sac", "osi")
        ]
        ood = [(f"over {b} ({s})", complete(["escp", b], (s,)), h) for b, s, h, _ in tests]
        out.append(("6", *_parts(ood), "; ".join(t for *_, t in tests), _decided(ood)))
        return out

    def table(self) -> list[str]:
        lines = [
            "| rule | outcome | the numbers | extrapolated from the learning curves, if it fails |",
            "| --- | --- | --- | --- |",
        ]
        rows = self.rows()
        _, rule0_complete, rule0_holds, _, _ = rows[0]
        for rule, complete, holds, numbers, decided_parts in rows:
            would = "hold" if holds else "fail"
            if not complete:
                outcome = f"incomplete: not every seed {list(self.seeds)} has what it needs"
                if decided_parts and rule0_complete and rule0_holds:
                    outcome += f" (decided so far: {decided_parts})"
            elif rule != "0" and not rule0_complete:
                outcome = f"pending rule 0 (would {would})"
            elif rule != "0" and not rule0_holds:
                outcome = f"not testable at this budget (would {would})"
            else:
                outcome = "holds" if holds else "fails"
            decided = rule == "0" or rule0_complete  # a pending rule is not extrapolated
            guide = self.extrapolation(rule) if complete and decided and not holds else "-"
            lines.append(f"| {rule} | {outcome} | {numbers} | {guide} |")
        return lines


def _parts(parts: list[tuple[str, bool, bool]]) -> tuple[bool, bool]:
    """(complete, holds) of a rule whose parts [(name, complete, holds)] must all hold."""
    return all(c for _, c, _ in parts), all(h for _, _, h in parts)


def _decided(parts: list[tuple[str, bool, bool]]) -> str:
    """The parts whose seeds are all in, and how each came out."""
    return "; ".join(f"{name} {'holds' if h else 'fails'}" for name, c, h in parts if c)


def with_rows(bounds: dict, rows: dict) -> dict:
    """Tier 1b (amendment 8): `rows`' escp, osi and dm in place of tier 1's, tier 1's sac and
    oracle as the bounds. A row missing from `rows` is missing, never tier 1's."""
    extra = sorted(set(rows) - set(ROWS))
    if extra:
        raise ValueError(f"the rows folder holds {', '.join(extra)}: its methods are {ROWS}")
    return {**{m: v for m, v in bounds.items() if m not in ROWS}, **rows}


def _steps(values: dict[int, int | None]) -> str:
    return ", ".join(f"{'never' if v is None else v}" for _, v in sorted(values.items())) or "-"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("records", type=Path, help="a folder of run records")
    parser.add_argument("--seeds", type=int, default=3, help="seeds a method needs (3)")
    parser.add_argument(
        "--rows",
        type=Path,
        help="tier 1b: a folder of records of escp, osi and dm, decided in place of those in "
        "`records`, whose sac and oracle are the bounds (amendment 8)",
    )
    args = parser.parse_args(argv)
    if args.seeds < 2:
        print(
            "decide.py: the rules compare standard errors over seeds: --seeds >= 2", file=sys.stderr
        )
        return 2
    if not args.records.is_dir():
        print(f"decide.py: {args.records} is not a folder of run records", file=sys.stderr)
        return 2
    if args.rows is not None and not args.rows.is_dir():
        print(f"decide.py: --rows {args.rows} is not a folder of run records", file=sys.stderr)
        return 2
    try:
        records, curves = load(args.records), load_curves(args.records)
        if args.rows is not None:
            records = with_rows(records, load(args.rows))
            curves = with_rows(curves, load_curves(args.rows))
    except ValueError as error:
        print(f"decide.py: {error}", file=sys.stderr)
        return 2
    print("\n".join(Rules(records, args.seeds, curves).table()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
