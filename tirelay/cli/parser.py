"""The parser class every `tirelay` command uses: mistakes cost one line, not a page of usage.

- An unknown flag is named with the closest real ones ("did you mean --steps?"), and it is
  reported before anything else (a missing --out is usually the same typo's fault).
- Every other parse error is one line too, ending with where to read more.
- `--help` shows a command's everyday flags; `--help-all` also the advanced ones.
Nothing here imports torch or Taichi.
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys

# A token that is a value, not a flag: -1, -0.5, -1e3, -.5
_NEGATIVE_NUMBER = re.compile(r"-\.?\d")


class ForgivingParser(argparse.ArgumentParser):
    """argparse with one-line errors and suggestions for misspelt flags."""

    def error(self, message: str):  # noqa: D401 (argparse's name)
        message = message.replace("the following arguments are required:", "missing required flag(s):")
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_known_args(self, args=None, namespace=None):
        if args is None:
            args = sys.argv[1:]
        args = list(args)
        if not self._is_group():
            self._refuse_unknown_flags(args)
        return super().parse_known_args(args, namespace)

    def _is_group(self) -> bool:
        return any(isinstance(a, argparse._SubParsersAction) for a in self._actions)

    def _refuse_unknown_flags(self, args: list[str]) -> None:
        known = [s for a in self._actions for s in a.option_strings]
        for token in args:
            if token == "--":
                return
            if not token.startswith("-") or token == "-" or _NEGATIVE_NUMBER.match(token):
                continue
            name = token.split("=", 1)[0]
            if name in known or (name.startswith("--") and any(k.startswith(name) for k in known)):
                continue  # exact, or an abbreviation argparse resolves (or calls ambiguous)
            close = difflib.get_close_matches(name, [k for k in known if k.startswith("--")], n=2, cutoff=0.6)
            hint = f"; did you mean {' or '.join(close)}?" if close else ""
            self.exit(2, f"{self.prog}: error: unknown flag {name}{hint} (see {self.prog} --help)\n")


class _HelpAll(argparse.Action):
    """--help-all: the full help, advanced flags included."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        for a in parser._actions:
            full = getattr(a, "_full_help", None)
            if full is not None:
                a.help = full
        parser.print_help()
        parser.exit()


def add_help_all(p: argparse.ArgumentParser, advanced: set[str]) -> None:
    """Hide the flags whose dest is in `advanced` from `p`'s --help; add --help-all that shows them."""
    hidden = 0
    for a in p._actions:
        if a.dest in advanced:
            a._full_help, a.help = a.help, argparse.SUPPRESS
            hidden += 1
    p.add_argument("--help-all", action=_HelpAll,
                   help=f"show every flag, the {hidden} advanced ones included (also: tirelay config fields)")
