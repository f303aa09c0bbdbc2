"""The paper's evaluation: many envs stepped in lockstep (rollout.py) and the protocol over
them (evaluate.py: stationary, in-distribution changing and out-of-distribution changing, with
the adaptation metrics)."""
