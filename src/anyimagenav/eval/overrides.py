"""Config overrides (moved to :mod:`anyimagenav.overrides`, below the agent layer)."""

from anyimagenav.overrides import apply_overrides, merge_overrides, nest_dotted

__all__ = ["apply_overrides", "merge_overrides", "nest_dotted"]
