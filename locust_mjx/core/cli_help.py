"""Option help that reads as prose in a terminal.

tyro takes each option's help from its field's docstring as written: our docstrings wrap at
100 columns and quote names in reST double backticks, so ``--help`` showed lines broken
mid-sentence and raw ````name````. :func:`readable_help` makes tyro join a paragraph's lines and
quote names as 'name'. tyro has no public hook for this; the patch wraps its docstring reader
(tyro 1.x's ``tyro._docstrings.get_field_docstring``) and leaves tyro as it is where that reader
is not found.
"""

from __future__ import annotations

import contextlib
import functools
import re
import sys
from pathlib import Path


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


class OptionError(ValueError):
    """A value that the options' own checks refused (a dataclass's ``__post_init__``)."""


@contextlib.contextmanager
def refusals_as_errors():
    """Inside: a config that tyro parsed but that refused to be built raises
    :class:`OptionError` with its own message, for the caller to print as one line. tyro's box
    would name the option by an internal path (``__tyro-dummy-inner__.env.tasks``). Uses tyro
    1.x's parse-error hook; where it is absent, tyro reports the error itself."""
    try:
        from tyro import _errors
    except ImportError:
        _errors = None
    hook = getattr(_errors, "on_parse_error", None)
    failure = getattr(_errors, "InstantiationFailure", None)
    if hook is None or failure is None:
        yield
        return

    def raise_refusal(event):
        if isinstance(event, failure):
            raise OptionError(event.message)

    with hook(raise_refusal):
        yield


def command_name(argv0: str) -> str:
    """How the user ran this command: ``python -m locust_mjx.run.curve`` for a module, else the
    script's name (``eval.py``)."""
    path = Path(argv0)
    parts = path.with_suffix("").parts
    if path.suffix == ".py" and "locust_mjx" in parts[:-1]:
        # the module's dotted name from the innermost locust_mjx folder; every command sits in
        # a subpackage (a script beside a checkout folder of that name is no module), and a
        # package's __main__ runs as the package
        inside = parts[len(parts) - 1 - parts[::-1].index("locust_mjx"):]
        if len(inside) >= 3:
            return "python -m " + ".".join(inside[:-1] if inside[-1] == "__main__" else inside)
    return path.name or "locust_mjx"


def run_command(config_cls, run, args=None) -> int:
    """A module command's main: the XLA:CPU flag and compilation cache, readable option help,
    then ``run`` on the options parsed into ``config_cls``; returns its exit code."""
    from locust_mjx.core.runtime import configure_cpu_runtime

    configure_cpu_runtime()
    import tyro

    readable_help()
    prog = command_name(sys.argv[0])
    try:
        with refusals_as_errors():
            cfg = tyro.cli(config_cls, args=args, prog=prog)
    except OptionError as err:
        print(f"{prog}: {err}", file=sys.stderr)
        return 2
    return run(cfg)
