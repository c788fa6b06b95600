#!/usr/bin/python3
"""SLEPc Krylov-Schur, shift-invert, the NEV eigenpairs of K phi = lam M phi nearest SIGMA,
for a model whose peer inputs femor-bench wrote (DIR/K.csc, DIR/M.csc: the lower-CSC format of
../shared/peers/prep.py). The same solver set-up as ../shared/peers/slepc_eig.py, with the
number of pairs, the shift and the reference frequencies as arguments.

Run with Debian's /usr/bin/python3 and
  PETSC_DIR=/usr/lib/petscdir/petsc3.18/x86_64-linux-gnu-real
  SLEPC_DIR=/usr/lib/slepcdir/slepc3.18/x86_64-linux-gnu-real
usage: slepc_nev.py DIR cholmod|mumps NEV SIGMA TOL [REF_HZ_FILE]
  REF_HZ_FILE: one frequency (Hz) per line, the reference for the relative error of the
  elastic pairs (those above 1 Hz)."""
import sys, os, json, time, resource
import numpy as np
import petsc4py, slepc4py
petsc4py.init([]); slepc4py.init([])
from petsc4py import PETSc
from slepc4py import SLEPc


def read_full_csr(fn):
    """Both triangles of the lower-CSC file as a PETSc AIJ matrix."""
    with open(fn, "rb") as f:
        if f.read(8) != b"LCSC0001":
            raise SystemExit(f"{fn}: not a LCSC0001 file")
        n, nnz = np.fromfile(f, "<i8", 2)
        p = np.fromfile(f, "<i8", n + 1); i = np.fromfile(f, "<i4", nnz).astype(np.int64); v = np.fromfile(f, "<f8", nnz)
    j = np.repeat(np.arange(n, dtype=np.int64), np.diff(p))
    off = i != j
    r = np.concatenate([i, j[off]]); c = np.concatenate([j, i[off]]); x = np.concatenate([v, v[off]])
    del i, j, v, off
    o = np.lexsort((c, r)); r, c, x = r[o], c[o], x[o]
    ptr = np.zeros(n + 1, dtype=np.int64); np.cumsum(np.bincount(r, minlength=n), out=ptr[1:])
    A = PETSc.Mat().createAIJ(size=(int(n), int(n)), csr=(ptr.astype(PETSc.IntType), c.astype(PETSc.IntType), x))
    A.assemble()
    return A


d, solver, nev, sigma, tol = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
ref_file = sys.argv[6] if len(sys.argv) > 6 else None
t0 = time.perf_counter()
K = read_full_csr(os.path.join(d, "K.csc")); M = read_full_csr(os.path.join(d, "M.csc"))
K.setOption(PETSc.Mat.Option.SYMMETRIC, True); M.setOption(PETSc.Mat.Option.SYMMETRIC, True)
load_s = time.perf_counter() - t0
rss_load = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1048576.0
t = time.perf_counter()
E = SLEPc.EPS().create()
E.setOperators(K, M); E.setProblemType(SLEPc.EPS.ProblemType.GHEP)
E.setType(SLEPc.EPS.Type.KRYLOVSCHUR)
E.setDimensions(nev=nev)
E.setTarget(sigma); E.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_MAGNITUDE)
E.setTolerances(tol, 1000)
st = E.getST(); st.setType(SLEPc.ST.Type.SINVERT); st.setShift(sigma)
ksp = st.getKSP(); ksp.setType("preonly"); pc = ksp.getPC(); pc.setType("cholesky")
pc.setFactorSolverType(solver)
E.setFromOptions()
E.solve()
eig_s = time.perf_counter() - t
nconv = E.getConverged()
pairs = sorted(((E.getEigenvalue(k).real, k) for k in range(nconv)), key=lambda p: abs(p[0] - sigma))[:nev]
w = np.array(sorted(p[0] for p in pairs))
err = max(E.computeError(k, SLEPc.EPS.ErrorType.BACKWARD) for _, k in pairs) if pairs else None
out = dict(peer=f"SLEPc {'.'.join(map(str, SLEPc.Sys.getVersion()))} Krylov-Schur + PETSc "
                f"{'.'.join(map(str, PETSc.Sys.getVersion()))} Cholesky/{solver}",
           n=int(K.getSize()[0]), nev=nev, sigma=sigma, tol=tol, nconv=int(nconv), restarts=int(E.getIterationNumber()),
           ncv=E.getDimensions()[1], load_s=load_s, eig_s=eig_s, max_backward_error=err,
           OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS"), rss_after_load_GiB=rss_load,
           rss_peak_GiB=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1048576.0)
if ref_file and len(w) == nev:
    ref = np.loadtxt(ref_file)
    f = np.sqrt(np.maximum(w, 0)) / (2 * np.pi)
    el = ref > 1.0
    out["max_rel_freq_err_vs_femor_elastic"] = float(np.max(np.abs(f[el] - ref[el]) / ref[el]))
print(json.dumps(out), flush=True)
