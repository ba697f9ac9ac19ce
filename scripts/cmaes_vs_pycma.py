#!/usr/bin/env python3
"""Side by side: Hive's CMA-ES (`hive cmaes`) against pycma from the same start, the same targets.

    pip install cma
    cargo build --release
    python3 scripts/cmaes_vs_pycma.py --seeds 1-11

10-D sphere, ellipsoid (`cma.ff.elli`, condition 1e6) and Rosenbrock: evaluations until the best
fitness is at most 1e-8 (counted per generation on both sides), median over the seeds; a run that does
not get there within the budget counts as infinitely many. Rastrigin: IPOP restarts (population doubled
per restart, from the same x0 and sigma0) until 1e-8 or the budget; the success rate. x0 = 0.5 in every
coordinate (Rosenbrock: 0), sigma0 = 0.5.

Both run twice: with positive recombination weights only (`hive cmaes --weights positive`, pycma's CMA_active=False)
and with active CMA (negative weights for the worse half: both defaults). pycma's
ask/tell loop is
written out here so both sides stop on the same rule; its own termination criteria end a run (and, with
IPOP, start the next).
"""
import argparse
import json
import math
import os
import statistics
import subprocess
import warnings

import numpy as np

warnings.filterwarnings("ignore")
import cma  # noqa: E402

HIVE = os.path.join(os.path.dirname(__file__), "..", "target", "release", "hive")
FUNCTIONS = {
    "sphere": cma.ff.sphere,
    "ellipsoid": cma.ff.elli,
    "rosenbrock": cma.ff.rosen,
    "rastrigin": cma.ff.rastrigin,
}


def seeds(text):
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def hive(function, dim, seed, ipop, target, budget, active):
    cmd = [HIVE, "cmaes", function, "--dim", str(dim), "--seed", str(seed), "--target", str(target),
           "--max-evals", str(budget), "--json"] + (["--ipop"] if ipop else []) + ["--weights", "active" if active else "positive"]
    out = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
    return out["evaluations"], out["converged"]


def pycma(function, dim, seed, ipop, target, budget, active):
    f = FUNCTIONS[function]
    x0 = [0.0 if function == "rosenbrock" else 0.5] * dim
    popsize = 4 + int(3 * math.log(dim))
    evals, best, restart = 0, math.inf, 0
    while evals < budget and best > target:
        es = cma.CMAEvolutionStrategy(x0, 0.5, {"seed": seed + 1000 * restart, "popsize": popsize,
                                                "CMA_active": active, "verbose": -9})
        while not es.stop() and evals < budget and best > target:
            xs = es.ask()
            fs = [f(np.asarray(x)) for x in xs]
            es.tell(xs, fs)
            evals += len(xs)
            best = min(best, min(fs))
        if not ipop:
            break
        popsize *= 2
        restart += 1
    return evals, bool(best <= target)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=seeds, default=seeds("1-11"))
    ap.add_argument("--dim", type=int, default=10)
    ap.add_argument("--target", type=float, default=1e-8)
    ap.add_argument("--budget", type=int, default=100_000, help="evaluations, sphere/ellipsoid/rosenbrock")
    ap.add_argument("--rastrigin-budget", type=int, default=300_000, help="evaluations per IPOP run")
    args = ap.parse_args()

    sides = [("hive", lambda *a: hive(*a, active=False)),
             ("pycma_passive", lambda *a: pycma(*a, active=False)),
             ("hive_active", lambda *a: hive(*a, active=True)),
             ("pycma", lambda *a: pycma(*a, active=True))]
    rows = []
    for function in ["sphere", "ellipsoid", "rosenbrock", "rastrigin"]:
        ipop = function == "rastrigin"
        budget = args.rastrigin_budget if ipop else args.budget
        result = {}
        for name, run in sides:
            runs = [run(function, args.dim, s, ipop, args.target, budget) for s in args.seeds]
            for s, (e, ok) in zip(args.seeds, runs):
                print(json.dumps({"side": name, "function": function, "seed": s, "evaluations": e,
                                  "converged": ok}))
            done = [e for e, ok in runs if ok]
            result[name] = dict(
                median=statistics.median([e if ok else math.inf for e, ok in runs]),
                successes=len(done),
                median_successful=statistics.median(done) if done else math.inf,
            )
        rows.append((function, result))

    n = len(args.seeds)
    print()
    print(f"| {args.dim}-D, seeds {args.seeds[0]}-{args.seeds[-1]} | Hive --weights positive | pycma CMA_active=False | Hive / pycma | "
          "Hive (default: active) | pycma (default: active) | Hive / pycma |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for function, r in rows:
        h, p, ha, a = r["hive"], r["pycma_passive"], r["hive_active"], r["pycma"]
        if function == "rastrigin":
            cell = lambda x: f"{x['successes']}/{n} (median {x['median_successful']:.0f} evals)"
            print(f"| rastrigin, IPOP: successes to {args.target:g} within {args.rastrigin_budget} evals | "
                  f"{cell(h)} | {cell(p)} | | {cell(ha)} | {cell(a)} | |")
        else:
            cell = lambda x: f"{x['median']:.0f}" + ("" if x["successes"] == n else f" ({x['successes']}/{n})")
            print(f"| {function}: median evaluations to {args.target:g} | {cell(h)} | {cell(p)} | "
                  f"{h['median'] / p['median']:.2f} | {cell(ha)} | {cell(a)} | {ha['median'] / a['median']:.2f} |")

if __name__ == "__main__":
    main()
