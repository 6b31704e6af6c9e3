"""The Z-command script parser: a scanner with line/column bookkeeping and `parse`.

The grammar (names, numbers, separators, comments) is described in the documentation's Z-command
guide (docs/zcommands.md); every error is a `ZCommandError` with the 1-based line and column.
"""

from __future__ import annotations

import bisect
import re
from typing import cast

from .commands import COMMANDS, Command, Location, ZCommandError, _Command, _first_problem

__all__ = ["parse"]

_BOM = "\ufeff"
_SPACE = re.compile(r"(?:\s+|#[^\r\n]*)*")  # a comment ends at a line break: LF, CR or CRLF, as lines are counted
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]*")
_WORD = re.compile(r"[^\s,();#]+")
_NUMBER = re.compile(
    r"[+-]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:e[+-]?\d+)?|nan|inf(?:inity)?)", re.ASCII | re.IGNORECASE
)


def _short(text: str, limit: int = 40) -> str:
    return text if len(text) <= limit else text[:limit] + "..."


class _Scanner:
    """A position in a script, with line/column bookkeeping."""

    def __init__(self, text: str):
        self.text = text
        self.pos = 0
        self._line_starts = [0] + [m.end() for m in re.finditer("\r\n|\r|\n", text)]  # LF, CR and CRLF

    def skip(self) -> None:
        """Skip whitespace and comments."""
        self.pos = _SPACE.match(self.text, self.pos).end()

    def at_end(self) -> bool:
        return self.pos >= len(self.text)

    def take(self, pattern: re.Pattern) -> str:
        match = pattern.match(self.text, self.pos)
        if match is None:
            return ""
        self.pos = match.end()
        return match.group()

    def take_char(self, char: str) -> bool:
        if self.text.startswith(char, self.pos):
            self.pos += 1
            return True
        return False

    def found(self) -> str:
        return "end of script" if self.at_end() else repr(self.text[self.pos])

    def location(self, pos: int | None = None) -> Location:
        pos = self.pos if pos is None else pos
        line = bisect.bisect_right(self._line_starts, pos)
        return Location(line, pos - self._line_starts[line - 1] + 1)

    def error(self, problem: str, pos: int | None = None) -> ZCommandError:
        return ZCommandError.at(problem, self.location(pos))


def _normalize(name: str) -> str:
    return name.lower().replace("_", "").replace("-", "")


def parse(text: str) -> list[Command]:
    """Parse a Z-command script into commands; raise ZCommandError if it is not one.

    Each command keeps its position in ``source`` (ignored by ==). Whether the
    segments go somewhere depends on the start pose and is checked by
    :func:`trajectory`.
    """
    if not isinstance(text, str):
        raise TypeError(f"a script is a str, got {type(text).__name__}"
                        + (" (decode it first, e.g. data.decode('utf-8'))" if isinstance(text, (bytes, bytearray))
                           else ""))
    if text.startswith(_BOM):
        text = text[1:]  # a byte-order mark that an editor put first: not part of the script (nor a column)
    scanner = _Scanner(text)
    commands = []
    scanner.skip()
    while not scanner.at_end():
        commands.append(_parse_command(scanner))
        scanner.skip()
    return commands


def _name_like(word: str) -> bool:
    """Letters, digits, '_' and '-' in any script: what a user means as one name."""
    return all(c.isalnum() or c in "_-" for c in word)


def _parse_command(s: _Scanner) -> Command:
    start = s.pos
    name = s.take(_NAME)
    word = _WORD.match(s.text, start)
    if word is not None and word.group() != name and word.group()[0].isalpha() and _name_like(word.group()):
        # A name with letters the grammar does not take ('tränslate'): quote all of it, not 'tr'.
        raise s.error(f"unknown command {_short(word.group())!r} (expected one of {', '.join(COMMANDS)})", start)
    if not name:
        raise s.error(f"expected a command name, found {s.found()}")
    cls = COMMANDS.get(_normalize(name))
    if cls is None:
        raise s.error(f"unknown command {_short(name)!r} (expected one of {', '.join(COMMANDS)})",
                      start)
    s.skip()
    if not s.take_char("("):
        raise s.error(f"expected '(' after {_short(name)!r}, found {s.found()}")
    arguments = _parse_arguments(s, cls.name)
    close = s.pos
    s.skip()
    if not s.take_char(";"):
        raise s.error(f"missing ';' after {cls.name}(...)", close)
    return _build(cls, arguments, s, start)


def _parse_arguments(s: _Scanner, name: str) -> list[tuple[float, int]]:
    """Parse ``arg, ...)`` after the '(' into (value, position) pairs."""
    s.skip()
    if s.take_char(")"):
        return []
    arguments: list[tuple[float, int]] = []
    while True:
        pos = s.pos
        k = len(arguments) + 1
        word = s.take(_WORD)
        if not word:
            raise s.error(f"expected argument {k} of {name}, found {s.found()}")
        if not _NUMBER.fullmatch(word):
            raise s.error(f"argument {k} of {name}: {_short(word)!r} is not a number", pos)
        arguments.append((float(word), pos))
        s.skip()
        if s.take_char(")"):
            return arguments
        if not s.take_char(","):
            raise s.error(f"expected ',' or ')' after argument {k} of {name}, found {s.found()}")
        s.skip()


def _build(cls: type[_Command], arguments: list[tuple[float, int]], s: _Scanner,
           start: int) -> Command:
    """Check the arity and values of parsed arguments and make the command."""
    expected = cls.arguments()
    if len(arguments) != len(expected):
        names = ", ".join(f.name for f in expected)
        raise s.error(f"{cls.name} takes {len(expected)} arguments ({names}), "
                      f"got {len(arguments)}", start)
    values = [value for value, _ in arguments]
    problem = _first_problem(cls, values)
    if problem is not None:
        raise s.error(f"{cls.name}: {problem[1]}", arguments[problem[0]][1])
    return cast(Command, cls(*values, source=s.location(start)))  # cls is one of the Command union

