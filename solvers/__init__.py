"""The built-in mpcbench backends, one module per backend.

Each is registered through the ``mpcbench.solvers`` entry-point group in
mpcbench's ``pyproject.toml``, exactly as a third-party plugin would be.
"""
