"""Print the robustness grids of several policies side by side as a markdown table (the one in
docs/robustness.md), from the robustness.json files that ``python -m
locust_mjx.evaluate.robustness`` wrote:

    python tools/robustness_compare.py NAME=PATH/robustness.json [NAME=PATH ...]
"""

import json
import sys
from pathlib import Path

from locust_mjx.evaluate.robustness import comparison_markdown


def main(argv: list[str]) -> int:
    if not argv or any("=" not in a for a in argv):
        print("usage: python tools/robustness_compare.py NAME=PATH/robustness.json [NAME=PATH ...]",
              file=sys.stderr)
        return 2
    named = {}
    for arg in argv:
        name, path = arg.split("=", 1)
        if name in named:
            print(f"robustness_compare: the name {name!r} is given twice", file=sys.stderr)
            return 2
        try:
            named[name] = json.loads(Path(path).read_text())["conditions"]
            if not isinstance(named[name], dict):
                raise ValueError("its conditions are not a table")
        except (OSError, ValueError, KeyError, TypeError) as err:
            print(f"robustness_compare: {path} is not a robustness.json ({err})", file=sys.stderr)
            return 2
    try:
        print(comparison_markdown(named))
    except ValueError as err:
        print(f"robustness_compare: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
