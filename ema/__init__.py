"""The command line: ``ema`` and its subcommands (a leaf: nothing in the product imports it).

Importing it sets one BLAS thread per process (unless the environment says otherwise), before
numpy loads. The product's matrices are tiny (a few columns), and it already runs one process per
core (analysis workers, simulation workers, re-analysis workers): OpenBLAS's own threads only
spin-wait beside them, which made a simulated test cost 17 ms of CPU instead of 7 ms, and on a
loaded 2-core machine slowed the demo's start several times over.
"""

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
