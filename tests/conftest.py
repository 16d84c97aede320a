"""Test session settings shared by every test file.

Compiled kernels are shared: the marcher is compiled once per machine
(numba's cache) and each equation once per process (fsurf.kernel's memory),
so tests render the same few equations freely. Numba is pinned to a generic
CPU so images agree between machines.
"""

import os

os.environ.setdefault("NUMBA_CPU_NAME", "generic")
