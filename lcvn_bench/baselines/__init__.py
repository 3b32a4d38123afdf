"""The reference baselines. Importing this package registers every one of them.

The interface they implement and the runner are in ``lcvn_bench.predictors``.
"""

from lcvn_bench.baselines import (  # noqa: F401 - registers
    constant_speed,
    copy_frame,
    oracle,
    retrieval,
    standstill,
    straight,
)
