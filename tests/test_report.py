"""`escp report`: every table and figure from run folders, and what is missing said plainly."""

import dataclasses
import os
import warnings

import matplotlib.image
import numpy as np
import pytest

import escp
from escp import report
from escp.algos.presets import preset
from escp.cli import main
from escp.envs.suites import get_suite
from escp.report import (
    Figures,
    Run,
    change_table,
    estimate_error,
    estimate_errors,
    estimate_table,
    file_slug,
    find_runs,
    iqm_interval,
    latent_figure,
    load_run,
    method,
    provenance_lines,
)

TINY = {
    "total_steps": 300,
    "random_steps": 100,
    "learning_starts": 100,
    "checkpoint_every": 0,
    "final_eval_envs": 2,
    "encoder.history": 4,
    "encoder.pre_hidden": 8,
    "encoder.gru_hidden": 8,
    "sac.actor_hidden": (16,),
    "sac.critic_hidden": (16,),
    "sac.batch_size": 16,
}


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    for algo, seed in (("escp", 0), ("escp", 1), ("sac", 0), ("escp", 2)):
        settings = {k: v for k, v in TINY.items() if algo == "escp" or "encoder" not in k}
        config = preset("quick", "gridworld", algo=algo, seed=seed, **settings)
        escp.train(config, root / f"{algo}-{seed}", progress=False)
    (root / "escp-2" / "eval.json").unlink()  # as a killed run leaves it
    return root


def test_a_report_has_every_table_and_figure(sweep_dir, tmp_path):
    out = tmp_path / "report"
    assert main(["report", str(sweep_dir), "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "| method | seeds | stationary | changing | OOD changing | IQM changing [95% CI] |" in md
    assert "seen recovery (per seed)" in md
    escp_label = method(escp.runs.stored.read_config(sweep_dir / "escp-0"))
    assert f"| `{escp_label}` | 2 |" in md  # seeds 0 and 1; seed 2 has no eval.json
    assert "escp-2: no eval.json" in md
    # the runs named as seen from the report's folder: right wherever the two move together
    assert f"4 runs from {os.path.relpath(sweep_dir, out)}." in md and str(sweep_dir) not in md
    assert "## Provenance" in md and "torch 2.13.0" in md and "4 runs" in md
    assert "one seed, no standard error" in md  # sac
    assert "| reward recovery, own level (per seed) | latent identification (per seed) |" in md
    assert "oracle's level" not in md  # no oracle among these runs
    assert "What each run cost" in md
    assert f"| `{escp_label}` | 2 | 300 | " in md  # the finished runs' wall time, per seed
    for name in ("learning", "adaptation", "recovery", "reward"):
        name = f"{name}-gridworld"
        assert f"({name}.png)" in md
    # the learning curves of all three settings, a row of panels each
    curves = load_run(sweep_dir / "escp-0").curves
    assert set(curves) == {"stationary", "changing", "ood_changing"}
    assert curves["changing"][-1][0] == 300  # the final evaluation is its last point
    learning = matplotlib.image.imread(out / "learning-gridworld.png")
    assert learning.shape[0] > 2 * 4 * 150  # three rows: over twice a 4-inch row at 150 dpi
    latents = sorted(out.glob("latents-gridworld-*.png"))
    assert len(latents) == 1  # escp has latents, sac none
    assert latents[0].name.startswith("latents-gridworld-escp-preset-quick-total-steps-300")
    for png in [*out.glob("*.png")]:
        image = matplotlib.image.imread(png)
        assert image.shape[0] > 200 and image.shape[1] > 300, png
        assert image[..., :3].std() > 0.01, png  # not blank
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(list(out.glob("*.png")))
    assert "<table>" in page and "report.md" not in page


def test_recovery_is_also_measured_against_the_oracles_level_of_the_same_seed(tmp_path):
    def run(algo, seed, level, after_change, task="0"):
        changing = {
            "reward_curve": after_change,
            "reward_by_new_task": {task: after_change},
            "changes_by_new_task": {task: 2},
        }
        results = {"stationary": {"task_rewards": {task: level}}, "changing": changing}
        return Run(tmp_path, preset("paper", "gridworld", algo=algo, seed=seed), results)

    groups = {
        # seeds draw their own test tasks: task "0" earns 10 in seed 0 and 4 in seed 1
        "oracle": [run("oracle", 0, 10.0, [10.0] * 3), run("oracle", 1, 4.0, [4.0] * 3)],
        "escp": [run("escp", 0, 10.0, [0.0, 9.5, 10.0]), run("escp", 1, 4.0, [0.0, 4.0, 4.0])],
        # poor everywhere: at its own level at once, never at the oracle's
        "sac": [run("sac", 0, 2.0, [2.0, 2.0, 2.0]), run("sac", 2, 2.0, [2.0, 2.0, 2.0])],
        "old": [Run(tmp_path, preset("paper", "gridworld", algo="dm"), {"changing": {}})],
    }
    rows = change_table(groups)
    assert "vs the oracle's level (per seed)" in rows[0] and rows[1].count("---") == 5
    assert rows[2:] == [
        "| `oracle` | 2 | 0, 0 | 0, 0 | -, - |",  # no latents
        "| `escp` | 2 | 1, 1 | 1, 1 | -, - |",
        "| `sac` | 2 | 0, 0 | never, - | -, - |",  # no oracle ran with seed 2
    ]  # "old": an eval.json from before these figures has no row
    del groups["oracle"]
    assert "oracle" not in change_table(groups)[0]


def test_provenance_names_the_evaluating_code_where_it_is_not_the_training_code(tmp_path):
    def code(commit):
        versions = {"escp": "0.1.0", "torch": "2.13.0", "gymnasium": "1.4.0", "mujoco": "4.1.0"}
        return {"versions": versions, "source": {"commit": commit}}

    config = preset("paper", "gridworld", algo="sac")
    same = [Run(tmp_path, config, {}, provenance=code("a" * 40), eval_provenance=code("a" * 40))]
    assert provenance_lines(same) == [
        "- trained: escp 0.1.0 (commit aaaaaaaaaaaa); torch 2.13.0, gymnasium 1.4.0, mujoco 4.1.0: "
        "1 run"
    ]
    later = [
        Run(tmp_path, config, {}, provenance=code("a" * 40), eval_provenance=code("b" * 40)),
        Run(tmp_path, config, None, provenance=code("a" * 40)),  # not evaluated yet
    ]
    lines = provenance_lines(later)
    assert len(lines) == 2 and "trained" in lines[0] and lines[0].endswith("2 runs")
    assert lines[1].startswith("- evaluated (eval.json): escp 0.1.0 (commit bbbbbbbbbbbb)")
    assert lines[1].endswith(": 1 run")
    # resumed at b and evaluated there, at the end of its training: named once, as a resume
    resumed = {**code("a" * 40), "resumed": [code("b" * 40)]}
    lines = provenance_lines([Run(tmp_path, config, {}, {}, resumed, code("b" * 40))])
    assert len(lines) == 2 and lines[1].startswith(
        "- resumed with other code: escp 0.1.0 (commit bbb"
    )
    # the same commit with other packages is other code
    other = {**code("a" * 40), "versions": {**code("a" * 40)["versions"], "torch": "2.14.1"}}
    assert len(provenance_lines([Run(tmp_path, config, {}, {}, code("a" * 40), other)])) == 2


def test_provenance_names_the_cpus_and_kernel_variables_that_trained_the_runs(tmp_path):
    config = preset("paper", "gridworld", algo="sac")
    amd = {"model": "AMD EPYC", "torch_capability": "AVX2", "environment": {}}
    preloaded = {**amd, "environment": {"LD_PRELOAD": "/s/libmkl_amd.so"}}
    xeon = {"model": "Intel Xeon", "torch_capability": "AVX512", "environment": {}}
    zen4 = {"model": "AMD EPYC", "torch_capability": "AVX512", "bf16_matrix_units": True}
    zen3 = {"model": "AMD EPYC", "torch_capability": "AVX2", "bf16_matrix_units": False}
    runs = [
        Run(tmp_path, config, None, provenance={"cpu": amd}),
        Run(tmp_path, config, None, provenance={"cpu": preloaded}),
        Run(tmp_path, config, None, provenance={"cpu": amd, "resumed": [{"cpu": xeon}]}),
        Run(tmp_path, config, None, provenance={"versions": {}}),  # from before it was recorded
        Run(tmp_path, config, None, provenance={"cpu": zen4}),
        Run(tmp_path, config, None, provenance={"cpu": zen3}),
    ]
    cpu = [line for line in provenance_lines(runs) if line.startswith("- trained on:")]
    assert cpu == [
        "- trained on: AMD EPYC (torch AVX2): 2 runs",
        "- trained on: AMD EPYC (torch AVX2; LD_PRELOAD=/s/libmkl_amd.so): 1 run",
        "- trained on: AMD EPYC (torch AVX2; no bf16 units): 1 run",
        "- trained on: AMD EPYC (torch AVX512; bf16 units): 1 run",
        "- trained on: Intel Xeon (torch AVX512): 1 run",
    ]


def test_a_method_is_the_algorithm_and_the_settings_it_reads_that_differ():
    config = preset("paper", "gridworld", algo="escp", seed=3, **{"encoder.history": 2})
    assert method(config) == "escp --encoder.history 2"
    assert method(preset("paper", "gridworld", algo="sac", seed=1)) == "sac"


def test_figure_names_keep_a_plain_method_name_and_never_share_one():
    assert file_slug("sac-rnn") == "sac-rnn" and file_slug("escp") == "escp"
    minus, plus = file_slug("escp --promp.x -0.5"), file_slug("escp --promp.x 0.5")
    assert minus != plus and minus.startswith("escp-promp.x-0.5-")
    assert len(file_slug("escp " + "--encoder.history 2 " * 20)) <= 57


def test_a_report_refuses_what_is_not_a_run_before_writing(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    out = tmp_path / "report"
    assert main(["report", str(tmp_path / "empty"), "--out", str(out)]) == 2
    assert "neither an escp run nor a folder of runs" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "nothing"), "--out", str(out)]) == 2
    assert not out.exists()
    assert main(["report", str(tmp_path / "empty")]) == 2


def test_without_rliable_the_report_leaves_out_the_intervals_only(sweep_dir, tmp_path, monkeypatch):
    from escp import report

    monkeypatch.setattr(report.tables, "has_rliable", lambda: False)
    out = tmp_path / "report"
    assert main(["report", str(sweep_dir), "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "IQM intervals need rliable" in md
    assert "seen recovery (per seed)" in md and "(learning-gridworld.png)" in md
    escp_label = method(escp.runs.stored.read_config(sweep_dir / "escp-0"))
    row = next(line for line in md.splitlines() if line.startswith(f"| `{escp_label}` | 2 |"))
    assert row.endswith("| - |")  # the IQM cell, and only it, left empty


def test_a_report_that_fails_on_the_way_leaves_its_folder_as_it_was(
    sweep_dir, tmp_path, monkeypatch
):
    from escp import report

    out = tmp_path / "report"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "report.md").write_text("the last report")

    def broken(*args):
        raise RuntimeError("a figure failed")

    monkeypatch.setattr(report.figures, "recovery_figure", broken)
    with pytest.raises(RuntimeError, match="a figure failed"):
        main(["report", str(sweep_dir), "--out", str(out)])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]  # no scratch folder left
    assert {p.name: p.read_text() for p in out.iterdir()} == {
        "notes.txt": "mine",
        "report.md": "the last report",
    }


def test_figures_for_a_paper_vector_formats_dpi_labels_and_captions(sweep_dir, tmp_path):
    out = tmp_path / "report"
    full = method(escp.runs.stored.read_config(sweep_dir / "escp-0"))
    argv = ["report", str(sweep_dir), "--out", str(out), "--format", "pdf", "svg", "--dpi", "80"]
    assert main([*argv, "--label", f"{full}=ESCP (quick)"]) == 0
    for stem in ("learning-gridworld", "adaptation-gridworld", "recovery-gridworld"):
        for suffix in ("png", "pdf", "svg"):
            assert (out / f"{stem}.{suffix}").stat().st_size > 1000, (stem, suffix)
    assert (out / "learning-gridworld.pdf").read_bytes().startswith(b"%PDF")
    small = matplotlib.image.imread(out / "learning-gridworld.png")
    md = (out / "report.md").read_text()
    assert "| `ESCP (quick)` | 2 |" in md and f"- `ESCP (quick)`: `{full}`" in md
    assert "*Return at each evaluation during training, a row per setting" in md  # captions
    assert md.count("\n*") >= 5
    assert "<em>Steps after a change until" in (out / "report.html").read_text()
    wide = tmp_path / "wide"
    assert main(["report", str(sweep_dir), "--out", str(wide), "--dpi", "160"]) == 0
    assert matplotlib.image.imread(wide / "learning-gridworld.png").shape[1] > small.shape[1]


def test_rows_follow_the_order_of_the_label_flags(sweep_dir, tmp_path):
    escp_name = method(escp.runs.stored.read_config(sweep_dir / "escp-0"))
    sac_name = method(escp.runs.stored.read_config(sweep_dir / "sac-0"))

    def rows(*labels: str) -> list[str]:
        out = tmp_path / f"report-{len(labels)}"
        argv = ["report", str(sweep_dir), "--out", str(out)]
        assert main([*argv, *(arg for label in labels for arg in ("--label", label))]) == 0
        md = (out / "report.md").read_text()
        table = md[md.index("| method | seeds | stationary") :].split("\n\n")[0]
        return [line.split("`")[1] for line in table.splitlines()[2:]]

    assert rows() == [escp_name, sac_name]  # the order the runs are found in (their folders)
    assert rows(f"{sac_name}=SAC", f"{escp_name}=ESCP") == ["SAC", "ESCP"]
    assert rows(f"{sac_name}=SAC") == ["SAC", escp_name]  # the unlabelled ones after
    assert rows(f"{sac_name}={sac_name}") == [sac_name, escp_name]  # a label that only orders
    assert "## Labels" not in (tmp_path / "report-1" / "report.md").read_text()


def test_bad_figure_options_are_refused_before_anything_is_written(sweep_dir, tmp_path, capsys):
    out = tmp_path / "report"
    for extra, message in (
        (["--format", "jpg"], "--format takes png, pdf, svg"),
        (["--dpi", "5"], "--dpi must be"),
        (["--label", "nothing=x"], "which no run is"),
        (["--label", "noequals"], "--label takes METHOD=SHORT"),
        (["--label", "sac=a", "--label", "sac=b"], "names 'sac' twice"),
    ):
        assert main(["report", str(sweep_dir), "--out", str(out), *extra]) == 2
        assert message in capsys.readouterr().err
        assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_a_seed_given_twice_is_refused_naming_both_runs(sweep_dir, tmp_path, capsys):
    import shutil

    copy = tmp_path / "other-sweep" / "escp-0"
    shutil.copytree(sweep_dir / "escp-0", copy)  # the same run kept in a second sweep's folder
    out = tmp_path / "report"
    assert main(["report", str(sweep_dir), str(copy.parent), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(sweep_dir / "escp-0") in err and str(copy) in err and "seed 0" in err
    assert not out.exists()
    assert main(["report", str(sweep_dir / "sac-0"), str(copy), "--out", str(out)]) == 0
    assert find_runs([sweep_dir, sweep_dir / "escp-0"]) == find_runs([sweep_dir])  # one run


def test_a_file_among_the_paths_is_refused_saying_what_is_taken(tmp_path):
    (tmp_path / "sweep.json").write_text("{}")  # what `escp status runs/grid/*` also names
    with pytest.raises(escp.ConfigError, match="is not a folder: give run folders"):
        find_runs([tmp_path / "sweep.json"])


def test_learning_curves_keep_the_final_evaluation_at_the_budget_and_skip_broken_rows(
    sweep_dir, tmp_path
):
    import json
    import shutil

    run = tmp_path / "run"
    shutil.copytree(sweep_dir / "escp-0", run)
    config = json.loads((run / "config.json").read_text())
    config.update(total_steps=250, eval_every=100)  # a budget off the evaluations' multiple
    (run / "config.json").write_text(json.dumps(config))
    (run / "metrics.csv").write_text(
        "step,time,key,value\n"
        "100,1.0,eval/changing/return_mean,1\n"
        "200,2.0,eval/changing/return_mean,2\n"
        "200,2.0,eval/stationary/return_mean,5\n"
        "250,3.0,eval/changing/return_mean,9\n"  # the final evaluation
        "250,3.0,eval/changing/return_mean,\n"  # cut short while it was written
    )
    curves = load_run(run).curves
    assert curves == {"changing": [(100, 1.0), (200, 2.0), (250, 9.0)], "stationary": [(200, 5.0)]}


def test_the_studys_report_on_halfcheetah_runs_evaluated_as_its_watcher_does(tmp_path):
    """docs/study-halfcheetah/analyse.sh's report, on tiny runs of the study's suite and three
    of its entries, each evaluated as finish_one.sh does (`escp eval --paper-ood`) and labelled
    by its algorithm: Table 1's paper-split column, Fig. 6's latents for escp and osi (gravity,
    a one-component context), recovery against the oracle's level, PDFs beside the PNGs."""
    root, labels = tmp_path / "runs", []
    for algo in ("escp", "osi", "oracle"):
        settings = {k: v for k, v in TINY.items() if algo != "oracle" or "encoder" not in k}
        settings["final_eval_envs"] = 1  # `eval --paper-ood` below writes the eval.json read
        config = preset("paper", "halfcheetah-gravity", algo=algo, seed=0, **settings)
        run = root / f"halfcheetah-gravity-{algo}-0"
        escp.train(config, run, progress=False)
        assert main(["eval", str(run), "--paper-ood", "--envs", "1"]) == 0
        labels += ["--label", f"{method(config)}={algo}"]
    out = tmp_path / "report"
    argv = ["report", str(root), "--out", str(out), "--format", "png", "pdf", *labels]
    assert main(argv) == 0
    md = (out / "report.md").read_text()
    assert "| OOD changing | OOD changing (paper's split) |" in md
    assert "| `escp` | 1 |" in md and "| `oracle` | 1 |" in md
    assert "vs the oracle's level (per seed)" in md
    latents = sorted(p.name for p in out.glob("latents-*.png"))  # none for the oracle, given it
    assert latents == [f"latents-halfcheetah-gravity-{algo}.png" for algo in ("escp", "osi")]
    for png in out.glob("*.png"):
        assert png.with_suffix(".pdf").read_bytes().startswith(b"%PDF"), png
        assert matplotlib.image.imread(png)[..., :3].std() > 0.01, png  # not blank


class _KeptFigures(Figures):
    """Figures that keep each figure open for the test to read, as well as saving it."""

    def save(self, fig, plt, stem):
        self.kept = fig
        fig.savefig(self.folder / f"{stem}.png")
        return self.folder / f"{stem}.png"


def test_osis_latent_is_drawn_against_what_it_regresses_on_its_scale(tmp_path):
    """osi's latent estimates a target (one number on gravity): its task latents are drawn
    against that target, not along a flat row, and its trace shares the target's axis (two
    autoscaled axes would make a poor estimate look like tracking). The target is the context
    in ESCP's window form and the normalised gravity in the paper's (the authors' target,
    whose units are not the context's); a latent of its own (escp's, 2-D) keeps z[1] and an
    axis apart from the context."""
    contexts = (-0.5, 0.0, 0.5)

    def results(latents):
        points = [{"context": [c], "latent": z} for c, z in zip(contexts, latents, strict=True)]
        trace = {
            "latent": [z for z in latents for _ in range(3)],
            "context": [[c] for c in contexts for _ in range(3)],
        }
        return {
            "stationary": {"latent_points": points},
            "changing": {"latent_points": [], "latent_trace": trace},
        }

    normalised = get_suite("halfcheetah-gravity").normalised_parameters(
        np.array(contexts)[:, None]
    )[:, 0]
    assert normalised[0] > normalised[1] > normalised[2]  # 1 at the weakest gravity, u < 0
    cases = (
        ("osi", {"objective.osi_target": "context"}, [[-0.1], [0.0], [0.1]], list(contexts)),
        ("osi", {}, [[0.9], [0.8], [0.7]], normalised.tolist()),
        ("escp", {}, [[1, 2], [3, 4], [5, 6]], None),
    )
    for algo, settings, latents, target in cases:
        config = preset("paper", "halfcheetah-gravity", algo=algo, **settings)
        run = Run(tmp_path, config, results(latents))
        out = _KeptFigures(tmp_path)
        assert latent_figure("halfcheetah-gravity", algo, run, out).is_file()
        scatter, *_ = out.kept.axes
        y = scatter.collections[0].get_offsets()[:, 1].tolist()
        if target is not None:  # one component, drawn against its target, on one trace axis
            assert np.allclose(y, target) and scatter.get_ylabel() == "target[0]"
            assert len(out.kept.axes) == 3  # the scatter, its colour bar, one trace axis
            trace_axis = next(a for a in out.kept.axes if a.get_title() == "latent trace")
            assert [line.get_label() for line in trace_axis.lines] == ["z[0]", "target[0]"]
            drawn = trace_axis.lines[1].get_ydata()
            assert np.allclose(drawn, np.repeat(target, 3))
        else:
            assert y == [2, 4, 6] and scatter.get_ylabel() == "z[1]"
            assert len(out.kept.axes) == 4  # the context on a twin axis of its own


def test_a_regression_latents_settled_error_says_whether_it_tracks_a_change(tmp_path):
    """osi's settled estimate against its target, in % of the stationary targets' span: exact
    when stationary, 0.1 off (of a span of 1: the stationary tasks', not the changing ones')
    when changing, is 0 and 10; the authors' target is the normalised gravity, not the
    context; a latent of its own (escp's) has no row; the seeds are those with a stationary
    error, and a setting that fewer have says so."""
    stationary = [{"context": [c], "latent": [c]} for c in (-0.5, 0.0, 0.5)]
    changing = [{"context": [c], "latent": [c + 0.1]} for c in (-0.25, 0.25)]
    results = {"stationary": {"latent_points": stationary}, "changing": {"latent_points": changing}}
    window = preset(
        "paper", "halfcheetah-gravity", algo="osi", **{"objective.osi_target": "context"}
    )
    osi = Run(tmp_path, window, results)
    assert estimate_error(osi, "stationary") == 0.0
    assert estimate_error(osi, "changing") == pytest.approx(10.0)
    uneven = {
        **results,
        "changing": {"latent_points": [{"context": [0.5], "latent": [0.2]}, *changing]},
    }
    by_segment = estimate_errors(Run(tmp_path, window, uneven), "changing")
    assert by_segment == pytest.approx(np.array([[30.0], [10.0], [10.0]]))  # in the points' order
    assert estimate_error(osi, "ood_changing") is None  # no points there
    paper = Run(tmp_path, preset("paper", "halfcheetah-gravity", algo="osi"), results)
    assert estimate_error(paper, "stationary") > 50  # the context is not what it regresses
    one_task = {**results, "stationary": {"latent_points": stationary[:1]}}
    assert estimate_error(Run(tmp_path, window, one_task), "changing") is None  # no span
    escp_run = Run(tmp_path, preset("paper", "halfcheetah-gravity", algo="escp"), results)
    assert estimate_error(escp_run, "changing") is None
    stationary_only = Run(tmp_path, window, {"stationary": results["stationary"]})
    unevaluated = Run(tmp_path, window, None)
    groups = {"osi": [osi, stationary_only, unevaluated], "escp": [escp_run]}
    table = estimate_table(groups)
    assert table[0] == "| method | seeds | stationary | changing |"
    assert table[2:] == ["| `osi` | 2 | 0.0 ± 0.0 | 10.0 (1 of 2 seeds) |"]
    assert estimate_table({"escp": [escp_run]}) == []


def test_eleven_methods_with_mixed_budgets_keep_apart_and_no_legend_covers_a_panel(
    sweep_dir, tmp_path, monkeypatch
):
    styles = [report.method_style(i) for i in range(11)]
    for i, a in enumerate(styles):
        for b in styles[i + 1 :]:  # a colour shared only with a hollow marker beside a filled one
            assert a["color"] != b["color"] or a["markerfacecolor"] != b["markerfacecolor"]
    base = load_run(sweep_dir / "escp-0")
    groups = {}
    for i in range(11):
        budget = 5_000_000 if i == 8 else 25_000  # ProMP's budget beside the others'
        steps = [budget // 5 * k for k in range(1, 6)]
        curves = {s: [(t, float(i * 100 + k)) for k, t in enumerate(steps)] for s in base.curves}
        config = dataclasses.replace(base.config, total_steps=budget)
        groups[f"method-{i}"] = [dataclasses.replace(base, config=config, curves=curves)]
    drawn = {}
    save = Figures.save

    def check_then_save(self, fig, plt, stem):
        fig.canvas.draw()
        drawn["panels"] = [ax.get_window_extent() for ax in fig.axes]
        drawn["legends"] = [*fig.legends, *(a.get_legend() for a in fig.axes if a.get_legend())]
        drawn["boxes"] = [legend.get_window_extent() for legend in drawn["legends"]]
        return save(self, fig, plt, stem)

    monkeypatch.setattr(Figures, "save", check_then_save)
    png = report.learning_curves("gridworld", groups, Figures(tmp_path))
    assert png is not None and png.exists()
    settings = len(base.curves)
    assert len(drawn["panels"]) == 2 * settings  # promp's budget in a column of its own
    assert len(drawn["legends"]) == 1  # one legend, of every method in either column
    assert len(drawn["legends"][0].get_texts()) == 11
    assert not [p for p in drawn["panels"] if drawn["boxes"][0].overlaps(p)]


def test_an_iqm_interval_is_the_same_each_time_and_warns_of_nothing():
    pytest.importorskip("rliable")
    values = [4766.298330014704, 4657.752795144358, 4815.546250660733]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        first = iqm_interval(values)
    assert first == "4747 [4658, 4816]" == iqm_interval(list(reversed(values)))
    assert [str(w.message) for w in caught] == []  # arch's deprecation of rliable's call
