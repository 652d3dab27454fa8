"""Reading the text files users hand in (scenarios, spacecraft files, lists of times,
Earth-orientation tables, AEMs, a solution's summary): bytes that are not UTF-8 are an error
naming the file and the line, not a decoding traceback."""

from __future__ import annotations

from pathlib import Path

from attrecon.errors import AttreconError


def read_text(path: str | Path) -> str:
    """The file's text (UTF-8)."""
    data = Path(path).read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise AttreconError(
            f"{path} is not UTF-8 text: byte 0x{data[exc.start]:02x} on line {line} cannot be read"
        ) from exc
