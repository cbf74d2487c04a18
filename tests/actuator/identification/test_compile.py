"""`compile_kernels` (run by make setup and the image build) reaches every compiled kernel.

Oracle: numba's own record of the signatures each kernel was compiled for, in a fresh process
with the on-disk cache switched off, so that nothing was compiled before the call.
"""

from __future__ import annotations

import os
import subprocess
import sys

SCRIPT = """
import numba
from actuator.identification import kernels
from actuator.identification.compile import compile_kernels
seconds = compile_kernels()
missing = [name for name in kernels.__all__
           if isinstance(getattr(kernels, name), numba.core.registry.CPUDispatcher)
           and not getattr(kernels, name).signatures]
print(repr((seconds, missing)))
"""


def test_compile_kernels_compiles_every_kernel() -> None:
    env = {**os.environ, "NUMBA_DISABLE_CACHING": "1", "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, check=True, timeout=600
    )
    seconds, missing = eval(out.stdout.strip().splitlines()[-1])
    assert seconds > 0
    assert missing == []
