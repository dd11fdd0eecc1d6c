"""Core types: the QP and the problem protocol, conversions to solver forms, scoring.

Nothing here depends on the quadrotor, the controllers or the study machinery.
"""

from mpcbench.core.qp import QP, Problem
from mpcbench.core.scoring import Score, score

__all__ = ["QP", "Problem", "Score", "score"]
