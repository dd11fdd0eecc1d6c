"""Benchmarks, each shown as a ratio against its reference measured in the same run.

``sim`` (closed-loop real-time factor; the runner's throughput with 1 and 2 workers),
``qp`` (recorded MPC QP sequences through every backend, cold and warm, against the raw
native calls of ``raw_calls``), ``meta`` (the metaheuristics against mealpy's) and ``nmpc``
(IPOPT against the real-time iteration). ``mpcbench bench`` and ``mpcbench bench-qp`` run
them; nothing here is imported by the rest of the framework.
"""
