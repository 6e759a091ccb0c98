"""Soft rank + rMSE throughput: stacks per second at B = 64 for K = 4, 10
and 20 classes, forward and backward, on one thread.

    PYTHONPATH=python_workers "$(sweep setup)" python_workers/benches/soft_rank_bench.py

Target: at least 5,000 stacks/s at 20 classes (1,000 updates in under 15 s).
"""

import time

import torch

from sweep_workers.losses import rmse_loss

torch.set_num_threads(1)
B = 64
for k in (4, 10, 20):
    classes = torch.arange(k, dtype=torch.float32).repeat(B, 1)
    pred = torch.randn(B, k, requires_grad=True)
    for _ in range(20):  # warm up
        rmse_loss(pred, classes).backward()
    n, started = 0, time.perf_counter()
    while time.perf_counter() - started < 2.0:
        pred.grad = None
        rmse_loss(pred * 0.3, classes).backward()
        n += 1
    seconds = time.perf_counter() - started
    print(f"K = {k:2d}: {n * B / seconds:8.0f} stacks/s ({1000 * seconds / n:.2f} ms per batch of {B}, forward + backward)")
