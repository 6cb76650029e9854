"""mkdocs hooks of the documentation site (mkdocs.yml ``hooks:``).

The docstrings name other objects with Sphinx roles (``:func:`load_model```), which read well
in ``help()`` and in an editor; on the site the role's prefix would show literally before the
name: it is dropped (with the ``~`` that shortens a name), the name stays code.
"""

from __future__ import annotations

import re

_ROLE = re.compile(r":(?:py:)?(?:func|meth|class|mod|data|attr|exc|obj|const):<code>~?")


def on_page_content(html: str, **kwargs) -> str:
    return _ROLE.sub("<code>", html)
