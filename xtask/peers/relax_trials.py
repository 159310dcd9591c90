"""Relax curvhop's trial structures with ASE's BFGS and geomeTRIC (TRIC) on curvhop's own model.

The model is computed by a `curvhop worker` process (the protocol of
crates/potentials/src/worker.rs), so every code sees the same energies and
forces: the valence force field, the composite adsorbate model or xtb GFN-FF.

Arguments: curvhop program, hello JSON file (model and reference structure),
the minimum the trials were made from (each relaxation begins there, as a
basin-hopping step does), fmax in eV/Å, codes (comma-separated: ase,geometric),
trial files. Prints one JSON object per code and trial: evaluations,
energy, converged, seconds.

With xtb's GFN2-xTB (retinoic acid) geomeTRIC computes tblite's GFN2-xTB
in this process through its ASE calculator instead (the same model where
one exists in Python); ASE's BFGS keeps the worker's libxtb GFN2.

geomeTRIC sees the free atoms only (the fixed ones are put back by the
calculator): the same optimization problem, without internal coordinates
for a frozen slab. Only its max-gradient criterion is active (the largest
per-atom gradient norm below fmax, ASE's rule); the others are set out of reach.
"""
import json
import logging
import os
import struct
import subprocess
import sys
import tempfile
import time

# One thread per calculation, as curvhop runs libxtb (set before tblite loads).
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import ase
import numpy as np
from ase.calculators.calculator import Calculator, all_changes
from ase.constraints import FixAtoms
from ase.io import read, write
from ase.optimize import BFGS
from ase import units

HARTREE_PER_BOHR = units.Hartree / units.Bohr


class Worker:
    """A `curvhop worker` child serving one model."""

    def __init__(self, program, hello):
        self.process = subprocess.Popen(
            [program, "worker"], stdin=subprocess.PIPE, stdout=subprocess.PIPE
        )
        self.write(b"CHW1" + struct.pack("<I", len(hello)) + hello)
        if self.read(1) != b"\x00":
            raise RuntimeError("worker: " + self.read_message().decode())
        self.name = self.read_message().decode()

    def write(self, data):
        self.process.stdin.write(data)
        self.process.stdin.flush()

    def read(self, n):
        data = self.process.stdout.read(n)
        if len(data) != n:
            raise RuntimeError("worker ended")
        return data

    def read_message(self):
        (n,) = struct.unpack("<I", self.read(4))
        return self.read(n)

    @staticmethod
    def structure(numbers, fixed, pbc, cell, positions):
        out = struct.pack("<I", len(numbers)) + bytes(numbers) + bytes(fixed) + bytes(pbc)
        if cell is None:
            out += b"\x00"
        else:
            out += b"\x01" + np.asarray(cell, dtype="<f8").tobytes()
        return out + np.asarray(positions, dtype="<f8").tobytes()

    def begin(self, message):
        self.write(b"B" + message)

    def evaluate(self, message, n):
        self.write(b"E" + message)
        if self.read(1) != b"\x00":
            raise RuntimeError("model: " + self.read_message().decode())
        energy = struct.unpack("<d", self.read(8))[0]
        forces = np.frombuffer(self.read(24 * n), dtype="<f8").reshape(n, 3)
        return energy, forces.copy()


class Model:
    """The full structure as curvhop sees it; evaluates positions of its free atoms or of all."""

    def __init__(self, worker, atoms):
        self.worker = worker
        self.numbers = [int(z) for z in atoms.numbers]
        fixed = np.zeros(len(atoms), dtype=bool)
        for c in atoms.constraints:
            if isinstance(c, FixAtoms):
                fixed[c.get_indices()] = True
        self.fixed = [int(f) for f in fixed]
        self.free = np.flatnonzero(~fixed)
        self.pbc = [int(p) for p in atoms.pbc]
        self.cell = atoms.cell.array if atoms.pbc.any() else None
        self.positions = atoms.positions.copy()
        self.evaluations = 0
        self.last_energy = float("nan")

    def message(self, positions):
        return Worker.structure(self.numbers, self.fixed, self.pbc, self.cell, positions)

    def begin(self, positions):
        self.worker.begin(self.message(positions))

    def evaluate(self, positions):
        self.evaluations += 1
        energy, forces = self.worker.evaluate(self.message(positions), len(self.numbers))
        self.last_energy = energy
        return energy, forces


class TbliteModel(Model):
    """tblite's GFN2-xTB in this process instead of the worker (for geomeTRIC: the
    same model where one exists in Python)."""

    def __init__(self, atoms):
        from tblite.ase import TBLite

        super().__init__(None, atoms)
        self.atoms = atoms.copy()
        self.atoms.constraints = []
        self.atoms.calc = TBLite(method="GFN2-xTB", verbosity=0)

    def begin(self, positions):
        pass

    def evaluate(self, positions):
        self.evaluations += 1
        self.atoms.positions = np.asarray(positions, dtype=float).copy()
        energy = float(self.atoms.get_potential_energy())
        self.last_energy = energy
        return energy, self.atoms.get_forces().copy()


def tblite_method(hello):
    """`GFN2-xTB` when the model is xtb's GFN2 (tblite computes it in Python), else None."""
    config = json.loads(hello)["config"]
    if config.get("kind") == "xtb" and config.get("method", "gfn2") == "gfn2":
        return "GFN2-xTB"
    return None


class Full(Calculator):
    """ASE calculator on all atoms."""

    implemented_properties = ["energy", "forces"]

    def __init__(self, model):
        super().__init__()
        self.model = model

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        super().calculate(atoms, properties, system_changes)
        energy, forces = self.model.evaluate(self.atoms.positions)
        self.results = {"energy": energy, "forces": forces}


class FreeOnly(Calculator):
    """ASE calculator on the free atoms; the fixed ones stay where the model has them."""

    implemented_properties = ["energy", "forces"]

    def __init__(self, model):
        super().__init__()
        self.model = model

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        super().calculate(atoms, properties, system_changes)
        positions = self.model.positions.copy()
        positions[self.model.free] = self.atoms.positions
        energy, forces = self.model.evaluate(positions)
        self.results = {"energy": energy, "forces": forces[self.model.free]}


def fmax_of(forces):
    return float(np.sqrt((forces**2).sum(axis=1)).max()) if len(forces) else 0.0


def ase_bfgs(model, trial, fmax):
    atoms = trial.copy()
    atoms.calc = Full(model)
    dynamics = BFGS(atoms, logfile=None)
    converged = dynamics.run(fmax=fmax, steps=5000)
    return float(atoms.get_potential_energy()), bool(converged)


def geometric_tric(model, trial, fmax, workdir):
    import geometric.molecule
    import geometric.optimize
    from geometric.ase_engine import EngineASE

    free = trial[model.free]
    free.constraints = []
    path = os.path.join(workdir, "trial.xyz")
    write(path, free, format="xyz")
    molecule = geometric.molecule.Molecule(path)
    engine = EngineASE(molecule, FreeOnly(model))
    gmax = fmax / HARTREE_PER_BOHR
    result = geometric.optimize.run_optimizer(
        customengine=engine,
        coordsys="tric",
        input=path,
        prefix=os.path.join(workdir, "run"),
        convergence_gmax=gmax,
        convergence_energy=1e10,
        convergence_grms=1e10,
        convergence_drms=1e10,
        convergence_dmax=1e10,
        maxiter=5000,
    )
    positions = model.positions.copy()
    positions[model.free] = result.xyzs[-1]
    energy, forces = model.evaluate(positions)
    model.evaluations -= 1  # the check of the end point is not geomeTRIC's
    return energy, fmax_of(forces[model.free]) < fmax * 1.0001


def main():
    program, hello_path, minimum_path, fmax, codes = sys.argv[1:6]
    trials = sys.argv[6:]
    fmax = float(fmax)
    logging.getLogger("geometric").setLevel(logging.ERROR)
    logging.disable(logging.CRITICAL)
    with open(hello_path, "rb") as f:
        hello = f.read()
    worker = Worker(program, hello)
    minimum = read(minimum_path)
    tblite = tblite_method(hello)
    for code in codes.split(","):
        for trial_path in trials:
            trial = read(trial_path)
            if code == "geometric" and tblite is not None:
                model = TbliteModel(trial)
            else:
                model = Model(worker, trial)
            model.begin(minimum.positions)
            start = time.perf_counter()
            with tempfile.TemporaryDirectory() as workdir:
                if code == "ase":
                    energy, converged = ase_bfgs(model, trial, fmax)
                    name = f"ASE {ase.__version__} BFGS"
                else:
                    cwd = os.getcwd()
                    os.chdir(workdir)
                    try:
                        energy, converged = geometric_tric(model, trial, fmax, workdir)
                    except RuntimeError as error:
                        # geomeTRIC gives up on some trials (e.g. its step
                        # search raises "Not bracketed"): a relaxation that
                        # did not converge, at the last energy it computed.
                        energy, converged = model.last_energy, False
                        print(f"geomeTRIC failed on {trial_path}: {error}", file=sys.stderr)
                    finally:
                        os.chdir(cwd)
                    import geometric

                    name = f"geomeTRIC {geometric.__version__} TRIC"
            seconds = time.perf_counter() - start
            print(
                json.dumps(
                    {
                        "code": name,
                        "trial": os.path.basename(trial_path),
                        "evaluations": model.evaluations,
                        "energy": None if energy != energy else energy,
                        "converged": converged,
                        "seconds": seconds,
                    }
                ),
                flush=True,
            )


if __name__ == "__main__":
    main()
