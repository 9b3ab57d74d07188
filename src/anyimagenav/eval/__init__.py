"""Evaluation: episode metrics (and, in sibling modules, episodes, runners, reports).

``anyimagenav.eval.metrics`` holds the paper's metrics (Sec. 3.1).
"""

from anyimagenav.eval.metrics import heading_error_deg, position_error_m, spl, success

__all__ = ["heading_error_deg", "position_error_m", "spl", "success"]
