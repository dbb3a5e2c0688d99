"""3D refinement: neighbourhood graphs, PCA features, region growing, filtering, CRF, merging.

The bridge paper's fine segmentation (Martens, Blut, Blankenbach, section 3.3) and the
depth-camera paper's post-processing, as kernels on arrays. Names load on first use (numba
compiles on first call), so ``import crossdomain.refine`` is cheap.

>>> import numpy as np
>>> from crossdomain.refine import knn_graph, compute_features, region_growing
>>> xyz = np.stack(np.meshgrid(np.arange(8.0), np.arange(8.0), [0.0]), -1).reshape(-1, 3)
>>> graph = knn_graph(xyz, k=9)
>>> features = compute_features(xyz, graph=graph)
>>> ids = region_growing(xyz, graph=graph, features=features, min_region_size=10)
>>> int(ids.max()), bool((ids[features["valid"]] == 0).all())
(0, True)
"""

from __future__ import annotations

import lazy_loader


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
