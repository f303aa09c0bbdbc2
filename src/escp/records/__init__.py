"""A run folder's files and how they are written: their formats (files.py: config.json,
metrics.csv, checkpoint.pt, status.json, eval.json), the lock, the signals and the atomic writes
that keep them whole (safety.py), and the provenance every config.json records
(provenance.py). Below the trainers, which write through them."""
