"""CCSDS space packets (CCSDS 133.0-B): fixed-length telemetry packets decoded with ccsdspy and the
packet definition the mapping names (`[ccsds] definition`, ccsdspy's CSV: name, data_type, bit_length;
`apid` to take one APID's packets from a mixed stream).

The stream's framing is checked before anything is decoded: each packet's primary header must declare
the definition's length, and the file must end on a packet's end. A packet that does not (a cut file,
a corrupt length, another packet type) is an error naming its number and byte offset: a length field
read wrongly would shift every packet after it, and no value decoded past it could be trusted.
"""

from __future__ import annotations

import io
import logging
from pathlib import Path

import numpy as np

from nutmon.schemas.errors import InputFileError
from nutmon.service.ingest.mapping import Mapping

__all__ = ["PRIMARY_HEADER", "read_packets"]

PRIMARY_HEADER = 6  # bytes


def read_packets(path: Path, mapping: Mapping):  # -> pyarrow.Table
    """The definition's fields of every packet (of the mapping's APID) as a pyarrow Table."""
    import pyarrow as pa

    if mapping.ccsds_definition is None:
        raise InputFileError(["a CCSDS packet file needs [ccsds] definition in the mapping"], str(path))
    logging.getLogger("ccsdspy").setLevel(logging.WARNING)  # its version banner is not ours to print
    import ccsdspy

    try:
        definition = ccsdspy.FixedLength.from_file(mapping.ccsds_definition)
    except (OSError, ValueError, KeyError) as exc:
        raise InputFileError(
            [f"{mapping.ccsds_definition}: not a packet definition: {exc}"], str(path)
        ) from None
    bits = sum(f._bit_length for f in definition._fields)  # ccsdspy keeps the lengths so
    if bits % 8:
        raise InputFileError([f"{mapping.ccsds_definition}: {bits} bits is not whole bytes"], str(path))
    size = PRIMARY_HEADER + bits // 8
    data = path.read_bytes()
    if not data:
        raise InputFileError(["empty: no packets"], str(path))
    selected = _frame(data, size, mapping.ccsds_apid, str(path))
    if not selected:
        raise InputFileError([f"no packet of APID {mapping.ccsds_apid}"], str(path))
    fields = definition.load(io.BytesIO(b"".join(selected)))
    # ccsdspy gives big-endian arrays, which Arrow does not take: native byte order
    native = {name: np.asarray(v).astype(np.asarray(v).dtype.newbyteorder("=")) for name, v in fields.items()}
    return pa.table(native)


def _frame(data: bytes, size: int, apid: int | None, source: str) -> list[bytes]:
    """The packets of a stream (of one APID if given), each checked: its declared length the
    definition's, none cut at the end of the file."""
    out, pos, n, seen = [], 0, 0, set()
    view = memoryview(data)
    while pos < len(data):
        if len(data) - pos < PRIMARY_HEADER:
            raise InputFileError(
                [f"packet {n + 1} at byte {pos}: cut ({len(data) - pos} bytes, not a header)"], source
            )
        head = bytes(view[pos : pos + PRIMARY_HEADER])
        declared = PRIMARY_HEADER + int.from_bytes(head[4:6], "big") + 1
        packet_apid = int.from_bytes(head[0:2], "big") & 0x7FF
        if head[0] >> 5:
            raise InputFileError(
                [f"packet {n + 1} at byte {pos}: version {head[0] >> 5}, not a CCSDS space packet (0)"],
                source,
            )
        if apid is None or packet_apid == apid:
            if declared != size:
                wrong = f"packet {n + 1} at byte {pos} (APID {packet_apid}) declares {declared} bytes"
                raise InputFileError([f"{wrong}; the definition's packets have {size}"], source)
            seen.add(packet_apid)
            if apid is None and len(seen) > 1:
                raise InputFileError(
                    [f"packet {n + 1} at byte {pos}: APID {packet_apid} after {min(seen - {packet_apid})}; "
                     "name one in [ccsds] apid"], source,
                )  # fmt: skip
        if pos + declared > len(data):
            raise InputFileError(
                [f"packet {n + 1} at byte {pos}: cut ({len(data) - pos} of {declared} bytes)"], source
            )
        if apid is None or packet_apid == apid:
            out.append(bytes(view[pos : pos + declared]))
        pos += declared
        n += 1
    return out
