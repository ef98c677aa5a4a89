"""A griffe extension for the API reference: the docstrings' Sphinx roles (``:class:`~a.b.C```,
``:func:``, ``:mod:``, ``:meth:``, ``:attr:``, ``:data:``) read as inline code (``C``, or the whole
path without ``~``) and the reStructuredText double backticks as Markdown's single ones."""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?:class|func|mod|meth|attr|data|exc|obj):`(~?)([^`]+)`")


def _plain(text: str) -> str:
    text = _ROLE.sub(lambda m: f"`{m.group(2).rsplit('.', 1)[-1] if m.group(1) else m.group(2)}`", text)
    return re.sub(r"``([^`]+)``", r"`\1`", text)


class SphinxRoles(griffe.Extension):
    def on_instance(self, *, obj, **kwargs) -> None:  # every module, class, function, attribute
        if obj.docstring is not None:
            obj.docstring.value = _plain(obj.docstring.value)
