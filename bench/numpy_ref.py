#!/usr/bin/python3
"""Reference regression with Debian's numpy: the design matrices kneebench-identify
solves (dumped by bench/dump_design from the same campaign), read with h5py and solved
with numpy.linalg.lstsq (LAPACK gelsd). Prints the time of read + solve and of the
solves alone, and the largest relative difference between numpy's coefficients and
ours (the two must agree: same problem, both least squares). Usage: numpy_ref.py FILE"""
import sys, time

import h5py
import numpy as np

t0 = time.perf_counter()
f = h5py.File(sys.argv[1], "r")
probs = [(name, f["fits"][name]["A"][()], f["fits"][name]["y"][()], f["fits"][name]["coef"][()])
         for name in f["fits"]]
t1 = time.perf_counter()
worst = 0.0
solve = 0.0
for name, A, y, coef in probs:
    s = time.perf_counter()
    x, *_ = np.linalg.lstsq(A, y, rcond=None)
    solve += time.perf_counter() - s
    scale = np.maximum(np.abs(coef), 1e-12 * np.max(np.abs(coef)))
    worst = max(worst, float(np.max(np.abs(x - coef) / scale)))
print("numpy %s lstsq: %d problems: read %.6f s, solve %.6f s, total %.6f s; "
      "largest relative coefficient difference to ours %.2e" % (
          np.__version__, len(probs), t1 - t0, solve, (t1 - t0) + solve, worst))
