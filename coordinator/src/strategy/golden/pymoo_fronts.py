"""Golden values for evoadapt's non-dominated sorting and crowding distance: pymoo's own functions
(pip install pymoo==0.6.2) on 24 seeded random point sets (20-60 points, 2-4 objectives, minimised,
some points repeated so that ties and duplicates are covered). `strategy::pareto::tests` compares: each
point's front exactly, and each front's crowding distances exactly.

    python3 coordinator/src/strategy/golden/pymoo_fronts.py > coordinator/src/strategy/golden/pymoo_fronts.json
"""
import json

import numpy as np
import pymoo
from pymoo.operators.survival.rank_and_crowding.metrics import calc_crowding_distance
from pymoo.util.nds.fast_non_dominated_sort import fast_non_dominated_sort

rng = np.random.default_rng(7)
cases = []
for case in range(24):
    n = int(rng.integers(20, 61))
    m = int(rng.integers(2, 5))
    F = rng.random((n, m))
    if case % 3 == 0:
        # A few coordinates on a coarse grid: equal values in an objective (ties in its sort).
        F[: n // 3, 0] = np.round(F[: n // 3, 0], 1)
    if case % 4 == 1:
        F[-3:] = F[:3]  # repeated points
    fronts = fast_non_dominated_sort(F)
    rank = [0] * n
    for r, front in enumerate(fronts):
        for i in front:
            rank[i] = r
    crowding = [[float(c) if np.isfinite(c) else None for c in calc_crowding_distance(F[front])] for front in fronts]
    cases.append({"points": F.tolist(), "rank": rank, "fronts": [list(map(int, f)) for f in fronts], "crowding": crowding})
print(json.dumps({"source": "pymoo " + pymoo.__version__, "cases": cases}))
