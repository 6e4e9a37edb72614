"""Test-wide settings: one BLAS thread per process (2 cores; many small matrices and agent
processes), set before numpy is first imported so that it also holds for child processes."""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
