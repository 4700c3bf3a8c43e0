"""One BLAS (and OpenMP) thread for the planner's linear algebra, through ``threadpoolctl``.

The planner works on small dense matrices (at most a few hundred rows), where BLAS threads only
contend for the cores (eye_controller README, "Results": a 30×30 matrix exponential under load).
:func:`limit_to_one_thread` is called by the planner's entry points, ``eye-plan`` and the
``saccade_planner`` node, once numpy and scipy have loaded their BLAS. A user's
``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` or ``MKL_NUM_THREADS`` wins.
"""

from __future__ import annotations

import os

from threadpoolctl import threadpool_limits

#: Environment variables by which a user chooses the thread count instead.
USER_SETTINGS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def limit_to_one_thread() -> bool:
    """Limit every loaded BLAS and OpenMP pool to one thread, unless the user set one; True if limited."""
    if any(name in os.environ for name in USER_SETTINGS):
        return False
    threadpool_limits(limits=1)
    return True
