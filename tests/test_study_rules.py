"""The HalfCheetah study's decision rules (docs/study-halfcheetah/decide.py) on made-up records."""

import importlib.util
import json
import shutil
from pathlib import Path

SCRIPT = Path(__file__).parents[1] / "docs" / "study-halfcheetah" / "decide.py"
spec = importlib.util.spec_from_file_location("decide", SCRIPT)
decide = importlib.util.module_from_spec(spec)
spec.loader.exec_module(decide)


def _record(folder, algo, seed, stationary, changing, ood, ident=None):
    run = folder / f"halfcheetah-gravity-{algo}-{seed}"
    run.mkdir(parents=True)
    config = {"suite": "halfcheetah-gravity", "algo": algo, "seed": seed}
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
