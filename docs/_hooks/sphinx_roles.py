"""mkdocs hook: render the Sphinx cross-reference roles used in the library's docstrings.

Docstrings say ``:class:`~anyimagenav.types.Observation``` (Sphinx style); mkdocstrings
renders the role name as literal text (":class:Observation"). This hook drops the role
and, for the ``~`` form, keeps only the last dotted component, as Sphinx would.
"""

from __future__ import annotations

import re
from typing import Any

_ROLE = re.compile(
    r":(?:py:)?(?:class|meth|func|mod|attr|data|exc|obj|const):<code>(~?)([^<]+)</code>"
)


def _replace(match: re.Match[str]) -> str:
    tilde, target = match.groups()
    shown = target.rsplit(".", 1)[-1] if tilde else target
    return f"<code>{shown}</code>"


def on_page_content(html: str, **kwargs: Any) -> str:
    """Rewrite every rendered role on a page."""
    return _ROLE.sub(_replace, html)
