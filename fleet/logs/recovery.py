"""Reading an MCAP file up to its last complete record: the truncation recovery both of the project's
MCAP readers use (``fleet.logs.reader.read_mcap`` for session logs and any MCAP file,
``lci.log.read_log`` for an LCI's demonstration log).

A file whose writer was killed has no footer, and its last record (a chunk) may be cut anywhere: every
record before that one is read, and the file is marked truncated with the error that stopped the
reading. Nothing here knows what the records mean.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Chunk, Footer, McapRecord
from mcap.stream_reader import StreamReader, breakup_chunk

# what reading a cut (or damaged) file raises, and what a reader's own handling of a record may raise
# to say it cannot use it (a message on an unknown channel, a record that does not validate)
CUT = (McapError, EOFError, ValueError, OSError, struct.error, KeyError)


@dataclass
class Recovered:
    """How far a file was read."""

    chunks: int = 0  # complete chunks read
    truncated: bool = False
    error: str = ""  # what stopped the reading ("no footer" if nothing did)
    bytes_read: int = 0  # up to the end of the last complete record; the whole file once its footer is read
    bytes_total: int = 0


def read_complete(path: str | Path, take: Callable[[McapRecord], None]) -> Recovered:
    """Give ``take`` every record of the file at ``path`` in order (a chunk's records, not the chunk),
    up to the last complete one. ``take`` raising one of ``CUT`` ends the reading as a cut file does
    (the records it took before stay taken)."""
    p = Path(path)
    out = Recovered(bytes_total=p.stat().st_size)
    footer = False
    with open(p, "rb") as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=True)
        try:
            for rec in reader.records:
                if isinstance(rec, Chunk):
                    inner = breakup_chunk(rec)
                    out.chunks += 1
                else:
                    inner = [rec]
                for r in inner:
                    take(r)
                out.bytes_read = f.tell()
                if isinstance(rec, Footer):
                    footer = True
        except CUT as exc:
            out.truncated = True
            out.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        if not footer and not out.truncated:
            out.truncated, out.error = True, "no footer"
        if footer:
            out.bytes_read = out.bytes_total
    return out
