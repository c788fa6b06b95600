#!/usr/bin/env python3
"""Independent dense inertia of A = K - sigma*M for the stability suite's peer comparison.
usage: dense_inertia.py CASEDIR   (reads CASEDIR/bench/{K,M}.csc and sigma.json, as femor writes them)
Prints one JSON line: the number of eigenvalues of (K, M) below sigma by LAPACK's generalized
symmetric-definite eigh (Cholesky of M), the negative eigenvalues of A by eigvalsh, and
min|eig(A)|/max|eig(A)| (below machine epsilon A is singular to working precision and no
normwise-stable method can certify its inertia)."""
import sys, os, json
import numpy as np, scipy.linalg as sl
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "../../../shared/peers"))
from prep import read_lcsc, full_from_lower

b = os.path.join(sys.argv[1], "bench")
K = full_from_lower(read_lcsc(os.path.join(b, "K.csc"))).toarray()
M = full_from_lower(read_lcsc(os.path.join(b, "M.csc"))).toarray()
s = json.load(open(os.path.join(b, "sigma.json")))["sigma_ind"]
out = {"peer": "LAPACK dense (scipy)", "sigma": s}
try:
    lam = sl.eigh(K, M, eigvals_only=True)
    out["pencil_below_sigma"] = int((lam < s).sum())
except Exception as e:  # M not positive definite (massless or orphan DOF)
    out["pencil_error"] = str(e).splitlines()[0][:80]
ev = np.linalg.eigvalsh(K - s * M)
out["negative"] = int((ev < 0).sum())
out["min_abs_eig_relative"] = float(abs(ev).min() / abs(ev).max())
print(json.dumps(out))
