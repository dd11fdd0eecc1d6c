"""Test-suite settings: the NMPC's real-time iteration evaluates its linearisation in CasADi's SX
virtual machine here (no C compiler is waited for; `tests/test_nmpc_codegen.py` compiles on
purpose and checks that both give the same step)."""

import os

os.environ.setdefault("MPCBENCH_NMPC_CODEGEN", "0")
