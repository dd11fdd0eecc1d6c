"""The built-in mpcbench backends, one module per backend (installed as ``mpcbench_solvers``).

Each is registered through the ``mpcbench.solvers`` entry-point group in mpcbench's
``pyproject.toml``, exactly as a third-party plugin would be, and holds only its backend
classes; the framework never imports this package except through the registry.
"""
