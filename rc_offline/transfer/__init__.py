"""Transfer runs: Algorithms 1-3 composed from the layers below, and their run directories.

``config.py`` (``TransferConfig``: every field a flag, in titled groups), ``budget.py`` (the
only door to the target world: it counts and enforces ``target_budget``), ``sources.py``
(source datasets as tensors) and ``online.py`` (the online source simulator), ``loop.py``
(the ``Run`` interface and ``RunLoop``), ``seeds.py`` (K seeds stepped together),
``threads.py`` (torch threads against the machine's load), ``single.py`` (Algorithm 1,
``TransferRun``, and the parts every algorithm builds its learners from), ``cotrain.py``
(Algorithm 2), ``multi.py`` (Algorithm 3), ``model_rollouts.py`` (the model mode),
``exploration.py`` (adaptive theta), ``rundir.py`` (run directories, safetensors
checkpoints, the policy of a run, the final video), ``replay.py`` (a run's buffer as a
dataset), ``plots.py``, ``commands.py``.

A run of Algorithm 1: source datasets load as tensors; SAC's observation scaler comes from
source statistics (relabelled goals included); the budget is spread evenly over the updates
as steps in the target world; the classifiers update on balanced source/target batches;
source batches are relabelled into the target goal region (by default turned about the base
joint, so BC still applies) and get ``r~ = r_src + w_dyn alpha dr_dyn + w_task dr_task``; SAC
updates on the mix; evaluations on fixed seeds (never buffered, never budgeted) go to
``metrics.csv``; checkpoints are atomic, in ``runs/NAME.partial/`` until the run finishes and
is renamed ``runs/NAME/``. With dynamics compensation the run ends with
``diagnostics.json``; with ``--compensation model`` a target dynamics model's rollouts join
each batch and the run ends with ``model_diagnostics.json``.

``transfer --baseline target`` on a source world is SAC trained there, every step in its
target buffer; ``--stop-score S`` ends it at a D4RL-style ``medium`` policy, which
``collect --policy run-stochastic:RUN`` rolls out, and ``export-replay RUN`` writes its
buffer back as episodes (``medium-replay``).
"""
