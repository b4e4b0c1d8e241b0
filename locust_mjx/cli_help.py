"""Option help that reads as prose in a terminal.

tyro takes each option's help from its field's docstring as written: our docstrings wrap at
100 columns and quote names in reST double backticks, so ``--help`` showed lines broken
mid-sentence and raw ````name````. :func:`readable_help` makes tyro join a paragraph's lines and
quote names as 'name'. tyro has no public hook for this; the patch wraps its docstring reader
(tyro 1.x's ``tyro._docstrings.get_field_docstring``) and leaves tyro as it is where that reader
is not found.
"""

from __future__ import annotations

import functools
import re


def prose(text: str | None) -> str | None:
    """One paragraph per blank-line-separated block, ``name`` quoted as 'name'."""
    if not text:
        return text
    paragraphs = [" ".join(line.strip() for line in block.splitlines())
                  for block in re.split(r"\n\s*\n", text.strip())]
    return re.sub(r"``([^`]+)``", r"'\1'", "\n\n".join(paragraphs))


def readable_help() -> None:
    try:
        from tyro import _docstrings
    except ImportError:
        return
    original = getattr(_docstrings, "get_field_docstring", None)
    if original is None or getattr(original, "_locust_prose", False):
        return

    @functools.wraps(original)
    def get_field_docstring(*args, **kwargs):
        return prose(original(*args, **kwargs))

    get_field_docstring._locust_prose = True
    _docstrings.get_field_docstring = get_field_docstring


def run_command(config_cls, run, args=None) -> int:
    """A module command's main: the XLA:CPU flag and compilation cache, readable option help,
    then ``run`` on the options parsed into ``config_cls``; returns its exit code."""
    from locust_mjx.runtime import configure_cpu_runtime

    configure_cpu_runtime()
    import tyro

    readable_help()
    return run(tyro.cli(config_cls, args=args))
