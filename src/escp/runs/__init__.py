"""A run from a request to a result: `train(config, run_dir)` (train.py), the one owner of a
folder while a run writes into it (folder.py), a folder's configuration read back (stored.py),
a trained policy loaded or exported (trained.py) and many runs at once (sweep.py: what to
run; pack.py: one pack of seeds in one process; executors.py: where the packs run)."""
