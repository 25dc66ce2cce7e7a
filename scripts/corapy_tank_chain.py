"""CORApy's reach() on CORA's six-tank test (test_nonlinearSys_reach_01_tank) and its chain
extensions to n tanks (examples/reach/tank{n}_cora.json): the reference side of `bench reach`.

Usage: PYTHONPATH=/path/to/CORApy python3 scripts/corapy_tank_chain.py 6 16 32
(CORApy: github.com/Floriannue/CORApy, with numpy, scipy and sympy.) Prints, per n, the
seconds of reach() (three runs, after one warm-up that builds the symbolic derivatives) and
the box hull of the last time-interval set, to compare with `reachsynth reach`.
"""
import sys
import time

import numpy as np
import sympy as sp

from cora_python.contDynamics.nonlinearSys import NonlinearSys
from cora_python.contSet.interval import Interval
from cora_python.contSet.zonotope import Zonotope

K, K2, G = 0.015, 0.01, 9.81
PATTERN = [2, 4, 4, 2, 10, 4]


def chain(n):
    def f(x, u):
        sym = isinstance(x, (sp.Matrix, sp.Basic)) or isinstance(u, (sp.Matrix, sp.Basic))
        sqrt = sp.sqrt if sym else np.sqrt
        dx = sp.zeros(n, 1) if sym else np.zeros((n, 1))
        dx[0, 0] = u[0, 0] + 0.1 + K2 * (4 - x[n - 1, 0]) - K * sqrt(2 * G) * sqrt(x[0, 0])
        for i in range(1, n):
            dx[i, 0] = K * sqrt(2 * G) * (sqrt(x[i - 1, 0]) - sqrt(x[i, 0]))
        return dx

    f.__name__ = f"tank{n}Eq"
    return f


def run(n):
    params = {
        "tFinal": 400,
        "R0": Zonotope(np.array([[PATTERN[i % 6]] for i in range(n)], dtype=float), 0.2 * np.eye(n)),
        "U": Zonotope(np.zeros((1, 1)), 0.005 * np.eye(1)),
    }
    options = {"timeStep": 4 if n < 32 else 2, "taylorTerms": 4, "zonotopeOrder": 50, "alg": "lin", "tensorOrder": 2}
    sys_ = NonlinearSys(chain(n), states=n, inputs=1)
    t0 = time.perf_counter()
    sys_.reach(params, options)  # first call: also derives and compiles the tensors
    first = time.perf_counter() - t0
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        R = sys_.reach(params, options)
        times.append(time.perf_counter() - t0)
    ih = Interval(R.timeInterval.set[-1])
    print(f"n={n}: first reach() {first:.3f} s; then best {min(times):.3f} s (runs: {', '.join(f'{t:.3f}' for t in times)})")
    print(f"  last time-interval hull lower {np.ravel(ih.inf).round(6).tolist()}")
    print(f"  last time-interval hull upper {np.ravel(ih.sup).round(6).tolist()}")


if __name__ == "__main__":
    for arg in sys.argv[1:] or ["6"]:
        run(int(arg))
