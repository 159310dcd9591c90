"""Any ASE calculator as an engine for curvhop: an i-PI client with ASE's SocketClient.

    python ase_emt.py STRUCTURE ADDRESS

STRUCTURE is the file curvhop searches (its elements, periodicity and cell
set the client's atoms; curvhop sends positions and cell every step).
ADDRESS is curvhop's `address` without the `ipi:` of a SPEC: unix:NAME (the
socket /tmp/ipi_NAME), tcp:PORT (127.0.0.1) or tcp:HOST:PORT.

EMT is the demo; put your own calculator (GPAW, VASP, MACE, tblite, ...)
where it says so. The client runs until curvhop sends EXIT.
"""

import os
import sys

from ase.calculators.emt import EMT
from ase.calculators.socketio import SocketClient
from ase.io import read


def client(address):
    """A SocketClient for curvhop's ADDRESS syntax."""
    kind, _, rest = address.partition(":")
    if kind == "unix":
        return SocketClient(unixsocket=rest)
    if kind == "tcp":
        host, _, port = rest.rpartition(":")
        return SocketClient(host=host or "localhost", port=int(port))
    sys.exit(f"unknown address {address!r}: unix:NAME, tcp:PORT or tcp:HOST:PORT")


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    atoms = read(sys.argv[1])
    atoms.calc = EMT()  # your calculator here
    print(f"ase_emt.py: pid {os.getpid()}, {len(atoms)} atoms, {sys.argv[2]}", flush=True)
    client(sys.argv[2]).run(atoms)


if __name__ == "__main__":
    main()
