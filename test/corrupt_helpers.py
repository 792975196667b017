"""Corrupting bags on purpose: a message record of an mcap file broken in a known way.

The bags written by the tests (rosbags' writer: uncompressed chunks, no chunk CRC) are
parsed here record by record, so a test can break message k and know what a reader
must make of it, whatever bytes the bag holds.
"""

from __future__ import annotations

import struct
from pathlib import Path

MAGIC = b'\x89MCAP0\r\n'
CHUNK, MESSAGE, FOOTER = 0x06, 0x05, 0x02


def message_offsets(mcap: Path) -> list[int]:
    """File offsets of the message records (their opcode byte) in the uncompressed
    chunks of ``mcap``, in file order."""
    data = mcap.read_bytes()
    assert data[:8] == MAGIC, f'{mcap} is not an mcap file'
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, length = data[pos], struct.unpack_from('<Q', data, pos + 1)[0]
        if op == FOOTER:
            break
        if op == CHUNK:
            body = pos + 9
            clen = struct.unpack_from('<I', data, body + 28)[0]
            compression = data[body + 32:body + 32 + clen]
            assert compression == b'', f'{mcap}: compressed chunk ({compression!r})'
            start = body + 32 + clen + 8
            end = pos + 9 + length
            rec = start
            while rec < end:
                rop, rlen = data[rec], struct.unpack_from('<Q', data, rec + 1)[0]
                if rop == MESSAGE:
                    out.append(rec)
                rec += 9 + rlen
        pos += 9 + length
    return out


def break_message(mcap: Path, k: int, how: str) -> None:
    """Break the ``k``-th message record of ``mcap`` in place.

    ``how``: 'overflow' (an unknown record of length 2^64 - 16: skipping it overflows a
    seek, rosbags raises OverflowError), 'vanish' (an unknown record of the same
    length: rosbags skips it without a word), 'stamp' (its log time 10^18 ns later).
    """
    data = bytearray(mcap.read_bytes())
    pos = message_offsets(mcap)[k]
    if how == 'overflow':
        data[pos] = 0x7F
        struct.pack_into('<Q', data, pos + 1, 2**64 - 16)
    elif how == 'vanish':
        data[pos] = 0x7F
    elif how == 'stamp':
        (log_time,) = struct.unpack_from('<Q', data, pos + 9 + 6)
        struct.pack_into('<Q', data, pos + 9 + 6, log_time + 10**18)
    else:
        raise ValueError(f'unknown way to break a message {how!r}')
    mcap.write_bytes(bytes(data))


def chunk_of(mcap: Path, k: int) -> int:
    """The index of the chunk holding message record ``k`` (in file order)."""
    data = mcap.read_bytes()
    target = message_offsets(mcap)[k]
    chunk, pos = -1, 8
    while pos + 9 <= len(data) and pos <= target:
        op, length = data[pos], struct.unpack_from('<Q', data, pos + 1)[0]
        if op == CHUNK:
            chunk += 1
        pos += 9 + length
    return chunk


def chunked_bag(path: Path, packets: int = 300, payload: int = 8192, storage: str = 'mcap'):
    """A bag of ``packets`` EVT3-typed event packets (random payloads of ``payload``
    bytes, 1 ms apart) and a String: with the defaults, 2.4 MB in three mcap chunks of
    1 MiB (rosbags' chunk size), so that a reader gets through one chunk before it meets
    a broken one. Returns the bag folder."""
    import numpy as np
    from ros_helpers import BAG_T0, EVENTS, SCENARIO, event_packet, string_msg, write_bag

    rng = np.random.default_rng(3)
    msgs = [(SCENARIO, BAG_T0, string_msg('chunked'))]
    msgs += [(EVENTS, BAG_T0 + (k + 1) * 1_000_000,
              event_packet(BAG_T0 + k * 1_000_000, k, rng.bytes(payload)))
             for k in range(packets)]
    topics = {EVENTS: ('event_camera_msgs/msg/EventPacket', 'best_effort'),
              SCENARIO: ('std_msgs/msg/String', 'reliable')}
    return write_bag(path, topics, msgs, storage=storage)
