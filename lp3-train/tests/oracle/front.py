"""Pareto-front measures for lp3's test, from other implementations: the hypervolume by
pymoo (MORL-Baselines' definition: pymoo's HV of the negated points against the negated
reference point, every objective maximized) and PGMORL's sparsity written out here with numpy.

Reads {"sets": [{"points": [[...]], "reference": [...]}]} from stdin and writes
{"hypervolume": [...], "sparsity": [...]} to stdout.
"""

import json
import sys

import numpy as np
from pymoo.indicators.hv import HV


def sparsity(front: np.ndarray) -> float:
    if len(front) < 2:
        return 0.0
    total = 0.0
    for dim in range(front.shape[1]):
        values = np.sort(front[:, dim])
        total += float(np.sum(np.square(np.diff(values))))
    return total / (len(front) - 1)


def main() -> None:
    request = json.load(sys.stdin)
    hv, sp = [], []
    for s in request["sets"]:
        points = np.asarray(s["points"], dtype=np.float64)
        reference = np.asarray(s["reference"], dtype=np.float64)
        hv.append(float(HV(ref_point=reference * -1)(points * -1)))
        sp.append(sparsity(points))
    json.dump({"hypervolume": hv, "sparsity": sp}, sys.stdout)


if __name__ == "__main__":
    main()
