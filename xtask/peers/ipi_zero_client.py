"""ASE's SocketClient with a calculator that returns zeros at once: what a
round trip through ASE's client costs beyond any engine's own time.

    python ipi_zero_client.py STRUCTURE unix:NAME|tcp:PORT
"""

import sys

import numpy as np
from ase.calculators.calculator import Calculator, all_changes
from ase.calculators.socketio import SocketClient
from ase.io import read


class Zero(Calculator):
    implemented_properties = ["energy", "forces"]

    def calculate(self, atoms=None, properties=None, system_changes=all_changes):
        super().calculate(atoms, properties, system_changes)
        self.results = {"energy": 0.0, "forces": np.zeros((len(self.atoms), 3))}


atoms = read(sys.argv[1])
atoms.calc = Zero()
kind, _, rest = sys.argv[2].partition(":")
client = SocketClient(unixsocket=rest) if kind == "unix" else SocketClient(host="localhost", port=int(rest))
client.run(atoms)
