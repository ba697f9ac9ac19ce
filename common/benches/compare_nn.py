"""Side-by-side table of `cargo bench -p hive-common --bench nn` and torch_nn.py on a noisy, shared machine:
alternates the two for several rounds and keeps, per row and side, the lowest median (wall and thread CPU
time separately), so that a burst of load from other processes does not decide a ratio.

    python common/benches/compare_nn.py [ROUNDS] [ROW_FILTER]   # run from the repository root
"""

import json
import os
import subprocess
import sys
import tempfile

import torch_nn


def main():
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    only = sys.argv[2] if len(sys.argv) > 2 else ""
    best_t, best_h = {}, {}

    def keep(best, run):
        for k, (w, c) in run.items():
            bw, bc = best.get(k, (float("inf"), float("inf")))
            best[k] = (min(w, bw), min(c, bc))

    for r in range(rounds):
        with tempfile.TemporaryDirectory() as d:
            t_path, h_path = os.path.join(d, "torch.json"), os.path.join(d, "hive.json")
            sys.argv = ["torch_nn.py", t_path, only]
            torch_nn.main()
            env = dict(os.environ, HIVE_TORCH_JSON=t_path, HIVE_BENCH_JSON=h_path)
            cmd = ["cargo", "bench", "-q", "-p", "hive-common", "--bench", "nn", "--"] + ([only] if only else [])
            subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
            with open(t_path) as f:
                keep(best_t, json.load(f))
            with open(h_path) as f:
                keep(best_h, json.load(f))
        print(f"round {r + 1}/{rounds} done", file=sys.stderr)

    print(f"best of {rounds} rounds, medians in ms; x = torch / hive (above 1: hive is faster)")
    print("| row | hive wall | hive cpu | torch wall | torch cpu | x wall | x cpu |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    # torch_nn.py's row order, which is the Rust benchmark's.
    for k in list(best_t) + [k for k in best_h if k not in best_t]:
        hw, hc = best_h.get(k, (float("nan"), float("nan")))
        tw, tc = best_t.get(k, (float("nan"), float("nan")))
        print(f"| {k} | {hw:.3f} | {hc:.3f} | {tw:.3f} | {tc:.3f} | {tw / hw:.2f}x | {tc / hc:.2f}x |")


if __name__ == "__main__":
    main()
