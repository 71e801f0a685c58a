"""MuJoCo worlds generated from robot and task cards (no learning code here).

Two families stand behind one interface: what code above ``envs/`` sizes its data by
(``layout.py``: ``layout_of``) and builds, scores and ends worlds with (``family.py``:
``make_world``, ``target_reward``, ``terminated``, ``relabels_goals``).

- The reacher: MJCF from a robot card (``mjcf.py``), the Gymnasium world and the batched
  stepper (``world.py``), rewards, goals and relabelling on the shared 10-dim observation
  (``tasks.py``), behaviour policies incl. the model-based expert (``policies.py``),
  camera views replayed from recorded qpos (``render.py``).
- ``locomotion/``: Gymnasium's MuJoCo v5 robots from a base model shifted in an
  ``MjSpec`` (``model.py``), worlds stepping exactly like ``gymnasium.make(base)``
  (``world.py``), rewards from recorded signals (``rewards.py``).
- Both: rollouts to flat ``Transitions`` (``rollout.py``), the fixed evaluation set and
  the normalised score (``evaluation.py``).

``import rc_offline`` registers their Gymnasium ids (``rc_offline.envs.ids``) when Gymnasium
is imported; importing this package imports neither Gymnasium nor MuJoCo, so the CLI's
``rc-offline worlds`` lists the ids without paying for either.
"""

ENV_ID = "rc_offline/Reacher-v0"
