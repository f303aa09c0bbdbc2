"""Whether torch's float32 products run at this CPU's speed: torch (MKL in its CPU build) against
numpy (OpenBLAS in its wheels) on the same matrices, one thread, interleaved, in GFLOP/s.

    python benchmarks/blas_speed.py [--rounds 3]
    LD_PRELOAD=$PWD/libmkl_amd.so python benchmarks/blas_speed.py   # docs/speed.md, AMD CPUs

The sizes: a square 1024^3 product, and the ESCP encoder's largest, the GRU's input gates over
a batch of 256 windows of 16 steps (4096 x 128 -> 192). On an AMD CPU MKL runs its generic code
unless told otherwise (docs/speed.md), and torch comes out well behind numpy.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import numpy as np
import torch

SIZES = [(1024, 1024, 1024), (4096, 128, 192)]


def gflops(matmul, a, b, repeats: int = 10) -> float:
    """The rate of `matmul(a, b)` over `repeats` calls after one to warm up."""
    matmul(a, b)
    start = time.perf_counter()
    for _ in range(repeats):
        matmul(a, b)
    (m, k), n = a.shape, b.shape[1]
    return 2 * m * k * n * repeats / (time.perf_counter() - start) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"m x k x n, GFLOP/s, medians of {args.rounds} interleaved rounds, one thread")
    for m, k, n in SIZES:
        a = np.random.default_rng(0).random((m, k), dtype=np.float32)
        b = np.random.default_rng(1).random((k, n), dtype=np.float32)
        ta, tb = torch.from_numpy(a), torch.from_numpy(b)
        rates: dict[str, list[float]] = {"torch": [], "numpy": []}
        for _ in range(args.rounds):
            rates["torch"].append(gflops(torch.matmul, ta, tb))
            rates["numpy"].append(gflops(np.matmul, a, b))
        torch_rate, numpy_rate = (statistics.median(rates[name]) for name in ("torch", "numpy"))
        print(
            f"{m} x {k} x {n}: torch {torch_rate:.1f}, numpy {numpy_rate:.1f} "
            f"(torch / numpy {torch_rate / numpy_rate:.2f})"
        )


if __name__ == "__main__":
    main()
