"""MCAP export/import: readable by the mcap reader, and an exact round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from rc_offline.data.buffer import load_dataset
from rc_offline.data.mcap_io import export_mcap, import_mcap
from rc_offline.errors import RcOfflineError

TOPICS = ["action", "episode", "goal", "next_state", "reward", "state"]


def test_export_is_readable_by_mcap_reader(small_dataset, tmp_path):
    from mcap.reader import make_reader

    out = export_mcap(small_dataset, tmp_path / "run.mcap")
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        fox = {"/rc_offline/transforms", "/rc_offline/scene"}  # tests/test_data_mcap_foxglove.py
        assert sorted(set(topics) - fox) == [f"/rc_offline/{t}" for t in TOPICS]
        for c in (c for c in topics.values() if c.topic not in fox):
            assert c.message_encoding == "json"
            assert summary.schemas[c.schema_id].encoding == "jsonschema"
        counts = {summary.channels[k].topic: v
                  for k, v in summary.statistics.channel_message_counts.items()}
        assert counts["/rc_offline/state"] == 300 and counts["/rc_offline/episode"] == 12
        assert counts["/rc_offline/goal"] == 6  # one goal per episode
        (meta,) = [m for m in reader.iter_metadata() if m.name == "rc_offline"]
        assert json.loads(meta.metadata["rc_offline.json"])["robot"]["name"] == "arm1"
        states = [(m.log_time, json.loads(m.data)) for _, _, m in
                  reader.iter_messages(topics=["/rc_offline/state"])]
    times = np.array([t for t, _ in states])
    # log times: dataset timestamps laid end to end at 50 Hz
    np.testing.assert_array_equal(times, np.arange(300) * 20_000_000)
    assert states[51][1]["episode_index"] == 1 and states[51][1]["frame_index"] == 1
    assert states[51][1]["timestamp"] == pytest.approx(0.02)


def test_round_trip_is_exact(small_dataset, tmp_path):
    mcap = export_mcap(small_dataset, tmp_path / "run.mcap")
    back = import_mcap(mcap, tmp_path / "back")
    a, b = load_dataset(small_dataset), load_dataset(back)
    for name in a._TENSORS:
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    ma, mb = a.sources[0].metadata, b.sources[0].metadata
    assert ma == mb  # cards, policy, seed, version, return stats
    assert json.loads((small_dataset / "meta/stats.json").read_text()) == \
        json.loads((back / "meta/stats.json").read_text())


def test_export_refuses_existing_file(small_dataset, tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"")
    with pytest.raises(RcOfflineError, match="already exists"):
        export_mcap(small_dataset, tmp_path / "x.mcap")


def test_import_rejects_foreign_or_broken_files(tmp_path):
    from mcap.writer import Writer

    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(name="x", encoding="jsonschema", data=b"{}")
        ch = w.register_channel(topic="/joint_states", message_encoding="json", schema_id=sid)
        w.add_message(ch, log_time=0, publish_time=0, data=b"{}")
        w.finish()
    with pytest.raises(RcOfflineError, match="no 'rc_offline' metadata record"):
        import_mcap(foreign, tmp_path / "out")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(RcOfflineError, match="not a readable rc-offline MCAP"):
        import_mcap(tmp_path / "junk.mcap", tmp_path / "out")
    assert not (tmp_path / "out").exists()
