"""The one numba set-up of the laws' compiled kernels.

The laws are sums over neighbour pairs. Written with numpy, one evaluation of
the 13-agent swarm is ~130 array operations on arrays of a few dozen
elements, and each costs a few microseconds of call overhead whatever its
size: the law was the largest part of a JSBSim control period (~415 of
~1440 us, bench/bench_flight.py on the 2-core machine). Each law's module
therefore keeps its pair sums twice, side by side:

* a kernel, the same arithmetic as loops compiled by numba with :data:`jit`
  (nopython mode, no fastmath, so IEEE arithmetic in a fixed order; compiled
  once and cached on disk next to the module, or in numba's user-wide cache
  when that is not writable);
* its numpy reference (``*_reference``, whole-array operations built on
  :mod:`controllers.potentials`, the code the controllers ran before the
  kernels), which tests/test_kernels.py checks the kernel against at random
  states, for every option.

Every kernel evaluates one row (agent) at a time, its terms summed in
neighbour order: a row's result does not depend on which other rows are
evaluated with it, to the last bit. One controller process per UAV
(cosim.net) reproduces the in-process run on it (tests/test_controller_rows.py).

Kernels: :func:`controllers.graph.pair_geometry`, :func:`controllers.cage.cage_rows`,
:func:`controllers.cage.cage_energy`, :func:`controllers.adaptive.adaptive_rows`,
:func:`controllers.malicious.regressor_sums`, :func:`controllers.malicious.regressor_times`,
:func:`controllers.estimator.estimator_step`; the paper's law for the whole swarm in one call,
:func:`controllers.paper_fused.paper_step`, built of those (tests/test_paper_fused.py);
over the candidate pairs of :mod:`controllers.neighbours` (above 64 agents):
:func:`controllers.neighbours.sparse_pair_geometry` and
:func:`controllers.adaptive.adaptive_rows_sparse`, each checked against its all-pairs
kernel to the bit (tests/test_neighbours.py).
"""
from __future__ import annotations

import numba

__all__ = ["jit"]

#: the decorator of every kernel
jit = numba.njit(cache=True, nogil=True)
