"""The shipped study definitions (TOML files), installed as ``mpcbench.studies``.

``mpcbench studies`` lists them and ``mpcbench run <name>`` runs one by name from any directory.
"""
