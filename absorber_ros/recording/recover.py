"""Rewrite the readable part of a damaged recording into a complete MCAP (like the `mcap recover` CLI)."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.writer import Writer

from .reader import open_recording
from .writer import PROFILE

RECOVERED_METADATA = "absorber_recovered"
"""Written by `recover` into the new file: where it came from and what was wrong with it."""


def recover(src: str | Path, dst: str | Path) -> dict[str, int]:
    """Copy every message of every completed chunk of `src` (plus schemas, channels, metadata) to `dst`.

    Returns the recovered message counts per topic. `dst` is a complete file with summary and
    statistics; the ``rosbag2`` metadata of a killed recorder is absent, the ``absorber_run``
    record (written at start) is kept.
    """
    rec = open_recording(src)
    with open(dst, "wb") as fh:
        w = Writer(fh)
        w.start(profile=rec.profile or PROFILE, library=rec.library + " (recovered by absorber_ros)")
        sids: dict[str, int] = {}
        cids: dict[str, int] = {}
        for name, t in rec.topics.items():
            if t.type not in sids:
                sids[t.type] = w.register_schema(t.type, t.schema_encoding, t.schema_text.encode())
            cids[name] = w.register_channel(name, t.message_encoding, sids[t.type], t.metadata)
        for mname, md in rec.metadata.items():
            w.add_metadata(mname, md)
        if not rec.complete:
            w.add_metadata(RECOVERED_METADATA, {"source": str(src), "problem": rec.problem or "",
                                                "recovered_counts": json.dumps(rec.counts())})
        merged = sorted(((m.log_time, name, m) for name, ms in rec.messages.items() for m in ms),
                        key=lambda x: x[0])
        for _, name, m in merged:
            w.add_message(cids[name], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
    return rec.counts()
