"""The pieces every algorithm is built from: the settings (config.py, config_io.py), the
networks (nets.py, with the fused GRU kernel of fused_gru.py), the replay buffer (replay.py),
the stacking of K seeds' networks (packing.py) and the random streams a checkpoint keeps
(rng.py). Nothing here knows an algorithm by name."""
