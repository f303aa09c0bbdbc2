"""The shared contextual-SAC learner: the context models that give the policy and the critic
their context (contexts.py), the SAC losses and the learner that steps them (sac.py), and the
agent that acts in an env with a learner's networks (agent.py)."""
