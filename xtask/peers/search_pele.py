"""Basin hopping on LJ clusters with pele (C++ LJ and L-BFGS under its Python loop).

Arguments: extended XYZ start (reduced units), steps, kT, step width, fmax,
and optionally the seed of numpy's random numbers (default 1).
pele's BasinHopping with its defaults: RandomDisplacement (every coordinate
uniform in [-dr, dr]), Metropolis against the current (Markov) energy, no
minima database, quenches by lbfgs_cpp (M = 4) to an RMS gradient below
fmax/sqrt(3): |g|/sqrt(3N) < tol holds when every atom has |F| = fmax, and
follows from max |F| < fmax, so curvhop's criterion is the stricter one.
Prints one JSON object: steps, seconds, steps per second, lowest energy,
mean L-BFGS iterations per basin-hopping step (the start's quench not
counted), and quenches that did not converge.

With "--lj-batch N": instead time pele.potentials.LJ.getEnergyGradient on
the start, N calls, and on a 2-atom cluster the same way; the difference is
the C++ cost of the extra pairs without Python's per-call overhead.
"""
import json
import sys
import time

import numpy as np
import pele
from pele.basinhopping import BasinHopping
from pele.optimize import lbfgs_cpp
from pele.potentials import LJ
from pele.takestep import RandomDisplacement


def read_positions(path):
    lines = open(path).read().splitlines()
    n = int(lines[0])
    return np.array([[float(v) for v in line.split()[1:4]] for line in lines[2 : 2 + n]]).ravel()


def lj_batch(x, calls):
    """Seconds per getEnergyGradient call on x and on a 2-atom cluster."""
    potential = LJ()
    two = np.array([0.0, 0.0, 0.0, 1.12, 0.0, 0.0])
    per_call = []
    for coords in (x, two):
        potential.getEnergyGradient(coords)
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(calls):
                potential.getEnergyGradient(coords)
            best = min(best, (time.perf_counter() - t0) / calls)
        per_call.append(best)
    n = len(x) // 3
    pairs = n * (n - 1) // 2
    print(json.dumps({"code": f"pele {pele_version()} LJ.getEnergyGradient", "atoms": n,
                      "seconds_per_call": per_call[0], "seconds_per_call_two_atoms": per_call[1],
                      "ns_per_pair": 1e9 * (per_call[0] - per_call[1]) / (pairs - 1)}))


def pele_version():
    try:
        from importlib.metadata import version
        return version("pele")
    except Exception:
        return getattr(pele, "__version__", "?")


def main():
    path = sys.argv[1]
    if len(sys.argv) > 3 and sys.argv[2] == "--lj-batch":
        lj_batch(read_positions(path), int(sys.argv[3]))
        return
    steps, kt, dr, fmax = int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
    seed = int(sys.argv[6]) if len(sys.argv) > 6 else 1
    x = read_positions(path)
    potential = LJ()
    tol = fmax / 3 ** 0.5
    iterations = []
    unconverged = [0]

    def quench(coords):
        result = lbfgs_cpp(coords, potential, tol=tol, nsteps=100000)
        iterations.append(result.nsteps)
        if not result.success:
            unconverged[0] += 1
        return result

    np.random.seed(seed)
    t0 = time.perf_counter()
    hopping = BasinHopping(x.copy(), potential, RandomDisplacement(stepsize=dr), temperature=kt,
                           quench=quench, outstream=None)
    hopping.run(steps)
    seconds = time.perf_counter() - t0
    print(json.dumps({"code": f"pele {pele_version()} BasinHopping (lbfgs_cpp, M 4)", "steps": steps,
                      "seconds": seconds, "steps_per_second": steps / seconds,
                      "lowest": float(hopping.result.energy),
                      "relax_steps_per_step": float(np.mean(iterations[1:])),
                      "unconverged": unconverged[0]}))


main()
