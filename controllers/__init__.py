"""The paper's mathematics: potentials, control laws, estimator, layers.

Zhang, Yang, Jiang, Cao, "Flocking control against malicious agent",
IEEE Trans. Automatic Control 69(5), 2024. Equation labels in docstrings are
the paper's LaTeX labels, e.g. (E1), (a2), (b3).

Everything here is pure computation on arrays: no sockets, files or clocks,
so the same objects run in-process and inside per-UAV controller processes.
Arrays are vectorised over N agents in m = 2 or 3 dimensions: positions and
velocities are (N, m) in the local ENU frame (m, m/s).

The laws by name: :mod:`controllers.registry` (what a law is: :mod:`controllers.law`).
Each law's compiled pair sums live in its module beside their numpy reference
(:mod:`controllers._jit`).
"""
