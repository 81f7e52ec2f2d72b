"""Griffe extension (mkdocs.yml, mkdocstrings' ``extensions``): the docstrings' Sphinx roles as cross-references.

The code's docstrings write ``:class:`~tensegrity_gym.wrappers.SensorNoise```, ``:func:`load_policy``` or
``:mod:`.ekf```. This turns each into an optional autorefs link: a link where the target is rendered in the
API reference, plain code where it is not (no warning, so ``mkdocs build --strict`` stays clean).
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|obj|exc|const):`(~?)([\w.]+)`")
LITERAL = re.compile(r" ?::$", re.MULTILINE)  # reST's "text::" before a code block: "text:"
PACKAGES = ("tensegrity_gym", "experts", "training")  # names under any other first part are module-relative


def sphinx_roles(text: str, module: str = "") -> str:
    """``text`` with every Sphinx role as an ``<autoref optional>`` tag (names outside :data:`PACKAGES` taken
    relative to ``module``: ``SensorNoise``, ``.ekf``, ``TensegrityEnv.obs_layout``) and ``::`` as ``:``."""

    def link(match: re.Match) -> str:
        short, name = match.groups()
        title = name.rsplit(".", 1)[-1] if short else name.lstrip(".")
        if module and name.split(".", 1)[0] not in PACKAGES:
            name = module + name if name.startswith(".") else f"{module}.{name}"
        return f'<autoref identifier="{name}" optional><code>{title}</code></autoref>'

    return LITERAL.sub(":", ROLE.sub(link, text))


class SphinxRoles(griffe.Extension):
    """Rewrite the Sphinx roles of every docstring (see :func:`sphinx_roles`)."""

    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = sphinx_roles(obj.docstring.value, obj.module.path)
