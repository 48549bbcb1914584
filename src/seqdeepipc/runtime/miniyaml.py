"""A reader for the small YAML subset of the dataset's route files, for a robot without PyYAML.

The route files (``<route>_routepoint_list.yml``, ``meta/<stem>.yml``, ``dataset.yml``) are written by
``yaml.safe_dump(..., default_flow_style=None)``: block mappings, block sequences (also of mappings),
flow lists and mappings of scalars (wrapped over several lines when long), plain and quoted scalars
(folded over lines when long) and comments. This module reads exactly that and resolves plain scalars
as PyYAML's safe loader does (YAML 1.1: ``yes``/``no`` are booleans, ``1e5`` is a string, ``1.0e+5`` a
float). Anything else (anchors, aliases, tags, block scalars ``|``/``>``, complex keys, dates) is
refused with an error naming the file and line, never guessed.

:func:`read_yaml_file` uses PyYAML when it is importable and this reader otherwise.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, List, Tuple

_NULL = {"", "~", "null", "Null", "NULL"}
_TRUE = {"yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"}
_FALSE = {"no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"}
_INT_DEC = re.compile(r"[-+]?(?:0|[1-9][0-9_]*)$")
_INT_OTHER = re.compile(r"[-+]?(?:0b[01_]+|0x[0-9a-fA-F_]+|0[0-7_]+)$")
_FLOAT = re.compile(
    r"[-+]?(?:[0-9][0-9_]*\.[0-9_]*|\.[0-9][0-9_]*)(?:[eE][-+][0-9]+)?$"
    r"|[-+]?\.(?:inf|Inf|INF)$|\.(?:nan|NaN|NAN)$"
)
_SEXAGESIMAL = re.compile(r"[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?$")
_TIMESTAMP = re.compile(r"[0-9]{4}-[0-9]{1,2}-[0-9]{1,2}(?:[Tt ].*)?$")
_ESCAPES = {"0": "\0", "a": "\a", "b": "\b", "t": "\t", "\t": "\t", "n": "\n", "v": "\v", "f": "\f",
            "r": "\r", "e": "\x1b", " ": " ", '"': '"', "/": "/", "\\": "\\", "N": "\x85",
            "_": "\xa0"}  # fmt: skip


class YamlSubsetError(ValueError):
    """Input outside the supported subset, or malformed: ``file:line: what``."""


@dataclass
class _Line:
    number: int  # 1-based line in the file
    indent: int
    text: str  # without indentation and comment


def _fail(source: str, line: int, what: str) -> YamlSubsetError:
    return YamlSubsetError(f"{source}:{line}: {what}")


def _strip_comment(text: str) -> str:
    """The line without a trailing ``# comment`` (a ``#`` inside quotes or glued to a word is kept)."""
    quote, i = None, 0
    while i < len(text):
        ch = text[i]
        if quote == "'" and text.startswith("''", i):
            i += 1  # an escaped quote inside single quotes
        elif quote == '"' and ch == "\\":
            i += 1  # an escape inside double quotes
        elif quote:
            quote = None if ch == quote else quote
        elif ch in "'\"" and (i == 0 or text[i - 1] in " \t[{,:"):
            quote = ch
        elif ch == "#" and (i == 0 or text[i - 1] in " \t"):
            return text[:i].rstrip()
        i += 1
    return text.rstrip()


def _resolve(plain: str, source: str, line: int) -> Any:
    """A plain scalar's value by PyYAML's safe resolver."""
    if plain in _NULL:
        return None
    if plain in _TRUE:
        return True
    if plain in _FALSE:
        return False
    if _INT_DEC.match(plain):
        return int(plain.replace("_", ""))
    if _INT_OTHER.match(plain):
        digits = plain.replace("_", "")
        sign = -1 if digits.startswith("-") else 1
        digits = digits.lstrip("+-")
        base = 2 if digits[1:2] == "b" else 16 if digits[1:2] == "x" else 8
        return sign * int(digits[2:] if base != 8 else digits, base)
    if _FLOAT.match(plain):
        low = plain.lower().replace("_", "")
        if low.endswith("inf"):
            return float("-inf") if low.startswith("-") else float("inf")
        return float("nan") if low.endswith("nan") else float(low)
    if _SEXAGESIMAL.match(plain) or _TIMESTAMP.match(plain):
        raise _fail(
            source, line, f"{plain!r}: sexagesimal numbers and dates are outside the supported subset"
        )
    if plain[0] in "&*!|>%@`":
        raise _fail(
            source,
            line,
            f"{plain!r}: anchors, aliases, tags, block scalars and directives are outside the supported "
            "subset (install PyYAML to read this file)",
        )
    return plain


class _Reader:
    def __init__(self, text: str, source: str) -> None:
        self.source = source
        self.lines: List[_Line] = []
        for number, raw in enumerate(text.splitlines(), start=1):
            body = raw.lstrip(" ")
            if body.startswith("\t"):
                raise _fail(source, number, "tab in indentation; YAML indents with spaces")
            text_ = _strip_comment(body)
            if not text_ or (not self.lines and text_ == "---"):
                continue
            if text_ == "?" or text_.startswith("? "):
                raise _fail(source, number, "complex keys ('? key') are outside the supported subset")
            if text_ in ("---", "..."):
                if text_ == "..." or any(_strip_comment(r.lstrip(" ")) for r in text.splitlines()[number:]):
                    if text_ == "---":
                        raise _fail(source, number, "a second document; expected one")
                break
            self.lines.append(_Line(number, len(raw) - len(body), text_))

    def fail(self, i: int, what: str) -> YamlSubsetError:
        line = self.lines[min(i, len(self.lines) - 1)].number if self.lines else 1
        return _fail(self.source, line, what)

    # ------------------------------------------------------------------------------------- blocks
    def document(self) -> Any:
        if not self.lines:
            return None
        value, i = self.block(0, self.lines[0].indent)
        if i < len(self.lines):
            raise self.fail(i, f"unexpected {self.lines[i].text!r} (indentation?)")
        return value

    def block(self, i: int, indent: int) -> Tuple[Any, int]:
        if _is_item(self.lines[i].text):
            return self.sequence(i, indent)
        if _key_split(self.lines[i].text) is not None:
            return self.mapping(i, indent)
        return self.inline(self.lines[i].text, i, indent - 1)

    def mapping(self, i: int, indent: int) -> Tuple[dict, int]:
        out: dict = {}
        while i < len(self.lines) and self.lines[i].indent == indent and not _is_item(self.lines[i].text):
            line = self.lines[i]
            split = _key_split(line.text)
            if split is None:
                raise self.fail(i, f"expected 'key: value', got {line.text!r}")
            key_text, rest = split
            key = self.scalar_key(key_text, i)
            if key in out:
                raise self.fail(i, f"duplicate key {key!r}")
            if rest:
                out[key], i = self.inline(rest, i, indent)
                continue
            i += 1
            if i < len(self.lines) and self.lines[i].indent > indent:
                out[key], i = self.block(i, self.lines[i].indent)
            elif i < len(self.lines) and self.lines[i].indent == indent and _is_item(self.lines[i].text):
                out[key], i = self.sequence(i, indent)  # PyYAML writes a list at its key's indent
            else:
                out[key] = None
        if i < len(self.lines) and self.lines[i].indent > indent:
            raise self.fail(i, f"unexpected indentation of {self.lines[i].text!r}")
        return out, i

    def sequence(self, i: int, indent: int) -> Tuple[list, int]:
        out: list = []
        while i < len(self.lines) and self.lines[i].indent == indent and _is_item(self.lines[i].text):
            line = self.lines[i]
            rest = line.text[1:].lstrip(" ")
            if not rest:
                i += 1
                if i < len(self.lines) and self.lines[i].indent > indent:
                    value, i = self.block(i, self.lines[i].indent)
                else:
                    value = None
            elif _key_split(rest) is not None or _is_item(rest):
                # "- key: value" opens a mapping (or "- - x" a list) at the column of its first key
                column = indent + len(line.text) - len(rest)
                self.lines[i] = _Line(line.number, column, rest)
                value, i = self.block(i, column)
            else:
                value, i = self.inline(rest, i, indent)
            out.append(value)
        if i < len(self.lines) and self.lines[i].indent > indent:
            raise self.fail(i, f"unexpected indentation of {self.lines[i].text!r}")
        return out, i

    def scalar_key(self, text: str, i: int) -> Any:
        if text[0] in "[{?":
            raise self.fail(i, f"complex key {text!r} is outside the supported subset")
        value, end = _Flow(text, self, i).scalar(0, in_flow=False)
        if end != len(text):
            raise self.fail(i, f"malformed key {text!r}")
        return value

    # ------------------------------------------------------------------------------------- inline
    def continuation(self, i: int, parent_indent: int) -> int:
        """Index after the lines that continue line ``i`` (more indented than its parent)."""
        j = i + 1
        while j < len(self.lines) and self.lines[j].indent > parent_indent:
            j += 1
        return j

    def inline(self, text: str, i: int, parent_indent: int) -> Tuple[Any, int]:
        """The value that starts with ``text`` on line ``i`` (continued on deeper lines)."""
        if text[0] in "|>":
            raise self.fail(i, "block scalars (| or >) are outside the supported subset")
        end = self.continuation(i, parent_indent)
        parts = [text] + [self.lines[j].text for j in range(i + 1, end)]
        if text[0] in "[{\"'":
            flow = _Flow("\n".join(parts), self, i)
            value, pos = flow.value(0, in_flow=False)
            pos = flow.skip_space(pos)
            if pos != len(flow.text):
                raise flow.fail(pos, f"unexpected {flow.text[pos : pos + 20]!r} after the value")
            return value, end
        for j in range(i + 1, end):
            if _key_split(self.lines[j].text) is not None or _is_item(self.lines[j].text):
                raise self.fail(j, f"unexpected {self.lines[j].text!r} inside a plain scalar (indentation?)")
        plain = " ".join(p.strip() for p in parts)
        if ": " in plain or plain.endswith(":"):
            raise self.fail(i, f"mapping values are not allowed here: {plain[:40]!r}")
        return _resolve(plain, self.source, self.lines[i].number), end


class _Flow:
    """Flow collections and quoted scalars over one (joined) string."""

    def __init__(self, text: str, reader: _Reader, i: int) -> None:
        self.text, self.reader, self.i = text, reader, i

    def fail(self, pos: int, what: str) -> YamlSubsetError:
        # the joined text spans lines i, i+1, ...: count the line breaks before pos
        line = self.i + self.text[:pos].count("\n")
        return self.reader.fail(line, what)

    def skip_space(self, pos: int) -> int:
        while pos < len(self.text) and self.text[pos] in " \t\n":
            pos += 1
        return pos

    def value(self, pos: int, in_flow: bool) -> Tuple[Any, int]:
        pos = self.skip_space(pos)
        if pos >= len(self.text):
            raise self.fail(pos, "unexpected end of a flow collection; expected a value")
        ch = self.text[pos]
        if ch == "[":
            return self.collection(pos, "]")
        if ch == "{":
            return self.collection(pos, "}")
        return self.scalar(pos, in_flow)

    def collection(self, pos: int, close: str) -> Tuple[Any, int]:
        out: Any = [] if close == "]" else {}
        pos += 1
        while True:
            pos = self.skip_space(pos)
            if pos >= len(self.text):
                raise self.fail(pos, f"flow collection not closed; expected {close!r}")
            if self.text[pos] == close:
                return out, pos + 1
            if close == "]":
                item, pos = self.value(pos, in_flow=True)
                out.append(item)
            else:
                key, pos = self.value(pos, in_flow=True)
                pos = self.skip_space(pos)
                if pos < len(self.text) and self.text[pos] == ":":
                    item, pos = self.value(pos + 1, in_flow=True)
                else:
                    item = None
                if isinstance(key, (list, dict)):
                    raise self.fail(pos, "complex keys are outside the supported subset")
                if key in out:
                    raise self.fail(pos, f"duplicate key {key!r}")
                out[key] = item
            pos = self.skip_space(pos)
            if pos < len(self.text) and self.text[pos] == ",":
                pos += 1
            elif pos >= len(self.text) or self.text[pos] != close:
                got = self.text[pos : pos + 20] if pos < len(self.text) else "the end"
                raise self.fail(pos, f"expected ',' or {close!r} in a flow collection, got {got!r}")

    def scalar(self, pos: int, in_flow: bool) -> Tuple[Any, int]:
        ch = self.text[pos]
        if ch == "'":
            out, pos = [], pos + 1
            while True:
                end = self.text.find("'", pos)
                if end < 0:
                    raise self.fail(pos, "single-quoted scalar not closed")
                out.append(_fold(self.text[pos:end]))
                if self.text[end + 1 : end + 2] == "'":
                    out.append("'")
                    pos = end + 2
                    continue
                return "".join(out), end + 1
        if ch == '"':
            out, pos = [], pos + 1
            while pos < len(self.text):
                c = self.text[pos]
                if c == '"':
                    return "".join(out), pos + 1
                if c == "\n":  # a line break inside the quotes folds to one space
                    while out and out[-1] == " ":
                        out.pop()
                    out.append(" ")
                    pos = self.skip_space(pos + 1)
                    continue
                if c == "\\":
                    nxt = self.text[pos + 1 : pos + 2]
                    if nxt == "\n":  # an escaped line break joins the lines without a space
                        pos = self.skip_space(pos + 2)
                        continue
                    if nxt in _ESCAPES:
                        out.append(_ESCAPES[nxt])
                        pos += 2
                        continue
                    width = {"x": 2, "u": 4, "U": 8}.get(nxt)
                    digits = self.text[pos + 2 : pos + 2 + width] if width else ""
                    if not width or not re.fullmatch(r"[0-9a-fA-F]+", digits) or len(digits) != width:
                        raise self.fail(
                            pos, f"unknown escape {self.text[pos : pos + 2]!r} in a double-quoted scalar"
                        )
                    out.append(chr(int(digits, 16)))
                    pos += 2 + width
                    continue
                out.append(c)
                pos += 1
            raise self.fail(pos, "double-quoted scalar not closed")
        stop = pos
        while stop < len(self.text):
            c = self.text[stop]
            if in_flow and c in ",[]{}":
                break
            if c == ":" and (stop + 1 == len(self.text) or self.text[stop + 1] in " ,[]{}" or not in_flow):
                if in_flow or stop + 1 == len(self.text) or self.text[stop + 1] == " ":
                    break
            stop += 1
        plain = " ".join(part.strip() for part in self.text[pos:stop].split("\n")).strip()
        if in_flow and not plain and stop < len(self.text) and self.text[stop] in "[]{}":
            raise self.fail(stop, f"unexpected {self.text[stop]!r} in a flow collection")
        return _resolve(plain, self.reader.source, self.reader.lines[self.i].number), stop


def _fold(text: str) -> str:
    """A single-quoted scalar continued over lines: each line break becomes one space."""
    return re.sub(r"[ \t]*\n[ \t]*", " ", text)


def _is_item(text: str) -> bool:
    return text == "-" or text.startswith("- ")


def _key_split(text: str) -> Tuple[str, str] | None:
    """``(key, rest)`` for ``key: rest`` / ``key:`` outside quotes and brackets, else None."""
    quote, depth = None, 0
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = None
            continue
        if ch in "'\"" and i == 0:
            quote = ch
        elif ch in "[{":
            if i == 0:
                return None  # a flow collection, not a key
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == ":" and depth == 0 and (i + 1 == len(text) or text[i + 1] == " "):
            key = text[:i].rstrip()
            return (key, text[i + 1 :].strip()) if key else None
    return None


def loads(text: str, source: str = "<string>") -> Any:
    """The value of one YAML document in the supported subset; :class:`YamlSubsetError` otherwise."""
    return _Reader(text, source).document()


def read_yaml_file(path: str | Path, force_subset: bool = False) -> Any:
    """A YAML file's value: PyYAML's ``safe_load`` when PyYAML is importable, else :func:`loads`.

    Errors name the file (and with this reader the line) and say what is wrong.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read as text ({e})") from None
    if not force_subset:
        try:
            import yaml
        except ImportError:
            pass
        else:
            try:
                return yaml.safe_load(text)
            except yaml.YAMLError as e:
                raise ValueError(f"{path}: not valid YAML ({e})") from None
    return loads(text, str(path))
