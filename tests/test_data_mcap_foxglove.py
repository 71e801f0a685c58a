"""The MCAP export's Foxglove channels (protobuf well-known schemas): frame transforms of
every body from forward kinematics and a scene entity for the goal, read back with the mcap
library and decoded with the schemas the file itself carries."""

from __future__ import annotations

import numpy as np
import pytest
from google.protobuf import descriptor_pool, message_factory
from google.protobuf.descriptor_pb2 import FileDescriptorSet

from rc_offline.cli import main
from rc_offline.data.buffer import load_dataset
from rc_offline.data.mcap_io import export_mcap


def _decoders(summary) -> dict[str, type]:
    """Message classes built from the schemas in the file (as Foxglove does), by topic."""
    out = {}
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        if schema.encoding != "protobuf":
            continue
        pool = descriptor_pool.DescriptorPool()
        for f in FileDescriptorSet.FromString(schema.data).file:
            pool.Add(f)
        out[channel.topic] = message_factory.GetMessageClass(
            pool.FindMessageTypeByName(schema.name))
    return out


def test_foxglove_channels_replay_the_arm(small_dataset, tmp_path):
    from mcap.reader import make_reader

    out = export_mcap(small_dataset, tmp_path / "run.mcap")
    buf = load_dataset(small_dataset)
    obs = buf.observation.numpy()
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        decoders = _decoders(summary)
        assert {summary.schemas[c.schema_id].name for c in summary.channels.values()
                if c.topic in decoders} == {"foxglove.FrameTransforms", "foxglove.SceneUpdate"}
        tfs, scenes = [], []
        for _, channel, m in reader.iter_messages(topics=list(decoders)):
            msg = decoders[channel.topic].FromString(m.data)
            (tfs if channel.topic.endswith("transforms") else scenes).append((m.log_time, msg))
    assert len(tfs) == len(obs) == 300
    assert np.array_equal([t for t, _ in tfs], np.arange(300) * 20_000_000)
    for i in (0, 50, 123, 299):
        frames = {tf.child_frame_id: tf for tf in tfs[i][1].transforms}
        assert set(frames) == {"body0", "body1", "fingertip", "target"}
        assert {tf.parent_frame_id for tf in frames.values()} == {"world"}
        tip, goal = (np.array([frames[k].translation.x, frames[k].translation.y])
                     for k in ("fingertip", "target"))
        np.testing.assert_allclose(goal, obs[i, 4:6], atol=1e-6)
        # the observation's fingertip - goal; exact at an episode's start, within the last
        # RK4 stage's offset (the one Reacher-v5 observes) elsewhere
        atol = 1e-6 if i % 50 == 0 else 5e-3
        np.testing.assert_allclose(tip - goal, obs[i, 8:10], atol=atol)
        q0 = np.arctan2(obs[i, 2], obs[i, 0])  # body0 turns about z by q0
        rot = frames["body0"].rotation
        assert rot.w == pytest.approx(np.cos(q0 / 2), abs=1e-6)
        assert rot.z == pytest.approx(np.sin(q0 / 2), abs=1e-6)
    # the links once, then the goal entity at each episode's start, where the goal is
    links, goals = scenes[0][1], scenes[1:]
    assert [e.id for e in links.entities] == ["link-body0", "link-body1"]
    assert all(e.frame_locked for e in links.entities)
    assert len(goals) == 6
    for k, (t, msg) in enumerate(goals):
        (entity,) = msg.entities
        assert entity.id == "goal" and t == k * 50 * 20_000_000
        pos = entity.spheres[0].pose.position
        np.testing.assert_allclose([pos.x, pos.y], obs[k * 50, 4:6], atol=1e-6)
        assert entity.cylinders[0].size.x == pytest.approx(2 * 0.02)  # success radius


def test_import_ignores_the_foxglove_channels_and_round_trips(small_dataset, tmp_path):
    export_mcap(small_dataset, tmp_path / "run.mcap")
    assert main(["import", str(tmp_path / "run.mcap"), "--out", str(tmp_path / "back")]) == 0
    a, b = load_dataset(small_dataset), load_dataset(tmp_path / "back")
    for name in ("observation", "action", "next_observation", "reward", "done", "truncated"):
        assert np.array_equal(getattr(a, name).numpy(), getattr(b, name).numpy()), name


def test_log_without_the_cards_is_one_line_and_writes_nothing(small_dataset, tmp_path, capsys):
    from mcap.reader import make_reader
    from mcap.writer import Writer

    export_mcap(small_dataset, tmp_path / "run.mcap")
    stripped = tmp_path / "no-cards.mcap"  # every channel and message, no metadata record
    with open(tmp_path / "run.mcap", "rb") as f, open(stripped, "wb") as g:
        reader, writer = make_reader(f), Writer(g)
        writer.start()
        summary = reader.get_summary()
        sids = {k: writer.register_schema(s.name, s.encoding, s.data)
                for k, s in summary.schemas.items()}
        cids = {k: writer.register_channel(c.topic, c.message_encoding, sids[c.schema_id])
                for k, c in summary.channels.items()}
        for _, channel, m in reader.iter_messages():
            writer.add_message(cids[channel.id], m.log_time, m.data, m.publish_time)
        writer.finish()
    assert main(["import", str(stripped), "--out", str(tmp_path / "back")]) == 2
    err = capsys.readouterr().err
    assert "no 'rc_offline' metadata record (robot/task cards)" in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["no-cards.mcap", "run.mcap"]
