"""Reference results for evoadapt's strategies on analytic problems: what the reference implementations
reach at a fixed budget over 10 seeds (pip install cma==4.6.0 pymoo==0.6.2 numpy). The strategies'
benchmark (`cargo run --release -p evoadapt-coordinator --example analytic`) runs evoadapt's strategies
on the same problems and budgets and prints them side by side; `strategy::analytic`'s test checks that
each strategy's median lies within its reference's spread.

The problems live in the unit cube the continuous strategies search, evaluated after evoadapt's own
repair (clip to the cube, then sort the three look-ahead coordinates 4, 5, 6 into l_min <= l_b <= l_max,
which is the same in cube coordinates because those genes share one box): 9-D sphere, Rosenbrock and
Rastrigin (of 10 (u - c), about ten local minima across each coordinate) with their optimum at the
reference adapter's point c, and ZDT1 and ZDT2 with 9 variables (their Pareto sets,
u_1..u_8 = 0, are left alone by the repair). What is compared: the best value found within the budget
(sphere, Rosenbrock), and the hypervolume, with reference point (1.1, 1.1), of the non-dominated set of
every point evaluated within the budget (ZDT) -- the same measure on both sides, over everything each
side evaluated.

    python3 coordinator/src/strategy/golden/analytic.py > coordinator/src/strategy/golden/analytic.json
"""
import json

import cma
import numpy as np
import pymoo
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.algorithms.soo.nonconvex.de import DE
from pymoo.core.problem import Problem
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM
from pymoo.operators.sampling.rnd import FloatRandomSampling
from pymoo.optimize import minimize

N = 9
SEEDS = range(10)
# The reference adapter (w_v 7.2, w_omega 3.8, o_v 0.2, o_omega 0.2, l_b 2.2, l_min 0.6, l_max 2.7,
# w_l -1.9, o_l 0) in the unit cube of the gene box.
LOWER = np.array([0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5, -5.0, 0.0])
UPPER = np.array([10.0, 10.0, 1.0, 1.0, 10.0, 10.0, 10.0, 5.0, 1.0])
CENTRE = (np.array([7.2, 3.8, 0.2, 0.2, 2.2, 0.6, 2.7, -1.9, 0.0]) - LOWER) / (UPPER - LOWER)
SINGLE_BUDGET = 2000
# Rastrigin's many local minima need the restarts' larger populations and more evaluations.
RASTRIGIN_BUDGET = 10000
ZDT_BUDGET = 5000


def repaired(u):
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    low, mid, high = sorted(u[4:7])
    u[5], u[4], u[6] = low, mid, high
    return u


def sphere(u):
    d = repaired(u) - CENTRE
    return float(np.sum(d * d))


def rosenbrock(u):
    x = 1.0 + 4.0 * (repaired(u) - CENTRE)
    return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2))


def rastrigin(u):
    x = 10.0 * (repaired(u) - CENTRE)
    return float(10.0 * N + np.sum(x * x - 10.0 * np.cos(2.0 * np.pi * x)))


def zdt(u, which):
    u = repaired(u)
    f1 = u[0]
    g = 1.0 + 9.0 / (N - 1) * np.sum(u[1:])
    f2 = g * (1.0 - np.sqrt(f1 / g)) if which == 1 else g * (1.0 - (f1 / g) ** 2)
    return float(f1), float(f2)


def hypervolume(points, reference=(1.1, 1.1)):
    """The area dominated by `points` (minimised) and bounded by `reference`."""
    inside = sorted((a, b) for a, b in points if a < reference[0] and b < reference[1])
    area, best = 0.0, reference[1]
    for a, b in inside:
        if b < best:
            area += (reference[0] - a) * (best - b)
            best = b
    return area


class Recorded(Problem):
    """A pymoo problem over the unit cube that keeps every value it is asked for, up to the budget."""

    def __init__(self, f, n_obj, budget):
        super().__init__(n_var=N, n_obj=n_obj, xl=0.0, xu=1.0)
        self.f, self.budget, self.seen = f, budget, []

    def _evaluate(self, x, out, *args, **kwargs):
        values = [self.f(row) for row in x]
        self.seen.extend(values[: max(0, self.budget - len(self.seen))])
        out["F"] = np.array(values, dtype=float).reshape(len(x), -1)


def random_search(f, budget, seed):
    rng = np.random.default_rng(seed)
    return min(f(rng.random(N)) for _ in range(budget))


def pycma(f, budget, seed):
    es = cma.CMAEvolutionStrategy(
        [0.5] * N, 0.3, {"popsize": 10, "bounds": [0.0, 1.0], "seed": seed + 1, "verbose": -9, "maxfevals": budget}
    )
    best, used = np.inf, 0
    while used < budget:
        xs = es.ask()
        values = [f(x) for x in xs]
        best = min([best] + values[: budget - used])
        used += len(xs)
        es.tell(xs, values)
    return best


def pycma_ipop(f, budget, seed):
    """IPOP: pycma's CMA-ES run until its own stopping criteria (tolfun, tolx at 1e-11 and the rest of its
    defaults) hold, then again from a uniformly random mean with twice the population, until the budget."""
    rng = np.random.default_rng(seed)
    best, used, restarts = np.inf, 0, 0
    while used < budget:
        es = cma.CMAEvolutionStrategy(
            rng.random(N),
            0.3,
            {"popsize": 10 * 2**restarts, "bounds": [0.0, 1.0], "seed": seed + 1 + restarts, "verbose": -9,
             "tolfun": 1e-11, "tolx": 1e-11, "maxfevals": budget - used},
        )
        while used < budget and not es.stop():
            xs = es.ask()
            values = [f(x) for x in xs]
            best = min([best] + values[: budget - used])
            used += len(xs)
            es.tell(xs, values)
        restarts += 1
    return best


def pymoo_de(f, budget, seed):
    problem = Recorded(f, 1, budget)
    algorithm = DE(
        pop_size=50, sampling=FloatRandomSampling(), variant="DE/rand/1/bin", CR=0.9, F=0.5, dither="no", jitter=False
    )
    minimize(problem, algorithm, ("n_eval", budget), seed=seed, verbose=False)
    return min(problem.seen)


def pymoo_nsga2(f, budget, seed):
    problem = Recorded(f, 2, budget)
    algorithm = NSGA2(pop_size=50, sampling=FloatRandomSampling(), crossover=SBX(prob=0.9, eta=20), mutation=PM(eta=20))
    minimize(problem, algorithm, ("n_eval", budget), seed=seed, verbose=False)
    return hypervolume(problem.seen)


def random_front(f, budget, seed):
    rng = np.random.default_rng(seed)
    return hypervolume([f(rng.random(N)) for _ in range(budget)])


def spread(run, f, budget):
    return sorted(run(f, budget, seed) for seed in SEEDS)


single = {"sphere": sphere, "rosenbrock": rosenbrock}
fronts = {"zdt1": lambda u: zdt(u, 1), "zdt2": lambda u: zdt(u, 2)}
out = {
    "source": f"cma {cma.__version__}, pymoo {pymoo.__version__}, numpy {np.__version__}",
    "centre": CENTRE.tolist(),
    "budgets": {"single": SINGLE_BUDGET, "rastrigin": RASTRIGIN_BUDGET, "zdt": ZDT_BUDGET},
    "problems": {},
}
for name, f in single.items():
    out["problems"][name] = {
        "random": {"reference": "numpy uniform", "values": spread(random_search, f, SINGLE_BUDGET)},
        "cmaes": {"reference": "pycma, popsize 10, sigma0 0.3, BoundTransform", "values": spread(pycma, f, SINGLE_BUDGET)},
        "de": {"reference": "pymoo DE/rand/1/bin, 50, F 0.5, CR 0.9", "values": spread(pymoo_de, f, SINGLE_BUDGET)},
    }
out["problems"]["rastrigin"] = {
    "random": {"reference": "numpy uniform", "values": spread(random_search, rastrigin, RASTRIGIN_BUDGET)},
    "cmaes": {
        "reference": "pycma, popsize 10, sigma0 0.3, BoundTransform",
        "values": spread(pycma, rastrigin, RASTRIGIN_BUDGET),
    },
    "cmaes_ipop": {
        "reference": "pycma restarted IPOP-style: random mean, popsize 10 * 2^r, its own stopping criteria",
        "values": spread(pycma_ipop, rastrigin, RASTRIGIN_BUDGET),
    },
}
for name, f in fronts.items():
    out["problems"][name] = {
        "random": {"reference": "numpy uniform", "values": spread(random_front, f, ZDT_BUDGET)},
        "nsga2": {"reference": "pymoo NSGA2, 50, SBX 0.9/20, PM 20", "values": spread(pymoo_nsga2, f, ZDT_BUDGET)},
    }
print(json.dumps(out, indent=1))
