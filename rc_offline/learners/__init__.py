"""Pretrained offline learners: the source side of a transfer, learned once per dataset.

- :mod:`.folder`: a learner as a folder a user can share (``model.safetensors``,
  ``config.json``, a ``README.md`` model card), written whole or not at all, checked when
  read (a damaged file or a layout that does not fit the target is refused in one line);
- :mod:`.hub`: learners to and from the Hugging Face Hub (model repos).

A learner is made by ``rc-offline pretrain`` (:mod:`rc_offline.transfer.pretrain`: the run
loop with no target world, on the dataset alone).

A transfer starts from a learner with ``--init LEARNER`` (``init:`` in recipes):
:class:`~rc_offline.transfer.single.TransferRun` loads its actor, critics, temperature and
observation statistics and spends its updates on the target side.
"""
