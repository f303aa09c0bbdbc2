"""The HalfCheetah study's decision rules (docs/study-halfcheetah/decide.py) on made-up records."""

import importlib.util
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).parents[1] / "docs" / "study-halfcheetah" / "decide.py"
spec = importlib.util.spec_from_file_location("decide", SCRIPT)
decide = importlib.util.module_from_spec(spec)
sys.modules["decide"] = decide  # dataclasses look their module up
spec.loader.exec_module(decide)


def _record(folder, algo, seed, stationary, changing, ood, ident=None):
    run = folder / f"halfcheetah-gravity-{algo}-{seed}"
    run.mkdir(parents=True)
    config = {"suite": "halfcheetah-gravity", "algo": algo, "seed": seed}
    config.update(total_steps=300_000, precision="fp32")  # tier 1's
    (run / "config.json").write_text(json.dumps(config))
    results = {
        "stationary": {"return_mean": stationary},
        "changing": {"return_mean": changing, "identification_steps": ident},
        "ood_changing": {"return_mean": ood},
        "ood_paper_changing": {"return_mean": ood + 100},
    }
    (run / "eval.json").write_text(json.dumps({"results": results}))


def _study(folder, escp_changing=5000.0, seeds=(0, 1, 2)):
    for seed in seeds:
        jitter = 10.0 * seed
        _record(folder, "oracle", seed, 6000 + jitter, 5900 + jitter, 5000)
        _record(folder, "sac", seed, 4500 + jitter, 4000 + jitter, 1500)
        _record(folder, "escp", seed, 5200 + jitter, escp_changing + jitter, 4000, ident=5)
        _record(folder, "osi", seed, 5000 + jitter, 4200 + jitter, 3000, ident=None)
        _record(folder, "dm", seed, 4800 + jitter, 4300 + jitter, 2000, ident=30)


def test_every_rule_is_decided_from_complete_records(tmp_path):
    _study(tmp_path)
    table = decide.Rules(decide.load(tmp_path), seeds=3).table()
    outcomes = {row.split(" | ")[0][2:]: row.split(" | ")[1] for row in table[2:]}
    assert outcomes == {str(r): "holds" for r in range(7)}
    assert "drop escp vs osi: seed 0: 200.0 vs 800.0" in table[4]


def test_a_failed_rule_0_leaves_the_others_undecided(tmp_path):
    _study(tmp_path)
    for seed in (0, 1, 2):  # the oracle no better than sac: the budget shows no context use
        run = tmp_path / f"halfcheetah-gravity-oracle-{seed}"
        data = json.loads((run / "eval.json").read_text())
        data["results"]["changing"]["return_mean"] = 4000.0 + 10 * seed
        (run / "eval.json").write_text(json.dumps(data))
    table = decide.Rules(decide.load(tmp_path), seeds=3).table()
    assert " | fails | " in table[2]
    assert all("not testable at this budget" in row for row in table[3:])


def test_missing_seeds_or_figures_make_a_rule_incomplete_and_a_weak_escp_fails(tmp_path):
    _study(tmp_path, escp_changing=4000.0)  # level with sac, and it drops more than osi
    (tmp_path / "halfcheetah-gravity-dm-2" / "eval.json").unlink()
    escp_2 = tmp_path / "halfcheetah-gravity-escp-2" / "eval.json"
    data = json.loads(escp_2.read_text())
    del data["results"]["ood_paper_changing"]  # a record evaluated without the paper's split
    escp_2.write_text(json.dumps(data))
    rows = decide.Rules(decide.load(tmp_path), seeds=3).table()[2:]
    outcomes = [row.split(" | ")[1] for row in rows]
    assert outcomes[1] == "fails" and outcomes[2] == "fails"  # rules 1 and 2
    assert outcomes[4].startswith("incomplete") and outcomes[5].startswith("incomplete")
    assert outcomes[6].startswith("incomplete")  # never decided on 2 seeds of escp
    assert decide.main([str(tmp_path / "nowhere")]) == 2


def test_while_rule_0_is_incomplete_the_others_are_pending_not_untestable(tmp_path):
    _study(tmp_path)
    (tmp_path / "halfcheetah-gravity-oracle-2" / "eval.json").unlink()
    rows = decide.Rules(decide.load(tmp_path), seeds=3).table()[2:]
    assert rows[0].split(" | ")[1].startswith("incomplete")
    assert rows[1].split(" | ")[1] == "pending rule 0 (would hold)"


def test_identification_unknown_is_not_never_and_duplicates_are_refused(tmp_path, capsys):
    _study(tmp_path)
    osi_0 = tmp_path / "halfcheetah-gravity-osi-0" / "eval.json"
    data = json.loads(osi_0.read_text())
    del data["results"]["changing"]["identification_steps"]  # not measured: not "never"
    osi_0.write_text(json.dumps(data))
    rows = decide.Rules(decide.load(tmp_path), seeds=3).table()[2:]
    assert rows[3].split(" | ")[1].startswith("incomplete")
    copy = tmp_path / "halfcheetah-gravity-escp-0-again"
    shutil.copytree(tmp_path / "halfcheetah-gravity-escp-0", copy)
    assert decide.main([str(tmp_path)]) == 2
    assert "two records of escp seed 0" in capsys.readouterr().err


def test_a_record_trained_otherwise_is_refused_and_a_further_seed_is_not_averaged(tmp_path, capsys):
    _study(tmp_path)
    _record(tmp_path, "escp", 3, 9000.0, 9000.0, 9000.0, ident=5)  # not pre-registered
    rules = decide.Rules(decide.load(tmp_path), seeds=3)
    assert rules.mean_se("escp", "changing")[0] == 5010.0  # seeds 0-2: 5000, 5010, 5020
    config = tmp_path / "halfcheetah-gravity-sac-1" / "config.json"
    config.write_text(json.dumps({**json.loads(config.read_text()), "total_steps": 20_000}))
    assert decide.main([str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert "halfcheetah-gravity-sac-1 is not a tier-1 record: its total_steps is 20000" in error


STEPS = (50_000, 100_000, 150_000, 200_000, 250_000, 300_000)  # 300,000: the final evaluation


def _curves(folder, algo, changing, stationary=None, seeds=(0, 1, 2), spread=0.0):
    """metrics.csv of each seed's record: `changing(step)` (and `stationary`) at each
    evaluation, for seed s plus (s - 1) x `spread` (spread 0: standard errors of zero)."""
    for seed in seeds:
        rows = ["step,time,key,value", "1000,1.0,train/episode_return,-100"]
        for step in STEPS:
            value = changing(step) + (seed - 1) * spread
            rows.append(f"{step},2.0,eval/changing/return_mean,{value}")
            rows.append(f"{step},2.0,eval/ood_changing/return_mean,{value - 1000}")
            if stationary is not None:
                rows.append(f"{step},2.0,eval/stationary/return_mean,{stationary(step)}")
        path = folder / f"halfcheetah-gravity-{algo}-{seed}" / "metrics.csv"
        path.write_text("\n".join(rows) + "\n")


def _decided(folder):
    rows = decide.Rules(decide.load(folder), 3, decide.load_curves(folder)).table()[2:]
    return {row.split(" | ")[0][2:]: row.split(" | ")[1:] for row in rows}


def test_a_failed_rule_is_extrapolated_from_the_learning_curves(tmp_path):
    _study(tmp_path, escp_changing=4000.0)  # level with sac at the end: rule 1 fails
    # escp's changing return gains 200 a decade of steps on sac's, 100 short at 100,000
    _curves(tmp_path, "sac", lambda t: 4000.0)
    _curves(tmp_path, "escp", lambda t: 3900.0 + 200 * math.log10(t / 100_000))
    rule_1 = _decided(tmp_path)["1"]
    assert rule_1[0] == "fails"
    assert rule_1[2].endswith("zero near 320,000 |")  # 100,000 x 10^0.5 = 316,228
    assert "margin -20.4 at 250,000, +200.0 a decade" in rule_1[2]  # the last curve point
    assert _decided(tmp_path)["0"][2] == "- |"  # a rule that holds is not extrapolated


def test_a_gap_that_widens_or_closes_too_late_predicts_no_budget(tmp_path):
    _study(tmp_path, escp_changing=4000.0)
    _curves(tmp_path, "sac", lambda t: 4000.0)
    _curves(tmp_path, "escp", lambda t: 3900.0 - 50 * math.log10(t / 100_000))
    assert _decided(tmp_path)["1"][2].endswith("not closing |")
    _curves(tmp_path, "escp", lambda t: 3000.0 + 100 * math.log10(t / 100_000))
    assert _decided(tmp_path)["1"][2].endswith("zero beyond 3,000,000 |")  # 10^10 x 100,000
    # a gap of 1,000 closing by a hundredth a decade: a zero at 10^100,005 steps, past any float
    _curves(tmp_path, "escp", lambda t: 3000.0 + 0.01 * math.log10(t / 100_000))
    assert _decided(tmp_path)["1"][2].endswith("zero beyond 3,000,000 |")
    (tmp_path / "halfcheetah-gravity-escp-1" / "metrics.csv").unlink()
    assert _decided(tmp_path)["1"][2] == "no learning curve for every seed |"


def test_the_paired_drop_rule_is_extrapolated_seed_by_seed(tmp_path):
    _study(tmp_path, escp_changing=4000.0)  # escp's drop is 1200 against osi's 800: rule 2 fails
    flat = lambda t: 5000.0  # noqa: E731
    _curves(tmp_path, "osi", lambda t: 4200.0, stationary=flat)  # a drop of 800 throughout
    # per seed, osi's drop minus escp's: a + b log10(t / 100,000); zero at 400,000, at
    # 1,000,000, and never (widening)
    for seed, (a, b) in enumerate([(-200 * math.log10(4), 200), (-100, 100), (-100, -50)]):
        changing = lambda t, a=a, b=b: 4200.0 + a + b * math.log10(t / 100_000)  # noqa: E731
        _curves(tmp_path, "escp", changing, stationary=flat, seeds=(seed,))
    rule_2 = _decided(tmp_path)["2"]
    assert rule_2[0] == "fails"
    assert "seed 0: margin -40.8 at 250,000, +200.0 a decade: zero near 400,000" in rule_2[2]
    assert "seed 1: margin -60.2 at 250,000, +100.0 a decade: zero near 1,000,000" in rule_2[2]
    assert "seed 2: margin -119.9 at 250,000, -50.0 a decade: not closing" in rule_2[2]
    assert rule_2[2].endswith("(2 seeds: by about 1,000,000) |")
    metrics = tmp_path / "halfcheetah-gravity-escp-2" / "metrics.csv"  # a NaN return: seed
    with metrics.open("a") as handle:  # 2 alone cannot be fitted
        handle.write("200000,3.0,eval/changing/return_mean,nan\n")
    rule_2 = _decided(tmp_path)["2"]
    assert "seed 1: margin -60.2 at 250,000, +100.0 a decade: zero near 1,000,000" in rule_2[2]
    assert "seed 2: a margin is not finite (too few seeds?): no fit" in rule_2[2]
    assert rule_2[2].endswith("(2 seeds: unknown) |")  # amendment 4: unknown, not 1,000,000


def test_the_fit_is_least_squares_from_100000_to_the_budget_with_the_standard_errors(
    tmp_path,
):
    _study(tmp_path, escp_changing=4000.0)
    gaps = {50_000: 5000.0, 100_000: -100.0, 150_000: -60.0, 200_000: -70.0, 250_000: -20.0}
    # the 50,000 point far off and left out of the fit, and the final evaluation (300,000,
    # over every test task, not the curve's 10 envs) too
    gaps[300_000] = 900.0
    _curves(tmp_path, "sac", lambda t: 4000.0)
    _curves(tmp_path, "escp", lambda t: 4000.0 + gaps[t], spread=30.0)  # se 17.3
    se = 30.0 / math.sqrt(3)
    x = np.log10(STEPS[1:-1])
    slope, intercept = np.polyfit(x, [gaps[t] - se for t in STEPS[1:-1]], 1)
    zero = 10 ** (-intercept / slope)
    assert 300_000 < zero < 3_000_000
    expected = f"margin {-20.0 - se:+.1f} at 250,000, {slope:+.1f} a decade: zero near"
    rule_1 = _decided(tmp_path)["1"][2]
    assert expected in rule_1
    digits = math.floor(math.log10(zero)) - 1
    assert rule_1.endswith(f"zero near {int(round(zero, -digits)):,} |")


def test_noise_a_curve_that_holds_and_a_comparison_that_holds_at_the_end(tmp_path):
    _study(tmp_path, escp_changing=4000.0)  # fails rules 1 and 5 (against osi 4200, dm 4300)
    _curves(tmp_path, "sac", lambda t: 4000.0)
    _curves(tmp_path, "osi", lambda t: 4000.0)
    _curves(tmp_path, "dm", lambda t: 4000.0)
    # above sac at 150,000 and 200,000, just below at 250,000: the fit is at zero by 300,000
    gaps = {50_000: -50.0, 100_000: -40.0, 150_000: 30.0, 200_000: 40.0, 250_000: -1.0}
    _curves(tmp_path, "escp", lambda t: 4000.0 + gaps.get(t, 500.0))
    assert _decided(tmp_path)["1"][2].endswith("the fit is at zero by 300,000 (noise) |")
    _curves(tmp_path, "escp", lambda t: 4010.0)  # above sac on every curve point
    assert _decided(tmp_path)["1"][2].endswith("holds on the curve (not on the final evaluation) |")
    for seed in (0, 1, 2):  # escp now beats osi at the end, not dm
        run = tmp_path / f"halfcheetah-gravity-osi-{seed}" / "eval.json"
        data = json.loads(run.read_text())
        data["results"]["changing"]["return_mean"] = 3500.0 + seed
        run.write_text(json.dumps(data))
    # escp's lead over dm: -100 + 200 a decade from 100,000, zero at 316,228
    _curves(tmp_path, "dm", lambda t: 4110.0 - 200 * math.log10(t / 100_000))
    rule_5 = _decided(tmp_path)["5"][2]
    assert rule_5.startswith("over osi: holds at the end; over dm: margin -20.4 at 250,000")
    assert rule_5.endswith("zero near 320,000 (all: by about 320,000) |")  # the later part


def test_a_method_above_the_oracle_is_extrapolated_to_fall_under_it(tmp_path):
    _study(tmp_path)
    for seed in (0, 1, 2):  # dm above the oracle at the end: rule 4 fails
        run = tmp_path / f"halfcheetah-gravity-dm-{seed}" / "eval.json"
        data = json.loads(run.read_text())
        data["results"]["changing"]["return_mean"] = 7000.0 + seed
        run.write_text(json.dumps(data))
    _curves(tmp_path, "oracle", lambda t: 5000.0 + 400 * math.log10(t / 100_000))
    _curves(tmp_path, "dm", lambda t: 5100.0 + 200 * math.log10(t / 100_000))
    for algo in ("sac", "escp", "osi"):
        _curves(tmp_path, algo, lambda t: 4000.0)
    rule_4 = _decided(tmp_path)["4"]
    assert rule_4[0] == "fails"  # the oracle's gain of 200 a decade over dm: zero at 316,228
    assert (
        rule_4[2] == "dm under oracle: margin -20.4 at 250,000, +200.0 a decade: zero near "
        "320,000 (all: by about 320,000) |"
    )


def test_one_seed_or_a_value_that_is_not_a_number_is_no_fit_and_no_crash(tmp_path, capsys):
    _study(tmp_path, escp_changing=4000.0)
    _curves(tmp_path, "sac", lambda t: 4000.0)
    _curves(tmp_path, "escp", lambda t: {200_000: math.nan}.get(t, 3900.0))
    assert _decided(tmp_path)["1"][2].startswith("a margin is not finite")
    metrics = tmp_path / "halfcheetah-gravity-escp-0" / "metrics.csv"
    metrics.write_text(metrics.read_text() + "300000,2.0,eval/chan")  # a cut-off last line
    curve = decide.load_curves(tmp_path)["escp"][0]["changing"]
    assert curve[250_000] == 3900.0 and 300_000 not in curve  # the final evaluation is not in it
    assert decide.main([str(tmp_path), "--seeds", "1"]) == 2
    assert "--seeds >= 2" in capsys.readouterr().err


def test_the_studys_own_records_go_through(capsys):
    """decide.py reads every saved record of the study and makes its table of rules 0-6; their
    outcomes are neither asserted nor shown (none is read before tier 1 is complete), and the
    test holds as records are added, up to the last."""
    folder = Path(__file__).parents[1] / "docs" / "study-halfcheetah" / "runs"
    records, curves = decide.load(folder), decide.load_curves(folder)
    loaded = {f"halfcheetah-gravity-{a}-{s}" for a, seeds in records.items() for s in seeds}
    assert loaded == {p.name for p in folder.iterdir()} and set(curves) == set(records)
    assert decide.main([str(folder)]) == 0
    rows = [row for row in capsys.readouterr().out.splitlines() if row.startswith("| ")]
    assert [row.split(" | ")[0][2:] for row in rows[2:]] == [str(r) for r in range(7)]
    if all(set(records.get(algo, {})) >= {0, 1, 2} for algo in decide.TIER_1):
        # tier 1 complete: every rule is decided (a key eval.json lacks would leave one open)
        outcomes = [row.split(" | ")[1] for row in rows[2:]]
        assert not [o for o in outcomes if o.startswith(("incomplete", "pending"))]


def test_rule_6_failing_on_the_papers_split_alone_is_not_said_to_hold(tmp_path):
    _study(tmp_path)
    for seed in (0, 1, 2):  # escp below osi on the paper's split only
        run = tmp_path / f"halfcheetah-gravity-escp-{seed}" / "eval.json"
        data = json.loads(run.read_text())
        data["results"]["ood_paper_changing"]["return_mean"] = 2000.0 + seed
        run.write_text(json.dumps(data))
    for algo in ("sac", "osi", "escp", "oracle", "dm"):
        _curves(tmp_path, algo, lambda t: 4000.0)
    rule_6 = _decided(tmp_path)["6"]
    assert rule_6[0] == "fails"
    assert "over sac, true OOD: holds at the end" in rule_6[2]
    assert "over osi, paper's OOD: no curve (evaluated at the end only)" in rule_6[2]
    assert rule_6[2].endswith("(all: unknown) |")


def test_tier_1b_decides_its_rows_against_tier_1s_bounds_part_by_part(tmp_path, capsys):
    """Amendment 8: --rows takes escp, osi and dm from another folder, tier 1's sac and oracle
    stay the bounds; with only escp's seeds in, the parts that name escp alone are decided and
    the rest wait, never filled in from tier 1's rows."""
    tier1, tier1b = tmp_path / "tier1", tmp_path / "tier1b"
    _study(tier1)
    for seed in (0, 1, 2):  # escp again, its changing return now below sac's
        _record(tier1b, "escp", seed, 5200 + seed, 3900 + seed, 1000, ident=12)
    records = decide.with_rows(decide.load(tier1), decide.load(tier1b))
    assert records["escp"][0]["changing"]["return_mean"] == 3900 and "osi" not in records
    rows = decide.Rules(records, seeds=3).table()[2:]
    outcomes = [row.split(" | ")[1] for row in rows]
    assert outcomes[0] == "holds" and outcomes[1] == "fails"  # rule 0: tier 1's bounds
    assert outcomes[3].endswith("(decided so far: escp's half fails)")  # 12 steps
    assert outcomes[4].startswith("incomplete") and "escp not above holds" in outcomes[4]
    assert "sac not above holds" in outcomes[4] and "osi not above" not in outcomes[4]
    assert outcomes[5].startswith("incomplete") and "so far" not in outcomes[5]  # osi, dm: none
    assert "over sac (ood_changing) fails" in outcomes[6]
    assert decide.main([str(tier1), "--rows", str(tier1b)]) == 0
    assert "decided so far" in capsys.readouterr().out
    _record(tier1b, "sac", 0, 1, 1, 1)  # a bound in the rows' folder: refused
    assert decide.main([str(tier1), "--rows", str(tier1b)]) == 2
    assert "its methods are ('escp', 'osi', 'dm')" in capsys.readouterr().err
