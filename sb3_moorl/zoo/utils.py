"""Small helpers of the RL Zoo entry points."""

import argparse
import contextlib
import sys
from collections.abc import Iterator, Sequence
from typing import Any


@contextlib.contextmanager
def patched(target: Any, **attributes: Any) -> Iterator[None]:
    """Set attributes of a module, class or object for the duration of a ``with`` block."""
    saved = {name: getattr(target, name) for name in attributes}
    for name, value in attributes.items():
        setattr(target, name, value)
    try:
        yield
    finally:
        for name, value in saved.items():
            setattr(target, name, value)


@contextlib.contextmanager
def command_line(prog: str, argv: Sequence[str]) -> Iterator[None]:
    """Set ``sys.argv`` for the duration of a ``with`` block (RL Zoo's entry points parse ``sys.argv``)."""
    saved = sys.argv
    sys.argv = [prog, *argv]
    try:
        yield
    finally:
        sys.argv = saved


def parse_own_arguments(parser: argparse.ArgumentParser, argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    """
    Parse the options an entry point reads before RL Zoo's parser reads the rest, refusing abbreviations of them.
    RL Zoo's parser expands abbreviations (``--conf`` is ``--conf-file`` there), and then takes the value the entry
    point hands it for that option, not the user's; an abbreviation here may also be RL Zoo's for another option
    (``--d``: ``--dataset`` here, ``--device`` there). Written in full, each option goes where it belongs.

    :param parser: the entry point's parser, with ``allow_abbrev=False``
    :param argv: the command line
    :return: the parsed options, and the arguments left for RL Zoo
    """
    args, rest = parser.parse_known_args(argv)
    own = [option for action in parser._actions for option in action.option_strings if option.startswith("--")]
    for token in rest:
        name = token.split("=", 1)[0]
        matches = [option for option in own if name.startswith("--") and option.startswith(name)]
        if matches:
            parser.error(
                f"{name} abbreviates {' or '.join(matches)}, which {parser.prog} reads itself: write the option in full "
                "(that one, or the RL Zoo option meant)"
            )
    return args, rest
