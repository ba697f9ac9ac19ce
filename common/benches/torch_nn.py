"""PyTorch (CPU, 1 thread) timings of the rows of `cargo bench -p hive-common --bench nn`, same networks,
same losses, medians in ms. Writes {row: [wall ms, cpu ms]} as JSON to the path given (for HIVE_TORCH_JSON) and prints them.

    python common/benches/torch_nn.py /tmp/torch_nn.json
    HIVE_TORCH_JSON=/tmp/torch_nn.json cargo bench -p hive-common --bench nn
"""

import json
import sys
import time

import torch
from torch import nn

torch.set_num_threads(1)
torch.manual_seed(0)


def median_ms(budget_s, max_iters, f):
    """(wall, thread CPU) medians in ms; CPU time does not count time other processes hold the core."""
    for _ in range(3):
        f()
    wall, cpu, start = [], [], time.perf_counter()
    while len(wall) < max_iters and (len(wall) < 5 or time.perf_counter() - start < budget_s):
        t, c = time.perf_counter(), time.thread_time()
        f()
        cpu.append((time.thread_time() - c) * 1e3)
        wall.append((time.perf_counter() - t) * 1e3)
    wall.sort()
    cpu.sort()
    return wall[len(wall) // 2], cpu[len(cpu) // 2]


class AC(nn.Module):
    def __init__(self, trunk, feat, n_out):
        super().__init__()
        self.trunk, self.pi, self.v = trunk, nn.Linear(feat, n_out), nn.Linear(feat, 1)

    def forward(self, x):
        h = self.trunk(x)
        return self.pi(h), self.v(h)


def nets():
    return [
        ("MLP 8-64-64 tanh (2+1)", (8,), lambda: AC(nn.Sequential(nn.Linear(8, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh()), 64, 2), [64, 512]),
        ("MLP 32-128-128 ELU (1+1)", (32,), lambda: AC(nn.Sequential(nn.Linear(32, 128), nn.ELU(), nn.Linear(128, 128), nn.ELU()), 128, 1), [256]),
        ("grid CNN 3x10x10 (5+1)", (3, 10, 10), lambda: AC(nn.Sequential(
            nn.Conv2d(3, 20, 3, padding="same"), nn.ReLU(), nn.Conv2d(20, 20, 2), nn.ReLU(),
            nn.Conv2d(20, 20, 2), nn.ReLU(), nn.Flatten()), 1280, 5), [32]),
        ("Nature CNN 1x100x160 (3+1)", (1, 100, 160), lambda: AC(nn.Sequential(
            nn.Conv2d(1, 32, 8, 4), nn.ReLU(), nn.Conv2d(32, 64, 4, 2), nn.ReLU(), nn.Conv2d(64, 64, 3, 1), nn.ReLU(),
            nn.Flatten(), nn.Linear(9216, 512), nn.ReLU()), 512, 3), [64]),
    ]


def train_ms(make, shape, batch):
    net = make()
    opt = torch.optim.Adam(net.parameters(), lr=1e-4, eps=1e-5)
    x = torch.rand(batch, *shape) * 2 - 1
    dp = torch.rand(batch, net.pi.out_features) * 2 - 1
    dv = torch.rand(batch, 1) * 2 - 1

    def step():
        p, v = net(x)
        loss = (p * dp).sum() + (v * dv).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()

    return median_ms(1.0, 2000, step)


def infer_ms(make, shape, batch):
    net = make()
    x = torch.rand(batch, *shape) * 2 - 1

    def run():
        with torch.inference_mode():
            net(x)

    return median_ms(0.5, 20000, run)


def main():
    # Optional second argument: only rows whose name contains it (like `cargo bench -- FILTER`).
    only = sys.argv[2] if len(sys.argv) > 2 else ""
    out = {}
    for name, shape, make, batches in nets():
        for b in batches:
            if only in f"train {name} b{b}":
                out[f"train {name} b{b}"] = train_ms(make, shape, b)
    for name, shape, make, _ in nets():
        for b in [1, 8, 64]:
            if only in f"infer {name} b{b}":
                out[f"infer {name} b{b}"] = infer_ms(make, shape, b)
    for k, v in out.items():
        print(f"{k:<42} {v[0]:9.3f} ms wall {v[1]:9.3f} ms cpu")
    if len(sys.argv) > 1:
        with open(sys.argv[1], "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
