"""The paper's evaluation: an agent's episodes in many envs stepped in lockstep (rollout.py),
what is measured from them (metrics.py: the action difference, recovery, identification, the
latents) and the protocol over them (evaluate.py: stationary, in-distribution changing and
out-of-distribution changing)."""
