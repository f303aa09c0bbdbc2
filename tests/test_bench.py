"""`escp bench`: every figure of the contract, measured side by side, in one JSON file."""

import json
from pathlib import Path

from escp.algos import ALGOS
from escp.cli import main

KEYS = (
    "env_wrapper_overhead",
    "update_sac_vs_sb3",
    "update_escp_vs_sb3",
    "e2e_sac_vs_sb3",
    "e2e_escp_vs_sb3",
    "e2e_escp_bf16_vs_sb3",
    "e2e_escp_fp32_vs_sb3",
    "e2e_escp_fast_vs_sb3",
    "packed3_escp_vs_sb3",
    "study_tier1_core_hours",
    "eval_share",
    "replay_1m_mb",
    "contention",
)


def test_the_quick_bench_writes_every_figure_as_escp_reference_and_ratio(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--out", str(out), "--quick"]) == 0
    results = json.loads(out.read_text())
    for key in KEYS:
        entry = results[key]
        assert {"escp", "reference", "ratio"} <= set(entry), key
        assert entry["escp"] > 0 and entry["reference"] > 0, key
    assert results["replay_1m_mb"]["ratio"] == results["replay_1m_mb"]["escp"]
    # a 1M-transition HalfCheetah replay holds at least its float32 [s, a, s'] rows: 160 MB
    assert results["replay_1m_mb"]["escp"] > 150
    for ratio_of in ("update_sac_vs_sb3", "e2e_escp_vs_sb3", "contention"):
        entry = results[ratio_of]
        assert abs(entry["ratio"] - entry["escp"] / entry["reference"]) < 0.01
    assert set(results["threads"]) == {"1", "2"}
    rates = results["study_tier1_rates"]  # what the study's cost is computed from
    assert set(rates) == {"escp", "sac", "oracle", "osi", "dm"}
    best = [max(rate["single"], rate["packed"]) for rate in rates.values()]  # per core
    hours = sum(3 * 300_000 / rate / 3600 for rate in best)
    assert abs(results["study_tier1_core_hours"]["escp"] - hours) < 0.01 * hours
    printed = capsys.readouterr().out
    assert all(key in printed for key in KEYS)


def test_bench_refuses_an_output_it_cannot_write_before_measuring(tmp_path, capsys):
    assert main(["bench", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert main(["bench", "--out", str(tmp_path / "missing" / "b.json")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["bench", "--out", str(tmp_path / "b.json"), "--threads", "0"]) == 2
    assert not (tmp_path / "b.json").exists()


def test_every_run_of_the_study_tiers_trains_what_its_name_says():
    """The tiers that benchmarks/study_cost.py costs: each run's config is the paper preset of
    its suite with its changes, and its trainer takes a step."""
    from escp.algos import make_trainer
    from escp.bench import STUDY_TIERS, _config, scaled_to_idle, study_core_hours

    sizes = {tier: len(runs) for tier, runs in STUDY_TIERS.items()}
    assert sizes == {"1": 5, "1b": 3, "2": 6, "3": 4}
    for tier, runs in STUDY_TIERS.items():
        for name, run in runs.items():
            config = _config(run.algo, **run.changes)
            assert config.algo == run.algo
            damping = config.suite == "halfcheetah-gravity-damping"
            assert damping == (tier == "3"), name
            if ALGOS[run.algo].window_encoder:  # sac and oracle have none
                assert config.encoder.history == {"escp-h2": 2, "escp-h32": 32}.get(name, 16)
            if run.algo in ("osi", "dm"):  # tier 1 trained ESCP's window, tier 1b the paper's
                assert config.encoder.full_history == (tier != "1"), name
    assert _config("escp", **STUDY_TIERS["1b"]["escp-authors"].changes).objective.variant == (
        "authors"
    )
    h32 = STUDY_TIERS["2"]["escp-h32"]
    config = _config(h32.algo, **h32.changes, random_steps=2, learning_starts=2, total_steps=4)
    trainer = make_trainer(config, Path("unused"), progress=False)
    for _ in range(4):
        trainer.train_step()
    # 3 seeds x 300,000 steps at 250 steps/s is 1 core-hour a run
    assert study_core_hours(dict.fromkeys(STUDY_TIERS["3"], 250.0), tuple(STUDY_TIERS["3"])) == 4.0
    # measured at a fifth of the idle speed beside busy processes, the reference among them
    busy = {"escp (tier 1)": 7.0, "sac-rnn": 3.0, "pearl": 8.0}
    assert scaled_to_idle(busy, "escp (tier 1)", 35.0) == {"sac-rnn": 15.0, "pearl": 40.0}
