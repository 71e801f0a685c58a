"""Experience and its formats (no networks).

The modules import in layers: ``transitions.py`` (in-memory experience, with the per-step
reward ``signals`` where the world has them) and ``video.py`` (MP4/PNG) -> ``lerobot_io.py``
(LeRobot v3.0 features sized from the world layout, written through ``LeRobotDataset``,
atomically; it imports nothing that reads) -> ``reading.py`` (``info.json`` and parquet
columns, checked) -> ``foreign.py`` (LeRobot datasets rc-offline did not write: cards from the
caller or ``annotate``, next state from the next frame) -> ``buffer.py`` (whole columns into
torch ``TransitionBuffer`` s) -> ``hub.py``, ``minari_io.py``, ``mcap_io.py`` (with Foxglove
channels, ``foxglove.py``). ``commands.py``: collect, annotate, export, import, push, pull,
datasets.

``rc-offline collect`` rolls a behaviour policy out (``rc_offline.envs.rollout``) into
``Transitions`` and writes them with the cards, policy and seed in ``meta/rc_offline.json``.
With ``--camera top side`` the rollout also records each frame's qpos, replayed in a camera
model of its own (the simulation never sees a camera) and encoded by LeRobot's streaming
h264 encoder as ``observation.images.NAME`` features. A locomotion world's episodes end at
termination or the time limit; every step's reward signals are the ``next.signals``
feature.
"""
