"""Shared mutations for fuzzing the line-and-cell file readers (.waypoints, stream CSV): random
edits to a valid file's rows and cells, then one of several encodings and line endings."""

from __future__ import annotations

from collections.abc import Callable

from hypothesis import strategies as st

ENCODINGS = ["utf-8", "utf-16", "latin-1", "utf-8-sig", "cp1252"]


def mutate_rows(draw, lines: list[list[str]], cells: list[str], *, data_from: int,
                extra: dict[str, Callable]) -> None:
    """1-4 random edits of `lines` in place: a cell of a data row (index ≥ data_from) replaced
    by a hostile value, a column dropped or added, a line dropped or doubled, free text, or
    one of the file kind's own edits `extra[name](draw, lines, row)`."""
    ops = ["cell", "cell", "cell", "drop_col", "add_col", "drop_line", "dup_line", *extra,
           "text"]
    for _ in range(draw(st.integers(1, 4))):
        row = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(ops))
        if op == "cell" and row >= data_from and lines[row]:
            col = draw(st.integers(0, len(lines[row]) - 1))
            lines[row][col] = draw(st.sampled_from(cells) | st.text(max_size=6)
                                   | st.floats().map(repr) | st.integers().map(str))
        elif op == "drop_col" and lines[row]:
            lines[row].pop(draw(st.integers(0, len(lines[row]) - 1)))
        elif op == "add_col":
            lines[row].append(draw(st.sampled_from(cells)))
        elif op == "drop_line" and len(lines) > 1:
            lines.pop(row)
        elif op == "dup_line":
            lines.insert(row, list(lines[row]))
        elif op in extra:
            extra[op](draw, lines, row)
        elif op == "text":
            lines[row] = [draw(st.text(max_size=30))]


def encoded(draw, lines: list[list[str]], sep: str) -> bytes:
    """The rows joined by `sep`, a drawn line ending after the last, in a drawn encoding."""
    body = "\n".join(sep.join(cols) for cols in lines) + draw(st.sampled_from(["\n", "",
                                                                                "\r\n"]))
    return body.encode(draw(st.sampled_from(ENCODINGS)), errors="replace")
