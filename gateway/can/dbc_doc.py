"""The protocol tables of ``docs/gateway.md``, generated from ``gateway/ema.dbc``.

Run ``python -m gateway.can.dbc_doc --write docs/gateway.md`` after changing the DBC: it replaces
the text between the two marker lines of the document. A test checks the document is current.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from contract.atomic import write_atomic
from gateway.can.protocol import BROADCAST_KINDS, PAYLOADS, Protocol

__all__ = ["BEGIN", "END", "protocol_tables", "replace_tables"]

BEGIN = "<!-- protocol tables: generated from gateway/ema.dbc by python -m gateway.can.dbc_doc -->"
END = "<!-- end of the generated tables -->"


def _num(x: float | None) -> str:
    if x is None:
        return ""
    return f"{x:.10g}"


def _comment(obj: object) -> str:
    c = getattr(obj, "comment", None)
    return (c or "").replace("|", "/").replace("\n", " ")


def protocol_tables(proto: Protocol) -> str:
    """Markdown: one overview table of the messages, then one table of signals per message."""
    lines = ["| message | id | sender | cycle | what |", "|---|---|---|---|---|"]
    for cls in PAYLOADS:
        msg = proto.message(cls.KIND, None if cls.KIND in BROADCAST_KINDS else 0)
        ids = f"0x{msg.frame_id:03X}" if cls.KIND in BROADCAST_KINDS else f"0x{msg.frame_id:03X} + node"
        sender = msg.senders[0] if msg.senders else ""
        sender = "node" if sender.startswith("Node") else sender.lower()
        cycle = getattr(msg, "cycle_time", None)
        cycle_text = f"{cycle} ms" if cycle else "on event"
        lines.append(f"| {cls.KIND} | {ids} | {sender} | {cycle_text} | {_comment(msg)} |")
    for cls in PAYLOADS:
        msg = proto.message(cls.KIND, None if cls.KIND in BROADCAST_KINDS else 0)
        lines += ["", f"**{cls.KIND}** (8 bytes, little-endian)", ""]
        lines += ["| signal | bits | type | step | range | unit | meaning |", "|---|---|---|---|---|---|---|"]
        for s in msg.signals:
            kind = "signed" if s.is_signed else "unsigned"
            bits = f"{s.start}-{s.start + s.length - 1}"
            rng = f"{_num(s.minimum)} to {_num(s.maximum)}"
            meaning = _comment(s)
            if s.choices:
                meaning += " " + ", ".join(f"{int(k)} {v}" for k, v in s.choices.items())
            unit = s.unit or ""
            lines.append(f"| {s.name} | {bits} | {kind} | {_num(s.scale)} | {rng} | {unit} | {meaning} |")
    return "\n".join(lines) + "\n"


def replace_tables(document: str, tables: str) -> str:
    """The document with the text between the markers replaced by ``tables``.

    Raises
    ------
    ValueError
        If the markers are missing.
    """
    try:
        head, rest = document.split(BEGIN + "\n", 1)
        _, tail = rest.split(END, 1)
    except ValueError:
        raise ValueError("the document lacks the protocol-table markers") from None
    return f"{head}{BEGIN}\n\n{tables}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    """Print the tables, or write them into a document between its markers."""
    ap = argparse.ArgumentParser(description="protocol tables from gateway/ema.dbc")
    ap.add_argument("--write", metavar="DOC", help="replace the tables in DOC (e.g. docs/gateway.md)")
    args = ap.parse_args(argv)
    tables = protocol_tables(Protocol.load())
    if args.write is None:
        sys.stdout.write(tables)
        return 0
    path = Path(args.write)
    write_atomic(path, replace_tables(path.read_text(encoding="utf-8"), tables))
    return 0


if __name__ == "__main__":
    sys.exit(main())
