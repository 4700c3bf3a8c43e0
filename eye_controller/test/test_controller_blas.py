"""The planner's entry points run BLAS on one thread, unless the user chose a thread count."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

#: numpy's and scipy.linalg's OpenBLAS are the pools the planner's linear algebra runs on.
PROBE = ("import json, numpy, scipy.linalg; from threadpoolctl import threadpool_info; "
         "from eye_controller.blas import limit_to_one_thread; limited = limit_to_one_thread(); "
         "print(json.dumps([limited, [pool['num_threads'] for pool in threadpool_info()]]))")


def _probe(**env) -> tuple[bool, list[int]]:
    clean = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                                "MKL_NUM_THREADS")}
    output = subprocess.run([sys.executable, "-c", PROBE], env={**clean, **env}, capture_output=True, text=True,
                            timeout=120, check=True).stdout
    limited, threads = json.loads(output)
    return limited, threads


def test_every_blas_pool_the_planner_loads_runs_one_thread():
    limited, threads = _probe()
    assert limited and len(threads) >= 2 and all(count == 1 for count in threads)   # numpy's and scipy's


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs two cores to tell a user's 2 threads from the limit")
def test_a_users_thread_count_wins():
    limited, threads = _probe(OPENBLAS_NUM_THREADS="2")
    assert not limited and all(count == 2 for count in threads)
