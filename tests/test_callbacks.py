"""The training loop's hooks (escp/training/callbacks.py): a user's callback sees every event,
may end training early (the documented early stop on a target return), and changes nothing
otherwise."""

import json

import torch
from test_train import tiny

import escp
from escp.records import files


class Recorder(escp.Callback):
    def __init__(self):
        self.events = []

    def on_start(self, loop):
        self.events.append(("start", loop.step))

    def on_step(self, loop, before, rows):
        assert loop.step == before + 1  # a replay trainer's unit: one env step
        self.events.append(("step", loop.step))

    def on_evaluation(self, loop, results):
        self.events.append(("evaluation", loop.step, results[0]["changing"]["return_mean"]))

    def on_checkpoint(self, loop):
        self.events.append(("checkpoint", loop.step))

    def on_end(self, loop, results):
        self.events.append(("end", loop.step, len(results)))


class StopAtReturn(escp.Callback):
    """End training once an evaluation's changing return reaches `target` (docs/extending.md)."""

    def __init__(self, target: float):
        self.target = target

    def on_evaluation(self, loop, results):
        return results[0]["changing"]["return_mean"] >= self.target


def test_a_callback_sees_every_event_and_changes_nothing(tmp_path):
    config = tiny(total_steps=600, eval_every=200, checkpoint_every=300)
    plain = escp.train(config, tmp_path / "plain", progress=False)
    recorder = Recorder()
    hooked = escp.train(config, tmp_path / "hooked", progress=False, callbacks=[recorder])
    assert hooked == plain  # the same evaluation to the last digit
    a, b = (
        files.load_checkpoint(tmp_path / name)["learner"]["actor"] for name in ("plain", "hooked")
    )
    assert all(torch.equal(a[key], b[key]) for key in a)
    kinds = [event[0] for event in recorder.events]
    assert kinds[0] == "start" and kinds[-1] == "end" and kinds.count("step") == 600
    assert [e[1] for e in recorder.events if e[0] == "evaluation"] == [200, 400]  # not at 600
    assert next(e[1] for e in recorder.events if e[0] == "checkpoint") >= 300
    assert recorder.events[-1] == ("end", 600, 1)


def test_an_early_stop_on_a_target_return_ends_the_run_evaluated_and_finished(tmp_path):
    config = tiny(total_steps=600, eval_every=200)
    results = escp.train(
        config, tmp_path / "early", progress=False, callbacks=[StopAtReturn(float("-inf"))]
    )
    status = json.loads((tmp_path / "early" / "status.json").read_text())
    assert status["state"] == "finished" and status["step"] == 200
    assert status["stopped_by"] == "StopAtReturn"
    record = json.loads((tmp_path / "early" / "eval.json").read_text())
    assert record["results"] == json.loads(json.dumps(results))  # the full final evaluation
    assert files.load_checkpoint(tmp_path / "early")["step"] == 200
    never = escp.train(
        config, tmp_path / "whole", progress=False, callbacks=[StopAtReturn(float("inf"))]
    )
    whole = json.loads((tmp_path / "whole" / "status.json").read_text())
    assert whole["step"] == 600 and "stopped_by" not in whole and never
