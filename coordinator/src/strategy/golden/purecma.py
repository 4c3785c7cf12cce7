"""Golden values for evoadapt's CMA-ES: Hansen's `cma.purecma` (pip install cma==4.6.0) run for 25
iterations on the 9-D Rosenbrock function, recording what each `tell` is given (the candidates and their
values) and the state it leaves (mean, step size, covariance, evolution paths), plus the strategy's
constants. `strategy::cmaes::tests` feeds the same candidates to evoadapt's `tell` and compares.

    python3 coordinator/src/strategy/golden/purecma.py > coordinator/src/strategy/golden/purecma.json
"""
import json
import random

from cma.more_algorithms import purecma


def rosenbrock(x):
    return sum(100 * (x[i + 1] - x[i] ** 2) ** 2 + (1 - x[i]) ** 2 for i in range(len(x) - 1))


random.seed(1)
N, LAMBDA = 9, 10
es = purecma.CMAES([0.3] * N, 0.3, popsize=LAMBDA)
p = es.params
out = {
    "source": "cma.purecma " + __import__("cma").__version__,
    "xstart": [0.3] * N,
    "sigma0": 0.3,
    "lambda": LAMBDA,
    "constants": {
        "mu": p.mu, "weights": p.weights, "mueff": p.mueff, "cc": p.cc, "cs": p.cs, "c1": p.c1,
        "cmu": p.cmu, "damps": p.damps, "chiN": p.chiN, "lazy_gap_evals": p.lazy_gap_evals,
    },
    "iterations": [],
}
for _ in range(25):
    arx = es.ask()
    fitvals = [rosenbrock(x) for x in arx]
    es.tell(arx, fitvals)
    out["iterations"].append({
        "arx": arx, "fitvals": fitvals,
        "xmean": list(es.xmean), "sigma": es.sigma, "C": [list(row) for row in es.C],
        "ps": list(es.ps), "pc": list(es.pc), "counteval": es.counteval,
    })
print(json.dumps(out))
