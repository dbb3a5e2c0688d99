"""Incremental instance segmentation over a sequence of registered scans (after Algorithm 1 of
the disaster-site paper, with a join rule robust to noisy classes; ``join_rule="paper"`` runs it
as written): :class:`InstanceMap`, :func:`instance_scores` and the scan-sequence driver behind
``crossdomain incremental``. See :mod:`crossdomain.pipelines.incremental.map` and
docs/incremental.md.
"""

from __future__ import annotations

import lazy_loader


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
