"""GFN1-xTB from tblite (`pip install tblite ase`) as an engine for curvhop.

    python tblite_gfn1.py STRUCTURE ADDRESS

Periodic tight binding, the class of model (DFTB) the seed paper used, for
CH4 on Ag(111) in ch4_ag111_tblite.toml. STRUCTURE and ADDRESS as for
ase_emt.py, whose SocketClient set-up this script shares.
"""

import os
import sys

from ase.io import read
from tblite.ase import TBLite

from ase_emt import client


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    atoms = read(sys.argv[1])
    # Fermi smearing at 300 K (tblite's default) helps the metal's SCF.
    atoms.calc = TBLite(method="GFN1-xTB", electronic_temperature=300.0, verbosity=0)
    print(f"tblite_gfn1.py: pid {os.getpid()}, {len(atoms)} atoms, {sys.argv[2]}", flush=True)
    client(sys.argv[2]).run(atoms)


if __name__ == "__main__":
    main()
