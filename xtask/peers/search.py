"""Basin hopping on LJ38 with ASE's BasinHopping and scipy's basinhopping.

Arguments: extended XYZ start (LJ38, reduced units), steps, kT, step width,
fmax. Both peers use the same start, k_B·T, step width (uniform [-dr, dr]
per coordinate, their own move) and force threshold; ASE relaxes with its
LBFGS, scipy with L-BFGS-B on an analytic numpy gradient. Prints one JSON
object per peer: steps, seconds, steps per second, lowest energy.
"""
import json
import os
import sys
import tempfile
import time

import numpy as np
import scipy
import ase
from ase.calculators.lj import LennardJones
from ase.io import read
from ase.optimize import LBFGS
from ase.optimize.basin import BasinHopping
from scipy.optimize import basinhopping

path, steps, kt, dr, fmax = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
# ASE takes tens of seconds per step here: it may run fewer steps (its rate is per step).
ase_steps = int(sys.argv[6]) if len(sys.argv) > 6 else steps
start = read(path)

# ASE's relaxation has no step limit in BasinHopping; a trial with two atoms
# pressed together can blow up (energy 1e5 after 20 000 LBFGS steps, seen with
# ASE 3.29.0 on LJ38 here), so each relaxation stops at 1000 steps, as a user
# would set it. Such a relaxation still counts as a step.
RELAX_STEP_LIMIT = 1000


class CappedLBFGS(LBFGS):
    """ASE's LBFGS with a step limit; counts the relaxations that reach it."""

    capped = 0

    def run(self, fmax=0.05, steps=None):
        converged = super().run(fmax=fmax, steps=RELAX_STEP_LIMIT)
        if not converged:
            CappedLBFGS.capped += 1
        return converged


# ASE: its LJ calculator with a cutoff beyond the cluster (every pair counts).
np.random.seed(1)
atoms = start.copy()
atoms.calc = LennardJones(epsilon=1.0, sigma=1.0, rc=100.0)
with tempfile.TemporaryDirectory() as scratch:
    cwd = os.getcwd()
    os.chdir(scratch)
    try:
        hopping = BasinHopping(
            atoms, temperature=kt, optimizer=CappedLBFGS, fmax=fmax, dr=dr, logfile=None,
            trajectory="lowest.traj", optimizer_logfile=None, local_minima_trajectory="minima.traj",
        )
        t0 = time.perf_counter()
        hopping.run(ase_steps)
        seconds = time.perf_counter() - t0
        lowest, _ = hopping.get_minimum()
    finally:
        os.chdir(cwd)
print(json.dumps({"code": f"ASE {ase.__version__} BasinHopping (LBFGS, {ase_steps} steps, "
                  f"{CappedLBFGS.capped} stopped at {RELAX_STEP_LIMIT} LBFGS steps)", "steps": ase_steps,
                  "seconds": seconds, "steps_per_second": ase_steps / seconds, "lowest": float(lowest)}))


def lj(x):
    """LJ energy and gradient, vectorised over all pairs."""
    r = x.reshape(-1, 3)
    d = r[:, None, :] - r[None, :, :]
    r2 = (d ** 2).sum(-1)
    n = len(r)
    iu = np.triu_indices(n, 1)
    inv6 = np.zeros_like(r2)
    inv6[iu] = 1.0 / r2[iu] ** 3
    energy = 4.0 * (inv6[iu] ** 2 - inv6[iu]).sum()
    coef = np.zeros_like(r2)
    coef[iu] = (-48.0 * inv6[iu] ** 2 + 24.0 * inv6[iu]) / r2[iu]
    coef = coef + coef.T
    grad = (coef[:, :, None] * d).sum(1)
    return energy, grad.ravel()


class Step:
    """scipy's default move (uniform in [-dr, dr]) with a seeded generator."""

    def __init__(self, stepsize):
        self.stepsize = stepsize
        self.rng = np.random.default_rng(1)

    def __call__(self, x):
        return x + self.rng.uniform(-self.stepsize, self.stepsize, x.shape)


# gtol bounds the largest gradient component; fmax/√3 per component keeps every atom's |F| < fmax.
t0 = time.perf_counter()
result = basinhopping(
    lj, start.get_positions().ravel(), niter=steps, T=kt, take_step=Step(dr),
    minimizer_kwargs={"method": "L-BFGS-B", "jac": True, "options": {"gtol": fmax / 3 ** 0.5, "maxiter": 10000}},
    seed=1,
)
seconds = time.perf_counter() - t0
print(json.dumps({"code": f"scipy {scipy.__version__} basinhopping (L-BFGS-B)", "steps": steps,
                  "seconds": seconds, "steps_per_second": steps / seconds, "lowest": float(result.fun)}))
