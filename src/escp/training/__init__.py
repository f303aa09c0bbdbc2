"""The training loop and what runs in it: the loop, its units of work and safe stops
(loop.py), a user's hooks on its events (callbacks.py), the replay-based trainer every SAC entry
shares (replay_trainer.py), its collector (collect.py) and its seeds (seed_group.py: one, or
K packed in one learner)."""
