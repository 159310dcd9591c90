"""SCC-DFTB with the mio Slater-Koster set (dftb-rs) as an engine for curvhop.

    pip install dftb-rs-python ase
    python dftb_mio.py STRUCTURE ADDRESS

dftb-rs is licensed GPL-3.0-or-later. It runs only here, in this separate
client process that talks to curvhop over the i-PI socket; curvhop (MIT OR
Apache-2.0) never links it and needs none of it to build or run.

STRUCTURE and ADDRESS as for ase_emt.py, whose SocketClient set-up this
script shares. The model is second-order, self-consistent-charge DFTB
(level 2) with mio-1-1 as dftb-rs bundles it (H, C, N, O, S, P), without
smearing, at dftb-rs's SCC defaults (charges to 1e-9 e, at most 250
iterations). Each geometry's SCC starts from the previous one's charges.

When the SCC does not converge on a geometry, that geometry is computed
once more, without the previous charges, with Fermi smearing at SMEARING_K.
When that fails too, the client raises RuntimeError naming the SCC failure (the
last line of its log) and exits: curvhop retries the geometry once on
another client and then fails that step with this message.
"""

import os
import sys

from ase.calculators.calculator import all_changes
from dftb_rs.calculator import DFTB

from ase_emt import client

#: Electronic temperature (K) of the one retry of a geometry whose SCC failed.
SMEARING_K = 300.0
#: The model, as dftb-rs's calculator takes it.
MODEL = {"params": "mio", "level": 2}


class MioDFTB(DFTB):
    """dftb-rs's calculator with forces in every call and one smeared retry.

    ASE's SocketClient asks for the energy and then the forces; dftb-rs
    computes only what is asked for, so two SCC solves per geometry. Forces
    (with the energy) are computed at once instead.
    """

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        properties = sorted(set(properties) | {"energy", "forces"})
        try:
            super().calculate(atoms, properties, system_changes)
        except RuntimeError as error:
            if "SCC did not converge" not in str(error):
                raise
            print(
                f"dftb_mio.py: {error}; computing this geometry again with Fermi "
                f"smearing at {SMEARING_K:g} K",
                flush=True,
            )
            # A fresh calculator (no charges carried over from the geometry
            # before) with this one's parameters.
            smeared = DFTB(**{**self.parameters, "temperature": SMEARING_K})
            try:
                smeared.calculate(self.atoms, properties, all_changes)
            except RuntimeError as again:
                if "SCC did not converge" not in str(again):
                    raise
                raise RuntimeError(
                    f"SCC-DFTB/mio: the SCC did not converge on this geometry, without "
                    f"smearing ({error}) nor with Fermi smearing at {SMEARING_K:g} K ({again})"
                ) from None
            self.results = dict(smeared.results)


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    from ase.io import read

    atoms = read(sys.argv[1])
    atoms.calc = MioDFTB(**MODEL)
    print(f"dftb_mio.py: pid {os.getpid()}, {len(atoms)} atoms, {sys.argv[2]}", flush=True)
    client(sys.argv[2]).run(atoms)


if __name__ == "__main__":
    main()
