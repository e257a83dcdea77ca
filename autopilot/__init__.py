"""The flight software: joint EKF, fault monitor, guidance, adaptive MPC, and the vehicle.

:mod:`autopilot.lib` is the foundation under it (units, frames, the R-50 model, parameters,
MAVLink), which the simulator (:mod:`sitl`) and the ground tools (:mod:`gcs_tools`) use too.
Nothing here imports either of them.
"""

import os

# One BLAS thread, set here before numpy loads (sitl and gcs_tools import this package first, so
# every process and script of the project gets it, and children inherit it): on these small
# matrices a multithreaded OpenBLAS only adds synchronisation (tests/bench/bench_mpc.py shows it
# with OPENBLAS_NUM_THREADS=2). An explicit OPENBLAS_NUM_THREADS in the environment wins.
BLAS_ENV = {"OPENBLAS_NUM_THREADS": "1"}
for _name, _value in BLAS_ENV.items():
    os.environ.setdefault(_name, _value)
